"""The alignment master as a CANopen device of its own: node 0x10 serving ``eds/toe_master.eds``.

A lift controller (a PLC with a CANopen master, or any SDO client with the
EDS) reads the results and drives the procedure here, with no Python:

- Results 0x2000–0x2004, 0x2010, 0x2011: the master's live readings in
  INTEGER16 0.001°; a value that is not valid (or does not fit INTEGER16) is
  −32768 and its validity bit (0x2003) is cleared — never a stale number. A
  wheel's bit covers its toe and camber together: when either is missing both
  are −32768. Bit 7 "measuring" is set from a completed MEASURE step (or full
  procedure) until the next calibrate/zero/mount/runout/intrinsic step starts.
- Result sets. On every SYNC on which a result TPDO is due the current
  values are latched into the objects as one set and the counter 0x2004
  goes up by one; the due TPDOs carry that set, so SDO reads and TPDOs agree
  (``result_set(counter)`` gives the set and the ``LiveReading`` behind it).
  While no TPDO is transmitted (not OPERATIONAL, all result TPDOs disabled,
  or no SYNC for three transmission periods) each live reading is latched
  instead, so SDO reads never go stale.
- TPDO1–3 (0x190/0x290/0x390, built from the static mappings 0x1A00–0x1A02):
  synchronous, every n-th SYNC with n = 0x1800+k sub2 (1..240), counted
  from entering OPERATIONAL; bit 31 of sub1 disables a TPDO. The device
  follows the master's SYNC epochs (``AlignmentMaster.on_sync``): in
  "observed" mode (SocketCAN, a virtual bus opened with
  ``receive_own_messages``, an external SYNC producer) on the Notifier thread
  after the SYNC frame, so its TPDOs go out after their SYNC; in "marked"
  mode (a bus that cannot return the master's own frames) the mark comes just
  before the SYNC is sent, and the TPDOs go out from the device's own thread
  (their order against the SYNC frame is then not guaranteed).
- Procedure control 0x3000: write the wheel selector (sub2), then a command
  (sub1: ``ProcedureCommand``); poll the state (sub3: ``ProcedureState``),
  step, progress, and on error the code (``MasterErrorCode``), wheel,
  detail and text. A command runs in the device's worker thread (an SDO
  write callback runs on the Notifier thread and returns at once); a
  command the state does not allow aborts 0x08000022, a value out of range
  0x06090030. ABORT stops the running step within about 0.25 s while it
  waits for the sensors (``AlignmentMaster.abort``; a running SDO transfer
  finishes first), wakes a waiting prompt, and skips the steps not yet
  begun; the command then ends in error 0x0001. RETRY (0x12) answers a redo
  offer (0x3001 sub1 = 0x80, ``LiftControllerOperator.offer_retry``); at any
  other time 0x08000022.
- Technician prompt 0x3001: served by the attached prompt source
  (``toecan.master.liftcontroller.LiftControllerOperator``); without one it
  reads "no prompt" and an acknowledgement aborts 0x08000022.
- Status 0x3002–0x3006: per wheel status bits, NMT state, lost and
  malformed frames; bus counters, and from 0x3006:09 on the bad input the
  master refused (samples per wheel, then per reason; conflicting frames).
- CiA 301 (the services shared with the sensor node: ``toecan.nmt``,
  ``toecan.heartbeat``, ``toecan.sdoserver``, ``toecan.emcy``,
  ``toecan.commparams``): boot-up, PRE-OPERATIONAL, then OPERATIONAL by
  itself (it is the NMT master, ``auto_start``); NMT commands to 0x10 or to
  all nodes are obeyed; reset node is an application reset (a running
  command aborted, results not available and the result counter 0x2004 back
  to 0 until the next set, 0x1003 cleared); no SYNC while STOPPED (the
  master's SYNC producer pauses); heartbeat from 0x1017; SDO in
  PRE-OPERATIONAL and OPERATIONAL only; TPDO COB-IDs and 0x1005 refuse the
  restricted CAN-IDs of CiA 301 (0x06090030). A wheel sensor lost (after it
  had been alive) raises EMCY 0x8130 with its node id in manufacturer byte 0
  and the communication bit in 0x1001; when every lost wheel is back an EMCY
  0x0000 follows. 0x1003 keeps the history. 0x1005, 0x1006 and 0x1016
  reflect the master's configuration; writing another value aborts
  0x08000021 (they are under local control).

Threads: SDO, NMT and observed SYNC on the Notifier thread (quick, never
blocking, never raising into python-can); live readings on the master's
readings thread; procedure commands on ``toecan-master-device``; marked SYNCs
on ``toecan-master-device-sync``. One lock guards the device's state; the
device never calls into the prompt source while holding it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

import canopen
from canopen import objectdictionary
from canopen.objectdictionary import datatypes
from canopen.sdo import SdoAbortedError

from toecan.alignment import WHEELS, AlignmentResult
from toecan.steeringresult import SteeringResult
from toecan.commparams import check_sync_cob_id, check_tpdo_cob_id, count_sync
from toecan.emcy import EmcyProducer
from toecan.heartbeat import HeartbeatProducer
from toecan.nmt import SDO_STATES, NmtSlave
from toecan.protocol import (
    COB_SYNC,
    MASTER_NODE_ID,
    MASTER_WHEEL_SUB,
    NOT_AVAILABLE,
    RESULT_DEG_PER_LSB,
    BusStatisticsSub,
    EmcyCode,
    ErrorRegister,
    FunctionCode,
    MasterErrorCode,
    MasterObject,
    MasterTotalsSub,
    NmtState,
    ProcedureCommand,
    ProcedureState,
    ProcedureStep,
    ProcedureSub,
    PromptSub,
    SdoAbortCode,
    ServiceSub,
    StdObject,
    UncertaintySub,
    ValidityFlag,
    WheelStatusFlag,
    CrossSub,
    FrontWheelSub,
    SteeringUncertaintySub,
    SteeringValidityFlag,
    SweepSub,
    ToeOutOnTurnsSub,
    master_od,
    tpdo_mapping,
)
from toecan.sdoserver import SdoServer, decode_number, od_entry

from .caster import METHOD_CODES
from .config import CasterPlan
from .errors import BusLostError, ConfigError, MasterError, ProcedureAborted
from .intrinsicstep import IntrinsicPlan
from .events import EventKind, MasterEvent
from .readings import LiveReading

if TYPE_CHECKING:
    from .core import AlignmentMaster

__all__ = [
    "encode_results",
    "encode_steering",
    "ResultSet",
    "CommandFailure",
    "CommandRefused",
    "PromptSource",
    "MasterDevice",
    "ERROR_CODES",
    "ascii_text",
]

log = logging.getLogger("toecan.master.device")

_COB_INVALID = 0x80000000
_SYNC_PRODUCER = 0x40000000
_STRUCT_CODE = {
    datatypes.INTEGER8: "b", datatypes.UNSIGNED8: "B", datatypes.INTEGER16: "h", datatypes.UNSIGNED16: "H",
    datatypes.INTEGER32: "i", datatypes.UNSIGNED32: "I", datatypes.REAL32: "f",
}
_U32_MAX = 0xFFFFFFFF
_TPDOS = (0, 1, 2, 3)  # TPDO1..4 as offsets from 0x1800 / 0x1A00
# 0x3006:09..0C: refused samples per wheel; 0x3006:0D.. per reason, by the kind the ingest/readings name it
_INVALID_SUB_WHEEL = {BusStatisticsSub.INVALID_FL + i: w for i, w in enumerate(WHEELS)}
_REFUSED_KINDS: dict[int, frozenset[str]] = {
    BusStatisticsSub.OUT_OF_RANGE: frozenset({"value out of range"}),
    BusStatisticsSub.NOT_AVAILABLE: frozenset({"value not available"}),
    BusStatisticsSub.IMU_FAULT: frozenset({"IMU fault"}),
    BusStatisticsSub.SATURATED: frozenset({"saturated"}),
    BusStatisticsSub.BAD_STATUS: frozenset({"bad status"}),
    BusStatisticsSub.JUMPS: frozenset({"impossible jump", "jump held"}),
}
_STEERING_OBJECTS = frozenset((MasterObject.CASTER, MasterObject.SAI, MasterObject.INCLUDED_ANGLE, MasterObject.CROSS,
                               MasterObject.TOE_OUT_ON_TURNS, MasterObject.STEERING_UNCERTAINTY,
                               MasterObject.STEERING_VALIDITY))
_RESULT_OBJECTS = frozenset((MasterObject.TOE, MasterObject.CAMBER, MasterObject.TOTALS, MasterObject.VALIDITY,
                             MasterObject.RESULT_COUNTER, MasterObject.UNCERTAINTY, MasterObject.FRONT_TOE_THRUST)
                            ) | _STEERING_OBJECTS
_STEP_CODES = {s.name.lower(): s for s in ProcedureStep if s is not ProcedureStep.NONE}
_ASCII = str.maketrans({"°": " deg", "—": "-", "–": "-", "±": "+/-", "…": "...", "σ": "sigma", "×": "x", "·": "*",
                        "√": "sqrt", "≥": ">=", "≤": "<=", "’": "'", "“": '"', "”": '"'})


def ascii_text(text: str) -> str:
    """A VISIBLE_STRING is ASCII: the master's messages with their symbols spelled out (others become '?')."""
    return text.translate(_ASCII).encode("ascii", errors="replace").decode("ascii")

#: ``MasterError.code`` → the contract's error code in 0x3000 sub6.
ERROR_CODES: Mapping[str, MasterErrorCode] = MappingProxyType({
    "aborted": MasterErrorCode.ABORTED,
    "prompt-timeout": MasterErrorCode.PROMPT_TIMEOUT,
    "operator": MasterErrorCode.OPERATOR,
    "procedure": MasterErrorCode.PROCEDURE,
    "turn-too-small": MasterErrorCode.TURN_TOO_SMALL,
    "sensor-moved": MasterErrorCode.SENSOR_MOVED,
    "platform-not-level": MasterErrorCode.PLATFORM_NOT_LEVEL,
    "capture-not-still": MasterErrorCode.CAPTURE_NOT_STILL,
    "pose-table-full": MasterErrorCode.POSE_TABLE_FULL,
    "not-calibrated": MasterErrorCode.NOT_CALIBRATED,
    "bus-lost": MasterErrorCode.BUS_LOST,
    "plc-lost": MasterErrorCode.PLC_LOST,
    "nmt-not-granted": MasterErrorCode.NMT_NOT_GRANTED,
    "step-order": MasterErrorCode.STEP_ORDER,
    "not-still": MasterErrorCode.NOT_STILL,
    "measurement": MasterErrorCode.MEASUREMENT,
    "imu-fault": MasterErrorCode.IMU_FAULT,
    "not-centred": MasterErrorCode.NOT_CENTRED,
    "node-lost": MasterErrorCode.NODE_LOST,
    "node-not-found": MasterErrorCode.NODE_NOT_FOUND,
    "sdo": MasterErrorCode.SDO,
    "config": MasterErrorCode.CONFIG,
})


# ------------------------------------------------------------------ results → objects
def _deg_raw(value_deg: float, valid: bool) -> int:
    """INTEGER16 in 0.001°; −32768 when not valid or not representable (never clamped: that would lie)."""
    if not valid or not math.isfinite(value_deg):
        return NOT_AVAILABLE
    raw = round(value_deg / RESULT_DEG_PER_LSB)
    return raw if -32767 <= raw <= 32767 else NOT_AVAILABLE


def encode_results(result: AlignmentResult, measuring: bool = False) -> dict[tuple[int, int], int]:
    """The raw values of 0x2000–0x2003, 0x2010 and 0x2011 for ``result`` (0x2004, the counter, is not included).

    A wheel's validity bit is set only when both its toe and camber are
    present; otherwise both are −32768. Every uncertainty of a missing value
    is −32768 too, as is an unknown (NaN) uncertainty.
    """
    out: dict[tuple[int, int], int] = {}
    validity = 0
    for wheel, sub in MASTER_WHEEL_SUB.items():
        toe = _deg_raw(result.toe_deg[wheel], bool(result.valid["toe_deg"][wheel]))
        camber = _deg_raw(result.camber_deg[wheel], bool(result.valid["camber_deg"][wheel]))
        if toe == NOT_AVAILABLE or camber == NOT_AVAILABLE:
            toe = camber = NOT_AVAILABLE
        else:
            validity |= ValidityFlag[wheel]
        present = toe != NOT_AVAILABLE
        out[(MasterObject.TOE, sub)] = toe
        out[(MasterObject.CAMBER, sub)] = camber
        out[(MasterObject.UNCERTAINTY, UncertaintySub[f"TOE_{wheel}"])] = _deg_raw(
            result.sigma["toe_deg"][wheel], present)
        out[(MasterObject.UNCERTAINTY, UncertaintySub[f"CAMBER_{wheel}"])] = _deg_raw(
            result.sigma["camber_deg"][wheel], present)
    for sub, flag, usub, value, sigma, ok in (
        (MasterTotalsSub.TOTAL_TOE_FRONT, ValidityFlag.TOTAL_TOE_FRONT, UncertaintySub.TOTAL_TOE_FRONT,
         result.total_toe_deg["front"], result.sigma["total_toe_deg"]["front"], result.valid["total_toe_deg"]["front"]),
        (MasterTotalsSub.TOTAL_TOE_REAR, ValidityFlag.TOTAL_TOE_REAR, UncertaintySub.TOTAL_TOE_REAR,
         result.total_toe_deg["rear"], result.sigma["total_toe_deg"]["rear"], result.valid["total_toe_deg"]["rear"]),
        (MasterTotalsSub.THRUST_ANGLE, ValidityFlag.THRUST_ANGLE, UncertaintySub.THRUST_ANGLE,
         result.thrust_angle_deg, result.sigma["thrust_angle_deg"], result.valid["thrust_angle_deg"]),
    ):
        raw = _deg_raw(value, bool(ok))
        out[(MasterObject.TOTALS, sub)] = raw
        out[(MasterObject.UNCERTAINTY, usub)] = _deg_raw(sigma, raw != NOT_AVAILABLE)
        if raw != NOT_AVAILABLE:
            validity |= flag
    for wheel, sub in (("FL", 1), ("FR", 2)):
        out[(MasterObject.FRONT_TOE_THRUST, sub)] = _deg_raw(
            result.toe_thrust_deg[wheel], bool(result.valid["toe_thrust_deg"][wheel]))
    if measuring:
        validity |= ValidityFlag.MEASURING
    out[(MasterObject.VALIDITY, 0)] = validity
    return out


def encode_steering(result: SteeringResult | None) -> dict[tuple[int, int], int]:
    """The raw values of 0x3020–0x3026 for a caster sweep's results (None: every value not available).

    An invalid value is −32768 and its validity bit (0x3026) clear, as are the 1σ of a missing value.
    """
    r = result if result is not None else SteeringResult.missing()
    out: dict[tuple[int, int], int] = {}
    validity = 0

    def put(index: int, sub: int, usub: int, flag: SteeringValidityFlag, name: str, key: str | None) -> None:
        nonlocal validity
        q = r.quantity(name, key)
        raw = _deg_raw(q.value_deg, q.valid)
        out[(index, sub)] = raw
        out[(MasterObject.STEERING_UNCERTAINTY, usub)] = _deg_raw(q.sigma_deg, raw != NOT_AVAILABLE)
        if raw != NOT_AVAILABLE:
            validity |= flag

    for w, sub in (("FL", FrontWheelSub.FL), ("FR", FrontWheelSub.FR)):
        put(MasterObject.CASTER, sub, SteeringUncertaintySub[f"CASTER_{w}"], SteeringValidityFlag[f"CASTER_{w}"],
            "caster_deg", w)
        put(MasterObject.SAI, sub, SteeringUncertaintySub[f"SAI_{w}"], SteeringValidityFlag[f"SAI_{w}"], "sai_deg", w)
        put(MasterObject.INCLUDED_ANGLE, sub, SteeringUncertaintySub[f"INCLUDED_ANGLE_{w}"],
            SteeringValidityFlag[f"INCLUDED_ANGLE_{w}"], "included_angle_deg", w)
    put(MasterObject.CROSS, CrossSub.CASTER, SteeringUncertaintySub.CROSS_CASTER, SteeringValidityFlag.CROSS_CASTER,
        "cross_caster_deg", None)
    put(MasterObject.CROSS, CrossSub.SAI, SteeringUncertaintySub.CROSS_SAI, SteeringValidityFlag.CROSS_SAI,
        "cross_sai_deg", None)
    put(MasterObject.TOE_OUT_ON_TURNS, ToeOutOnTurnsSub.LEFT_TURN, SteeringUncertaintySub.TOE_OUT_ON_TURNS_LEFT,
        SteeringValidityFlag.TOE_OUT_ON_TURNS_LEFT, "toe_out_on_turns_deg", "left")
    put(MasterObject.TOE_OUT_ON_TURNS, ToeOutOnTurnsSub.RIGHT_TURN, SteeringUncertaintySub.TOE_OUT_ON_TURNS_RIGHT,
        SteeringValidityFlag.TOE_OUT_ON_TURNS_RIGHT, "toe_out_on_turns_deg", "right")
    out[(MasterObject.TOE_OUT_ON_TURNS, ToeOutOnTurnsSub.INNER)] = _deg_raw(
        r.toot_inner_deg, bool(validity & (SteeringValidityFlag.TOE_OUT_ON_TURNS_LEFT
                                           | SteeringValidityFlag.TOE_OUT_ON_TURNS_RIGHT)))
    out[(MasterObject.STEERING_VALIDITY, 0)] = int(validity)
    return out


def _empty_results() -> dict[tuple[int, int], int]:
    od = master_od()
    out: dict[tuple[int, int], int] = {}
    for index in _RESULT_OBJECTS - {MasterObject.RESULT_COUNTER}:
        obj = od[index]
        if isinstance(obj, objectdictionary.ODVariable):
            assert obj.default is not None  # the master EDS gives every result object a default
            out[(index, 0)] = int(obj.default)
        else:
            for sub, var in obj.subindices.items():
                if sub:
                    out[(index, sub)] = int(var.default)
    return out


@dataclass(frozen=True)
class ResultSet:
    """One latched result set: ``counter`` (0x2004), raw values by (index, sub), the reading behind them.

    ``synced``: latched at a SYNC for the TPDOs (else from a live reading
    while no TPDO is transmitted). ``reading`` is None before the first
    live reading.
    """

    counter: int
    raw: Mapping[tuple[int, int], int]
    reading: LiveReading | None
    t_s: float
    synced: bool

    def value_deg(self, index: int, sub: int) -> float | None:
        """A result in degrees (None when −32768, not available)."""
        raw = self.raw[(index, sub)]
        return None if raw == NOT_AVAILABLE else raw * RESULT_DEG_PER_LSB


# ------------------------------------------------------------------ procedure control types
@dataclass(frozen=True)
class CommandFailure:
    """Why the last command failed (a record the device publishes, not an exception): 0x3000 sub6 code,
    sub7 wheel, sub8 detail, sub9 text."""

    code: MasterErrorCode
    wheel: str | None
    detail: int
    text: str

    @classmethod
    def from_exception(cls, exc: BaseException) -> CommandFailure:
        if isinstance(exc, MasterError):
            code = ERROR_CODES.get(exc.code, MasterErrorCode.PROCEDURE)
            detail = int(getattr(exc, "abort_code", None) or 0)
            return cls(code, exc.wheel, detail & _U32_MAX, str(exc))
        return cls(MasterErrorCode.INTERNAL, None, 0, f"internal error: {type(exc).__name__}: {exc}")


class CommandRefused(MasterError):
    """A command or acknowledgement the device does not accept now; ``abort_code`` is what an SDO client sees."""

    code = "command-refused"

    def __init__(self, message: str, abort_code: int, *, hint: str = "") -> None:
        self.abort_code = int(abort_code)
        super().__init__(message, hint=hint)


class PromptSource(Protocol):
    """What serves 0x3001 (``LiftControllerOperator``). Called on the Notifier thread: quick, never blocking."""

    @property
    def pending(self) -> bool:
        """A prompt is open (the technician has something to do)."""
        ...

    def prompt_value(self, sub: int) -> int | float | str:
        """The value of 0x3001 ``sub`` (1–6)."""
        ...

    def acknowledge(self, sequence: int) -> None:
        """The lift controller completed prompt ``sequence``; ``CommandRefused`` when that is not the open one."""
        ...

    def abort(self) -> None:
        """Wake a waiting prompt: the device's abort was requested."""
        ...


# ------------------------------------------------------------------ the CANopen node
class _DeviceNode(canopen.LocalNode):
    """canopen's LocalNode with the device's values and rules (canopen's ODArray invents sub-indices: not here)."""

    sdo: SdoServer  # ours, not canopen's (typed here for mypy)

    def __init__(self, device: MasterDevice, node_id: int) -> None:
        super().__init__(node_id, master_od(node_id))
        self.device = device
        self.sdo = SdoServer(0x600 + node_id, 0x580 + node_id, self, name=f"master device (node 0x{node_id:02X}) SDO server")

    def associate_network(self, network: canopen.Network) -> None:
        super().associate_network(network)
        network.unsubscribe(0, self.nmt.on_command)
        network.unsubscribe(self.sdo.rx_cobid, self.sdo.on_request)
        network.subscribe(0, self.device._nmt.on_command)
        network.subscribe(self.sdo.rx_cobid, self.device._on_sdo_request)

    def remove_network(self) -> None:
        if not self.has_network():
            return
        network = self.network
        for cob, cb in ((0, self.device._nmt.on_command), (self.sdo.rx_cobid, self.device._on_sdo_request)):
            try:
                network.unsubscribe(cob, cb)
            except (KeyError, ValueError):
                pass
        # LocalNode.remove_network unsubscribes what it subscribed: put those back so it finds them
        network.subscribe(self.sdo.rx_cobid, self.sdo.on_request)
        network.subscribe(0, self.nmt.on_command)
        super().remove_network()

    def find(self, index: int, subindex: int) -> objectdictionary.ODVariable:
        return od_entry(self.object_dictionary, index, subindex)

    def get_data(self, index: int, subindex: int, check_readable: bool = False) -> bytes:
        obj = self.find(index, subindex)
        if check_readable and not obj.readable:
            raise SdoAbortedError(SdoAbortCode.WRITE_ONLY)
        value = self.device._read(index, subindex)
        if value is None:
            value = self.device._param(index, subindex)
        if isinstance(value, str):
            value = ascii_text(value)
        return obj.encode_raw(value)

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        obj = self.find(index, subindex)
        if check_writable and not obj.writable:
            raise SdoAbortedError(SdoAbortCode.READ_ONLY)
        if obj.data_type not in objectdictionary.NUMBER_TYPES:
            raise SdoAbortedError(SdoAbortCode.UNSUPPORTED_ACCESS)
        value = decode_number(obj, data)
        try:
            self.device._write(index, subindex, value)
        except CommandRefused as exc:
            log.info("0x%04X sub%d = %r refused: %s", index, subindex, value, exc)
            raise SdoAbortedError(exc.abort_code) from None


# ------------------------------------------------------------------ the device
class MasterDevice:
    """The alignment master as CANopen node ``node_id`` (0x10) on the master's network.

    ``start()`` joins the network (boot-up, heartbeat, OPERATIONAL with
    ``auto_start``) and follows the master's readings, events and SYNC;
    ``stop()`` leaves it. Start the master first and stop the device before
    closing the master (or use both as context managers, nested). The
    lift controller's technician interface is
    ``toecan.master.liftcontroller.LiftControllerOperator(device)``.
    """

    def __init__(self, master: AlignmentMaster, *, node_id: int = MASTER_NODE_ID, auto_start: bool = True) -> None:
        if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
            raise ConfigError(f"the device's node id must be 1..127, got {node_id!r}")
        if node_id in master.config.node_ids.values():
            raise ConfigError(f"node id {node_id} is a wheel sensor's; the master device needs its own")
        self.master = master
        self.node_id = node_id
        self.auto_start = bool(auto_start)
        self.node = _DeviceNode(self, node_id)
        self.od = self.node.object_dictionary
        self._lock = threading.RLock()
        self._nmt = NmtSlave(
            f"master device (node 0x{node_id:02X})", node_id, self._lock, on_state_change=self._nmt_changed,
            on_reset_node=self._reset_node, on_reset_communication=self._reset_communication,
            active=lambda: self._started,
        )
        self._heartbeat = HeartbeatProducer(f"master device (node 0x{self.node_id:02X})")
        self._params: dict[tuple[int, int], int | float] = {}
        self._tpdo_structs = [self._tpdo_struct(n) for n in _TPDOS]
        self._sync_counts = [0] * len(_TPDOS)
        self._encoded: tuple[dict[tuple[int, int], int], LiveReading] | None = None
        self._steering: dict[tuple[int, int], int] = encode_steering(None)  # the last caster sweep's, 0x3020-0x3026
        self._empty = _empty_results()
        self._set = ResultSet(0, MappingProxyType({**self._empty, (MasterObject.RESULT_COUNTER, 0): 0}),
                              None, time.time(), False)
        self._sets: deque[ResultSet] = deque(maxlen=256)
        self._last_sync_mono: float | None = None
        self._last_latch_mono = 0.0
        # procedure control
        self._state = ProcedureState.IDLE
        self._command = ProcedureCommand.NONE
        self._wheel_selector = 0
        self._step = ProcedureStep.NONE
        self._progress = 0
        self._progress_text = "idle"
        self._error: CommandFailure | None = None
        self._running = False  # a device command is running
        self._foreign_step: str | None = None  # a step started through the Python API
        self._measuring = False
        self._plan_pos = (0, 1)
        self._prompts_in_step = 0
        self._abort = threading.Event()
        self._forced_error: CommandFailure | None = None  # why the running command is being ended (fail_command)
        self._bus_down = False  # between the master's BUS_LOST and BUS_RESTORED: no reading is taken over
        #: the lift controller's heartbeat consumer (liftcontroller.LiftControllerHeartbeat), for 0x3007 sub3
        self.plc_heartbeat: Any = None
        self._idle = threading.Condition(self._lock)
        self._prompts: PromptSource | None = None
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._worker: threading.Thread | None = None
        # errors and EMCY
        self._seen_alive: set[str] = set()
        self._lost: set[str] = set()
        self._emcy = EmcyProducer(node_id)
        # wiring
        self._removers: list[Callable[[], None]] = []
        self._marked: queue.SimpleQueue[Any] | None = None
        self._marked_thread: threading.Thread | None = None
        self._started = False

    # ================================================================ lifecycle
    def start(self) -> MasterDevice:
        """Join the master's network: boot-up, PRE-OPERATIONAL, heartbeat, OPERATIONAL (``auto_start``)."""
        if self._started:
            return self
        m = self.master
        if m.network.notifier is None:
            raise ConfigError("start the master before its device (the device shares the master's Notifier)")
        if self.node_id in m.network:
            raise ConfigError(f"node id {self.node_id} is already on the master's network")
        self._started = True
        m.network.add_node(self.node)
        self._worker = threading.Thread(target=self._work, name="toecan-master-device", daemon=True)
        self._worker.start()
        self._removers.append(m.on_reading(self._on_reading))
        self._removers.append(m.on_event(self._on_event))
        if m.sync_mode == "marked":
            self._marked = queue.SimpleQueue()
            self._marked_thread = threading.Thread(target=self._relay_marked, name="toecan-master-device-sync",
                                                   daemon=True)
            self._marked_thread.start()
        self._removers.append(m.on_sync(self._on_epoch))
        self._boot(reset_application=True)
        log.info("master device: node 0x%02X on the bus (%s SYNC)", self.node_id, m.sync_mode)
        return self

    def stop(self) -> None:
        """Leave the network: abort a running command, stop the heartbeat, unsubscribe."""
        if not self._started:
            return
        self._started = False
        self._abort.set()
        self._wake_prompts()
        if self._running:
            self.master.abort("aborted: the master device stopped")
        for remove in self._removers:
            remove()
        self._removers.clear()
        m = self.master
        if self._marked is not None:
            self._marked.put(None)
            if self._marked_thread is not None:
                self._marked_thread.join(timeout=2)
            self._marked = None
        with self._lock:
            self._heartbeat.stop()
            self._nmt.set_state(NmtState.BOOT_UP)  # leaving STOPPED: the master's SYNC is its own again
        self._jobs.put(None)
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout=5)
        if self.node_id in m.network and m.network[self.node_id] is self.node:
            del m.network[self.node_id]
        log.info("master device: node 0x%02X left the bus", self.node_id)

    def __enter__(self) -> MasterDevice:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ================================================================ public state
    @property
    def nmt_state(self) -> NmtState:
        return self._nmt.state

    @property
    def state(self) -> ProcedureState:
        """0x3000 sub3 as the lift controller reads it."""
        with self._lock:
            busy = self._running or self._foreign_step is not None
            stored = self._state
        if busy:
            prompts = self._prompts
            return ProcedureState.WAITING if prompts is not None and prompts.pending else ProcedureState.BUSY
        return stored

    @property
    def step(self) -> ProcedureStep:
        return self._step

    @property
    def progress(self) -> int:
        return self._progress

    @property
    def error(self) -> CommandFailure | None:
        return self._error

    @property
    def measuring(self) -> bool:
        return self._measuring

    @property
    def abort_requested(self) -> bool:
        """ABORT (or an NMT reset, or stop) was asked for since the running command started."""
        return self._abort.is_set()

    @property
    def prompt_timeout_s(self) -> float | None:
        """0x3001 sub7 in seconds; None = wait forever."""
        with self._lock:
            t = int(self._param(MasterObject.PROMPT, PromptSub.TIMEOUT))
        return float(t) if t else None

    @property
    def last_result_set(self) -> ResultSet:
        """The set the result objects hold now (sent in the TPDOs when ``synced``)."""
        return self._set

    def result_set(self, counter: int) -> ResultSet | None:
        """The most recent latched set with this counter (the last 256 are kept)."""
        with self._lock:
            for s in reversed(self._sets):
                if s.counter == counter:
                    return s
        return None

    def attach_prompts(self, source: PromptSource | None) -> None:
        """Serve 0x3001 from ``source`` (the lift-controller operator), or from nothing (None)."""
        self._prompts = source

    def fail_command(self, exc: MasterError, *, when_idle: bool = False) -> bool:
        """End the running command with ``exc``'s error code (the bus or the lift controller lost).

        The step stops at its next abort point (a prompt, a progress message, between wheels when
        storing calibrations: a calibration is stored whole or not at all); the "measuring" bit goes.
        ``when_idle``: with no command running, enter the error state anyway (the PLC must RESET and
        so learns of it). True when a command was running.
        """
        err = CommandFailure.from_exception(exc)
        with self._lock:
            self._measuring = False
            running = self._running
            if running:
                self._forced_error = err
                self._abort.set()
                self._progress_text = f"ending: {err.text}"
            elif when_idle:
                self._state = ProcedureState.ERROR
                self._error = err
                self._progress_text = "error"
        if running:
            self._wake_prompts()
            self.master.abort(str(exc))
        return running

    def wait(self, timeout_s: float | None = None) -> ProcedureState:
        """Block until no command runs; the state then (``TimeoutError`` after ``timeout_s``)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._idle:
            while self._running:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise TimeoutError(f"the command still runs after {timeout_s:g} s")
                self._idle.wait(timeout=0.5 if left is None else min(left, 0.5))
        return self.state

    def command(self, command: int, wheel: int | str | None = None) -> None:
        """Give a command as the lift controller would (0x3000 sub2 then sub1); ``CommandRefused`` if refused."""
        if wheel is not None:
            sel = MASTER_WHEEL_SUB.get(wheel, -1) if isinstance(wheel, str) else wheel
            if isinstance(sel, bool) or not isinstance(sel, int) or not 0 <= sel <= len(WHEELS):
                raise CommandRefused(f"wheel must be 0 (all), 1..4 or one of {', '.join(WHEELS)}, got {wheel!r}",
                                     SdoAbortCode.VALUE_RANGE)
            self._wheel_selector = sel
        self._do_command(command)

    # ================================================================ parameters
    def _param(self, index: int, sub: int) -> int | float | str:
        value = self._params.get((index, sub))
        if value is not None:
            return value
        var = self.node.find(index, sub)
        if var.value is not None:
            return var.value
        assert var.default is not None, f"0x{index:04X}:{sub} has no default in the EDS"
        return var.default

    def _reset_communication_params(self) -> None:
        for key in [k for k in self._params if k[0] < 0x2000]:
            del self._params[key]
        self._sync_counts = [0] * len(_TPDOS)

    def _tpdo_struct(self, n: int) -> tuple[struct.Struct, tuple[tuple[int, int], ...]]:
        mapping = tpdo_mapping(self.od, n + 1)
        codes, keys = [], []
        for index, sub, _bits in mapping:
            obj = self.od[index]
            var = obj if isinstance(obj, objectdictionary.ODVariable) else obj[sub]
            assert var.data_type is not None  # every mapped object has a type in the EDS
            codes.append(_STRUCT_CODE[var.data_type])
            keys.append((index, sub))
        return struct.Struct("<" + "".join(codes)), tuple(keys)

    # ================================================================ NMT and heartbeat
    def _boot(self, reset_application: bool) -> None:
        """Boot-up message, PRE-OPERATIONAL, heartbeat; then OPERATIONAL with ``auto_start``."""
        frames: list[tuple[int, bytes]] = [(FunctionCode.HEARTBEAT + self.node_id, b"\x00")]
        with self._lock:
            self._heartbeat.stop()
            self._reset_communication_params()
            if reset_application:  # NMT reset node: the application's power-on state (CiA 301)
                self._measuring = False
                self._params.pop((MasterObject.PROMPT, PromptSub.TIMEOUT), None)
                self._wheel_selector = 0
                self._encoded = None  # results: not available until the next live reading
                self._steering = encode_steering(None)  # and the caster sweep's until the next sweep
                self._sets.clear()
                self._set = ResultSet(0, MappingProxyType({**self._empty, (MasterObject.RESULT_COUNTER, 0): 0}),
                                      None, time.time(), False)
                self._last_sync_mono = None
                self._emcy.clear()
                self._lost.clear()
                self._seen_alive.clear()
                self._step = ProcedureStep.NONE if not self._running else self._step
                if not self._running:
                    self._state = ProcedureState.IDLE
                    self._error = None
                    self._progress = 0
                    self._progress_text = "idle"
            self._nmt.set_state(NmtState.BOOT_UP)
        self._send(frames)
        with self._lock:
            self._set_nmt(NmtState.PRE_OPERATIONAL)
            self._start_heartbeat()
            if self.auto_start:
                self._set_nmt(NmtState.OPERATIONAL)

    def _set_nmt(self, state: NmtState) -> None:
        self._nmt.set_state(state)

    def _nmt_changed(self, old: NmtState, new: NmtState) -> None:
        """The NMT state changed (under the lock): canopen's view, heartbeat, TPDO counters, SDO transfers, SYNC."""
        self.node.nmt._state = int(new)  # keep canopen's view (node.nmt.state) in step, as the sensor node does
        if new == NmtState.OPERATIONAL:
            self._sync_counts = [0] * len(_TPDOS)  # every n-th SYNC counted from entering OPERATIONAL
        self._heartbeat.update(int(new))
        if new not in SDO_STATES:
            self.node.sdo.reset()  # a transfer open when the device stopped or reset is gone
        if (new == NmtState.STOPPED) != (old == NmtState.STOPPED):
            # CiA 301: in STOPPED only NMT and heartbeat; the master's SYNC is this device's SYNC object
            self.master.produce_sync(new != NmtState.STOPPED)

    def _start_heartbeat(self) -> None:
        period_ms = int(self._param(StdObject.PRODUCER_HEARTBEAT, 0)) if self._started else 0
        self._heartbeat.start(self.master.network, self.node_id, period_ms, int(self._nmt.state))

    def _reset_node(self) -> None:
        log.info("master device: NMT reset node")
        if self._running:
            self._abort.set()
            self._wake_prompts()
            self.master.abort("aborted by an NMT reset of the master device")
        self._boot(reset_application=True)

    def _reset_communication(self) -> None:
        log.info("master device: NMT reset communication")
        self._boot(reset_application=False)

    # ================================================================ SDO
    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        try:
            if not self._nmt.sdo_allowed or not self._started:
                return
            self.node.sdo.on_request(can_id, data, timestamp)  # never raises: every failure is an abort
        except Exception:
            log.exception("master device: SDO request %s failed", bytes(data).hex())

    def _read(self, index: int, sub: int) -> int | float | str | None:
        """The application's value of an object (None: the stored parameter or EDS default)."""
        if index in _STEERING_OBJECTS:  # the last sweep's, at once (TPDO4 carries them from the next set on)
            steering = self._steering
            if index == MasterObject.STEERING_VALIDITY:
                return steering[(index, 0)]
            return steering[(index, sub)] if sub else None
        if index in _RESULT_OBJECTS:
            s = self._set
            if index == MasterObject.RESULT_COUNTER:
                return s.counter
            if index == MasterObject.VALIDITY:
                return s.raw[(index, 0)]
            return s.raw[(index, sub)] if sub else None
        if index == MasterObject.PROCEDURE:
            return self._read_procedure(sub)
        if index == MasterObject.SWEEP and sub and sub != SweepSub.SWEEP_ANGLE:
            return self._read_sweep(sub)
        if index == MasterObject.PROMPT:
            if sub in (PromptSub.TIMEOUT, 0):
                return None
            prompts = self._prompts
            if prompts is None:
                return None  # EDS defaults: no prompt
            return prompts.prompt_value(sub)
        if index in (MasterObject.WHEEL_STATUS, MasterObject.WHEEL_NMT_STATE, MasterObject.WHEEL_LOST_FRAMES,
                     MasterObject.WHEEL_MALFORMED) and sub:
            return self._read_wheel(index, WHEELS[sub - 1])
        if index == MasterObject.BUS_STATISTICS and sub:
            return self._read_bus(sub)
        if index == MasterObject.SERVICE and sub:
            return self._read_service(sub)
        if index == StdObject.NMT_STARTUP:
            return self.master.config.nmt_startup
        if index == StdObject.ERROR_REGISTER:
            return self._error_register()
        if index == StdObject.ERROR_FIELD:
            with self._lock:
                return self._emcy.read_error_field(sub)
        cfg = self.master.config
        if index == StdObject.COB_ID_SYNC:
            return COB_SYNC | (_SYNC_PRODUCER if cfg.sync_hz else 0)
        if index == StdObject.COMM_CYCLE_PERIOD:
            return int(round(1e6 / cfg.sync_hz)) if cfg.sync_hz else 0
        if index == StdObject.CONSUMER_HEARTBEAT and sub > len(WHEELS):  # sub5: the lift controller
            return cfg.plc_node_id << 16 | cfg.plc_heartbeat_ms if cfg.plc_heartbeat_ms else 0
        if index == StdObject.CONSUMER_HEARTBEAT and sub:
            nid = cfg.node_ids[WHEELS[sub - 1]]
            return nid << 16 | min(int(round(cfg.lost_after_s * 1000)), 0xFFFF)
        return None

    def _write(self, index: int, sub: int, value: int | float) -> None:
        """Apply an SDO write (type and EDS limits checked); ``CommandRefused`` refuses it."""
        if index == MasterObject.PROCEDURE:
            if sub == ProcedureSub.COMMAND:
                self._do_command(int(value))
            elif sub == ProcedureSub.WHEEL:
                self._wheel_selector = int(value)
            return
        if index == MasterObject.SWEEP and sub == SweepSub.SWEEP_ANGLE:
            with self._lock:
                self._params[(index, sub)] = int(value)  # the EDS limits (5..25) were checked
            return
        if index == MasterObject.PROMPT:
            if sub == PromptSub.ACKNOWLEDGE:
                prompts = self._prompts
                if prompts is None:
                    raise CommandRefused("no technician prompt is served here (no lift-controller operator)",
                                         SdoAbortCode.DEVICE_STATE)
                prompts.acknowledge(int(value))
            elif sub == PromptSub.TIMEOUT:
                with self._lock:
                    self._params[(index, sub)] = int(value)
            return
        if index == StdObject.ERROR_FIELD:
            with self._lock:
                self._emcy.write_error_field(sub, value)  # only 0 (clears the history), else 0x06090030
            return
        if index == StdObject.COB_ID_SYNC:
            check_sync_cob_id(int(value), self._cob_ids_in_use(exclude=index), producer=True)
        if index in (StdObject.COB_ID_SYNC, StdObject.COMM_CYCLE_PERIOD, StdObject.CONSUMER_HEARTBEAT,
                     StdObject.NMT_STARTUP):
            if value != self._read(index, sub):
                raise CommandRefused(f"0x{index:04X} follows the master's configuration (MasterConfig)",
                                     SdoAbortCode.LOCAL_CONTROL)
            return
        if index == StdObject.PRODUCER_HEARTBEAT:
            with self._lock:
                self._params[(index, 0)] = int(value)
                self._start_heartbeat()
            return
        if StdObject.TPDO1_COMM <= index <= StdObject.TPDO4_COMM:
            n = index - StdObject.TPDO1_COMM
            with self._lock:
                if sub == 1:
                    value = int(value)
                    check_tpdo_cob_id(value, int(self._param(index, 1)), self._cob_ids_in_use(exclude=index))
                if sub == 2:
                    self._sync_counts[n] = 0
                self._params[(index, sub)] = value
            return
        raise CommandRefused(f"0x{index:04X} sub{sub} cannot be written", SdoAbortCode.READ_ONLY)

    def _cob_ids_in_use(self, exclude: int) -> dict[int, str]:
        """The CAN-IDs the device's configurable objects use now, but ``exclude``'s (id → what)."""
        used = {FunctionCode.EMCY + self.node_id: "EMCY COB-ID (0x1014)"}
        if exclude != StdObject.COB_ID_SYNC:
            used[COB_SYNC] = "SYNC COB-ID (0x1005)"
        for n in _TPDOS:
            comm = StdObject.TPDO1_COMM + n
            cob = int(self._param(comm, 1))
            if comm != exclude and not cob & _COB_INVALID:
                used[cob & 0x7FF] = f"TPDO COB-ID (0x{comm:04X})"
        return used

    # ================================================================ procedure control
    def _read_sweep(self, sub: int) -> int | float:
        """0x3027: the caster sweep as it runs (``toecan.master.caster.SweepState``)."""
        st = self.master.procedure.sweep_state
        if sub == SweepSub.PHASE:
            return int(st.phase)
        if sub == SweepSub.TARGET:
            return float(st.target_deg)
        if sub in (SweepSub.STEER_FL, SweepSub.STEER_FR):
            return float(st.steer_deg["FL" if sub == SweepSub.STEER_FL else "FR"])
        if sub == SweepSub.AT_TARGET:
            return int(st.at_target)
        if sub == SweepSub.METHOD:
            return METHOD_CODES[self.caster_plan().method]
        return int(st.counter)

    def caster_plan(self) -> CasterPlan:
        """The plan a CASTER command runs: the master's, with the sweep angle of 0x3027 sub6."""
        plan = self.master.config.caster
        angle = int(self._param(MasterObject.SWEEP, SweepSub.SWEEP_ANGLE))
        return plan if angle == plan.sweep_deg else dataclasses.replace(plan, sweep_deg=float(angle))

    def _read_procedure(self, sub: int) -> int | str | None:
        err = self._error
        if sub == ProcedureSub.COMMAND:
            return int(self._command)
        if sub == ProcedureSub.WHEEL:
            return self._wheel_selector
        if sub == ProcedureSub.STATE:
            return int(self.state)
        if sub == ProcedureSub.STEP:
            return int(self._step)
        if sub == ProcedureSub.PROGRESS:
            return self._progress
        if sub == ProcedureSub.ERROR_CODE:
            return int(err.code) if err else 0
        if sub == ProcedureSub.ERROR_WHEEL:
            return MASTER_WHEEL_SUB.get(err.wheel, 0) if err and err.wheel else 0
        if sub == ProcedureSub.ERROR_DETAIL:
            return err.detail if err else 0
        if sub == ProcedureSub.ERROR_TEXT:
            return (err.text if err else "no error") or "error"
        if sub == ProcedureSub.PROGRESS_TEXT:
            return self._progress_text or "-"
        return None

    def _do_command(self, value: int) -> None:
        try:
            cmd = ProcedureCommand(value)
        except ValueError:
            raise CommandRefused(f"unknown command 0x{value:02X}", SdoAbortCode.VALUE_RANGE) from None
        wake = False
        if cmd is ProcedureCommand.RETRY:  # the answer to a redo offer: the prompt source decides (0x08000022 else)
            prompts = self._prompts
            if not self._running or prompts is None or not hasattr(prompts, "retry"):
                raise CommandRefused("RETRY: no command is waiting for a redo", SdoAbortCode.DEVICE_STATE)
            prompts.retry()
            return
        with self._lock:
            busy = self._running or self._foreign_step is not None
            if cmd is ProcedureCommand.NONE:
                return
            if cmd is ProcedureCommand.ABORT:
                if not self._running:
                    raise CommandRefused("ABORT: no command is running", SdoAbortCode.DEVICE_STATE)
                self._abort.set()
                self._command = cmd
                self._progress_text = "aborting"
                wake = True
            elif cmd is ProcedureCommand.RESET:
                if busy:
                    raise CommandRefused("RESET while a command runs: ABORT it first", SdoAbortCode.DEVICE_STATE)
                self._command = cmd
                self._state = ProcedureState.IDLE
                self._error = None
                self._progress = 0
                self._progress_text = "idle"
            else:
                if busy:
                    raise CommandRefused(f"{cmd.name}: a step is running", SdoAbortCode.DEVICE_STATE)
                if self._state is ProcedureState.ERROR:
                    raise CommandRefused(f"{cmd.name}: the last command failed; RESET (0x11) first",
                                         SdoAbortCode.DEVICE_STATE)
                if not self._started:
                    raise CommandRefused("the device is not started", SdoAbortCode.DEVICE_STATE)
                sel = self._wheel_selector
                wheels = None if sel == 0 or cmd in (ProcedureCommand.MEASURE, ProcedureCommand.FULL,
                                                     ProcedureCommand.FULL_WITH_CALIBRATION,
                                                     ProcedureCommand.CASTER) else (WHEELS[sel - 1],)
                self._abort.clear()
                self._forced_error = None
                self._command = cmd
                self._running = True
                self._state = ProcedureState.BUSY
                self._error = None
                self._progress = 0
                self._progress_text = f"{cmd.name.lower().replace('_', ' ')} accepted"
                self._jobs.put((cmd, wheels))
        if wake:
            self._wake_prompts()
            self.master.abort("aborted by the lift controller (0x3000 sub1 = 0x10)")

    def _wake_prompts(self) -> None:
        prompts = self._prompts
        if prompts is not None:
            try:
                prompts.abort()
            except Exception:
                log.exception("master device: waking the prompt source failed")

    def _plan(self, cmd: ProcedureCommand, wheels: tuple[str, ...] | None) -> list[tuple[str, Callable[[], Any]]]:
        m = self.master
        single = {
            ProcedureCommand.CALIBRATE: ("calibrate", lambda: m.calibrate(wheels)),
            ProcedureCommand.ZERO: ("zero", lambda: m.zero(wheels)),
            ProcedureCommand.MOUNT: ("mount", lambda: m.mount(wheels)),
            ProcedureCommand.RUNOUT: ("runout", lambda: m.runout(wheels)),
            ProcedureCommand.MEASURE: ("measure", lambda: m.measure()),
            ProcedureCommand.INTRINSIC: ("intrinsic", lambda: m.intrinsic_calibrate(wheels)),
            ProcedureCommand.CASTER: ("caster", lambda: m.caster(self.caster_plan())),
        }
        if cmd in single:
            return [single[cmd]]
        todo = WHEELS if cmd is ProcedureCommand.FULL_WITH_CALIBRATION else m.needs_calibration()
        plan: list[tuple[str, Callable[[], Any]]] = []
        if todo:
            plan.append(("calibrate", lambda: m.calibrate(todo)))
        plan += [("zero", lambda: m.zero()), ("mount", lambda: m.mount()), ("runout", lambda: m.runout()),
                 ("measure", lambda: m.measure())]
        return plan

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            cmd, wheels = job
            error: CommandFailure | None = None
            try:
                plan = self._plan(cmd, wheels)
                for i, (_name, fn) in enumerate(plan):
                    if self._abort.is_set():
                        raise ProcedureAborted("aborted by the lift controller (0x3000 sub1 = 0x10)")
                    with self._lock:
                        self._plan_pos = (i, len(plan))
                        self._progress = max(self._progress, int(100 * i / len(plan)))
                    fn()
                if self._abort.is_set():
                    raise ProcedureAborted("aborted by the lift controller (0x3000 sub1 = 0x10) at the end of the step")
            except BaseException as exc:  # every failure becomes the device's error state
                error = self._forced_error or CommandFailure.from_exception(exc)
                if error.code is MasterErrorCode.INTERNAL:
                    log.exception("master device: %s failed", cmd.name)
                else:
                    log.info("master device: %s failed: %s", cmd.name, exc)
            with self._idle:
                self._running = False
                if error is None and self._forced_error is not None:
                    error = self._forced_error  # the step returned before it saw the abort
                if error is None:
                    self._state = ProcedureState.DONE
                    self._progress = 100
                    self._progress_text = f"{cmd.name.lower().replace('_', ' ')} done"
                else:
                    self._state = ProcedureState.ERROR
                    self._error = error
                    self._progress_text = "error"
                self._idle.notify_all()

    # ================================================================ master events
    def _on_event(self, ev: MasterEvent) -> None:
        """Steps, prompts and progress (on the thread that runs the step)."""
        step = ev.data.get("step")
        if ev.kind is EventKind.BUS_LOST:
            self._on_bus_lost(ev)
            return
        if ev.kind is EventKind.BUS_RESTORED:
            with self._lock:
                self._bus_down = False
                if self._started:
                    self._start_heartbeat()  # its periodic task went with the old bus
            return
        with self._lock:
            if ev.kind is EventKind.STEP_STARTED and step in _STEP_CODES:
                self._step = _STEP_CODES[step]
                self._prompts_in_step = 0
                if step == "caster":  # the last sweep's results are not this vehicle's any more
                    self._steering = encode_steering(None)
                if step not in ("measure", "caster"):  # the caster sweep keeps the readings live
                    self._measuring = False
                if not self._running:
                    self._foreign_step = step
                self._progress_text = ev.message
            elif ev.kind in (EventKind.STEP_DONE, EventKind.STEP_FAILED):
                if ev.kind is EventKind.STEP_DONE and step == "measure":
                    self._measuring = True
                last = self.master.procedure.last_caster
                if ev.kind is EventKind.STEP_DONE and step == "caster" and last is not None:
                    # in the objects (0x3020-0x3026) before the command reads "done"; TPDO4 carries them from the
                    # next set on. A set is latched here only where no TPDO sends the sets (each set on the bus
                    # has the next counter: a lift controller counts them)
                    self._steering = encode_steering(last.steering)
                    if not self._transmitting():
                        self._latch(synced=False)
                if not self._running:
                    self._foreign_step = None
                self._progress_text = ev.message
            elif ev.kind is EventKind.PROMPT:
                self._prompts_in_step += 1
                self._update_progress()
            elif ev.kind is EventKind.PROGRESS:
                self._progress_text = ev.message
                self._update_progress()

    def _on_bus_lost(self, ev: MasterEvent) -> None:
        """The bus is gone: results not available at once (never a stale valid value), the command ended
        with 0x0203; idle, the error state too, so the PLC learns of it once the bus is back."""
        with self._lock:
            self._bus_down = True
            self._encoded = None
            self._measuring = False
            self._latch(synced=False)
        self.fail_command(BusLostError(ev.message), when_idle=True)

    def _update_progress(self) -> None:
        if not self._running:
            return
        i, n = self._plan_pos
        expected = {
            ProcedureStep.CALIBRATE: 1 + len(self.master.config.calibration.turns_deg),
            ProcedureStep.ZERO: 1, ProcedureStep.MOUNT: 1, ProcedureStep.RUNOUT: 1,
            ProcedureStep.INTRINSIC: 1 + len(IntrinsicPlan().steps()),
            ProcedureStep.CASTER: 6,  # brake, heads, left, right, centre, heads
        }.get(self._step, 0)
        frac = min(self._prompts_in_step / (expected + 1), 0.95)
        self._progress = max(self._progress, min(99, int(100 * (i + frac) / n)))

    # ================================================================ results
    def _transmitting(self) -> bool:
        if not self._nmt.pdo_allowed:
            return False
        if all(int(self._param(StdObject.TPDO1_COMM + n, 1)) & _COB_INVALID for n in _TPDOS):
            return False
        if self._last_sync_mono is None:
            return False
        longest = max(int(self._param(StdObject.TPDO1_COMM + n, 2)) for n in _TPDOS)
        period = 1.0 / self.master.config.sync_hz if self.master.config.sync_hz else 0.01
        return time.monotonic() - self._last_sync_mono <= max(3 * longest * period, 0.3)

    def _latch(self, synced: bool) -> ResultSet:
        raw, reading = self._encoded if self._encoded is not None else (self._empty, None)
        counter = (self._set.counter + 1) & 0xFF
        values = {**raw, **self._steering}
        if self._measuring:  # the master's state now, not when the reading was encoded
            values[(MasterObject.VALIDITY, 0)] |= ValidityFlag.MEASURING
        values[(MasterObject.RESULT_COUNTER, 0)] = counter
        s = ResultSet(counter, MappingProxyType(values), reading, time.time(), synced)
        self._set = s
        self._sets.append(s)
        self._last_latch_mono = time.monotonic()
        return s

    def _on_reading(self, reading: LiveReading) -> None:
        """A live reading (readings thread): encode it; latch it when no TPDO carries the sets."""
        try:
            raw = encode_results(reading.result)
            with self._lock:
                if self._bus_down:
                    return  # the bus is gone: the results stay "not available"
                self._encoded = (raw, reading)
                if not self._transmitting():
                    self._latch(synced=False)
            self._watch_wheels(reading)
        except Exception:
            log.exception("master device: reading not taken over")

    def _on_epoch(self, epoch: int, t_s: float) -> None:
        """A SYNC epoch began: observed, on the Notifier thread after the frame; marked, before it is sent."""
        relay = self._marked
        if relay is not None:
            relay.put(True)  # the SYNC thread must not wait for us
        else:
            self._on_sync()

    def _relay_marked(self) -> None:
        relay = self._marked
        while relay is not None and relay.get() is not None:
            self._on_sync()

    def _on_sync(self) -> None:
        """A SYNC (Notifier thread, or the marked-SYNC thread): the due TPDOs, from one latched set."""
        try:
            frames: list[tuple[int, bytes]] = []
            with self._lock:
                self._last_sync_mono = time.monotonic()
                if not self._nmt.pdo_allowed or not self._started:
                    return
                due = []
                for n in _TPDOS:
                    cob = int(self._param(StdObject.TPDO1_COMM + n, 1))
                    if cob & _COB_INVALID:
                        continue
                    self._sync_counts[n], now = count_sync(self._sync_counts[n],
                                                           int(self._param(StdObject.TPDO1_COMM + n, 2)))
                    if now:
                        due.append((n, cob & 0x7FF))
                if not due:
                    return
                s = self._latch(synced=True)
                for n, cob in due:
                    packer, keys = self._tpdo_structs[n]
                    frames.append((cob, packer.pack(*(s.raw[k] for k in keys))))
            self._send(frames)
        except Exception:
            log.exception("master device: SYNC handling failed")

    # ================================================================ status objects
    def _wheel_flags(self, wheel: str) -> int:
        m = self.master
        info = m.node(wheel)
        flags = 0
        if info.alive:
            flags |= WheelStatusFlag.ALIVE
        if info.configured:
            flags |= WheelStatusFlag.CONFIGURED
        if wheel not in m.needs_calibration():
            flags |= WheelStatusFlag.CALIBRATED
        proc = m.procedure
        if wheel in proc.zeroed:
            flags |= WheelStatusFlag.ZEROED
        if wheel in proc.mounted:
            flags |= WheelStatusFlag.MOUNTED
        reading = m.reading()
        if reading is not None:
            lw = reading.wheels[wheel]
            if lw.runout_compensated:
                flags |= WheelStatusFlag.RUNOUT_COMPENSATED
            if lw.settled:
                flags |= WheelStatusFlag.SETTLED
            if lw.valid:
                flags |= WheelStatusFlag.VALID
        return int(flags)

    def _read_wheel(self, index: int, wheel: str) -> int:
        if index == MasterObject.WHEEL_STATUS:
            return self._wheel_flags(wheel)
        if index == MasterObject.WHEEL_NMT_STATE:
            state = self.master.node(wheel).nmt_state
            return 0xFF if state is None else int(state) & 0xFF
        counters = self.master.stats().ingest.wheels[wheel]
        value = counters.lost_frames if index == MasterObject.WHEEL_LOST_FRAMES else counters.malformed
        return min(int(value), _U32_MAX)

    def _read_service(self, sub: int) -> int:
        m = self.master
        if sub == ServiceSub.BUS_STATE:
            return 0 if m.bus_ok else 1
        if sub == ServiceSub.RECONNECTIONS:
            return min(m.reconnections, _U32_MAX)
        if sub == ServiceSub.PLC_STATE:
            watch = self.plc_heartbeat
            return int(watch.state) if watch is not None else 0
        want = NmtState.PRE_OPERATIONAL if sub == ServiceSub.NMT_REQUEST_PRE_OPERATIONAL else NmtState.OPERATIONAL
        mask = 0
        for wheel, wsub in MASTER_WHEEL_SUB.items():
            if m.node(wheel).nmt_request == want:
                mask |= 1 << (wsub - 1)
        return mask

    def _read_bus(self, sub: int) -> int:
        if sub >= BusStatisticsSub.INVALID_FL:
            return min(self._read_refused(BusStatisticsSub(sub)), _U32_MAX)
        st = self.master.stats().ingest
        value = {
            BusStatisticsSub.FRAMES: st.frames,
            BusStatisticsSub.SYNCS: st.syncs,
            BusStatisticsSub.SAMPLE_SETS: st.sets,
            BusStatisticsSub.INCOMPLETE_SETS: st.incomplete_sets,
            BusStatisticsSub.MALFORMED: st.malformed,
            BusStatisticsSub.UNKNOWN: st.unknown,
            BusStatisticsSub.LOST: st.lost_frames,
            BusStatisticsSub.LISTENER_ERRORS: st.errors,
        }[BusStatisticsSub(sub)]
        return min(int(value), _U32_MAX)

    def _read_refused(self, sub: BusStatisticsSub) -> int:
        """Bad input the master refused: per wheel (every reason) or per reason (every wheel).

        Samples as counted by the readings (``WheelLive.rejected``, as of the
        latest live reading: one is published at once after a bad sample);
        conflicting frames as counted by the ingest (frames, not samples).
        """
        if sub == BusStatisticsSub.CONFLICTS:
            return sum(c.conflicts for c in self.master.stats().ingest.wheels.values())
        reading = self.master.reading()
        if reading is None:
            return 0
        wheel = _INVALID_SUB_WHEEL.get(sub)
        if wheel is not None:
            return sum(reading.wheels[wheel].rejected.values())
        kinds = _REFUSED_KINDS[sub]
        return sum(n for lw in reading.wheels.values() for kind, n in lw.rejected.items() if kind in kinds)

    # ================================================================ errors and EMCY
    def _error_register(self) -> int:
        reg = 0
        if self._lost:
            reg |= ErrorRegister.GENERIC | ErrorRegister.COMMUNICATION
        if self._state is ProcedureState.ERROR and not self._running:
            reg |= ErrorRegister.GENERIC | ErrorRegister.MANUFACTURER
        return int(reg)

    def _watch_wheels(self, reading: LiveReading) -> None:
        """EMCY 0x8130 when a wheel that was alive is lost, EMCY 0x0000 when every lost wheel is back."""
        frames: list[tuple[int, bytes]] = []
        with self._lock:
            for wheel in WHEELS:
                alive = reading.wheels[wheel].alive
                if alive:
                    self._seen_alive.add(wheel)
                    if wheel in self._lost:
                        self._lost.discard(wheel)
                        if not self._lost:
                            frames.append(self._emcy_frame(EmcyCode.NO_ERROR, 0))
                elif wheel in self._seen_alive and wheel not in self._lost:
                    self._lost.add(wheel)
                    nid = self.master.config.node_ids[wheel]
                    self._emcy.record(EmcyCode.HEARTBEAT, nid)
                    frames.append(self._emcy_frame(EmcyCode.HEARTBEAT, nid))
            if not self._nmt.emcy_allowed:
                frames = []
        self._send(frames)

    def _emcy_frame(self, code: int, info: int) -> tuple[int, bytes]:
        return self._emcy.frame(code, self._error_register(), info)

    def _send(self, frames: list[tuple[int, bytes]]) -> None:
        for cob, data in frames:
            try:
                self.master.network.send_message(cob, data)
            except Exception as exc:
                if not self.master.bus_ok:
                    return  # the bus is gone (reported once by the master); nothing to send until it is back
                self.master.bus_failed(exc)
                if self.master.bus_ok:
                    log.exception("master device: sending 0x%03X failed", cob)
                return
