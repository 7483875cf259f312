"""Fast PDO codecs compiled from the DBC: one precompiled ``struct`` per message.

cantools' ``Message.decode`` is the reference (cantools keeps its message model
in ``database/can/message.py`` beside the parser in ``formats/dbc.py``); this
module only makes the per-frame work cheap, with the same scaling.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Callable

from ..errors import ToecanError
from .cia301 import FunctionCode, _check_node_id
from .files import DBC_FILE, dbc
from .objects import DEFAULT_NODE_IDS, MASTER_NODE_ID, NODE_WHEELS

if TYPE_CHECKING:  # imported lazily: loading cantools costs ~0.3 s
    import cantools.database

__all__ = ["PdoCodec", "PdoLengthError", "sensor_codecs", "master_codecs", "master_steering_codec"]


class PdoLengthError(ToecanError, ValueError):
    """A PDO payload of the wrong length."""


_ALIGNED = {8: "b", 16: "h", 32: "i", 64: "q"}
_FLOATS = {32: "f", 64: "d"}
_CHUNK = {1: "B", 2: "H", 4: "I", 8: "Q"}


class PdoCodec:
    """Decode/encode one DBC message with a precompiled ``struct`` format (no cantools per call).

    Values are in signal order (by start bit, as cantools sorts them), scaled
    like cantools' ``Message.decode(decode_choices=False)``: ``raw * scale + offset``,
    an ``int`` where scale is 1 and offset 0. Little-endian (Intel) signals only:
    CANopen is little-endian.
    """

    def __init__(self, message: cantools.database.can.Message, frame_id: int | None = None) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id if frame_id is None else frame_id
        self.length: int = message.length
        signals = list(message.signals)
        for s in signals:
            if s.byte_order != "little_endian":
                raise ValueError(f"{message.name}.{s.name}: big-endian signals are not supported (CANopen is little-endian)")
            if s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{message.name}.{s.name}: multiplexed signals are not supported")
            if s.start + s.length > 8 * message.length:
                raise ValueError(f"{message.name}.{s.name}: signal beyond the message length")
        self.names: tuple[str, ...] = tuple(s.name for s in signals)
        self.units: tuple[str, ...] = tuple(s.unit or "" for s in signals)
        self.scales: tuple[float, ...] = tuple(s.scale for s in signals)
        self.offsets: tuple[float, ...] = tuple(s.offset for s in signals)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._signals = signals
        self.decode: Callable[[bytes | bytearray | memoryview], tuple[float | int, ...]]
        self.encode: Callable[[Sequence[float | int]], bytes]
        self._compile()
        self._compile_encode()

    def __repr__(self) -> str:
        return f"PdoCodec({self.name!r}, 0x{self.frame_id:03X}, {self.names})"

    def index(self, name: str) -> int:
        """Position of a signal in the decoded tuple."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"{self.name} has no signal {name!r} (signals: {', '.join(self.names)})") from None

    def decode_dict(self, data: bytes | bytearray | memoryview) -> dict[str, float | int]:
        """``{signal: value}``, for convenience (slower than ``decode``)."""
        return dict(zip(self.names, self.decode(data)))

    # The layout: aligned 8/16/32/64-bit signals are struct fields of their own;
    # the other signals are cut with shifts from "chunks", runs of bytes that
    # only such bit-field signals touch.
    def _compile(self) -> None:
        n = len(self._signals)
        owner: list[int | None] = [None] * self.length  # byte -> aligned signal
        aligned: set[int] = set()
        for i, s in enumerate(self._signals):
            if s.start % 8 == 0 and (s.length in (_FLOATS if s.is_float else _ALIGNED)):
                aligned.add(i)
                for b in range(s.start // 8, (s.start + s.length) // 8):
                    owner[b] = i
            elif s.is_float:
                raise ValueError(f"{self.name}.{s.name}: a float signal must be byte-aligned")
        bit_bytes = [False] * self.length
        for i, s in enumerate(self._signals):
            if i not in aligned:
                for b in range(s.start // 8, (s.start + s.length - 1) // 8 + 1):
                    o = owner[b]
                    if o is not None:
                        raise ValueError(f"{self.name}.{s.name}: overlaps signal {self._signals[o].name}")
                    bit_bytes[b] = True
        fmt = ["<"]
        fields: list[str] = []  # struct field variable names in byte order
        chunk_of_byte: dict[int, tuple[str, int]] = {}  # byte -> (chunk variable, first byte)
        chunk_fixups: list[str] = []
        chunks: list[tuple[str, int, int, str]] = []  # (var, first byte, n bytes, struct code)
        b = 0
        while b < self.length:
            o = owner[b]
            if o is not None:
                s = self._signals[o]
                code = _FLOATS[s.length] if s.is_float else _ALIGNED[s.length]
                fmt.append(code if s.is_signed or s.is_float else code.upper())
                fields.append(f"s{o}")
                b += s.length // 8
            elif bit_bytes[b]:
                first = b
                while b < self.length and bit_bytes[b]:
                    b += 1
                size = b - first
                var = f"c{first}"
                code = _CHUNK.get(size, f"{size}s")
                fmt.append(code)
                fields.append(var)
                if code.endswith("s"):
                    chunk_fixups.append(f"    {var} = _from_bytes({var}, 'little')")
                chunks.append((var, first, size, code))
                for k in range(first, b):
                    chunk_of_byte[k] = (var, first)
            else:
                fmt.append("x")
                b += 1
        self._struct = struct.Struct("".join(fmt))
        self._fields = fields
        self._chunks = chunks
        self._aligned = aligned
        self._chunk_of_byte = chunk_of_byte

        exprs = []
        for i, s in enumerate(self._signals):
            if i in aligned:
                raw = f"s{i}"
            else:
                var, first = chunk_of_byte[s.start // 8]
                shift = s.start - 8 * first
                raw = f"(({var} >> {shift}) & {(1 << s.length) - 1})" if shift else f"({var} & {(1 << s.length) - 1})"
                if s.is_signed:
                    half = 1 << (s.length - 1)
                    raw = f"(({raw} ^ {half}) - {half})"
            if s.is_float or (s.scale == 1 and s.offset == 0):
                exprs.append(raw)
            elif s.offset == 0:
                exprs.append(f"{raw} * _k{i}")
            else:
                exprs.append(f"{raw} * _k{i} + _o{i}")
        names = ", ".join(fields)
        lines = [
            "def decode(data):",
            "    try:",
            f"        {names}{',' if len(fields) == 1 else ''} = _unpack(data)" if fields else "        _unpack(data)",
            "    except _error:",
            "        raise _length_error(data) from None",
            *chunk_fixups,
            f"    return ({', '.join(exprs)}{',' if n == 1 else ''})",
        ]
        env: dict[str, object] = {
            "_unpack": self._struct.unpack,
            "_error": struct.error,
            "_from_bytes": int.from_bytes,
            "_length_error": self._length_error,
        }
        for i, s in enumerate(self._signals):
            env[f"_k{i}"] = s.scale
            env[f"_o{i}"] = s.offset
        exec("\n".join(lines), env)  # generated straight-line code: a few µs per frame
        self.decode = env["decode"]  # type: ignore[assignment]
        self._source = "\n".join(lines)

    def _length_error(self, data: bytes | bytearray | memoryview) -> PdoLengthError:
        return PdoLengthError(f"{self.name} (0x{self.frame_id:03X}) needs {self.length} data bytes, got {len(data)}")

    def _compile_encode(self) -> None:
        """Generate ``encode``: the fast path of ``_encode_checked`` (same results, errors found by the latter)."""
        n = len(self._signals)
        if n == 0:  # e.g. SYNC: nothing to be fast about
            self.encode = self._encode_checked
            self._encode_source = ""
            return
        lines = ["def encode(values):"]
        lines += ["    try:", f"        {', '.join(f'v{i}' for i in range(n))}{',' if n == 1 else ''} = values"]
        lines += ["    except (TypeError, ValueError):", "        return _checked(values)", "    try:"]
        checks = []
        for i, s in enumerate(self._signals):
            if s.is_float:
                lines.append(f"        r{i} = _float(v{i})")
                continue
            if s.scale == 1 and s.offset == 0:
                lines.append(f"        r{i} = _round(v{i})")
            elif s.offset == 0:
                lines.append(f"        r{i} = _round(v{i} / _k{i})")
            else:
                lines.append(f"        r{i} = _round((v{i} - _o{i}) / _k{i})")
            lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
            checks.append(f"{lo} <= r{i} <= {hi}")
        lines += ["    except (TypeError, ValueError, OverflowError):", "        return _checked(values)"]
        if checks:
            lines += [f"    if not ({' and '.join(checks)}):", "        return _checked(values)"]
        parts: dict[str, list[str]] = {var: [] for var, *_ in self._chunks}
        for i, s in enumerate(self._signals):
            if i not in self._aligned:
                var, first = self._chunk_of_byte[s.start // 8]
                shift = s.start - 8 * first
                parts[var].append(f"((r{i} & {(1 << s.length) - 1}) << {shift})" if shift else f"(r{i} & {(1 << s.length) - 1})")
        sizes = {var: (size, code) for var, _, size, code in self._chunks}
        args = []
        for var in self._fields:
            if var in parts:
                expr = " | ".join(parts[var])
                size, code = sizes[var]
                args.append(f"({expr}).to_bytes({size}, 'little')" if code.endswith("s") else expr)
            else:
                args.append("r" + var[1:])
        lines.append(f"    return _pack({', '.join(args)})")
        env: dict[str, object] = {"_pack": self._struct.pack, "_round": round, "_float": float, "_checked": self._encode_checked}
        for i, s in enumerate(self._signals):
            env[f"_k{i}"] = s.scale
            env[f"_o{i}"] = s.offset
        exec("\n".join(lines), env)
        self.encode = env["encode"]  # type: ignore[assignment]
        self._encode_source = "\n".join(lines)

    def _encode_checked(self, values: Sequence[float | int]) -> bytes:
        """Signal by signal, with a specific error for the first bad value."""
        if not isinstance(values, Sequence) or len(values) != len(self._signals):
            got = len(values) if isinstance(values, Sequence) else type(values).__name__
            raise ValueError(f"{self.name} takes {len(self._signals)} values ({', '.join(self.names)}), got {got}")
        field_values: dict[str, float | int] = {var: 0 for var, *_ in self._chunks}
        for i, (s, v) in enumerate(zip(self._signals, values)):
            if not isinstance(v, (int, float)) and not hasattr(v, "__float__"):
                raise ValueError(f"{self.name}.{s.name}: {v!r} is not a number")
            if s.is_float:
                field_values[f"s{i}"] = float(v)
                continue
            try:
                raw = round(v if s.scale == 1 and s.offset == 0 else (v - s.offset) / s.scale)
            except (ValueError, OverflowError):
                raise ValueError(f"{self.name}.{s.name}: {v!r} is not a finite number") from None
            lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
            if not lo <= raw <= hi:
                raise ValueError(f"{self.name}.{s.name}: {v!r} is out of range (raw {raw} not in {lo}..{hi})")
            if i in self._aligned:
                field_values[f"s{i}"] = raw
            else:
                var, first = self._chunk_of_byte[s.start // 8]
                field_values[var] |= (raw & ((1 << s.length) - 1)) << (s.start - 8 * first)  # type: ignore[operator]
        packed: list[float | int | bytes] = []
        sizes = {var: (size, code) for var, _, size, code in self._chunks}
        for var in self._fields:
            value: float | int | bytes = field_values[var]
            if var in sizes and sizes[var][1].endswith("s"):
                value = int(value).to_bytes(sizes[var][0], "little")
            packed.append(value)
        return self._struct.pack(*packed)


def _message(frame_id: int) -> cantools.database.can.Message:
    try:
        return dbc().get_message_by_frame_id(frame_id)
    except KeyError:
        raise KeyError(f"no message with COB-ID 0x{frame_id:03X} in {DBC_FILE}") from None


@functools.lru_cache(maxsize=None)
def sensor_codecs(node_id: int) -> tuple[PdoCodec, PdoCodec]:
    """(TPDO1 Euler codec, TPDO2 acceleration codec) of a wheel sensor.

    Every sensor has the same layout; for a node id the DBC does not list
    (ids other than 1–4) the FL layout is used with that node's COB-IDs.
    """
    _check_node_id(node_id)
    if node_id in NODE_WHEELS:
        return (PdoCodec(_message(FunctionCode.TPDO1 + node_id)), PdoCodec(_message(FunctionCode.TPDO2 + node_id)))
    fl = DEFAULT_NODE_IDS["FL"]
    return (PdoCodec(_message(FunctionCode.TPDO1 + fl), FunctionCode.TPDO1 + node_id),
            PdoCodec(_message(FunctionCode.TPDO2 + fl), FunctionCode.TPDO2 + node_id))


@functools.lru_cache(maxsize=None)
def master_codecs(node_id: int = MASTER_NODE_ID) -> tuple[PdoCodec, PdoCodec, PdoCodec]:
    """(TPDO1 toe, TPDO2 camber, TPDO3 totals/validity/counter) codecs of the master."""
    _check_node_id(node_id)
    base = MASTER_NODE_ID
    return tuple(  # type: ignore[return-value]
        PdoCodec(_message(fc + base), fc + node_id) for fc in (FunctionCode.TPDO1, FunctionCode.TPDO2, FunctionCode.TPDO3)
    )


@functools.lru_cache(maxsize=None)
def master_steering_codec(node_id: int = MASTER_NODE_ID) -> PdoCodec:
    """The master's TPDO4 codec: caster FL, FR, SAI FL, FR of the last steering sweep (0x3020, 0x3021)."""
    _check_node_id(node_id)
    return PdoCodec(_message(FunctionCode.TPDO4 + MASTER_NODE_ID), FunctionCode.TPDO4 + node_id)
