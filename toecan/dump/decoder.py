"""Fast DBC decoding for the dump, compiled from cantools ``Message`` objects.

cantools' ``Message.decode`` costs microseconds per frame; a dump of a busy
bus needs a fraction of that. Each message is compiled once into two small
Python functions (generated source, exec'd): ``text(data)`` renders the
signals as ``name=value unit`` in one ``%`` format, ``values(data)`` returns
them as a dict. Byte-aligned little-endian layouts unpack with one
precompiled ``struct``; any other layout (Motorola, odd bit positions and
lengths, floats) takes shifts and masks on the payload as one integer.
Multiplexed and container messages, and frames whose length differs from the
DBC's, fall back to cantools itself (correct, slower, rare).

Generic over any DBC: nothing here knows toecan's frames.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import cantools

__all__ = ["MessageDecoder", "DbcDecoder", "signal_format", "load_dbc"]

_STRUCT_CODES = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h",
                 (32, False): "I", (32, True): "i", (64, False): "Q", (64, True): "q"}
_FLOAT_CODES = {32: "f", 64: "d"}


def signal_format(scale: float, is_float: bool, is_int: bool) -> str:
    """The ``%`` conversion showing every step of a signal's resolution.

    Integer-valued signals print as integers; a scale of 180/32768 (0.0055)
    needs four decimals, 0.001 three.
    """
    if is_float:
        return "%.7g"
    if is_int:
        return "%d"
    step = abs(scale)
    decimals = max(0, math.ceil(-math.log10(step) - 1e-9))
    if abs(step * 10**decimals - round(step * 10**decimals)) > 1e-9:
        decimals += 1
    return f"%.{decimals}f"


def _unit_suffix(unit: str | None) -> str:
    if not unit:
        return ""
    return unit if unit[0] in "°%" else f" {unit}"


@dataclass(frozen=True)
class _Sig:
    name: str
    unit: str | None
    scale: float
    offset: float
    is_float: bool
    is_int: bool  # physical value is an integer (scale and offset integers, not float)
    choices: dict[int, str] | None
    start: int  # bit position of the LSB in the little-endian or big-endian payload integer
    length: int
    signed: bool
    big_endian: bool
    first_byte: int  # byte span, to know whether a short frame still carries it
    last_byte: int


def _signal_info(sig: Any, length_bytes: int) -> _Sig:
    conv = sig.conversion
    scale, offset = conv.scale, conv.offset
    is_float = bool(conv.is_float)
    is_int = (not is_float and float(scale).is_integer() and float(offset).is_integer())
    choices = {int(k): str(v) for k, v in sig.choices.items()} if sig.choices else None
    if sig.byte_order == "big_endian":
        # DBC numbers Motorola signals by their MSB (byte*8 + bit, bit 0 = LSB of the byte);
        # in the payload read as one big-endian integer that bit sits at:
        msb = (length_bytes - 1 - sig.start // 8) * 8 + sig.start % 8
        lsb = msb - sig.length + 1
        first = sig.start // 8
        last = length_bytes - 1 - lsb // 8
        return _Sig(sig.name, sig.unit, scale, offset, is_float, is_int, choices, lsb, sig.length,
                    bool(sig.is_signed), True, first, last)
    first = sig.start // 8
    last = (sig.start + sig.length - 1) // 8
    return _Sig(sig.name, sig.unit, scale, offset, is_float, is_int, choices, sig.start, sig.length,
                bool(sig.is_signed), False, first, last)


def _struct_plan(sigs: list[_Sig], length: int) -> tuple[str, list[str], list[str], dict[int, tuple[str, int]]] | None:
    """How to unpack a little-endian layout with one ``struct`` call.

    Byte-aligned 8/16/32/64-bit signals are struct fields of their own; runs of
    bytes that only bit-field signals touch are unpacked as one integer
    ("chunk") and cut with shifts. Returns (format, unpack targets, extra source
    lines setting r<i>), or None when the layout does not allow it (Motorola
    signals, overlaps); the last item maps a bit-field signal to (chunk, shift).
    """
    owner: list[int | None] = [None] * length
    aligned: set[int] = set()
    for i, s in enumerate(sigs):
        if s.big_endian or s.start + s.length > 8 * length:
            return None
        codes = _FLOAT_CODES if s.is_float else {n: c for (n, signed), c in _STRUCT_CODES.items()
                                                  if signed == s.signed}
        if s.start % 8 == 0 and s.length in codes:
            for b in range(s.start // 8, (s.start + s.length) // 8):
                if owner[b] is not None:
                    return None
                owner[b] = i
            aligned.add(i)
        elif s.is_float:
            return None
    bits = [False] * length
    for i, s in enumerate(sigs):
        if i not in aligned:
            for b in range(s.start // 8, (s.start + s.length - 1) // 8 + 1):
                if owner[b] is not None:
                    return None
                bits[b] = True
    fmt, targets, extra = "<", [], []
    chunk_of: dict[int, int] = {}  # byte -> first byte of its chunk
    b = 0
    while b < length:
        o = owner[b]
        if o is not None:
            s = sigs[o]
            fmt += _FLOAT_CODES[s.length] if s.is_float else _STRUCT_CODES[(s.length, s.signed)]
            targets.append(f"r{o}")
            b += s.length // 8
        elif bits[b]:
            first = b
            while b < length and bits[b]:
                chunk_of[b] = first
                b += 1
            size = b - first
            code = {1: "B", 2: "H", 4: "I", 8: "Q"}.get(size)
            fmt += code or f"{size}s"
            targets.append(f"c{first}")
            if code is None:
                extra.append(f"c{first} = _from(c{first}, 'little')")
        else:
            fmt += "x"
            b += 1
    bit_of: dict[int, tuple[str, int]] = {}
    for i, s in enumerate(sigs):
        if i in aligned:
            continue
        first = chunk_of[s.start // 8]
        shift = s.start - 8 * first
        bit_of[i] = (f"c{first}", shift)
        mask = (1 << s.length) - 1
        extra.append(f"r{i} = (c{first} >> {shift}) & {mask:#x}" if shift else f"r{i} = c{first} & {mask:#x}")
        if s.signed:
            extra.append(f"if r{i} & {1 << (s.length - 1):#x}: r{i} -= {1 << s.length:#x}")
    return fmt, targets, extra, bit_of


_CACHE_LIMIT = 4096  # texts cached per signal


def _text_cache(fmt: str, scale: float, offset: float, unit: str = "") -> tuple[dict[Any, str], Callable[[Any], str]]:
    """A raw value → text cache for one signal, and the function that fills it on a miss."""
    cache: dict[Any, str] = {}

    def put(raw: Any) -> str:
        text = fmt % (raw * scale + offset if offset else raw * scale) + unit
        if len(cache) < _CACHE_LIMIT:
            cache[raw] = text
        return text
    return cache, put


def _escape(text: str) -> str:
    return text.replace("%", "%%")


class MessageDecoder:
    """One DBC message compiled: ``text(data)``, ``values(data)``, and its counter signal."""

    def __init__(self, message: Any, counter_names: Iterable[str] = ("counter",)) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended: bool = bool(message.is_extended_frame)
        self.length: int = message.length
        self.signal_names: list[str] = [s.name for s in message.signals]
        self.units: dict[str, str] = {s.name: s.unit for s in message.signals if s.unit}
        self._complex = bool(message.is_multiplexed() or message.is_container)
        sigs = [] if self._complex else [_signal_info(s, self.length) for s in message.signals]
        self._sigs = sigs
        wanted = tuple(n.lower() for n in counter_names)
        #: the sample counter (an unsigned integer signal named like ``counter``), if any
        self.counter_signal: str | None = None
        self.counter_bits = 0
        for s in sigs:
            if s.is_int and not s.signed and not s.is_float and s.scale == 1 and s.offset == 0 \
                    and any(w in s.name.lower() for w in wanted):
                self.counter_signal, self.counter_bits = s.name, s.length
        self.text: Callable[[bytes], str]
        self.values: Callable[[bytes], dict[str, Any]]
        #: ``text_counter(data) -> (text, counter or None)`` when the message has a counter
        self.text_counter: Callable[[bytes], tuple[str, int | None]] | None = None
        if self._complex:
            self.text, self.values = self._cantools_text, self._cantools_values
        else:
            self._compile()

    # -- code generation ---------------------------------------------------------------------

    def _unpack_lines(self, ns: dict[str, Any]) -> tuple[list[str], list[str], dict[int, tuple[str, int]]]:
        """Source lines that set r0, r1, … (raw signal values) from ``d``; those names;
        and where the bit-field signals sit (chunk variable, shift) if a struct unpacks."""
        sigs = self._sigs
        plan = _struct_plan(sigs, self.length)
        if plan is not None:
            fmt, targets, extra, bit_of = plan
            ns["_unpack"] = struct.Struct(fmt).unpack
            lhs = ", ".join(targets) + ("," if len(targets) == 1 else "")
            return [f"{lhs} = _unpack(d)", *extra], [f"r{i}" for i in range(len(sigs))], bit_of
        lines = [f"if len(d) != {self.length}: raise _error"]
        if any(not s.big_endian for s in sigs):
            lines.append("il = _from(d, 'little')")
        if any(s.big_endian for s in sigs):
            lines.append("ib = _from(d, 'big')")
        for i, s in enumerate(sigs):
            src = "ib" if s.big_endian else "il"
            mask = (1 << s.length) - 1
            lines.append(f"r{i} = ({src} >> {s.start}) & {mask:#x}" if s.start else f"r{i} = {src} & {mask:#x}")
            if s.is_float:
                code = _FLOAT_CODES.get(s.length)
                if code is None:
                    raise ValueError(f"{self.name}.{s.name}: float signal of {s.length} bits")
                ns[f"_f{i}"] = struct.Struct("<" + code).unpack
                lines.append(f"r{i} = _f{i}(r{i}.to_bytes({s.length // 8}, 'little'))[0]")
            elif s.signed:
                lines.append(f"if r{i} & {1 << (s.length - 1):#x}: r{i} -= {1 << s.length:#x}")
        return lines, [f"r{i}" for i in range(len(sigs))], {}

    @staticmethod
    def _is_flag(s: _Sig) -> bool:
        return (s.length == 1 and not s.signed and not s.is_float and s.scale == 1 and s.offset == 0
                and not s.choices and not s.unit)

    def _compile(self) -> None:
        sigs = self._sigs
        ns: dict[str, Any] = {"_slow_text": self._slow_text, "_slow_values": self._slow_values,
                              "_error": struct.error, "_from": int.from_bytes}
        body, raw, bit_of = self._unpack_lines(ns) if sigs else ([], [], {})
        phys: list[str] = []
        for i, s in enumerate(sigs):
            expr = raw[i]
            if s.scale != 1:
                ns[f"_s{i}"] = int(s.scale) if s.is_int else s.scale
                expr = f"{expr} * _s{i}"
            if s.offset != 0:
                ns[f"_o{i}"] = int(s.offset) if s.is_int else s.offset
                expr = f"{expr} + _o{i}"
            phys.append(expr)
        # One-bit flags (two or more, no unit, no value table) show as the names of
        # those set, "[Stationary CalibrationValid]", from a table indexed by the bits.
        flags = [i for i, s in enumerate(sigs) if self._is_flag(s)]
        text_skip: set[str] = set()  # extraction lines the text does not need
        if len(flags) < 2 or len(flags) > 12:
            flags = []
        fmt_parts: list[str] = []
        args: list[str] = []
        for i, s in enumerate(sigs):
            if flags and i == flags[0]:
                names = [sigs[k].name for k in flags]
                ns["_flags"] = tuple("[" + " ".join(n for b, n in enumerate(names) if v >> b & 1) + "]"
                                     for v in range(1 << len(flags)))
                fmt_parts.append("%s")
                places = [bit_of.get(k) for k in flags]
                if all(p is not None and p[0] == places[0][0] and p[1] == places[0][1] + b  # type: ignore[index]
                       for b, p in enumerate(places)):
                    # consecutive bits of one chunk: the table index is a single shift and mask
                    var, shift = places[0]  # type: ignore[misc]
                    args.append(f"_flags[({var} >> {shift}) & {(1 << len(flags)) - 1:#x}]" if shift
                                else f"_flags[{var} & {(1 << len(flags)) - 1:#x}]")
                    text_skip = {f"r{k} = " for k in flags}
                else:
                    args.append("_flags[" + " | ".join(f"{raw[k]} << {b}" if b else raw[k]
                                                       for b, k in enumerate(flags)) + "]")
                continue
            if i in flags:
                continue
            unit = _escape(_unit_suffix(s.unit))
            if s.choices:
                # a value-table name stands alone; a number keeps its format and unit
                ns[f"_c{i}"] = s.choices
                ns[f"_m{i}"], ns[f"_p{i}"] = _text_cache(signal_format(s.scale, s.is_float, s.is_int),
                                                         s.scale, s.offset, _unit_suffix(s.unit))
                fmt_parts.append(f"{_escape(s.name)}=%s")
                args.append(f"(_c{i}.get({raw[i]}) or _m{i}.get({raw[i]}) or _p{i}({raw[i]}))")
            elif s.is_float or s.is_int:
                fmt_parts.append(f"{_escape(s.name)}={signal_format(s.scale, s.is_float, s.is_int)}{unit}")
                args.append(phys[i])
            else:
                # a scaled value: its text per raw value is cached (bounded), formatting floats is slow
                ns[f"_m{i}"], ns[f"_p{i}"] = _text_cache(signal_format(s.scale, False, False), s.scale, s.offset)
                fmt_parts.append(f"{_escape(s.name)}=%s{unit}")
                args.append(f"(_m{i}.get({raw[i]}) or _p{i}({raw[i]}))")
        ns["_fmt"] = " ".join(fmt_parts)
        def guard_of(lines: list[str]) -> str:
            inner = "".join(f"        {line}\n" for line in lines)
            return "    try:\n" + inner + "    except _error:\n        return {slow}\n"
        guard = guard_of(body)
        text_guard = guard_of([line for line in body if not any(line.startswith(p) for p in text_skip)])
        arg_list = ", ".join(args) + ("," if len(args) == 1 else "")
        counter_raw = raw[self.signal_names.index(self.counter_signal)] if self.counter_signal else None
        if sigs:
            text_src = f"def text(d):\n{text_guard.format(slow='_slow_text(d)')}    return _fmt % ({arg_list})\n"
            values_src = (f"def values(d):\n{guard.format(slow='_slow_values(d)')}"
                          f"    return {{{', '.join(f'{s.name!r}: {phys[i]}' for i, s in enumerate(sigs))}}}\n")
        else:
            text_src, values_src = "def text(d):\n    return ''\n", "def values(d):\n    return {}\n"
        sources = [text_src, values_src]
        if counter_raw is not None:
            # text and sample counter in one call, for the summary's gap count on the hot path
            sources.append(f"def text_counter(d):\n{text_guard.format(slow='(_slow_text(d), None)')}"
                           f"    return _fmt % ({arg_list}), {counter_raw}\n")
        for src in sources:
            exec(compile(src, f"<dbc {self.name}>", "exec"), ns)  # noqa: S102 - source generated above
        self.text, self.values = ns["text"], ns["values"]
        self.text_counter = ns.get("text_counter")
        self._text_src = "".join(sources)

    # -- slow paths ---------------------------------------------------------------------------

    def _partial(self, data: bytes) -> tuple[dict[str, Any], list[str]]:
        """Decode the signals a frame of unexpected length still carries completely."""
        n = len(data)
        padded = data[: self.length].ljust(self.length, b"\0")
        il = int.from_bytes(padded, "little")
        ib = int.from_bytes(padded, "big")
        values: dict[str, Any] = {}
        missing: list[str] = []
        for s in self._sigs:
            if s.last_byte >= n or s.first_byte >= n:
                missing.append(s.name)
                continue
            raw = ((ib if s.big_endian else il) >> s.start) & ((1 << s.length) - 1)
            if s.is_float:
                raw = struct.unpack("<" + _FLOAT_CODES[s.length], raw.to_bytes(s.length // 8, "little"))[0]
            elif s.signed and raw & (1 << (s.length - 1)):
                raw -= 1 << s.length
            phys = raw * s.scale + s.offset if (s.scale != 1 or s.offset != 0) else raw
            values[s.name] = phys
        return values, missing

    def _slow_values(self, data: bytes) -> dict[str, Any]:
        return self._partial(data)[0]

    def _slow_text(self, data: bytes) -> str:
        values, missing = self._partial(data)
        parts = []
        for s in self._sigs:
            if s.name in values:
                v = values[s.name]
                shown = s.choices.get(v, None) if s.choices and isinstance(v, int) else None
                if shown is None:
                    shown = signal_format(s.scale, s.is_float, s.is_int) % v
                parts.append(f"{s.name}={shown}{_unit_suffix(s.unit)}")
        note = f"[{len(data)} bytes, DBC says {self.length}"
        note += f"; missing {', '.join(missing)}]" if missing else "]"
        return " ".join(parts + [note])

    def _cantools_values(self, data: bytes) -> dict[str, Any]:
        try:
            return dict(self.message.decode(data, decode_choices=False, allow_truncated=True,
                                            allow_excess=True))
        except Exception as exc:  # cantools raises several types for a frame it cannot decode
            return {"error": str(exc)}

    def _cantools_text(self, data: bytes) -> str:
        try:
            decoded = self.message.decode(data, allow_truncated=True, allow_excess=True)
        except Exception as exc:
            return f"[cannot decode: {exc}]"
        return " ".join(f"{k}={v}{_unit_suffix(self.units.get(k))}" for k, v in decoded.items())


class DbcDecoder:
    """All messages of one or more DBC files, by (frame id, extended)."""

    def __init__(self, messages: Iterable[Any], counter_names: Iterable[str] = ("counter",)) -> None:
        self.by_id: dict[tuple[int, bool], MessageDecoder] = {}
        names = tuple(counter_names)
        for message in messages:
            dec = MessageDecoder(message, names)
            self.by_id[(dec.frame_id, dec.is_extended)] = dec

    @classmethod
    def from_files(cls, paths: Iterable[str | Path]) -> "DbcDecoder":
        return cls(m for p in paths for m in load_dbc(p).messages)

    def get(self, frame_id: int, extended: bool = False) -> MessageDecoder | None:
        return self.by_id.get((frame_id, extended))

    def __len__(self) -> int:
        return len(self.by_id)


def load_dbc(path: str | Path) -> Any:
    """A DBC file as a cantools database, with a clear error for a missing or bad file.

    Not strict (as ``cantools decode --no-strict``): a diagnostics tool reads the
    DBCs found in the field, overlapping signals and all.
    """
    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"DBC file {str(path)!r} not found") from None
    except Exception as exc:
        raise ValueError(f"cannot read DBC file {str(path)!r}: {exc}") from None
