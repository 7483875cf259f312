"""Whole blocks of the canonical candump ``-L`` line, checked and rewritten with numpy.

Without meaning to compute (``--no-decode``), a dump is only parsing and
printing; done per line in Python that is ~1 µs a line, 20× slower than
reading the file. Almost every line of a real log has one shape,
``(SSSSSSSSSS.UUUUUU) <channel> III#DD…`` (candump's own ``%010ld.%06ld``, the
same interface, an 11-bit id in upper-case hex, 0–8 data bytes in upper-case
hex); for a block of those, numpy checks every character at once and builds
the default view the same way. A line of any other shape is left to the
per-line parser: the scanner only says which lines are canonical, never
rejects one.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BlockScanner"]

_DIGIT = np.zeros(256, dtype=bool)
_DIGIT[np.frombuffer(b"0123456789", dtype=np.uint8)] = True
_HEX = _DIGIT.copy()
_HEX[np.frombuffer(b"ABCDEF", dtype=np.uint8)] = True
_HEX_VALUE = np.zeros(256, dtype=np.int32)
_HEX_VALUE[np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)] = np.arange(16, dtype=np.int32)
_ID_FIRST = np.zeros(256, dtype=bool)
_ID_FIRST[np.frombuffer(b"01234567", dtype=np.uint8)] = True
_NL = 10
_TS = 17  # "SSSSSSSSSS.UUUUUU"


class BlockScanner:
    """Canonical lines of one interface ``channel``: which they are, and their default view."""

    def __init__(self, channel: str) -> None:
        self.channel = channel
        ch = channel.encode("ascii")
        self._ch = np.frombuffer(ch, dtype=np.uint8)
        lc = len(ch)
        self.prefix = 25 + lc  # bytes before the data: "(" ts ") " channel " " id "#"
        const = {0: ord("("), 11: ord("."), 18: ord(")"), 19: ord(" "), 20 + lc: ord(" "), 24 + lc: ord("#")}
        for i, c in enumerate(ch):
            const[20 + i] = c
        self._const_idx = np.array(sorted(const), dtype=np.int64)
        self._const_val = np.array([const[i] for i in sorted(const)], dtype=np.uint8)
        self._digit_idx = np.array(list(range(1, 11)) + list(range(12, 18)), dtype=np.int64)
        self._id_idx = 21 + lc
        self._cols = np.arange(self.prefix, dtype=np.int32)  # int32 indices and np.take: 3x faster gathers
        self._data_cols = np.arange(16, dtype=np.int32)

    def scan(self, block: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(line starts, line ends, canonical?) for a block of whole lines (ending with a newline)."""
        a = np.frombuffer(block, dtype=np.uint8)
        ends = np.flatnonzero(a == _NL).astype(np.int32)
        starts = np.empty_like(ends)
        if len(ends):
            starts[0] = 0
            starts[1:] = ends[:-1] + 1
        data_len = ends - starts - self.prefix
        ok = (data_len >= 0) & (data_len <= 16) & (data_len % 2 == 0)
        head = np.take(a, starts[:, None] + self._cols, mode="clip")
        ok &= (head[:, self._const_idx] == self._const_val).all(axis=1)
        ok &= _DIGIT[head[:, self._digit_idx]].all(axis=1)
        ok &= _ID_FIRST[head[:, self._id_idx]] & _HEX[head[:, self._id_idx + 1]] & _HEX[head[:, self._id_idx + 2]]
        data = np.take(a, (starts + self.prefix)[:, None] + self._data_cols, mode="clip")
        inside = self._data_cols[None, :] < data_len[:, None]
        ok &= (_HEX[data] | ~inside).all(axis=1)
        return starts, ends, ok

    def ids(self, block: bytes, starts: np.ndarray) -> np.ndarray:
        """The 11-bit ids of canonical lines (for any other line of ``starts`` a value that
        means nothing: a short last line has no id column, so indices are clipped)."""
        a = np.frombuffer(block, dtype=np.uint8)
        at = starts + self._id_idx
        return (_HEX_VALUE[np.take(a, at, mode="clip")] << 8) | (_HEX_VALUE[np.take(a, at + 1, mode="clip")] << 4) \
            | _HEX_VALUE[np.take(a, at + 2, mode="clip")]

    def view(self, block: bytes, starts: np.ndarray, ends: np.ndarray, width: int, indent_sff: bool,
             timestamps: bool) -> bytes:
        """candump's default view of canonical lines (all of ``starts``/``ends`` must be):
        ``  <channel>  III   [n]  DD DD…`` padded to ``width``, optionally ``-t a``."""
        a = np.frombuffer(block, dtype=np.uint8)
        m = len(starts)
        if m == 0:
            return b""
        n = (ends - starts - self.prefix) // 2
        lead = b" (" if timestamps else b"  "
        segments: list[tuple[bytes | None, int]] = [(lead, 0)]  # (constant, or None: copy from column)
        if timestamps:
            segments += [(None, 1 + k) for k in range(_TS)] + [(b")  ", 0)]
        segments.append((self.channel.rjust(width).encode("ascii") + b"  " + (b"     " if indent_sff else b""), 0))
        segments += [(None, self._id_idx + k) for k in range(3)]
        segments.append((b"   [", 0))
        columns: list[np.ndarray] = []
        for const, col in segments:
            if const is None:
                columns.append(np.take(a, starts + col)[:, None])
            else:
                columns.append(np.broadcast_to(np.frombuffer(const, dtype=np.uint8), (m, len(const))))
        head = np.concatenate(columns, axis=1)
        h = head.shape[1]  # the data-length digit goes here, then "]", then "  " or " "
        out = np.full((m, h + 28), ord(" "), dtype=np.uint8)  # the longest line: 8 bytes, newline at h + 27
        out[:, :h] = head
        out[:, h] = n + ord("0")
        out[:, h + 1] = ord("]")
        data_at = (starts + self.prefix)[:, None] + self._data_cols
        pairs = np.take(a, data_at, mode="clip")
        cols = h + 4 + 3 * (self._data_cols // 2) + (self._data_cols % 2)  # "XX XX …" after "]  "
        out[:, cols] = pairs
        rows = np.arange(m)
        newline_at = h + 3 + 3 * n  # "[0] " + newline, or "[n]  XX … XX" + newline
        out[rows, newline_at] = _NL
        keep = np.arange(out.shape[1])[None, :] <= newline_at[:, None]
        return out[keep].tobytes()
