"""Frames → decoded samples → sample sets, one set per SYNC epoch (the four wheels at one instant).

``Ingest`` is a python-can ``Listener`` on the network's shared Notifier
(python-can ≥ 4.6 refuses a second Notifier on a bus). It runs on the
Notifier thread, so per frame it does one dict look-up, one struct unpack
(``protocol.PdoCodec``, compiled from the DBC) and a few attribute writes;
it never blocks and never raises (an exception in a listener stops the
Notifier thread: every frame is handled inside a guard that counts and logs).

Epochs. Every SYNC starts an epoch. Where the bus lets the master see its
own SYNC (SocketCAN, whose broadcast manager's SYNC comes back through the
kernel loopback; a ``virtual`` bus opened with ``receive_own_messages``; or
another SYNC producer) the observed SYNC frames delimit the epochs, in frame
order ("observed" mode). Elsewhere the SYNC producer calls ``mark_sync()``
just before it sends ("marked" mode). Either way a sample's epoch is derived
from its sample counter once the wheel is anchored: epoch = the wheel's
previous epoch + the counter step. So a frame that is processed late (after
the next SYNC was marked) still lands in the epoch of the SYNC it answered,
and a counter gap of n means n − 1 sample sets were lost on the wire. A
wheel is (re-)anchored to the current epoch at its first sample, after a
reboot, or when its counter runs ahead of the epochs. A sample whose counter
places it before the reorder window (a sensor held up before sending, or
this master's receive path behind its SYNCs: a stall under CPU load) is
late, never re-stamped with the current SYNC's time (a stale value with a
fresh time would be an impossible jump to the readings); only a counter that
stays that far behind (the sensor skipped SYNCs without counting them) is
re-anchored, at its second such sample.

A set is handed on (``on_sample_set``, still on the Notifier thread: the
consumer must only enqueue it) as soon as every active wheel has delivered,
or ``reorder_epochs`` SYNCs later with the wheels that did (so a sample may
be up to ``reorder_epochs − 1`` epochs late).

Checked, per half sample, against the contract (``toecan.protocol``, the
EDS): every value within the LowLimit/HighLimit of its object (pitch within
±16384 counts, i.e. ±90°), no value "not available" (INTEGER16 −32768,
0x8000: a sensor sends ±180° as 32767, never as −32768), no status bit that
says IMU fault or saturated, no reserved status bit set, the status of
TPDO1 and TPDO2 of one sample alike, and no second frame with the same
counter but other contents (two producers on one COB-ID). A sample that
fails is still handed on, with ``Sample.problem`` saying what is wrong
(``WheelCounters.invalid`` counts them): the readings make that wheel
invalid at once and keep the sample out of every estimator.

Counted, never raised: lost frames (counter gaps, a TPDO1 without its TPDO2
or the reverse), malformed frames (wrong length on a known id, remote
frames), unknown ids (not part of the v1 contract for the configured
nodes), late samples (for an epoch already handed on), duplicates, and in
marked mode the SYNC frames seen anyway (``foreign_syncs``: echoes of the
master's own on buses that loop them back, e.g. ``udp_multicast``, or a
second SYNC producer).
"""

from __future__ import annotations

import errno
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import can

from toecan.protocol import (
    COB_NMT,
    COB_SYNC,
    COB_TIME,
    MASTER_NODE_ID,
    NOT_AVAILABLE,
    FunctionCode,
    PdoCodec,
    PdoLengthError,
    SensorObject,
    StatusFlag,
    sensor_codecs,
    sensor_od,
    tpdo_mapping,
)
from toecan.udpreceive import is_junk_datagram

__all__ = ["Sample", "SampleSet", "WheelCounters", "IngestStats", "Ingest"]

log = logging.getLogger("toecan.master.ingest")

_TPDO1, _TPDO2, _HB, _EMCY, _SYNC, _KNOWN = range(6)


@dataclass(frozen=True, slots=True)
class Sample:
    """One wheel's sample of one epoch: Euler set (deg, G relative to G0), acceleration in G (g)."""

    wheel: str
    epoch: int
    t_s: float
    euler_deg: tuple[float, float, float]
    accel_g: tuple[float, float, float]
    status: int
    counter: int
    problem: str = ""  # why the sample must not be used, "what: detail" ("" when it passed every check)
    #: when its later TPDO arrived (s, on the clock of ``t_s``); its values are at most this new, though
    #: ``t_s`` is the SYNC's time (a node that answers a SYNC late may send a newer sample than the SYNC's)
    arrival_s: float = math.nan


@dataclass(frozen=True)
class SampleSet:
    """The samples of one SYNC epoch, keyed by wheel; ``missing`` lists active wheels without one."""

    epoch: int
    t_s: float
    samples: Mapping[str, Sample]
    missing: tuple[str, ...] = ()


@dataclass
class WheelCounters:
    """Per-wheel frame counts (all since the master started)."""

    tpdo1: int = 0
    tpdo2: int = 0
    samples: int = 0
    lost_frames: int = 0
    malformed: int = 0
    late: int = 0
    duplicates: int = 0
    reanchors: int = 0
    heartbeats: int = 0
    emcy: int = 0
    invalid: int = 0  # samples handed on with a problem (a value out of its limits, a fault bit, ...)
    conflicts: int = 0  # frames with a counter already seen but other contents (a second producer)


@dataclass(frozen=True)
class IngestStats:
    """A snapshot of the counters; ``unknown_ids`` and ``malformed_ids`` map CAN id → count."""

    frames: int
    syncs: int
    epoch: int
    sets: int
    incomplete_sets: int
    foreign_syncs: int
    errors: int
    wheels: Mapping[str, WheelCounters]
    unknown_ids: Mapping[int, int]
    malformed_ids: Mapping[int, int]
    mode: str

    @property
    def lost_frames(self) -> int:
        return sum(w.lost_frames for w in self.wheels.values())

    @property
    def malformed(self) -> int:
        return sum(self.malformed_ids.values())

    @property
    def unknown(self) -> int:
        return sum(self.unknown_ids.values())

    def to_dict(self) -> dict[str, object]:
        return {
            "frames": self.frames,
            "syncs": self.syncs,
            "epoch": self.epoch,
            "sample_sets": self.sets,
            "incomplete_sets": self.incomplete_sets,
            "lost_frames": self.lost_frames,
            "malformed_frames": self.malformed,
            "unknown_frames": self.unknown,
            "foreign_syncs": self.foreign_syncs,
            "listener_errors": self.errors,
            "sync_mode": self.mode,
            "unknown_ids": {f"0x{k:03X}": v for k, v in sorted(self.unknown_ids.items())},
            "malformed_ids": {f"0x{k:03X}": v for k, v in sorted(self.malformed_ids.items())},
            "wheels": {w: vars(c).copy() for w, c in self.wheels.items()},
        }


class _Half:
    """A TPDO1 or TPDO2 waiting for its partner with the same counter."""

    __slots__ = ("counter", "values", "status", "problem", "data", "arrival_s")

    def __init__(self, counter: int, values: tuple[float, float, float], status: int, problem: str = "",
                 data: tuple[float | int, ...] = (), arrival_s: float = math.nan) -> None:
        self.arrival_s = arrival_s  # the frame's timestamp (bus clock)
        self.counter = counter
        self.values = values
        self.status = status
        self.problem = problem
        self.data = data


#: The status bits the contract defines (the others are reserved, 0); plain ints (IntFlag's ``&`` is slow).
_KNOWN_STATUS = int(StatusFlag.STATIONARY | StatusFlag.CALIBRATION_VALID | StatusFlag.CAPTURE_BUSY
                    | StatusFlag.IMU_FAULT | StatusFlag.SATURATED)
_IMU_FAULT = int(StatusFlag.IMU_FAULT)
_SATURATED = int(StatusFlag.SATURATED)


class _PdoCheck:
    """The contract's limits of one sensor TPDO: its three values (decoded units) and its status byte.

    Derived from the EDS (``toecan.protocol.sensor_od``): LowLimit/HighLimit
    of each mapped INTEGER16 object times its scale; −32768 (0x8000) is "not
    available" for each of them.
    """

    __slots__ = ("names", "low", "high", "na", "status_byte", "what", "passes")

    def __init__(self, node_id: int, n: int, codec: PdoCodec) -> None:
        od = sensor_od(node_id)
        mapping = tpdo_mapping(od, n)
        self.what = f"TPDO{n}"
        names, low, high, na = [], [], [], []
        offset = 0
        self.status_byte = -1
        for k, (index, sub, bits) in enumerate(mapping):
            if index == SensorObject.STATUS:
                self.status_byte = offset // 8
            offset += bits
            if k >= 3:
                continue
            var = od.get_variable(index, sub)
            assert var is not None  # tpdo_mapping read the mapping from this same OD
            scale = codec.scales[k]
            lo = var.min if var.min is not None else -32768
            hi = var.max if var.max is not None else 32767
            names.append(codec.names[k])
            low.append(lo * scale)
            high.append(hi * scale)
            na.append(NOT_AVAILABLE * scale)
        if len(names) != 3 or self.status_byte < 0:
            raise ValueError(f"node {node_id} TPDO{n}: three values and a status byte expected in the mapping")
        self.names, self.low, self.high, self.na = tuple(names), tuple(low), tuple(high), tuple(na)
        (l0, l1, l2), (h0, h1, h2), (n0, n1, n2) = self.low, self.high, self.na
        sb, bad = self.status_byte, ~_KNOWN_STATUS | _IMU_FAULT | _SATURATED

        def passes(v: tuple[float, ...], data: bytes | bytearray) -> bool:  # the common case, in one expression
            x0, x1, x2 = v[0], v[1], v[2]
            return (l0 <= x0 <= h0 and l1 <= x1 <= h1 and l2 <= x2 <= h2 and x0 != n0 and x1 != n1 and x2 != n2
                    and not data[sb] & bad)

        self.passes = passes

    def problem(self, v: tuple[float, ...], data: bytes | bytearray) -> str:
        """"" when the frame's values and status pass; otherwise what is wrong (cheap: Notifier thread)."""
        if self.passes(v, data):
            return ""
        for k in range(3):
            x = v[k]
            if x == self.na[k]:
                return f"value not available: {self.what} {self.names[k]} −32768 (0x8000)"
            if not self.low[k] <= x <= self.high[k]:
                scale = self.na[k] / NOT_AVAILABLE
                return (f"value out of range: {self.what} {self.names[k]} {round(x / scale)} counts outside "
                        "the EDS limits "
                        f"{round(self.low[k] / scale)}..{round(self.high[k] / scale)}")
        status = data[self.status_byte]
        if status & _IMU_FAULT:
            return f"IMU fault: {self.what} status 0x{status:02X}"
        if status & _SATURATED:
            return f"saturated: {self.what} status 0x{status:02X}"
        if status & ~_KNOWN_STATUS:
            return f"bad status: {self.what} status 0x{status:02X} has reserved bits set"
        return ""


class _WheelState:
    __slots__ = ("wheel", "node_id", "euler", "accel", "lone", "anchored", "last_counter", "last_epoch", "counters",
                 "active", "done", "conflict", "behind")

    def __init__(self, wheel: str, node_id: int) -> None:
        self.wheel = wheel
        self.node_id = node_id
        self.euler: _Half | None = None
        self.accel: _Half | None = None
        self.lone = 0  # halves received since the last complete sample whose partner never came
        self.anchored = False
        self.last_counter = 0
        self.last_epoch = 0
        self.counters = WheelCounters()
        self.active = False
        self.done: tuple[int, tuple, tuple] | None = None  # counter and decoded frames of the last complete sample
        self.conflict = ""  # a conflict seen since the last sample: the next one carries it
        self.behind = 0  # epochs the last late sample's counter was behind the current one (0: not late)


class Ingest(can.Listener):
    """The master's frame listener: decodes sensor PDOs, groups them by epoch, counts the rest.

    ``node_ids``: wheel → node id. ``on_sample_set(SampleSet)``,
    ``on_heartbeat(wheel, state, t_s)``, ``on_emcy(wheel, data, t_s)`` and
    ``on_epoch(epoch, t_s)`` (a SYNC epoch began) are called on the Notifier
    thread — ``on_epoch`` in marked mode on the SYNC thread, before the SYNC
    is sent: they must be quick and must not block or make SDO requests.
    ``master_id``: the master's own node id, whose frames are expected.
    """

    def __init__(
        self,
        node_ids: Mapping[str, int],
        *,
        on_sample_set: Callable[[SampleSet], None],
        on_heartbeat: Callable[[str, int, float], None] | None = None,
        on_emcy: Callable[[str, bytes, float], None] | None = None,
        on_epoch: Callable[[int, float], None] | None = None,
        reorder_epochs: int = 2,
        master_id: int = MASTER_NODE_ID,
        mode: str = "observed",
    ) -> None:
        if mode not in ("observed", "marked"):
            raise ValueError(f"mode must be 'observed' or 'marked', got {mode!r}")
        self.mode = mode
        self._on_set = on_sample_set
        self._on_hb = on_heartbeat
        self._on_emcy = on_emcy
        self._on_epoch = on_epoch
        self.reorder_epochs = int(reorder_epochs)
        self._lock = threading.Lock()
        self._wheels: dict[str, _WheelState] = {}
        self._dispatch: dict[int, tuple[int, _WheelState | None, tuple[PdoCodec, _PdoCheck] | None]] = {}
        for wheel, nid in node_ids.items():
            ws = _WheelState(wheel, nid)
            self._wheels[wheel] = ws
            c1, c2 = sensor_codecs(nid)
            self._dispatch[c1.frame_id] = (_TPDO1, ws, (c1, _PdoCheck(nid, 1, c1)))
            self._dispatch[c2.frame_id] = (_TPDO2, ws, (c2, _PdoCheck(nid, 2, c2)))
            self._dispatch[FunctionCode.HEARTBEAT + nid] = (_HB, ws, None)
            self._dispatch[FunctionCode.EMCY + nid] = (_EMCY, ws, None)
            for fc in (FunctionCode.SDO_TX, FunctionCode.SDO_RX):
                self._dispatch[fc + nid] = (_KNOWN, ws, None)
        self._dispatch[COB_SYNC] = (_SYNC, None, None)
        for cob in (COB_NMT, COB_TIME, 0x7E4, 0x7E5):
            self._dispatch[cob] = (_KNOWN, None, None)
        for fc in (FunctionCode.TPDO1, FunctionCode.TPDO2, FunctionCode.TPDO3, FunctionCode.EMCY,
                   FunctionCode.HEARTBEAT, FunctionCode.SDO_TX, FunctionCode.SDO_RX):
            self._dispatch.setdefault(fc + master_id, (_KNOWN, None, None))
        # indices of the decoded tuple (Yaw, Pitch, Roll, Stationary, CalibrationValid, CaptureBusy,
        # ImuFault, Saturated, Counter): the status bits come back as bit 0..4
        self._epoch = 0
        self._epoch_t: dict[int, float] = {0: time.time()}
        self._open: dict[int, dict[str, Sample]] = {}
        self._emitted = -1  # highest epoch handed on
        self.frames = 0
        self.syncs = 0
        self.sets = 0
        self.incomplete_sets = 0
        self.foreign_syncs = 0
        self.errors = 0
        self.junk_datagrams = 0  # of the errors: datagrams on a udp_multicast group that were no frame
        #: the python-can Notifier this listens on (the master sets it): a handled error is cleared from it
        self.notifier: Any = None
        self._unknown: dict[int, int] = {}
        self._malformed: dict[int, int] = {}

    # -- configuration (any thread) ---------------------------------------

    def set_active(self, wheel: str, active: bool) -> None:
        """Whether sample sets wait for this wheel (configured, alive, operational)."""
        with self._lock:
            ws = self._wheels[wheel]
            ws.active = bool(active)
            if not active:
                ws.anchored = False
                ws.euler = ws.accel = None
                ws.done, ws.conflict, ws.behind = None, "", 0

    def reanchor(self, wheel: str) -> None:
        """Forget the wheel's counter history (after a reboot its counter restarts)."""
        with self._lock:
            ws = self._wheels[wheel]
            ws.anchored = False
            ws.euler = ws.accel = None
            ws.done, ws.conflict, ws.behind = None, "", 0

    @property
    def epoch(self) -> int:
        return self._epoch

    # -- SYNC --------------------------------------------------------------

    def mark_sync(self, t_s: float | None = None) -> None:
        """A SYNC is about to be sent (marked mode): a new epoch starts."""
        t = time.time() if t_s is None else t_s
        with self._lock:
            self._new_epoch(t)
            e = self._epoch
        self._epoch_started(e, t)

    def _epoch_started(self, epoch: int, t_s: float) -> None:
        if self._on_epoch is not None:
            try:
                self._on_epoch(epoch, t_s)
            except Exception:
                self.errors += 1
                log.exception("ingest: epoch consumer failed")

    def _new_epoch(self, t_s: float) -> None:
        self.syncs += 1
        self._epoch += 1
        e = self._epoch
        self._epoch_t[e] = t_s
        self._epoch_t.pop(e - 256, None)
        limit = e - self.reorder_epochs  # sets this old can get no more samples
        if self._open and min(self._open) <= limit:
            self._flush_through(limit)

    # -- frames (Notifier thread) -----------------------------------------

    def on_message_received(self, msg: can.Message) -> None:
        try:
            self._handle(msg)
        except Exception:  # never let an exception reach the Notifier thread
            self.errors += 1
            log.exception("ingest: frame 0x%X dropped after an error", msg.arbitration_id)

    #: What ``on_error`` knows about a failing receive path (class defaults; set per instance when it fails).
    bus_lost: Exception | None = None
    """The error that showed the bus is gone (None while it works); see ``on_error``."""
    on_bus_lost: Callable[[Exception], None] | None = None
    """Called once (Notifier thread) when the bus is found gone: the master's "bus lost" event."""
    BUS_LOST_BACKOFF_S = 0.25  # while the bus is gone, each failed receive waits this long (bounded CPU)
    ERROR_LOG_INTERVAL_S = 1.0  # other receive errors: at most one log line per interval
    _LOST_AFTER_ERRORS = 20  # this many errors in a row with no frame between: the bus is gone
    _errors_in_row = 0
    _frames_at_error = -1
    _error_logged_t = -math.inf
    _errors_unlogged = 0

    def on_error(self, exc: Exception) -> None:
        """python-can's receive loop failed with ``exc`` (Notifier thread); it calls again at once while it fails.

        A bus closed or shut down under the master (or an interface gone) fails every receive at once:
        ~60 000 calls in 3 s. That is reported once: one ERROR line, ``bus_lost`` set, ``on_bus_lost(exc)``
        called once; then each call waits ``BUS_LOST_BACKOFF_S`` (the receive thread has nothing else
        to do) and logs nothing. Frames arriving again clear it. Any other error is counted and logged
        at most once per ``ERROR_LOG_INTERVAL_S``. Never raises: the receive loop keeps running until the
        master stops it.
        """
        self.errors += 1
        now = time.monotonic()
        if is_junk_datagram(exc):  # the bus works: one datagram on the group was no frame (anyone can send one)
            self._forgive(exc)
            self.junk_datagrams += 1
            if now - self._error_logged_t >= self.ERROR_LOG_INTERVAL_S:
                log.warning("ingest: a datagram that is not a CAN frame ignored (%d in all)", self.junk_datagrams)
                self._error_logged_t = now
            return
        if self.frames != self._frames_at_error:  # frames came since the last error
            if self.bus_lost is not None:
                log.warning("ingest: frames arrive again after the bus was lost (%s)", self.bus_lost)
                self.bus_lost = None
            self._errors_in_row = 0
        self._frames_at_error = self.frames
        self._errors_in_row += 1
        if self.bus_lost is not None:
            time.sleep(self.BUS_LOST_BACKOFF_S)
            return
        if self._bus_gone(exc) or self._errors_in_row >= self._LOST_AFTER_ERRORS:
            self.bus_lost = exc
            log.error("ingest: the bus is gone (%s: %s): no frames can be received; the readings are invalid "
                      "from now on", type(exc).__name__, exc)
            callback = self.on_bus_lost
            if callback is not None:
                try:
                    callback(exc)
                except Exception:
                    log.exception("ingest: the bus-lost handler failed")
            return
        self._forgive(exc)
        if now - self._error_logged_t >= self.ERROR_LOG_INTERVAL_S:
            more = f" ({self._errors_unlogged} more since the last report)" if self._errors_unlogged else ""
            log.warning("ingest: bus error %s%s (the bus's, not the master's: receiving goes on)", exc, more)
            self._error_logged_t, self._errors_unlogged = now, 0
        else:
            self._errors_unlogged += 1

    def forgive_junk(self) -> None:
        """Clear a junk datagram's error that reached the Notifier before ``notifier`` was set (it runs from
        ``connect``). A send on another thread between python-can storing an error and this listener
        clearing it can still fail once (a communication error the caller's retry covers)."""
        exc = getattr(self.notifier, "exception", None)
        if exc is not None and is_junk_datagram(exc):
            self._forgive(exc)

    def _forgive(self, exc: Exception) -> None:
        """Clear a handled error from the Notifier: python-can keeps it in ``notifier.exception`` although a
        listener handled it, and canopen's ``send_message`` raises it from then on (one junk datagram on a
        udp_multicast group stopped every SDO and NMT the master sent)."""
        notifier = self.notifier
        if notifier is not None and getattr(notifier, "exception", None) is exc:
            notifier.exception = None

    @staticmethod
    def _bus_gone(exc: Exception) -> bool:
        """An error that no retry can cure: the bus object is closed, its socket gone, the interface down."""
        text = str(exc).lower()
        if isinstance(exc, can.CanOperationError) and ("closed" in text or "shut down" in text):
            return True
        gone = (errno.EBADF, errno.ENODEV, errno.ENXIO, errno.ENETDOWN)
        if isinstance(exc, OSError) and exc.errno in gone:
            return True
        if isinstance(exc, can.CanError) and getattr(exc, "error_code", None) in gone:
            return True  # python-can's SocketCAN wraps the OSError: "Failed to receive: Network is down"
        return isinstance(exc, ValueError) and ("closed" in text or "file descriptor" in text)

    def stop(self) -> None:
        pass

    def _count(self, table: dict[int, int], can_id: int) -> None:
        table[can_id] = table.get(can_id, 0) + 1

    def _handle(self, msg: can.Message) -> None:
        self.frames += 1
        if msg.is_error_frame:
            return
        can_id = msg.arbitration_id
        entry = None if msg.is_extended_id else self._dispatch.get(can_id)
        if entry is None:
            with self._lock:
                self._count(self._unknown, can_id)
            return
        kind, ws, codec = entry
        if msg.is_remote_frame:
            with self._lock:
                self._count(self._malformed, can_id)
                if ws is not None:
                    ws.counters.malformed += 1
            return
        if kind == _KNOWN:
            return
        data = msg.data
        if kind == _TPDO1 or kind == _TPDO2:
            decoder, check = codec  # type: ignore[misc]
            try:
                v: tuple[Any, ...] = decoder.decode(data)  # the counter and status bits are ints
            except PdoLengthError:
                with self._lock:
                    self._count(self._malformed, can_id)
                    ws.counters.malformed += 1  # type: ignore[union-attr]
                return
            status = v[3] | (v[4] << 1) | (v[5] << 2) | (v[6] << 3) | (v[7] << 4)
            # its arrival on the clock of the epochs' times: the frame's own timestamp where the SYNC frames'
            # are the epochs' (observed), else now on the clock ``mark_sync`` stamps with (marked: an
            # interface may stamp frames on a clock of its own; now is after the frame arrived)
            arrival = (msg.timestamp or time.time()) if self.mode == "observed" else time.time()
            half = _Half(v[8], (v[0], v[1], v[2]), status, check.problem(v, data), v, arrival)
            with self._lock:
                self._pdo(ws, kind, half)  # type: ignore[arg-type]
        elif kind == _SYNC:
            if self.mode == "observed":
                t = msg.timestamp or time.time()
                with self._lock:
                    self._new_epoch(t)
                    e = self._epoch
                self._epoch_started(e, t)
            else:
                self.foreign_syncs += 1
        elif kind == _HB:
            if len(data) != 1:
                with self._lock:
                    self._count(self._malformed, can_id)
                    ws.counters.malformed += 1  # type: ignore[union-attr]
                return
            ws.counters.heartbeats += 1  # type: ignore[union-attr]
            if self._on_hb is not None:
                self._on_hb(ws.wheel, data[0], msg.timestamp)  # type: ignore[union-attr]
        elif kind == _EMCY:
            if len(data) != 8:
                with self._lock:
                    self._count(self._malformed, can_id)
                    ws.counters.malformed += 1  # type: ignore[union-attr]
                return
            ws.counters.emcy += 1  # type: ignore[union-attr]
            if self._on_emcy is not None:
                self._on_emcy(ws.wheel, bytes(data), msg.timestamp)  # type: ignore[union-attr]

    def _pdo(self, ws: _WheelState, kind: int, half: _Half) -> None:
        c = ws.counters
        if kind == _TPDO1:
            c.tpdo1 += 1
            mine, other = ws.euler, ws.accel
        else:
            c.tpdo2 += 1
            mine, other = ws.accel, ws.euler
        done = ws.done
        if done is not None and done[0] == half.counter and ws.euler is None and ws.accel is None:
            # the counter of the sample just completed: a repeat, or a second producer on this COB-ID
            if half.data != done[1 if kind == _TPDO1 else 2]:
                self._conflict(ws, kind, half)
            else:
                c.duplicates += 1
            return
        if mine is not None:
            if mine.counter == half.counter:
                if mine.data != half.data:
                    self._conflict(ws, kind, half)
                else:
                    c.duplicates += 1
                return
            ws.lone += 1  # the pending half's partner never came
        if other is not None and other.counter == half.counter:
            euler, accel = (half, other) if kind == _TPDO1 else (other, half)
            ws.euler = ws.accel = None
            self._sample(ws, euler, accel)
            return
        if other is not None:
            # the partner is of another sample set: it is older and its own partner was lost
            ws.lone += 1
            ws.euler = ws.accel = None
        if kind == _TPDO1:
            ws.euler = half
        else:
            ws.accel = half

    def _conflict(self, ws: _WheelState, kind: int, half: _Half) -> None:
        ws.counters.conflicts += 1
        ws.conflict = (f"conflicting frames: two different TPDO{1 if kind == _TPDO1 else 2} frames with counter "
                       f"{half.counter} "
                       "(a second producer on its COB-ID?)")
        log.debug("%s: %s", ws.wheel, ws.conflict)

    def _sample(self, ws: _WheelState, euler: _Half, accel: _Half) -> None:
        counter = euler.counter
        ws.done = (counter, euler.data, accel.data)
        problem = euler.problem or accel.problem or ws.conflict
        ws.conflict = ""
        if not problem and euler.status != accel.status:
            problem = (f"bad status: TPDO1 status 0x{euler.status:02X} and TPDO2 status 0x{accel.status:02X} "
                       "of one sample differ")
        cur = self._epoch
        c = ws.counters
        lone, ws.lone = ws.lone, 0
        if not ws.anchored:
            e = cur
            ws.anchored = True
            ws.behind = 0
            c.lost_frames += lone
        else:
            step = (counter - ws.last_counter) & 0xFF
            if step == 0:
                c.duplicates += 1
                return
            e = ws.last_epoch + step
            if e > cur:
                # the counter ran ahead of the epochs (SYNCs not seen here, a counter restarted, anchored a SYNC
                # late): the sample answers the current SYNC or a later one, never an older one
                c.reanchors += 1
                c.lost_frames += lone
                e = cur
                ws.behind = 0
            elif e <= cur - self.reorder_epochs:
                lag = cur - e
                if not ws.behind or lag < ws.behind:
                    # Its counter says it answered a SYNC whose set is gone: a frame held up (a stalled
                    # sender, or this master's receive path behind its SYNCs). Late, never re-stamped with
                    # the current SYNC's time: a stale value with a fresh time is an impossible jump to the
                    # readings. The counter keeps its place: the frames behind it catch up.
                    ws.behind = lag
                    ws.last_counter = counter
                    ws.last_epoch = e
                    c.late += 1
                    c.lost_frames += max(2 * (step - 1) - lone, lone)
                    return
                # as far behind as the last one: not catching up, the counter skipped SYNCs it did not answer
                c.reanchors += 1
                c.lost_frames += lone
                e = cur
                ws.behind = 0
            else:
                # of the 2·(step − 1) frames of the skipped sets, `lone` halves did arrive
                c.lost_frames += max(2 * (step - 1) - lone, lone)
                ws.behind = 0
        ws.last_counter = counter
        ws.last_epoch = e
        if e <= self._emitted:
            c.late += 1
            return
        c.samples += 1
        if problem:
            c.invalid += 1
        t = self._epoch_t.get(e, time.time())
        sample = Sample(ws.wheel, e, t, euler.values, accel.values, euler.status | accel.status, counter, problem,
                        max(euler.arrival_s, accel.arrival_s))
        bucket = self._open.setdefault(e, {})
        bucket[ws.wheel] = sample
        if all(w.wheel in bucket for w in self._wheels.values() if w.active):
            self._flush_through(e)

    def _flush_through(self, epoch: int) -> None:
        for e in sorted(k for k in self._open if k <= epoch):
            bucket = self._open.pop(e)
            self._emitted = max(self._emitted, e)
            if not bucket:
                continue
            missing = tuple(w.wheel for w in self._wheels.values() if w.active and w.wheel not in bucket)
            self.sets += 1
            if missing:
                self.incomplete_sets += 1
            s = SampleSet(e, self._epoch_t.get(e, time.time()), MappingProxyType(bucket), missing)
            try:
                self._on_set(s)
            except Exception:
                self.errors += 1
                log.exception("ingest: sample-set consumer failed")

    # -- statistics --------------------------------------------------------

    def stats(self) -> IngestStats:
        with self._lock:
            return IngestStats(
                frames=self.frames,
                syncs=self.syncs,
                epoch=self._epoch,
                sets=self.sets,
                incomplete_sets=self.incomplete_sets,
                foreign_syncs=self.foreign_syncs,
                errors=self.errors,
                wheels=MappingProxyType({w: WheelCounters(**vars(s.counters)) for w, s in self._wheels.items()}),
                unknown_ids=MappingProxyType(dict(self._unknown)),
                malformed_ids=MappingProxyType(dict(self._malformed)),
                mode=self.mode,
            )
