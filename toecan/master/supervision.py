"""Node supervision: boot-up → configure → start, heartbeat consumer, NMT, SDO per node.

Threads:
- the Notifier thread delivers heartbeats (``on_heartbeat``, via the ingest)
  and every other frame (``BusClock.on_message``, a listener of its own), and
  only records them and enqueues work;
- the *manager* thread (``toecan-master-nodes``) does everything that talks
  SDO: on a boot-up it checks the next heartbeat (a real reboot is followed
  by PRE-OPERATIONAL; a bogus boot-up frame, e.g. from ``cansend``, by the
  node's unchanged OPERATIONAL state), then configures the node — producer
  heartbeat 0x1017, TPDO1/TPDO2 valid and synchronous on every SYNC, the
  capture settings 0x2100 sub4/sub5 — reads its stored calibration 0x2200
  and starts it (NMT start);
- the *supervisor* thread (``toecan-master-heartbeat``) ticks every tenth
  of a heartbeat period and marks a node lost the moment its heartbeat has
  been missing for ``lost_after_periods`` periods of *bus time*.

Bus time (``BusClock``) is the newest frame timestamp the receive path has
processed, not the wall clock: when the Notifier thread lags (a loaded PC,
User-Mode Linux), frames are handled late but carry the time they were
received by the interface, so a lagging receive path never makes a live
wheel look silent. A wheel is lost when bus time is ``lost_after_s`` past
its last heartbeat's timestamp, i.e. as soon as the receive path has seen a
frame that much younger (at 25 Hz SYNC that is within 40 ms). When no frame
at all arrives (a dead bus, or a dead receive path) bus time stops; after
``SILENCE_MARGIN_S`` (1 s) of silence it runs on with the wall clock, so a
dead bus still loses every wheel, ``lost_after_s`` + 1 s after its last
heartbeat at the latest. When this process itself stalled (the supervisor's
pass comes more than half of ``lost_after_s`` after the one before: a
loaded PC or User-Mode Linux descheduled it), senders in the same process
(simulated sensors on a virtual bus) were frozen too and may not have sent
their heartbeat yet when another frame moves bus time on: the supervisor
then waits ``lost_after_s`` of wall time before it judges again, so a node
that really stopped is lost at most that much later. Frame timestamps are
only ever compared with each other (interfaces differ in their clocks'
epochs); the wall clock only measures elapsed time (``time.monotonic``).

SDO transfers to one node are serialised by that node's lock (canopen's SDO
client is not safe for concurrent use); different nodes proceed in
parallel. Aborts become ``SdoError`` with the CiA 301 text; timeouts are
retried ``sdo_attempts`` times. No SDO is ever made on the Notifier thread.

An SDO answer is data like any frame: a value outside the LowLimit/HighLimit
of its object in the sensor's EDS, or a REAL32 that is not a finite number,
is refused with an ``SdoError`` that names it (never used). A stored
calibration (0x2200) that fails so, or whose valid flag is neither 0 nor 1,
counts as no calibration: the wheel stays "not calibrated", invalid.
"""

from __future__ import annotations

import logging
import math
import queue
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can
import canopen
import numpy as np
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from toecan.calibration import SensorFrame, sensor_frame
from toecan.estimators.fullres import FullResWindow
from toecan.geometry import angle_between_deg
from toecan.protocol import (
    FULLRES_DEG_PER_LSB,
    FULLRES_G_PER_LSB,
    STATIONARITY_DEG_PER_LSB,
    FullResCommand,
    FullResState,
    FullResSub,
    SdoAbortCode,
    CalibrationSub,
    CalResultSub,
    FunctionCode,
    NmtCommand,
    NmtState,
    SensorObject,
    StdObject,
    sdo_abort_text,
    sensor_od,
)

from .config import MasterConfig
from .errors import BusLostError, NmtNotGrantedError, NodeLostError, NodeNotFoundError, SdoError

__all__ = ["SILENCE_MARGIN_S", "BusClock", "StoredCalibration", "NodeLink", "NodeSupervisor"]

log = logging.getLogger("toecan.master.supervision")

_CONFIGURE_RETRIES = 5
_CONFIGURE_RETRY_S = 1.0
#: A node heard (heartbeat) but not configured, with no boot-up to come: adopted again at most this often (s).
ADOPT_RETRY_S = 2.0

#: Seconds without any frame after which bus time runs on with the wall clock (s).
SILENCE_MARGIN_S = 1.0


class BusClock:
    """Bus time: the newest frame timestamp the receive path has processed (s, the interface's clock).

    ``on_message`` (a python-can listener) and ``observe`` run on the
    Notifier thread; ``now`` on any thread. Bus time only moves forward:
    a frame stamped a little earlier than the newest one (two senders
    interleaved) leaves it where it is. After ``margin_s`` without a newer
    frame, ``now`` adds the wall-clock time elapsed beyond the margin (the
    fallback for a silent bus or a dead receive path).

    Clock steps: a frame more than ``margin_s`` older than bus time, or
    newer by more than the wall-clock time elapsed since the last frame plus
    ``margin_s``, is taken for a step of the interface's clock (an NTP step,
    a hardware clock with another epoch): bus time continues from where it
    was (an offset absorbs the step). Smaller steps are not told apart from
    a lagging receive path: backwards they delay a loss by at most the step,
    forwards they may lose and at once resume a wheel.

    ``mono`` (elapsed seconds, default ``time.monotonic``) and ``wall``
    (the start value and the stamp of frames without a timestamp, default
    ``time.time``) can be replaced for tests.
    """

    def __init__(
        self,
        margin_s: float = SILENCE_MARGIN_S,
        *,
        mono: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if not margin_s > 0:
            raise ValueError(f"margin_s must be > 0 s, got {margin_s!r}")
        self.margin_s = float(margin_s)
        self._mono = mono
        self._wall = wall
        self._offset = 0.0  # added to frame timestamps (clock steps)
        self._latest = (float(wall()), float(mono()))  # (bus time, monotonic time it was reached); one tuple: atomic
        self.frames = 0  # seen by the listener
        self.steps = 0  # clock steps absorbed

    def monotonic(self) -> float:
        """Elapsed seconds on the clock's monotonic source (the supervisor's stall detection)."""
        return float(self._mono())

    def observe(self, t_s: float | None) -> float:
        """Take one frame's timestamp into account; returns bus time after it (Notifier thread)."""
        mono = self._mono()
        if t_s is None or not math.isfinite(t_s) or t_s <= 0.0:  # an interface (or a test) that stamps nothing
            t_s = self._wall()
        t = t_s + self._offset
        bus_t, bus_mono = self._latest
        if t > bus_t:
            elapsed = mono - bus_mono
            if t - bus_t > elapsed + self.margin_s:
                self._step(bus_t + elapsed - t)
                t = bus_t + elapsed
            self._latest = (t, mono)
            return t
        if t < bus_t - self.margin_s:
            self._step(bus_t - t)
        return bus_t

    def _step(self, delta_s: float) -> None:
        self._offset += delta_s
        self.steps += 1
        log.log(logging.DEBUG if self.steps == 1 else logging.WARNING,
                "bus clock step of %+.3f s absorbed (frame timestamps now offset by %+.3f s)", -delta_s, self._offset)

    def on_message(self, msg: can.Message) -> None:
        """python-can listener: every frame moves bus time (never raises into the Notifier)."""
        try:
            self.frames += 1
            self.observe(msg.timestamp)
        except Exception:
            log.exception("bus clock: frame 0x%X ignored", getattr(msg, "arbitration_id", -1))

    def now(self) -> float:
        """Bus time now: the newest frame's, plus the wall-clock time beyond ``margin_s`` of silence."""
        bus_t, bus_mono = self._latest
        return bus_t + max(0.0, self._mono() - bus_mono - self.margin_s)

    def silent_s(self) -> float:
        """Wall-clock seconds since bus time last moved (no newer frame processed)."""
        return self._mono() - self._latest[1]


@dataclass(frozen=True)
class StoredCalibration:
    """A sensor's 0x2200: housing z-axis ``k`` and x-axis in G, 1σ uncertainty (deg), valid flag."""

    k: tuple[float, float, float]
    x_axis: tuple[float, float, float]
    sigma_deg: float
    valid: bool

    def frame(self) -> SensorFrame:
        """The housing frame from k (the stored x-axis is checked against it by the supervisor)."""
        return sensor_frame(self.k)


class NodeLink:
    """One wheel sensor as the master sees it: SDO client (with its lock), NMT, supervision state."""

    def __init__(self, wheel: str, node_id: int, network: canopen.Network, config: MasterConfig) -> None:
        self.wheel = wheel
        self.node_id = node_id
        self.config = config
        self.node: canopen.RemoteNode = canopen.RemoteNode(node_id, sensor_od(node_id))
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = config.sdo_timeout_s
        self.lock = threading.RLock()
        self.hb_cond = threading.Condition()
        # supervision state (written under hb_cond)
        self.last_hb_t: float | None = None  # bus time of the last heartbeat (BusClock), or of the configuration
        self.last_hb_mono: float | None = None  # when the receive path handled it (diagnostics)
        self.last_hb_state: int | None = None
        self.hb_count = 0
        self.boot_t: float | None = None  # bus time of the last boot-up frame
        self.boot_mono: float | None = None  # when the receive path handled it
        self.post_boot_state: int | None = None  # NMT state of the first heartbeat after it
        self.configured_mono: float | None = None
        self.configure_failures = 0
        self.alive = False
        self.configured = False
        self.boots = 0  # boot-ups acted upon (real reboots)
        self.bogus_boots = 0
        self.losses = 0
        self.calibration: StoredCalibration | None = None
        #: managed device (0x1F80 bit 0 = 0): the NMT state the master needs the NMT master to set, or None
        self.nmt_request: int | None = None
        self.adopt_mono = -math.inf  # when an adoption was last queued (heartbeat-driven retries)
        self.adopt_every = ADOPT_RETRY_S  # doubles after each failed adoption, up to 60 s
        self.no_full_res = False  # the sensor answered 0x2220 with "no such object"
        self.full_res_samples: tuple[int, int] | None = None  # (boots, 0x2220 sub2) last written

    def __repr__(self) -> str:
        return f"NodeLink({self.wheel}, id {self.node_id}, alive={self.alive}, configured={self.configured})"

    # -- SDO ---------------------------------------------------------------

    @property
    def lost(self) -> bool:
        """Was configured and alive, and its heartbeat stopped (not: never seen yet)."""
        return self.losses > 0 and not self.alive

    def _fail_if_gone(self) -> None:
        if self.lost:
            raise NodeLostError(f"node {self.node_id} is lost (no heartbeat)", wheel=self.wheel,
                                hint="check the sensor's power and cable")

    def read(self, index: int, subindex: int, fmt: str, *, check_alive: bool = True,
             check_limits: bool = True) -> int | float:
        """Read one value by SDO; ``fmt`` is a struct code (B H I b h i f).

        ``check_limits``: refuse a value outside its object's EDS limits or
        a non-finite float (``SdoError``); off only where the caller puts a
        wrong value right (the communication parameters it configures).
        """
        if check_alive:
            self._fail_if_gone()
        data = self._transfer(index, subindex, None)
        size = struct.calcsize("<" + fmt)
        if len(data) < size:
            raise SdoError(
                f"0x{index:04X} sub{subindex} returned {len(data)} bytes, {size} expected",
                wheel=self.wheel, index=index, subindex=subindex,
            )
        value: int | float = struct.unpack_from("<" + fmt, data)[0]
        if check_limits:
            problem = self.value_problem(index, subindex, value)
            if problem:
                raise SdoError(f"0x{index:04X} sub{subindex} of node {self.node_id} answered {value!r}: {problem}",
                               wheel=self.wheel, index=index, subindex=subindex,
                               hint="the sensor's answer breaks its EDS: check its firmware")
        return value

    def value_problem(self, index: int, subindex: int, value: int | float) -> str:
        """"" or why ``value`` cannot be an answer for that object (its EDS limits, a finite number)."""
        if isinstance(value, float) and not math.isfinite(value):
            return "not a finite number"
        try:
            obj = self.node.object_dictionary[index]
            var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[subindex]
        except KeyError:
            return ""
        lo, hi = var.min, var.max
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return f"outside the EDS limits {lo}..{hi}"
        return ""

    def write(self, index: int, subindex: int, fmt: str, value: int | float, *, check_alive: bool = True) -> None:
        if check_alive:
            self._fail_if_gone()
        try:
            data = struct.pack("<" + fmt, value)
        except struct.error as exc:
            raise SdoError(f"cannot encode {value!r} for 0x{index:04X} sub{subindex}: {exc}",
                           wheel=self.wheel, index=index, subindex=subindex) from None
        self._transfer(index, subindex, data)

    def read_full_res(self, samples: int) -> FullResWindow | None:
        """LATCH the sensor's mean of its last ``samples`` samples (0x2220) and read it: the Euler set
        and acceleration at 1e-5° / 1e-6 g, finer than the INTEGER16 PDOs. None when the sensor has no
        0x2220 (abort 0x06020000: a sensor of the contract before it, or a third party's; its PDOs are
        used then) or the window was short or held a flagged sample."""
        if self.no_full_res:
            return None
        try:
            if self.full_res_samples != (self.boots, samples):  # sub2 is not stored: a reboot resets it
                self.write(SensorObject.FULLRES, FullResSub.SAMPLES, "H", samples)
                self.full_res_samples = (self.boots, samples)
            self.write(SensorObject.FULLRES, FullResSub.COMMAND, "B", FullResCommand.LATCH)
            if int(self.read(SensorObject.FULLRES, FullResSub.STATE, "B")) != FullResState.LATCHED:
                return None  # (LATCHED: sub5, the samples averaged, is the sub2 asked for)
            e = [float(self.read(SensorObject.FULLRES, s, "i")) * FULLRES_DEG_PER_LSB
                 for s in (FullResSub.YAW, FullResSub.PITCH, FullResSub.ROLL)]
            a = [float(self.read(SensorObject.FULLRES, s, "i")) * FULLRES_G_PER_LSB
                 for s in (FullResSub.ACCEL_X, FullResSub.ACCEL_Y, FullResSub.ACCEL_Z)]
        except SdoError as exc:
            if exc.abort_code in (SdoAbortCode.NO_OBJECT, SdoAbortCode.NO_SUB_INDEX):
                if not self.no_full_res:
                    log.info("%s: node %d has no 0x2220: readings from its PDOs", self.wheel, self.node_id)
                self.no_full_res = True
                return None
            raise
        return FullResWindow(np.array(e), np.array(a), samples)

    def probe(self, timeout_s: float = 0.3) -> bool:
        """One quick SDO read of 0x1000: does the node answer at all?"""
        with self.lock:
            saved = self.node.sdo.RESPONSE_TIMEOUT
            self.node.sdo.RESPONSE_TIMEOUT = min(timeout_s, saved)
            try:
                self.node.sdo.upload(StdObject.DEVICE_TYPE, 0)
                return True
            except (SdoCommunicationError, SdoAbortedError):
                return False
            finally:
                self.node.sdo.RESPONSE_TIMEOUT = saved

    def _transfer(self, index: int, subindex: int, data: bytes | None) -> bytes:
        what = "writing" if data is not None else "reading"
        last: Exception | None = None
        with self.lock:
            for _ in range(self.config.sdo_attempts):
                try:
                    if data is None:
                        return self.node.sdo.upload(index, subindex)
                    self.node.sdo.download(index, subindex, data)
                    return b""
                except SdoAbortedError as exc:
                    code = int(exc.code)
                    raise SdoError(
                        f"{what} 0x{index:04X} sub{subindex} aborted by node {self.node_id}: "
                        f"0x{code:08X} {sdo_abort_text(code)}",
                        wheel=self.wheel, index=index, subindex=subindex, abort_code=code,
                    ) from None
                except (can.CanError, OSError) as exc:  # the send itself failed: the bus is gone
                    raise BusLostError(f"{what} 0x{index:04X} sub{subindex} of node {self.node_id}: the CAN bus "
                                       f"is gone ({exc})", wheel=self.wheel,
                                       hint="check the CAN adapter and cable; the master reconnects by itself") from None
                except SdoCommunicationError as exc:
                    last = exc
                    if self.lost:
                        raise NodeLostError(
                            f"{what} 0x{index:04X} sub{subindex}: node {self.node_id} was lost (no heartbeat)",
                            wheel=self.wheel, hint="check the sensor's power and cable",
                        ) from None
        raise SdoError(
            f"{what} 0x{index:04X} sub{subindex}: no valid SDO answer from node {self.node_id} ({last})",
            wheel=self.wheel, index=index, subindex=subindex,
            hint="check that the sensor is powered and on the bus",
        )

    # -- NMT ---------------------------------------------------------------

    def nmt(self, command: NmtCommand) -> None:
        """Send an NMT command to this node; as a managed device (0x1F80 bit 0 = 0) ask for it instead.

        Managed: nothing is sent. ENTER_PRE_OPERATIONAL waits (``step_timeout_s``) until the node's
        heartbeat shows PRE-OPERATIONAL, set by the network's NMT master, which sees the request in
        0x3007 sub4 (``NmtNotGrantedError`` otherwise); START only records the request (0x3007 sub5).
        """
        if self.config.nmt_master:
            try:
                self.node.nmt.send_command(int(command))
            except (can.CanError, OSError) as exc:
                raise BusLostError(f"NMT {command.name} to node {self.node_id}: the CAN bus is gone ({exc})",
                                   wheel=self.wheel) from None
            return
        if command == NmtCommand.ENTER_PRE_OPERATIONAL:
            self.await_state(NmtState.PRE_OPERATIONAL, self.config.step_timeout_s)
        elif command == NmtCommand.START:
            with self.hb_cond:
                self.nmt_request = None if self.last_hb_state == NmtState.OPERATIONAL else int(NmtState.OPERATIONAL)
        else:
            log.info("%s: NMT %s not sent: a managed device sends no NMT commands", self.wheel, command.name)

    def await_state(self, state: NmtState, timeout_s: float) -> None:
        """Managed: request ``state`` (0x3007) and wait until the node's heartbeat shows it."""
        deadline = time.monotonic() + timeout_s
        with self.hb_cond:
            if self.last_hb_state == state:
                self.nmt_request = None
                return
            self.nmt_request = int(state)
            log.info("%s: waiting for the NMT master to set node %d %s (0x3007)", self.wheel, self.node_id,
                     state.name)
            while self.last_hb_state != state:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.nmt_request = None
                    raise NmtNotGrantedError(
                        f"the NMT master did not set node {self.node_id} {state.name} within {timeout_s:g} s",
                        wheel=self.wheel, hint="the lift controller sends NMT to the wheels 0x3007 sub4/sub5 name")
                self.hb_cond.wait(min(left, 0.25))
            self.nmt_request = None

    # -- configuration (manager thread or procedure thread) ----------------

    def configure(self, heartbeat_ms: int, samples_per_capture: int, stationarity_limit_deg: float) -> StoredCalibration:
        """PRE-OPERATIONAL, heartbeat, TPDOs on every SYNC, capture settings; returns 0x2200."""
        kw = {"check_alive": False}
        if self.config.nmt_master:
            self.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        self.write(StdObject.PRODUCER_HEARTBEAT, 0, "H", heartbeat_ms, **kw)
        for n in (1, 2):
            comm = StdObject.TPDO1_COMM + n - 1
            want = FunctionCode.TPDO1 + 0x100 * (n - 1) + self.node_id
            cob = int(self.read(comm, 1, "I", check_limits=False, **kw))
            if cob & 0x80000000 or (cob & 0x7FF) != want:
                self.write(comm, 1, "I", want | (cob & 0x40000000), **kw)
            if int(self.read(comm, 2, "B", check_limits=False, **kw)) != 1:  # whatever it was: set right
                self.write(comm, 2, "B", 1, **kw)
        self.write(SensorObject.CALIBRATION, CalibrationSub.SAMPLES_PER_CAPTURE, "H", samples_per_capture, **kw)
        limit = int(round(stationarity_limit_deg / STATIONARITY_DEG_PER_LSB))
        self.write(SensorObject.CALIBRATION, CalibrationSub.STATIONARITY_LIMIT, "H", limit, **kw)
        return self.read_calibration(check_alive=False)

    def read_calibration(self, check_alive: bool = True) -> StoredCalibration:
        kw = {"check_alive": check_alive, "check_limits": False}  # judged here: a bad one is no calibration
        v = [float(self.read(SensorObject.CAL_RESULT, s, "f", **kw)) for s in range(1, 8)]
        flag = int(self.read(SensorObject.CAL_RESULT, CalResultSub.VALID, "B", **kw))
        valid = flag == 1
        cal = StoredCalibration(k=(v[0], v[1], v[2]), x_axis=(v[3], v[4], v[5]), sigma_deg=v[6], valid=valid)
        problems = [f"sub{s} {x!r} {p}" for s, x in enumerate([*v, flag], start=1)
                    if (p := self.value_problem(SensorObject.CAL_RESULT, s, x))]
        if problems and (valid or flag > 1):
            log.warning("%s: stored calibration unusable (%s): ignored", self.wheel, "; ".join(problems))
            return StoredCalibration(cal.k, cal.x_axis, cal.sigma_deg, False)
        if valid:
            k = np.array(cal.k)
            if not (np.all(np.isfinite(k)) and abs(float(np.linalg.norm(k)) - 1.0) < 1e-3):
                log.warning("%s: stored calibration has a non-unit z-axis %s: ignored", self.wheel, cal.k)
                return StoredCalibration(cal.k, cal.x_axis, cal.sigma_deg, False)
            x = sensor_frame(k).i
            off = float(angle_between_deg(x, np.array(cal.x_axis)))
            if not math.isfinite(off) or off > 0.01:
                log.warning("%s: stored x-axis is %.4f° from the one k implies; k is used", self.wheel, off)
        return cal


class NodeSupervisor:
    """Boot-up handling, configuration and heartbeat supervision of the four wheel sensors.

    ``on_event(kind, wheel, **data)`` reports ``boot`` (bogus=bool),
    ``configured`` (calibration=StoredCalibration, reboot=bool), ``lost``
    (silent_s: bus time since its last heartbeat), ``resumed`` (heartbeat
    back without a reboot), ``state`` (NMT state changed) and ``error``
    (configuration failed, message), on the manager or supervisor thread;
    and ``boot-frame`` on the Notifier thread the moment a boot-up frame
    arrives (its handler must only mark the wheel suspect: no SDO, no
    waiting).

    ``clock``: the bus clock (default a new ``BusClock``). ``start`` hooks its
    listener onto the links' network's Notifier when there is one; a receive
    path without a Notifier feeds every frame to ``clock.on_message``.
    """

    def __init__(
        self,
        links: Mapping[str, NodeLink],
        config: MasterConfig,
        on_event: Callable[..., None],
        *,
        clock: BusClock | None = None,
    ) -> None:
        self.links = dict(links)
        self.config = config
        self.on_event = on_event
        self.clock = clock if clock is not None else BusClock()
        self._notifier: can.Notifier | None = None
        self._jobs: queue.Queue[tuple[str, str] | None] = queue.Queue()
        self._stop = threading.Event()
        self._manager = threading.Thread(target=self._run_manager, name="toecan-master-nodes", daemon=True)
        self._supervisor = threading.Thread(target=self._run_supervisor, name="toecan-master-heartbeat", daemon=True)
        self._ready_cond = threading.Condition()
        self._last_pass: float | None = None  # monotonic time of the last check(), for stall detection
        self._judge_from = 0.0  # monotonic time from which check() judges again after a stall
        self.stalls = 0  # passes that came late enough to count as a stall of this process

    def start(self, adopt: bool = True, supervise: bool = True) -> None:
        """Listen to the bus clock and start the threads.

        With ``adopt`` every node that already answers SDO is configured at
        once. ``supervise=False`` leaves the heartbeat thread off: the caller
        runs ``check()`` itself (tests, an integrator's own loop).
        """
        network = next((link.node.network for link in self.links.values()), None)
        notifier = getattr(network, "notifier", None)
        if notifier is not None:
            notifier.add_listener(self.clock.on_message)
            self._notifier = notifier
        self._manager.start()
        if supervise:
            self._supervisor.start()
        if adopt:
            for wheel in self.links:
                self._jobs.put(("adopt", wheel))

    def notifier_replaced(self, notifier: can.Notifier) -> None:
        """The master reopened the bus: the clock's listener is on the new Notifier (carried over by the master)."""
        self._notifier = notifier

    def stop(self) -> None:
        self._stop.set()
        self._jobs.put(None)
        notifier, self._notifier = self._notifier, None
        if notifier is not None:
            try:
                notifier.remove_listener(self.clock.on_message)
            except ValueError:
                pass
        for t in (self._manager, self._supervisor):
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=5)

    # -- Notifier thread ---------------------------------------------------

    def on_heartbeat(self, wheel: str, state: int, t_s: float | None) -> None:
        """Record a heartbeat received at ``t_s`` (frame timestamp; Notifier thread: no SDO, no waiting)."""
        link = self.links[wheel]
        now = time.monotonic()
        t_bus = self.clock.observe(t_s)  # the frame's time, or bus time if it came out of order
        with link.hb_cond:
            previous = link.last_hb_state
            link.last_hb_t = t_bus
            link.last_hb_mono = now
            link.last_hb_state = state
            link.hb_count += 1
            if state == NmtState.BOOT_UP:
                link.boot_t = t_bus
                link.boot_mono = now
                link.post_boot_state = None
            elif link.boot_mono is not None and link.post_boot_state is None:
                link.post_boot_state = state
            granted = link.nmt_request is not None and state == link.nmt_request
            if granted and state == NmtState.OPERATIONAL:
                link.nmt_request = None
            link.hb_cond.notify_all()
            was_alive = link.alive
        if state == NmtState.BOOT_UP:
            self.on_event("boot-frame", wheel)  # Notifier thread: the handler only marks the wheel suspect
            self._jobs.put(("boot", wheel))
        elif granted and state == NmtState.PRE_OPERATIONAL and not link.configured:
            self._jobs.put(("configure", wheel))  # managed: the NMT master let it be configured now
        elif not link.configured and now - link.adopt_mono >= link.adopt_every:
            # heard but not configured and no boot-up coming (running since before the master, its first
            # SDO answer late, a configuration that failed): try again while it is heard, backing off
            link.adopt_mono = now
            self._jobs.put(("adopt", wheel))
        elif not was_alive and link.configured:
            self._jobs.put(("resume", wheel))
        elif previous is not None and state != previous and previous != NmtState.BOOT_UP:
            self._jobs.put(("state", wheel))

    # -- waiting -------------------------------------------------------------

    def wait_configured(self, wheels: tuple[str, ...], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._ready_cond:
            while True:
                missing = [w for w in wheels if not (self.links[w].configured and self.links[w].alive)]
                if not missing:
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    ids = ", ".join(f"{w} (node {self.links[w].node_id})" for w in missing)
                    raise NodeNotFoundError(
                        f"no answer from {ids} within {timeout_s:g} s",
                        hint="check that the sensors are powered, on the bus and have the expected node ids",
                    )
                self._ready_cond.wait(min(left, 0.1))

    # -- manager thread ------------------------------------------------------

    def _run_manager(self) -> None:
        while not self._stop.is_set():
            job = self._jobs.get()
            if job is None:
                return
            kind, wheel = job
            try:
                getattr(self, f"_job_{kind}")(self.links[wheel])
            except Exception as exc:  # a failed job must not end supervision
                log.warning("%s: %s failed: %s", wheel, kind, exc)
                self.on_event("error", wheel, message=f"{kind} failed: {exc}")

    def _job_adopt(self, link: NodeLink) -> None:
        """A node that is already running when the master starts (no boot-up will come)."""
        if link.configured:
            return
        link.adopt_mono = time.monotonic()
        heard = link.last_hb_mono is not None and time.monotonic() - link.last_hb_mono < 2 * ADOPT_RETRY_S
        if not heard and not link.probe():  # heard by its heartbeat: configure straight away
            log.info("%s: node %d does not answer yet; waiting for its boot-up or heartbeat", link.wheel,
                     link.node_id)
            return
        if not self._may_configure(link):
            return
        try:
            self._configure(link, reboot=False)
        except Exception:
            link.adopt_every = min(2 * link.adopt_every, 60.0)
            raise
        link.adopt_every = ADOPT_RETRY_S

    def _job_boot(self, link: NodeLink) -> None:
        t_boot, mono_boot = link.boot_t, link.boot_mono
        if t_boot is None or mono_boot is None:
            return
        if link.configured_mono is not None and link.configured_mono >= mono_boot:
            log.debug("%s: boot-up already handled (configured after it)", link.wheel)
            return
        # A real boot-up is followed by the PRE-OPERATIONAL heartbeat one period later; a bogus
        # boot-up frame by the running node's unchanged OPERATIONAL heartbeat. Waited for in bus
        # time, so a lagging receive path does not miss it.
        deadline = t_boot + 2.5 * max(self.config.heartbeat_s, 0.01)
        poll = max(self.config.heartbeat_s / 10.0, 0.005)
        with link.hb_cond:
            while link.post_boot_state is None and not self._stop.is_set() and self.clock.now() < deadline:
                link.hb_cond.wait(poll)
            state = link.post_boot_state
        bogus = link.configured and state == NmtState.OPERATIONAL
        if bogus:
            link.bogus_boots += 1
            self.on_event("boot", link.wheel, bogus=True)
            return
        link.boots += 1
        was_configured = link.configured
        link.configured = False
        self.on_event("boot", link.wheel, bogus=False)
        if self._may_configure(link):
            self._configure(link, reboot=was_configured or link.boots > 1)

    def _job_resume(self, link: NodeLink) -> None:
        if link.alive or not link.configured:
            return
        with link.hb_cond:
            link.alive = True
        self.on_event("resumed", link.wheel)
        with self._ready_cond:
            self._ready_cond.notify_all()

    def _job_state(self, link: NodeLink) -> None:
        self.on_event("state", link.wheel, state=link.last_hb_state)

    def _job_configure(self, link: NodeLink) -> None:
        """A retry after a failed configuration (the node may have been busy or briefly unreachable), or a
        managed node its NMT master just set PRE-OPERATIONAL."""
        if not link.configured and self._may_configure(link):
            self._configure(link, reboot=link.boots > 1)

    def _may_configure(self, link: NodeLink) -> bool:
        """As NMT master always; managed only while the node is PRE-OPERATIONAL (else ask for it, 0x3007 sub4)."""
        if self.config.nmt_master:
            return True
        with link.hb_cond:
            state = link.last_hb_state
            if state in (None, NmtState.PRE_OPERATIONAL, NmtState.BOOT_UP):
                return True  # just booted (PRE-OPERATIONAL by itself) or not heard yet: SDO will tell
            link.nmt_request = int(NmtState.PRE_OPERATIONAL)
        log.info("%s: node %d is %s; configuring when its NMT master sets it PRE-OPERATIONAL (0x3007 sub4)",
                 link.wheel, link.node_id, NmtState(state).name if state in NmtState._value2member_map_ else state)
        return False

    def _configure(self, link: NodeLink, reboot: bool) -> None:
        plan = self.config.calibration
        try:
            cal = link.configure(self.config.heartbeat_ms, plan.samples_per_capture, plan.stationarity_limit_deg)
        except (SdoError, NodeLostError):
            link.configure_failures += 1
            if link.configure_failures <= _CONFIGURE_RETRIES and not self._stop.is_set():
                t = threading.Timer(_CONFIGURE_RETRY_S, self._jobs.put, args=(("configure", link.wheel),))
                t.daemon = True
                t.start()
            raise
        link.configure_failures = 0
        link.calibration = cal
        link.nmt(NmtCommand.START)  # managed: only the request (0x3007 sub5)
        with link.hb_cond:
            # supervision starts now, with the configured period (a heartbeat handled meanwhile may be newer)
            t_now = self.clock.now()
            link.last_hb_t = t_now if link.last_hb_t is None else max(link.last_hb_t, t_now)
            link.last_hb_mono = time.monotonic()
            link.configured_mono = link.last_hb_mono
            link.alive = True
            link.configured = True
        self.on_event("configured", link.wheel, calibration=cal, reboot=reboot)
        with self._ready_cond:
            self._ready_cond.notify_all()

    # -- supervisor thread ---------------------------------------------------

    def _run_supervisor(self) -> None:
        tick = max(self.config.heartbeat_s / 10.0, 0.005)
        while not self._stop.wait(tick):
            self.check()

    def check(self) -> list[str]:
        """One supervision pass: mark lost every alive wheel whose heartbeat is ``lost_after_s`` of bus time
        old (with its ``lost`` event); returns those wheels."""
        limit = self.config.lost_after_s
        mono = self.clock.monotonic()
        last, self._last_pass = self._last_pass, mono
        if last is not None and mono - last > limit / 2:
            self.stalls += 1
            self._judge_from = mono + limit
            log.info("supervision: this process stalled for %.3f s; heartbeats are judged again in %.3f s",
                     mono - last, limit)
        if mono < self._judge_from:
            return []
        now = self.clock.now()
        newly_lost: list[str] = []
        for link in self.links.values():
            with link.hb_cond:
                silent = now - link.last_hb_t if link.last_hb_t is not None else 0.0
                lost = link.alive and link.last_hb_t is not None and silent >= limit
                if lost:
                    link.alive = False
                    link.losses += 1
            if lost:
                newly_lost.append(link.wheel)
                log.debug("%s: heartbeat missing for %.3f s of bus time (receive path silent for %.3f s)",
                         link.wheel, silent, self.clock.silent_s())
                try:
                    self.on_event("lost", link.wheel, silent_s=silent)
                except Exception:
                    log.exception("%s: lost-event handler failed", link.wheel)
        return newly_lost
