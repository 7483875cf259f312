"""SDO protocol (CiA 301 §7.2.4): command specifiers, expedited values, segmented
transfers, aborts, and each response paired with its request.

Knows nothing of a particular object dictionary: object names, value
rendering and abort texts are passed in, so the same tracker serves any node.
State is one entry per server node (at most 127), so memory stays bounded.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["SdoEvent", "SdoTracker", "NameOf", "ValueOf", "AbortText"]

NameOf = Callable[[int, int, int], "str | None"]  # (node, index, sub) -> object name
ValueOf = Callable[[int, int, int, bytes], "str | None"]  # (node, index, sub, raw) -> value text
AbortText = Callable[[int], str]  # abort code -> meaning

_U16_U8_U32 = struct.Struct("<HBI")
_SEGMENT_KEEP = 256  # bytes of a segmented transfer kept to show its value at the end


@dataclass
class SdoEvent:
    """The meaning of one SDO frame."""

    node: int
    role: str  # "request" (client→server, 0x600+id) or "response" (0x580+id)
    service: str  # e.g. "initiate upload", "upload segment", "abort"
    index: int | None = None
    subindex: int | None = None
    name: str | None = None
    value: str | None = None  # rendered value: expedited data, or a finished segmented transfer
    raw: bytes | None = None
    size: int | None = None  # declared size of a segmented or block transfer
    progress: int | None = None  # bytes moved so far in a segmented transfer
    toggle: int | None = None
    last: bool = False
    abort_code: int | None = None
    abort_text: str | None = None
    latency_ms: float | None = None  # response after its request
    problem: str | None = None  # protocol error seen (toggle, unsolicited response, ...)

    def text(self) -> str:
        parts = [self.service]
        if self.index is not None:
            parts.append(f"{self.index:04X}:{self.subindex:02X}")
            if self.name:
                parts.append(f'"{self.name}"')
        if self.toggle is not None:
            parts.append(f"t={self.toggle}")
        if self.progress is not None:
            parts.append(f"{self.progress}/{self.size}" if self.size is not None else f"{self.progress}")
            parts.append("bytes")
        elif self.size is not None:
            parts.append(f"size {self.size}")
        if self.last:
            parts.append("last")
        if self.value is not None:
            parts.append(f"= {self.value}")
        if self.abort_code is not None:
            parts.append(f"0x{self.abort_code:08X} {self.abort_text}")
        if self.latency_ms is not None:
            parts.append(f"({self.latency_ms:.1f} ms)")
        if self.problem:
            parts.append(f"[{self.problem}]")
        return " ".join(parts)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"role": self.role, "service": self.service}
        for key in ("index", "subindex", "name", "value", "size", "progress", "toggle", "abort_code",
                    "abort_text", "latency_ms", "problem"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        if self.raw is not None:
            out["raw"] = self.raw.hex()
        if self.last:
            out["last"] = True
        return out


@dataclass
class _Transfer:
    upload: bool
    index: int
    subindex: int
    size: int | None
    moved: int = 0
    toggle: int = 0
    data: bytearray = field(default_factory=bytearray)


@dataclass
class _NodeState:
    pending: tuple[str, int | None, int | None, float | None] | None = None  # (kind, index, sub, time s)
    transfer: _Transfer | None = None
    block_sender: str | None = None  # "request"/"response": who sends block sub-block segments now
    block_last: bool = False  # the segment with c=1 was seen in the current sub-block


def _plain_value(raw: bytes) -> str:
    if not raw:
        return "(empty)"
    if len(raw) <= 4:
        return f"{int.from_bytes(raw, 'little')} (0x{raw[::-1].hex().upper()})"
    return raw.hex(" ").upper()


class SdoTracker:
    """Follows the SDO traffic of every node; one call per SDO frame."""

    def __init__(self, name_of: NameOf | None = None, value_of: ValueOf | None = None,
                 abort_text: AbortText | None = None) -> None:
        self._name_of = name_of or (lambda node, index, sub: None)
        self._value_of = value_of or (lambda node, index, sub, raw: None)
        self._abort_text = abort_text or (lambda code: "abort")
        self._nodes: dict[int, _NodeState] = {}
        self.aborts: list[tuple[int, float | None, int, int, int]] = []  # (node, t, index, sub, code)

    def _state(self, node: int) -> _NodeState:
        state = self._nodes.get(node)
        if state is None:
            state = self._nodes[node] = _NodeState()
        return state

    def _value(self, node: int, index: int, sub: int, raw: bytes) -> str:
        try:
            text = self._value_of(node, index, sub, raw)
        except Exception:  # a value the dictionary cannot render is shown raw
            text = None
        return text if text is not None else _plain_value(raw)

    def _event(self, node: int, role: str, service: str, index: int | None = None,
               sub: int | None = None, **kwargs: Any) -> SdoEvent:
        name = self._name_of(node, index, sub) if index is not None and sub is not None else None
        return SdoEvent(node, role, service, index, sub, name, **kwargs)

    def _abort(self, node: int, role: str, data: bytes, t: float | None) -> SdoEvent:
        index, sub, code = _U16_U8_U32.unpack_from(data, 1)
        state = self._state(node)
        state.transfer = None
        state.block_sender = None
        latency = None
        if role == "response" and state.pending is not None and state.pending[3] is not None and t is not None:
            latency = (t - state.pending[3]) * 1000.0
        state.pending = None
        self.aborts.append((node, t, index, sub, code))
        if len(self.aborts) > 64:
            del self.aborts[0]
        return self._event(node, role, "abort", index, sub, abort_code=code,
                           abort_text=self._abort_text(code), latency_ms=latency)

    def request(self, node: int, data: bytes, t: float | None = None) -> SdoEvent:
        """A client→server frame (COB-ID 0x600 + node)."""
        index: int | None  # None: a segment with no transfer to name
        sub: int | None
        if len(data) < 1:
            return SdoEvent(node, "request", "empty SDO frame", problem="no command byte")
        if len(data) < 8:
            data = data.ljust(8, b"\0")
            short = "short frame"
        else:
            short = None
        state = self._state(node)
        cmd = data[0]
        if state.block_sender == "request" and cmd != 0x80:  # 0x80 is an abort, never a segment
            return self._block_segment(state, node, "request", cmd)
        ccs = cmd >> 5
        if ccs == 4:
            return self._abort(node, "request", data, t)
        if ccs == 1:  # initiate download
            index, sub = data[1] | data[2] << 8, data[3]
            expedited, sized, unused = cmd & 2, cmd & 1, (cmd >> 2) & 3
            state.pending = ("download", index, sub, t)
            if expedited:
                raw = bytes(data[4 : 8 - unused if sized else 8])
                state.transfer = None
                return self._event(node, "request", "download", index, sub,
                                   value=self._value(node, index, sub, raw), raw=raw, problem=short)
            size = int.from_bytes(data[4:8], "little") if sized else None
            state.transfer = _Transfer(False, index, sub, size)
            return self._event(node, "request", "initiate download", index, sub, size=size, problem=short)
        if ccs == 0:  # download segment
            toggle, unused, last = (cmd >> 4) & 1, (cmd >> 1) & 7, cmd & 1
            segment = bytes(data[1 : 8 - unused])
            tr = state.transfer
            problem = short
            if tr is None or tr.upload:
                problem = "no segmented download in progress"
                index = sub = None
                moved, size = len(segment), None
            else:
                if toggle != tr.toggle:
                    problem = f"toggle error (expected t={tr.toggle})"
                tr.moved += len(segment)
                if len(tr.data) < _SEGMENT_KEEP:
                    tr.data += segment
                index, sub, moved, size = tr.index, tr.subindex, tr.moved, tr.size
            state.pending = ("download segment", index, sub, t)
            value = None
            if last and tr is not None and not tr.upload and index is not None and sub is not None:
                value = self._value(node, index, sub, bytes(tr.data))
            return self._event(node, "request", "download segment", index, sub, toggle=toggle,
                               progress=moved, size=size, last=bool(last), value=value, problem=problem)
        if ccs == 2:  # initiate upload
            index, sub = data[1] | data[2] << 8, data[3]
            state.pending = ("upload", index, sub, t)
            state.transfer = None
            return self._event(node, "request", "upload", index, sub, problem=short)
        if ccs == 3:  # upload segment request
            toggle = (cmd >> 4) & 1
            tr = state.transfer
            problem = short
            if tr is None or not tr.upload:
                problem = "no segmented upload in progress"
                index = sub = None
            else:
                if toggle != tr.toggle:
                    problem = f"toggle error (expected t={tr.toggle})"
                index, sub = tr.index, tr.subindex
            state.pending = ("upload segment", index, sub, t)
            return self._event(node, "request", "upload segment", index, sub, toggle=toggle, problem=problem)
        if ccs == 5:  # block upload, client side: cs 0 initiate, 1 end, 2 ack, 3 start (§7.2.4.3.10ff)
            sub_cmd = cmd & 3
            if sub_cmd == 0:
                index, sub = data[1] | data[2] << 8, data[3]
                state.pending = ("block upload", index, sub, t)
                return self._event(node, "request", "block upload initiate", index, sub, problem=short)
            if sub_cmd == 3:
                state.block_sender, state.block_last = "response", False
            elif sub_cmd == 2:
                state.block_sender = None if state.block_last else "response"
            return SdoEvent(node, "request", ("", "block upload end", "block upload ack",
                                              "block upload start")[sub_cmd])
        if ccs == 6:  # block download, client side: cs 0 initiate, 1 end
            if cmd & 1 == 0:
                index, sub = data[1] | data[2] << 8, data[3]
                state.pending = ("block download", index, sub, t)
                size = int.from_bytes(data[4:8], "little") if cmd & 2 else None
                return self._event(node, "request", "block download initiate", index, sub, size=size)
            return SdoEvent(node, "request", "block download end")
        return SdoEvent(node, "request", f"unknown command 0x{cmd:02X}", problem="bad command specifier")

    @staticmethod
    def _block_segment(state: _NodeState, node: int, role: str, cmd: int) -> SdoEvent:
        """A sub-block segment of a block transfer: byte 0 is c<<7 | seqno."""
        last = bool(cmd & 0x80)
        if last:
            state.block_last = True
        seqno = cmd & 0x7F
        problem = None if 1 <= seqno <= 127 else f"bad sequence number {seqno}"
        # the sub-block runs until the receiver's ack (handled on the other direction)
        return SdoEvent(node, role, f"block segment {seqno}", last=last, problem=problem)

    def _latency(self, state: _NodeState, t: float | None) -> float | None:
        if state.pending is None or state.pending[3] is None or t is None:
            return None
        return (t - state.pending[3]) * 1000.0

    def _pair(self, state: _NodeState, expect: str, index: int | None, sub: int | None) -> str | None:
        """Why this response does not answer the pending request (None if it does)."""
        pending = state.pending
        if pending is None:
            return "no request pending"
        if pending[0] != expect:
            return f"answers a {expect}, pending is a {pending[0]}"
        if index is not None and pending[1] is not None and (pending[1], pending[2]) != (index, sub):
            return f"request was {pending[1]:04X}:{pending[2]:02X}"
        return None

    def response(self, node: int, data: bytes, t: float | None = None) -> SdoEvent:
        """A server→client frame (COB-ID 0x580 + node)."""
        index: int | None  # None: a segment with no transfer to name
        sub: int | None
        last: int  # the frame's c bit, or whether the transfer is complete
        if len(data) < 1:
            return SdoEvent(node, "response", "empty SDO frame", problem="no command byte")
        short = None
        if len(data) < 8:
            data = data.ljust(8, b"\0")
            short = "short frame"
        state = self._state(node)
        cmd = data[0]
        if state.block_sender == "response" and cmd != 0x80:
            return self._block_segment(state, node, "response", cmd)
        scs = cmd >> 5
        if scs == 4:
            return self._abort(node, "response", data, t)
        latency = self._latency(state, t)
        if scs == 3:  # initiate download response
            index, sub = data[1] | data[2] << 8, data[3]
            problem = self._pair(state, "download", index, sub) or short
            state.pending = None
            done = state.transfer is None
            return self._event(node, "response", "download ok" if done else "initiate download ok",
                               index, sub, latency_ms=latency, problem=problem)
        if scs == 1:  # download segment response
            toggle = (cmd >> 4) & 1
            problem = self._pair(state, "download segment", None, None) or short
            tr = state.transfer
            index = sub = None
            last = False
            if tr is not None and not tr.upload:
                index, sub = tr.index, tr.subindex
                if toggle != tr.toggle:
                    problem = problem or f"toggle error (expected t={tr.toggle})"
                tr.toggle ^= 1
            pending = state.pending
            state.pending = None
            if pending is not None and pending[0] == "download segment" and tr is not None:
                last = tr.size is not None and tr.moved >= tr.size
            if last:
                state.transfer = None
            return self._event(node, "response", "download segment ok", index, sub, toggle=toggle,
                               latency_ms=latency, last=last, problem=problem)
        if scs == 2:  # initiate upload response
            index, sub = data[1] | data[2] << 8, data[3]
            expedited, sized, unused = cmd & 2, cmd & 1, (cmd >> 2) & 3
            problem = self._pair(state, "upload", index, sub) or short
            state.pending = None
            if expedited:
                raw = bytes(data[4 : 8 - unused if sized else 8])
                state.transfer = None
                return self._event(node, "response", "upload", index, sub, raw=raw,
                                   value=self._value(node, index, sub, raw), latency_ms=latency,
                                   problem=problem)
            size = int.from_bytes(data[4:8], "little") if sized else None
            state.transfer = _Transfer(True, index, sub, size)
            return self._event(node, "response", "initiate upload", index, sub, size=size,
                               latency_ms=latency, problem=problem)
        if scs == 0:  # upload segment response
            toggle, unused, last = (cmd >> 4) & 1, (cmd >> 1) & 7, cmd & 1
            segment = bytes(data[1 : 8 - unused])
            problem = self._pair(state, "upload segment", None, None) or short
            state.pending = None
            tr = state.transfer
            if tr is None or not tr.upload:
                return self._event(node, "response", "upload segment", toggle=toggle, progress=len(segment),
                                   last=bool(last), latency_ms=latency,
                                   problem=problem or "no segmented upload in progress")
            if toggle != tr.toggle:
                problem = problem or f"toggle error (expected t={tr.toggle})"
            tr.toggle ^= 1
            tr.moved += len(segment)
            if len(tr.data) < _SEGMENT_KEEP:
                tr.data += segment
            value = None
            if last:
                state.transfer = None
                value = self._value(node, tr.index, tr.subindex, bytes(tr.data))
                if tr.size is not None and tr.moved != tr.size:
                    problem = problem or f"{tr.moved} bytes moved, {tr.size} announced"
            return self._event(node, "response", "upload segment", tr.index, tr.subindex, toggle=toggle,
                               progress=tr.moved, size=tr.size, last=bool(last), value=value,
                               latency_ms=latency, problem=problem)
        if scs == 5:  # block download, server side: ss 0 initiate, 1 end, 2 ack
            sub_cmd = cmd & 3
            state.pending = None
            if sub_cmd == 0:
                state.block_sender, state.block_last = "request", False
                index, sub = data[1] | data[2] << 8, data[3]
                return self._event(node, "response", "block download initiate ok", index, sub,
                                   latency_ms=latency)
            if sub_cmd == 2:
                state.block_sender = None if state.block_last else "request"
                state.block_last = False
                return SdoEvent(node, "response", "block download ack", latency_ms=latency)
            return SdoEvent(node, "response", "block download end ok", latency_ms=latency)
        if scs == 6:  # block upload, server side: ss 0 initiate, 1 end
            state.pending = None
            if cmd & 1 == 0:
                index, sub = data[1] | data[2] << 8, data[3]
                size = int.from_bytes(data[4:8], "little") if cmd & 2 else None
                return self._event(node, "response", "block upload initiate ok", index, sub, size=size,
                                   latency_ms=latency)
            return SdoEvent(node, "response", "block upload end", latency_ms=latency)
        return SdoEvent(node, "response", f"unknown command 0x{cmd:02X}", problem="bad command specifier")
