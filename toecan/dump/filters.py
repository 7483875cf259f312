"""candump's frame filters: ``123:7FF`` (match), ``123~7FF`` (no match),
``#ERRMASK`` (error frames), ``j`` (all filters must match instead of any).

The semantics are SocketCAN's CAN_RAW_FILTER: a frame matches ``id:mask``
when ``frame_id & mask == id & mask``, where the frame id carries the EFF
(0x80000000) and RTR (0x40000000) flags, so ``123:7FF`` also matches the
29-bit id 0x123 and remote frames, ``123:C00007FF`` only a standard data
frame. As in candump, an 8-digit id sets the EFF flag.
"""

from __future__ import annotations

from typing import Iterable

from toecan.dump.candump import ERROR, EXTENDED, REMOTE
from toecan.errors import ToecanError

__all__ = ["FilterSet", "FilterError"]

EFF_FLAG = 0x80000000
RTR_FLAG = 0x40000000
_ERR_FLAG = 0x20000000  # also CAN_INV_FILTER in a filter's id
_CACHE_LIMIT = 4096


class FilterError(ToecanError, ValueError):
    """A filter that is not of candump's form."""


def _hex(text: str, spec: str) -> int:
    if not text or len(text) > 8 or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise FilterError(f"bad filter {spec!r}: {text!r} is not a hex number of at most 8 digits")
    return int(text, 16)


class FilterSet:
    """A list of candump filters; ``FilterSet([])`` passes everything.

    Each spec may hold several comma-separated filters (``"181:7FF,182:7FF,j"``).
    """

    def __init__(self, specs: Iterable[str] = ()) -> None:
        self.filters: list[tuple[int, int, bool]] = []  # (id, mask, inverted)
        self.err_mask: int | None = None
        self.join = False
        for spec in specs:
            for token in spec.split(","):
                self._add(token.strip(), spec)
        self._cache: dict[tuple[int, int], bool] = {}

    def _add(self, token: str, spec: str) -> None:
        if not token:
            return
        if token in ("j", "J"):
            self.join = True
            return
        if token[0] == "#":
            self.err_mask = (self.err_mask or 0) | (_hex(token[1:], spec) & 0x1FFFFFFF)
            return
        for sep, inverted in ((":", False), ("~", True)):
            if sep in token:
                id_text, _, mask_text = token.partition(sep)
                can_id = _hex(id_text, spec)
                mask = _hex(mask_text, spec) & ~_ERR_FLAG
                if len(id_text) == 8:
                    can_id |= EFF_FLAG
                self.filters.append((can_id & ~_ERR_FLAG, mask, inverted))
                return
        raise FilterError(f"bad filter {token!r}: expected ID:MASK, ID~MASK, #ERRMASK or j")

    @property
    def passes_all(self) -> bool:
        return not self.filters and self.err_mask is None

    def _match(self, can_id: int, flags: int) -> bool:
        if flags & ERROR:
            return self.err_mask is None or bool(can_id & self.err_mask)
        if not self.filters:
            return True
        full = can_id | (EFF_FLAG if flags & EXTENDED else 0) | (RTR_FLAG if flags & REMOTE else 0)
        results = (((full & mask) == (fid & mask)) != inverted for fid, mask, inverted in self.filters)
        return all(results) if self.join else any(results)

    def __call__(self, can_id: int, flags: int) -> bool:
        """Does a frame with this id and these flags (candump.EXTENDED…) pass?"""
        key = (can_id, flags)
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) >= _CACHE_LIMIT:
                self._cache.clear()
            hit = self._cache[key] = self._match(can_id, flags)
        return hit
