"""candump's line formats (can-utils lib.c / candump.c), parsed and printed exactly.

Two forms exist:

* the log form ``candump -L`` / ``-l`` writes and canplayer, cantools and
  python-can read: ``(1436509052.249713) vcan0 181#0011223344556677``;
* the default view: ``  vcan0  181   [8]  00 11 22 33 44 55 66 77``, with
  ``-t a|d|z|A`` a timestamp in front, ``-a`` the payload as ASCII behind,
  ``-x`` ``RX - -`` after the interface, ``-8`` the raw DLC in braces (``{C}``),
  error frames marked ``ERRORFRAME``.

A frame is a :class:`Frame`; timestamps stay text (``"1436509052.249713"``,
seconds with six decimals, as candump prints them) so a log is reproduced
byte for byte and a number is parsed only where one is needed (:func:`ts_micros`).
"""

from __future__ import annotations

import time
from typing import NamedTuple

from toecan.errors import ToecanError

__all__ = [
    "EXTENDED",
    "REMOTE",
    "ERROR",
    "FD",
    "BRS",
    "ESI",
    "FDF",
    "Frame",
    "LineError",
    "MAX_LINE",
    "fast_log_line",
    "log_fields",
    "parse_log_line",
    "parse_view_line",
    "parse_line",
    "is_log_form",
    "format_log",
    "format_view",
    "view_timestamp",
    "ts_micros",
    "micros_to_ts",
]

# Frame flags (toecan's own bits, not SocketCAN's can_id flags).
EXTENDED = 1  # 29-bit identifier
REMOTE = 2  # remote transmission request
ERROR = 4  # SocketCAN error frame (can_id carries the error class)
FD = 8  # CAN FD frame
BRS = 16  # CAN FD bit rate switch
ESI = 32  # CAN FD error state indicator
FDF = 64  # CAN FD frame flag CANFD_FDF (Linux >= 5.14 sets it on received FD frames: "##5…")

MAX_LINE = 4096  # characters: a longer line is not candump text (its longest frame line is ~200)

_SOCKETCAN_ERR_FLAG = 0x20000000
_SFF_MASK = 0x7FF
_EFF_MASK = 0x1FFFFFFF
_HEX = frozenset("0123456789abcdefABCDEF")
_UPPER_HEX = frozenset("0123456789ABCDEF")
_LEN8_DLC = "9ABCDEFabcdef"  # candump's _X suffix: a raw DLC above 8


class Frame(NamedTuple):
    """One CAN frame as a log shows it.

    ``ts``: seconds as text (``"1436509052.249713"``) or None when the source
    has none; ``dlc``: the data length code (for a remote frame the requested
    length, otherwise ``len(data)``; for a classic frame of 8 bytes it may be
    9..15, Linux's ``len8_dlc``, candump's ``_9``..``_F`` suffix).
    """

    ts: str | None
    channel: str
    can_id: int
    flags: int
    data: bytes
    dlc: int

    @property
    def timestamp(self) -> float | None:
        """Seconds (float), or None."""
        return None if self.ts is None else float(self.ts)

    @property
    def is_extended(self) -> bool:
        return bool(self.flags & EXTENDED)

    @property
    def is_error(self) -> bool:
        return bool(self.flags & ERROR)

    @property
    def is_fd(self) -> bool:
        return bool(self.flags & FD)


class LineError(ToecanError, ValueError):
    """A line that is not a well-formed candump line; the message says why."""


def _new(ts: str | None, channel: str, can_id: int, flags: int, data: bytes, dlc: int) -> Frame:
    return tuple.__new__(Frame, (ts, channel, can_id, flags, data, dlc))


def _bad_hex(text: str) -> str:
    """The first pair of characters in ``text`` that is not hex, for the error message."""
    for i in range(0, len(text), 2):
        pair = text[i : i + 2]
        if len(pair) < 2 or not set(pair) <= _HEX:
            return pair
    return text


def _parse_can_id(text: str) -> tuple[int, int]:
    """candump's id field: 3 hex digits = 11-bit, 8 digits = 29-bit or error frame."""
    n = len(text)
    if n not in (3, 8) or not set(text) <= _HEX:
        raise LineError(f"bad CAN id {text!r} (3 or 8 hex digits)")
    value = int(text, 16)
    if n == 3:
        if value > _SFF_MASK:
            raise LineError(f"CAN id {text!r} exceeds 11 bits")
        return value, 0
    if value & _SOCKETCAN_ERR_FLAG:
        return value & _EFF_MASK, EXTENDED | ERROR
    if value > _EFF_MASK:
        raise LineError(f"CAN id {text!r} exceeds 29 bits")
    return value, EXTENDED


def _parse_frame_field(text: str) -> tuple[int, int, bytes, int]:
    """``<id>#<data>``, ``<id>#R[dlc]``, ``<id>##<flags><data>`` (lib.c parse_canframe)."""
    id_text, sep, rest = text.partition("#")
    if not sep:
        raise LineError(f"no '#' in frame {text!r}")
    can_id, flags = _parse_can_id(id_text)
    if rest[:1] in ("R", "r") and not flags & ERROR:
        dlc_text = rest[1:]
        if not dlc_text:
            return can_id, flags | REMOTE, b"", 0
        if len(dlc_text) == 1 and dlc_text in "012345678":
            return can_id, flags | REMOTE, b"", int(dlc_text)
        if len(dlc_text) == 3 and dlc_text[:2] == "8_" and dlc_text[2] in _LEN8_DLC:
            return can_id, flags | REMOTE, b"", int(dlc_text[2], 16)
        raise LineError(f"bad remote frame length {dlc_text!r}")
    maxlen = 8
    len8_dlc = 0
    if rest[:1] == "#":
        fd_flags = rest[1:2]
        if not fd_flags or fd_flags not in "0123456789ABCDEFabcdef":
            raise LineError(f"bad CAN FD flags {fd_flags!r}")
        bits = int(fd_flags, 16)
        flags |= FD | (BRS if bits & 1 else 0) | (ESI if bits & 2 else 0) | (FDF if bits & 4 else 0)
        rest = rest[2:]
        maxlen = 64
    elif "_" in rest:  # lib.c: "_" and one hex digit 9..F after exactly 8 bytes, the raw DLC
        rest, _, suffix = rest.partition("_")
        if len(suffix) != 1 or suffix not in _LEN8_DLC:
            raise LineError(f"bad len8_dlc suffix {'_' + suffix!r} (_9 .. _F after 8 data bytes)")
        len8_dlc = int(suffix, 16)
    if "." in rest:  # lib.c skips one '.' before a byte ("11.22.33"), nowhere else
        parts = rest.split(".")
        if any(len(p) % 2 or (not p and 0 < k < len(parts) - 1) for k, p in enumerate(parts)):
            raise LineError(f"misplaced '.' in data {rest!r}")
        rest = "".join(parts)
    if len(rest) % 2:
        raise LineError(f"odd number of hex digits in data {rest!r}")
    try:
        data = bytes.fromhex(rest)
    except ValueError:
        raise LineError(f"bad hex data {_bad_hex(rest)!r}") from None
    if len(rest) != 2 * len(data):  # fromhex skips whitespace; a log field has none
        raise LineError(f"bad hex data {rest!r}")
    if len(data) > maxlen:
        raise LineError(f"{len(data)} data bytes in a {'CAN FD' if maxlen == 64 else 'classic CAN'} frame")
    if len8_dlc:
        if len(data) != 8:
            raise LineError(f"len8_dlc suffix after {len(data)} data bytes (only after 8)")
        return can_id, flags, data, len8_dlc
    return can_id, flags, data, len(data)


def _check_ts(ts: str) -> str:
    """Seconds and exactly six digits of microseconds (``1436509052.249713``), as candump
    writes them: can-utils reads ``(1.5)`` as 1 s and 5 µs, python-can as 1.5 s, so a
    fraction of any other length is ambiguous and the line malformed."""
    sec, dot, frac = ts.partition(".")
    if not (dot and sec.isdigit() and sec.isascii() and len(frac) == 6 and frac.isdigit() and frac.isascii()):
        raise LineError(f"bad timestamp {ts!r} (seconds and six digits of microseconds)")
    return ts


# canonical 3-digit ids: a dict look-up both validates and converts
_SFF_IDS = {f"{i:03X}": i for i in range(_SFF_MASK + 1)}


def log_fields(line: str) -> tuple[str, str, int, int, bytes, int] | None:
    """The common case of :func:`parse_log_line` (11-bit id, classic data frame,
    ASCII) as a plain tuple in :class:`Frame` order, or None when the line needs
    the full parser (which says what is wrong). The hot path of a dump."""
    parts = line.split()
    if len(parts) != 3 or len(line) > MAX_LINE:
        return None
    ts, channel, field = parts
    if ts[0] != "(" or ts[-1] != ")" or field[3:4] != "#" or not line.isascii():
        return None
    can_id = _SFF_IDS.get(field[:3])
    if can_id is None:
        return None
    ts = ts[1:-1]
    sec, dot, frac = ts.partition(".")
    if not (dot and sec.isdigit() and frac.isdigit() and len(frac) == 6):
        return None
    try:
        data = bytes.fromhex(field[4:])  # rejects R (remote), # (CAN FD) and bad hex
    except ValueError:
        return None
    n = len(data)
    if n > 8:
        return None
    return (ts, channel, can_id, 0, data, n)


def fast_log_line(line: str) -> Frame | None:
    """:func:`log_fields` as a :class:`Frame`."""
    fields = log_fields(line)
    return None if fields is None else tuple.__new__(Frame, fields)


def parse_log_line(line: str) -> Frame:
    """Parse one ``candump -L`` line: ``(ts) channel frame`` with an optional
    trailing ``R``/``T`` (direction, newer can-utils)."""
    if len(line) > MAX_LINE:
        raise LineError(f"line of {len(line)} characters")
    if not line.isascii():
        raise LineError(f"non-ASCII characters in {line.strip()[:40]!r}")
    parts = line.split()
    n = len(parts)
    if n != 3 and not (n == 4 and parts[3] in ("R", "T")):
        raise LineError("not a candump -L line '(time) interface id#data'")
    ts, channel, field = parts[0], parts[1], parts[2]
    if ts[:1] != "(" or ts[-1:] != ")":
        raise LineError(f"bad timestamp {ts!r}")
    can_id, flags, data, dlc = _parse_frame_field(field)
    return _new(_check_ts(ts[1:-1]), channel, can_id, flags, data, dlc)


def _parse_view_timestamp(parts: list[str]) -> tuple[str | None, int]:
    """Timestamp of a default-view line; returns (seconds text, tokens used)."""
    first = parts[0]
    if first[:1] != "(":
        return None, 0
    if first[-1:] == ")":
        return _check_ts(first[1:-1]), 1
    # -t A: "(2015-07-10 08:17:32.249713)", local time with date
    if len(parts) < 2 or parts[1][-1:] != ")":
        raise LineError(f"bad timestamp {first!r}")
    text = f"{first[1:]} {parts[1][:-1]}"
    clock, dot, frac = text.partition(".")
    try:
        seconds = int(time.mktime(time.strptime(clock, "%Y-%m-%d %H:%M:%S")))
    except (ValueError, OverflowError):
        raise LineError(f"bad timestamp {text!r}") from None
    if not dot or not (len(frac) == 6 and frac.isdigit() and frac.isascii()):
        raise LineError(f"bad timestamp {text!r} (seconds and six digits of microseconds)")
    return f"{seconds}.{frac}", 2


def parse_view_line(line: str) -> Frame:
    """Parse one line of candump's default view (any of ``-t``, ``-a``, ``-x``, ``-e``).

    Anything after the payload (ASCII column, ``ERRORFRAME``, a meaning) is ignored.
    """
    if len(line) > MAX_LINE:
        raise LineError(f"line of {len(line)} characters")
    if not line.isascii():
        raise LineError(f"non-ASCII characters in {line.strip()[:40]!r}")
    parts = line.split()
    if not parts:
        raise LineError("empty line")
    ts, i = _parse_view_timestamp(parts)
    if len(parts) < i + 3:
        raise LineError("not a candump line 'interface id [len] data'")
    channel = parts[i]
    i += 1
    extra = 0
    if parts[i] in ("RX", "TX") and len(parts) >= i + 5:  # -x: "RX - -" / "TX B E" (BRS, ESI)
        extra = (BRS if parts[i + 1] == "B" else 0) | (ESI if parts[i + 2] == "E" else 0)
        i += 3
    can_id, flags = _parse_can_id(parts[i])
    dlc_text = parts[i + 1]
    raw_dlc = 0
    if len(dlc_text) == 3 and dlc_text[0] == "{" and dlc_text[2] == "}" and dlc_text[1] in _UPPER_HEX:
        raw_dlc = int(dlc_text[1], 16)  # candump -8: the raw DLC of a classic frame, "{C}" for 8 bytes
        dlc = min(raw_dlc, 8)
    else:
        if dlc_text[:1] != "[" or dlc_text[-1:] != "]" or not dlc_text[1:-1].isdigit():
            raise LineError(f"bad length field {dlc_text!r}")
        dlc = int(dlc_text[1:-1])
        if len(dlc_text) == 4:  # "[08]", "[12]": the CAN FD view
            flags |= FD | extra
            if dlc > 64:
                raise LineError(f"bad length field {dlc_text!r}")
        elif dlc > 8:
            raise LineError(f"bad length field {dlc_text!r}")
    body = parts[i + 2 :]
    if body[:2] == ["remote", "request"]:
        return _new(ts, channel, can_id, flags | REMOTE, b"", max(dlc, raw_dlc))
    if len(body) < dlc:
        raise LineError(f"{len(body)} data bytes for length {dlc}")
    hex_bytes = body[:dlc]
    for pair in hex_bytes:
        if len(pair) != 2 or not set(pair) <= _HEX:
            raise LineError(f"bad hex data {pair!r}")
    if len(body) > dlc and len(body[dlc]) == 2 and set(body[dlc]) <= _UPPER_HEX:
        raise LineError(f"more data bytes than length {dlc}")
    return _new(ts, channel, can_id, flags, bytes.fromhex("".join(hex_bytes)), max(dlc, raw_dlc))


def is_log_form(line: str) -> bool:
    """Is this line in the log form (``(time) interface id#data``) rather than the default view?"""
    parts = line.split(None, 3)
    return len(parts) >= 3 and parts[0][:1] == "(" and parts[0][-1:] == ")" and "#" in parts[2]


def parse_line(line: str) -> Frame:
    """Parse a line of either form (the log form is recognised by its ``id#data`` field)."""
    if is_log_form(line):
        return parse_log_line(line)
    return parse_view_line(line)


def format_log_field(frame: Frame) -> str:
    """The ``id#data`` field of the log form (lib.c sprint_canframe, no separators)."""
    flags = frame.flags
    if flags & ERROR:
        head = f"{frame.can_id | _SOCKETCAN_ERR_FLAG:08X}#"
    elif flags & EXTENDED:
        head = f"{frame.can_id:08X}#"
    else:
        head = f"{frame.can_id:03X}#"
    dlc = frame.dlc
    if flags & REMOTE and not flags & FD:
        if 8 < dlc <= 15:
            return f"{head}R8_{dlc:X}"
        return f"{head}R{dlc}" if 0 < dlc <= 8 else f"{head}R"
    if flags & FD:
        head = f"{head}#{(1 if flags & BRS else 0) | (2 if flags & ESI else 0) | (4 if flags & FDF else 0):X}"
    elif 8 < dlc <= 15 and len(frame.data) == 8:
        return f"{head}{frame.data.hex().upper()}_{dlc:X}"
    return head + frame.data.hex().upper()


def _log_ts(ts: str | None) -> str:
    """candump -L prints ``%010ld.%06ld``."""
    if ts is None:
        return "0000000000.000000"
    sec, _, frac = ts.partition(".")
    return f"{sec.zfill(10)}.{frac[:6].ljust(6, '0')}"


def format_log(frame: Frame) -> str:
    """The ``candump -L`` line of a frame (no newline)."""
    return f"({_log_ts(frame.ts)}) {frame.channel} {format_log_field(frame)}"


def format_view(frame: Frame, indent_sff: bool = False, ascii: bool = False) -> str:
    """The frame part of candump's default view (lib.c sprint_long_canframe):
    ``181   [8]  00 11 22 33 44 55 66 77`` (no interface, no timestamp)."""
    flags = frame.flags
    data = frame.data
    n = len(data)
    if flags & ERROR:
        head = f"{frame.can_id | _SOCKETCAN_ERR_FLAG:08X}  "
    elif flags & EXTENDED:
        head = f"{frame.can_id:08X}  "
    elif indent_sff:
        head = f"     {frame.can_id:03X}  "
    else:
        head = f"{frame.can_id:03X}  "
    if flags & FD:
        text = f"{head}[{n:02d}]  {data.hex(' ').upper()}" if n else f"{head}[00] "
    elif flags & REMOTE:
        return f"{head} [{min(frame.dlc, 8)}]  remote request"
    else:
        text = f"{head} [{n}]  {data.hex(' ').upper()}" if n else f"{head} [0] "
    if n > 8:
        return text
    if flags & ERROR:
        return text + "ERRORFRAME".rjust(3 * (8 - n) + 13)
    if ascii:
        chars = "".join(chr(b) if 0x1F < b < 0x7F else "." for b in data)
        return f"{text}{chr(39).rjust(3 * (8 - n) + 4)}{chars}'"
    return text


def ts_micros(ts: str) -> int:
    """Exact integer microseconds of a seconds text (no float rounding)."""
    sec, _, frac = ts.partition(".")
    return int(sec) * 1_000_000 + int(frac[:6].ljust(6, "0"))


def micros_to_ts(us: int) -> str:
    return f"{us // 1_000_000}.{us % 1_000_000:06d}"


def view_timestamp(mode: str, us: int, ref_us: int | None) -> str:
    """candump's ``-t`` prefix for one frame at ``us`` microseconds.

    ``a`` absolute ``(%010ld.%06ld)``, ``A`` local date, ``d``/``z`` the time
    since ``ref_us`` (the previous or the first frame) as ``(%03ld.%06ld)``.
    """
    if mode == "a":
        return f"({us // 1_000_000:010d}.{us % 1_000_000:06d}) "
    if mode == "A":
        clock = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(us // 1_000_000))
        return f"({clock}.{us % 1_000_000:06d}) "
    diff = 0 if ref_us is None else max(us - ref_us, 0)
    return f"({diff // 1_000_000:03d}.{diff % 1_000_000:06d}) "
