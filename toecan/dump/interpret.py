"""The CANopen meaning of a frame: service and node from the COB-ID (CiA 301
predefined connection set), NMT, SYNC, EMCY, TIME, PDOs through the DBC, SDO
with the EDS's object names, heartbeat and boot-up.

The interpreter hands out one compiled handler per COB-ID (``handler``): a
function of the payload and timestamp text that returns the meaning as text
and reports what it saw to the :class:`~toecan.dump.summary.Summary`. The
PDO handlers are the hot path (hundreds of thousands per second).
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from toecan import protocol
from toecan.dump.candump import ERROR, EXTENDED, FD, REMOTE
from toecan.dump.decoder import DbcDecoder, MessageDecoder
from toecan.dump.sdo import SdoEvent, SdoTracker
from toecan.dump.summary import Summary
from toecan.protocol import Service

if TYPE_CHECKING:
    import canopen

__all__ = ["NodeNames", "ObjectNames", "Interpreter", "Meaning", "default_node_names", "default_eds"]

#: ``handler(data, ts) -> meaning text``
Handler = Callable[[bytes, "str | None"], str]
#: ``describe(data, ts) -> (meaning text, fields for JSON)``
Describer = Callable[[bytes, "str | None"], "tuple[str, dict[str, Any]]"]

_TIME_EPOCH = datetime.datetime(1984, 1, 1)
# NMT commands after which the node sends no PDOs until it is started again (CiA 301)
_NO_PDO_COMMANDS = frozenset(int(c) for c in (protocol.NmtCommand.STOP, protocol.NmtCommand.ENTER_PRE_OPERATIONAL,
                                               protocol.NmtCommand.RESET_NODE,
                                               protocol.NmtCommand.RESET_COMMUNICATION))  # CiA 301 TIME_OF_DAY counts days from here


def default_node_names() -> dict[int, str]:
    """Node id → name: the wheels of ``protocol.DEFAULT_NODE_IDS`` and the master."""
    names = {node: wheel for wheel, node in protocol.DEFAULT_NODE_IDS.items()}
    names[protocol.MASTER_NODE_ID] = "master"
    return names


def default_eds() -> dict[int, Path]:
    """Node id → EDS file: the (simulated, a superset) sensor EDS for the wheels, the master's."""
    sensor = protocol.data_path(protocol.SENSOR_SIM_EDS)
    eds = {node: sensor for node in protocol.DEFAULT_NODE_IDS.values()}
    eds[protocol.MASTER_NODE_ID] = protocol.data_path(protocol.MASTER_EDS)
    return eds


class NodeNames:
    """How a node is called in the output: ``FL``, ``master``, or ``node 5``."""

    def __init__(self, names: Mapping[int, str] | None = None) -> None:
        self.names = dict(default_node_names() if names is None else names)

    def __call__(self, node: int | None) -> str:
        if node is None:
            return "-"
        return self.names.get(node) or f"node {node}"


class ObjectNames:
    """Object names and value rendering from the EDS of each node, loaded on first use."""

    def __init__(self, eds: Mapping[int, str | Path] | None = None) -> None:
        self.eds = dict(default_eds() if eds is None else eds)
        self._od: dict[int, canopen.ObjectDictionary | None] = {}
        self.errors: list[str] = []  # EDS files that could not be read

    def od(self, node: int) -> canopen.ObjectDictionary | None:
        if node in self._od:
            return self._od[node]
        path = self.eds.get(node)
        od = None
        if path is not None:
            import canopen

            try:
                od = canopen.import_od(str(path), node)
            except Exception as exc:  # a broken EDS costs the names, not the dump
                self.errors.append(f"cannot read EDS {str(path)!r} for node {node}: {exc}")
        self._od[node] = od
        return od

    def variable(self, node: int, index: int, sub: int) -> Any:
        od = self.od(node)
        if od is None or index not in od:
            return None
        obj = od[index]
        subindices = getattr(obj, "subindices", None)
        if subindices is None:  # a plain VAR
            return obj if sub == 0 else None
        return subindices.get(sub)

    def name(self, node: int, index: int, sub: int) -> str | None:
        var = self.variable(node, index, sub)
        if var is None:
            return None
        parent = getattr(var, "parent", None)
        parent_name = getattr(parent, "name", None)
        if parent_name and getattr(parent, "subindices", None) is not None:
            return f"{parent_name}.{var.name}"
        return var.name

    def value(self, node: int, index: int, sub: int, raw: bytes) -> str | None:
        var = self.variable(node, index, sub)
        if var is None:
            return None
        value = var.decode_raw(raw)
        if isinstance(value, (bytes, bytearray)):
            return bytes(value).hex(" ").upper() or "(empty)"
        if isinstance(value, str):
            return repr(value)
        descriptions = getattr(var, "value_descriptions", None) or {}
        if isinstance(value, int) and value in descriptions:
            return f"{value} ({descriptions[value]})"
        unit = f" {var.unit}" if getattr(var, "unit", "") else ""
        factor = getattr(var, "factor", 1) or 1
        if isinstance(value, float):
            return f"{value:.7g}{unit}"
        if factor != 1:
            return f"{value * factor:.6g}{unit} (raw {value})"
        width = max(2, len(raw) * 2)
        return f"{value}{unit} (0x{value & ((1 << (8 * max(len(raw), 1))) - 1):0{width}X})"


class Meaning:
    """The compiled interpretation of one COB-ID."""

    __slots__ = ("service", "node", "name", "text", "describe")

    def __init__(self, service: str, node: int | None, name: str, text: Handler, describe: Describer) -> None:
        self.service = service
        self.node = node
        self.name = name
        self.text = text
        self.describe = describe


def _t(ts: str | None) -> float | None:
    return None if ts is None else float(ts)


class Interpreter:
    """Compiles, per COB-ID, the meaning of its frames.

    ``dbc``: the DBC decoder for PDOs (and for any id CANopen does not name);
    ``canopen=False`` uses only the DBC (a bus that is not CANopen).
    """

    def __init__(self, dbc: DbcDecoder | None, summary: Summary | None = None,
                 node_names: NodeNames | None = None, objects: ObjectNames | None = None,
                 canopen: bool = True) -> None:
        self.dbc = dbc
        self.summary = summary if summary is not None else Summary()
        self.label = node_names or NodeNames()
        self.objects = objects or ObjectNames()
        self.canopen = canopen
        self.sdo = SdoTracker(self.objects.name, self.objects.value, protocol.sdo_abort_text)
        self._meanings: dict[tuple[int, int], Meaning] = {}

    def meaning(self, can_id: int, flags: int) -> Meaning:
        """The compiled meaning of frames with this id and these flags (cached)."""
        key = (can_id, flags & (EXTENDED | REMOTE | ERROR | FD))
        m = self._meanings.get(key)
        if m is None:
            if len(self._meanings) > 8192:  # only a bus of random ids gets here
                self._meanings.clear()
            m = self._meanings[key] = self._compile(can_id, key[1])
        return m

    # -- compilation ---------------------------------------------------------------------------

    def _compile(self, can_id: int, flags: int) -> Meaning:
        if flags & ERROR:
            return self._simple("ERROR", None, self._error_frame)
        if flags & EXTENDED or not self.canopen:
            return self._dbc_only(can_id, flags)
        service, node = protocol.classify_cob_id(can_id)
        if flags & REMOTE:
            if service is Service.HEARTBEAT and node is not None:
                name = self.label(node)
                return self._simple("GUARD", node, lambda d, ts: (f"node guarding request {name}", {}))
            who = f" {self.label(node)}" if node is not None else ""
            return self._simple(str(service), node, lambda d, ts: (f"{service}{who} remote request", {}))
        if service is Service.NMT:
            return self._simple("NMT", None, self._nmt)
        if service is Service.SYNC:
            return self._sync_meaning()
        if service is Service.TIME:
            return self._simple("TIME", None, self._time)
        if service is Service.EMCY:
            return self._simple("EMCY", node, self._emcy_for(node))
        if service is Service.HEARTBEAT:
            return self._simple("HEARTBEAT", node, self._heartbeat_for(node))
        if service in (Service.SDO_RX, Service.SDO_TX):
            return self._simple(str(service), node, self._sdo_for(node, service is Service.SDO_RX))
        if service.value[1:4] == "PDO":
            return self._pdo(can_id, service.value, node)
        if service in (Service.LSS_TX, Service.LSS_RX):
            return self._simple(str(service), None, lambda d, ts: (f"{service} {d.hex(' ').upper()}", {}))
        return self._dbc_only(can_id, flags)

    def _simple(self, service: str, node: int | None, describe: Describer) -> Meaning:
        return Meaning(service, node, self.label(node) if node is not None else "-",
                       lambda d, ts: describe(d, ts)[0], describe)

    def _dbc_message(self, can_id: int, extended: bool) -> MessageDecoder | None:
        return self.dbc.get(can_id, extended) if self.dbc is not None else None

    def _dbc_only(self, can_id: int, flags: int) -> Meaning:
        dec = self._dbc_message(can_id, bool(flags & EXTENDED))
        summary = self.summary
        if dec is None:
            def unknown(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
                summary.unknown(can_id)
                return "", {}
            return Meaning("UNKNOWN", None, "-", lambda d, ts: unknown(d, ts)[0], unknown)
        head = f"{dec.name}: "
        text = dec.text

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            return head + text(d), {"message": dec.name, "signals": dec.values(d), "units": dec.units}
        return Meaning("DBC", None, "-", lambda d, ts: head + text(d), describe)

    def _pdo(self, can_id: int, service: str, node: int | None) -> Meaning:
        name = self.label(node)
        dec = self._dbc_message(can_id, False)
        if dec is None:
            head = f"{service} {name} "
            return self._simple(service, node, lambda d, ts: (f"{head}(not in the DBC) {len(d)} bytes", {}))
        short = dec.name[len(name) + 1:] if dec.name.lower().startswith(f"{name.lower()}_") else dec.name
        head = f"{service} {name} {short}: "
        assert node is not None
        stats = self.summary.pdo(node, name, can_id, service, dec.name, dec.counter_bits)
        text, values, text_counter = dec.text, dec.values, dec.text_counter
        if text_counter is None:
            def fast(d: bytes, ts: str | None) -> str:
                stats.count += 1
                if stats.first is None:
                    stats.first = _t(ts)
                stats.last_ts = ts
                return head + text(d)
        else:
            mask = (1 << dec.counter_bits) - 1

            def fast(d: bytes, ts: str | None) -> str:
                stats.count += 1
                if stats.first is None:
                    stats.first = _t(ts)
                stats.last_ts = ts
                shown, c = text_counter(d)
                if c is not None:
                    previous = stats.last_counter
                    stats.last_counter = c
                    if previous is not None and c != (previous + 1) & mask:
                        lost = stats.jump(previous, c)
                        if lost:
                            return f"{head}{shown} [counter {previous}\u2192{c}: {lost} lost]"
                        return f"{head}{shown} [counter repeated]"
                return head + shown

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            shown = fast(d, ts)
            return shown, {"message": dec.name, "signals": values(d), "units": dec.units}
        return Meaning(service, node, name, fast, describe)

    # -- the services ----------------------------------------------------------------------------

    def _error_frame(self, d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
        self.summary.error_frames += 1
        return "error frame", {}

    def _nmt(self, d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
        if len(d) != 2:
            return f"NMT malformed ({len(d)} bytes, expected 2)", {"problem": "length"}
        cmd, target = d[0], d[1]
        try:
            command = protocol.NmtCommand(cmd).name.lower().replace("_", " ")
        except ValueError:
            command = f"unknown command 0x{cmd:02X}"
        who = "all nodes" if target == 0 else self.label(target)
        if cmd in _NO_PDO_COMMANDS:
            self.summary.pdos_paused(target or None)
        if target:
            self.summary.nmt(target, self.label(target), _t(ts), command)
        else:
            for node, ns in self.summary.nodes.items():
                self.summary.nmt(node, ns.name, _t(ts), f"{command} (all nodes)")
        return f"NMT {command} {who}", {"command": command, "command_code": cmd, "target": target}

    def _sync_meaning(self) -> Meaning:
        summary = self.summary

        def text(d: bytes, ts: str | None) -> str:
            summary.sync(_t(ts))
            if d:
                return f"SYNC counter={d[0]}" if len(d) == 1 else f"SYNC malformed ({len(d)} bytes)"
            return "SYNC"

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            return text(d, ts), ({"counter": d[0]} if len(d) == 1 else {})
        return Meaning("SYNC", None, "-", text, describe)

    def _time(self, d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
        if len(d) != 6:
            return f"TIME malformed ({len(d)} bytes, expected 6)", {"problem": "length"}
        ms = int.from_bytes(d[0:4], "little") & 0x0FFFFFFF
        days = int.from_bytes(d[4:6], "little")
        when = _TIME_EPOCH + datetime.timedelta(days=days, milliseconds=ms)
        text = when.isoformat(sep=" ", timespec="milliseconds")
        return f"TIME {text}", {"time": text, "days": days, "ms": ms}

    def _emcy_for(self, node: int | None) -> Describer:
        assert node is not None
        name = self.label(node)
        summary = self.summary

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            if len(d) < 3:
                return f"EMCY {name} malformed ({len(d)} bytes, expected 8)", {"problem": "length"}
            code = d[0] | d[1] << 8
            register = d[2]
            known = protocol.EMCY_CODE_TEXT.get(code)
            klass = protocol.emcy_class(code)
            what = known if known else klass
            bits = [f.name.lower().replace("_", " ") for f in protocol.ErrorRegister
                    if register & f.value and f.name]
            text = f"EMCY {name} 0x{code:04X} {what}"
            if known and klass not in known:
                text += f" [{klass}]"
            text += f", register 0x{register:02X}" + (f" ({', '.join(bits)})" if bits else "")
            extra = d[3:8]
            if any(extra):
                text += f", manufacturer {extra.hex(' ').upper()}"
            summary.emcy(node, name, _t(ts), code, register, what)
            return text, {"code": code, "text": what, "class": klass, "register": register,
                          "register_bits": bits, "manufacturer": extra.hex()}
        return describe

    def _heartbeat_for(self, node: int | None) -> Describer:
        assert node is not None
        name = self.label(node)
        summary = self.summary
        states = {s.value: s.label for s in protocol.NmtState}

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            if len(d) != 1:
                return f"heartbeat {name} malformed ({len(d)} bytes, expected 1)", {"problem": "length"}
            state_code = d[0] & 0x7F
            reserved = d[0] >> 7  # CiA 301: reserved (0) in a heartbeat; only node guarding toggles it
            state = states.get(state_code, f"state 0x{state_code:02X}")
            bootup = state_code == 0
            summary.heartbeat(node, name, _t(ts), state, bootup)
            text = f"boot-up {name}" if bootup else f"heartbeat {name} {state}"
            if reserved:
                text += " (reserved bit 7 set)"
            return text, {"state": state, "state_code": state_code, "reserved": reserved}
        return describe

    def _sdo_for(self, node: int | None, request: bool) -> Describer:
        assert node is not None
        name = self.label(node)
        summary = self.summary
        tracker = self.sdo
        head = f"SDO {'req' if request else 'rsp'} {name} "

        def describe(d: bytes, ts: str | None) -> tuple[str, dict[str, Any]]:
            t = _t(ts)
            event: SdoEvent = tracker.request(node, d, t) if request else tracker.response(node, d, t)
            summary.sdo(node, name, request)
            if event.abort_code is not None:
                summary.sdo_abort(node, name, t, event.index or 0, event.subindex or 0,
                                  event.abort_code, event.abort_text or "")
            return head + event.text(), {"sdo": event.as_dict()}
        return describe
