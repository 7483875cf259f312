"""The simulated wheel sensor: the IMU simulator behind a real node, its 0x5F00 technician objects, a runner.

- ``SimSource``: a ``toecan.sim.SimulatedSensor`` as the node's sample source
  (the node's clock, seconds since it started, is the simulated time).
- ``SimulatedSensorNode``: a ``WheelSensorNode`` serving
  ``eds/toe_sensor_sim.eds``, whose simulation-only objects play the
  technician: 0x5F00 action (write the parameters sub2/sub3/sub5, then the code
  in sub1, poll sub4 until idle; sub6 says where the sensor is), 0x5F01 the
  wheel truth used by MOUNT, 0x5F02 the true misalignment (read-only, for
  tests), 0x5F03 the platform tilt used by PLACE, 0x5F04 the support TIP
  (action 10: onto a face or a 45° wedge, the intrinsic calibration's faces)
  lays the sensor on, 0x5F06 the front wheel's steering axis (MOUNT) and
  the wheel STEER names, 0x5F07 how far the wheel is steered (read-only),
  0x5F08 the true toe and camber as ADJUST_TOE (16, a tie-rod turn) changes
  them. The source tells the node's intrinsic fit the grade's ARW and the
  samples' grid (``SimSource.imu_figures``). An action the simulator
  refuses where the sensor is ends in state 0x80, a value it rejects in 0x81;
  every action is logged (logger ``toecan.simnode``).
- ``SimulatedSensors``: one to four of them on one python-can bus (the CLI
  ``toecan sim``, the demo, tests and fixtures), driven by one tick thread
  (``toecan-sim-tick``, ``tick_hz``, 25 by default) instead of a sample
  thread per node: each tick reads every sensor's samples due since the
  last one, and SYNC and SDO requests read a node's due samples first (see
  ``toecan.node``), so the TPDOs carry the latest sample and captures get the
  same samples at any tick rate. The simulator's cost is per call, not per
  sample, so reading four samples at once costs about what one did. The
  tick thread also answers the SYNCs (the Notifier thread only queues them),
  so SDO requests never wait behind the simulator; an SDO or NMT request
  answers its node's queued SYNCs first, so the order of events is kept.

Physical reality survives a reboot, the electronics do not: with a state
directory each sensor keeps ``node-<id>.world.json`` (where it lies, its
misalignment and scale-factor errors; written atomically after every action
and at stop) next to the node's non-volatile memory ``node-<id>.json``. A
restarted process finds its sensors where they were, with a new G0 and new
turn-on biases, and with the IMU rate it is given now (``rate_hz``, else the
grade's): the output rate is an electronics setting, so the one the world
file recorded is not restored. Without a saved world the unit is drawn from the seed and the
node id (``SeedSequence([seed, node_id])``), so every sensor is different and
reproducible.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
from canopen.sdo import SdoAbortedError

from toecan.canbus import standard_frames_only
from toecan.node import SampleRow, WheelSensorNode
from toecan.jsonfile import read_json_file
from toecan.nvm import atomic_write_text, remove_stale_temporaries

from toecan.protocol import (
    DEFAULT_NODE_IDS,
    LiveAdjustSub,
    NmtState,
    WHEELS,
    Placement,
    PlatformSub,
    SdoAbortCode,
    SimAction,
    SimActionState,
    SimActionSub,
    SimObject,
    SimSupportSub,
    SteeringSub,
    SteeringTruthSub,
    TrueMisalignmentSub,
    WheelTruthSub,
)
from toecan.intrinsicrun import ImuFigures
from toecan.sim import ACCEL_LSB_G, EULER_LSB_DEG, GRADES, SampleBlock, SimStateError, SimulatedSensor, Vehicle, VehicleFileError
from toecan.sim.motion import PlatformPlace, WheelPlace

if TYPE_CHECKING:
    import can
    import canopen

__all__ = [
    "DEFAULT_TICK_HZ",
    "SimSource",
    "SimulatedSensorNode",
    "SimulatedSensors",
    "WORLD_FORMAT",
    "parse_wheels",
]

log = logging.getLogger("toecan.simnode")

WORLD_FORMAT = "toecan-sim-world"
#: How often ``SimulatedSensors``' tick thread samples its nodes (Hz) by default.
DEFAULT_TICK_HZ = 25.0
_TRANSFERS = (SimAction.PLACE_ON_PLATFORM, SimAction.PLACE_IN_FIXTURE, SimAction.MOUNT)


#: A SYNC handled this long after its frame's timestamp (s) shows the Notifier thread behind: it is queued
#: for the tick thread instead of answered at once (an interface whose timestamps are not on the wall
#: clock's epoch has every SYNC answered by the tick thread: correct, a thread switch dearer).
SYNC_LATE_S = 0.02
#: How far ahead of the node's clock ``SimSource`` reads the simulator (s): a read costs about the same for 25
#: samples as for 100 (0.55 vs 0.64 ms), so a second ahead is a quarter of the cost per sample of 0.25 s; an
#: action rewinds to the node's "now" and reads again, so the lookahead changes no sample.
LOOKAHEAD_S = 1.0
_EMPTY = SampleBlock.empty()  # shared, so read-only
for _a in (_EMPTY.t_s, _EMPTY.euler_deg, _EMPTY.accel_g, _EMPTY.fault, _EMPTY.stationary_truth):
    _a.flags.writeable = False


class SimSource:
    """A ``SimulatedSensor`` as a node's sample source; technician actions happen at the node's "now".

    The simulator's cost is per call, not per sample (numpy on a handful of
    numbers), and a node reads one sample at a time when SYNC and the IMU run
    at the same rate. So the source reads ``lookahead_s`` ahead in one call
    and hands the samples out as the node's clock reaches them. An action
    winds the simulator back to the node's "now" first (``sampling_state``),
    so it happens then, and the samples before it are the ones the node
    would have got without the lookahead.
    """

    def __init__(self, sensor: SimulatedSensor, lookahead_s: float = LOOKAHEAD_S) -> None:
        self.sensor = sensor
        self.rate_hz = float(sensor.rate_hz)
        self.lookahead_s = float(lookahead_s)
        self.lock = threading.Lock()
        self._pending: list[SampleBlock] = []
        self._ahead = _EMPTY  # read from the simulator; from ``_pos`` on not handed out yet
        self._ahead_t: list[float] = []  # its times (bisect on a list: numpy's per-call cost is the point)
        self._ahead_rows: list[SampleRow] | None = None  # its samples as rows, once a row read wants them
        self._pos = 0  # the first sample of ``_ahead`` not handed out
        self._rewind: dict[str, Any] | None = None  # the simulator's sampling state before ``_ahead`` was read
        self.closed = False

    @property
    def imu_figures(self) -> ImuFigures:
        """The datasheet figures the node's intrinsic fit weighs by, and the grid the simulator's samples lie on."""
        s = self.sensor
        return ImuFigures(s.grade.arw_deg_per_rt_h, ACCEL_LSB_G if s.quantize else 0.0,
                          EULER_LSB_DEG if s.quantize else 0.0)

    def read_until(self, t_s: float) -> SampleBlock:
        with self.lock:
            return self._read_until(t_s)

    def read_rows_until(self, t_s: float) -> list[SampleRow]:
        """``read_until`` as plain rows (what the node takes one sample per SYNC without numpy): the
        read-ahead block is turned into rows once, and a read within it is a slice of them."""
        with self.lock:
            if self._pending or t_s > self.sensor.time_s:  # an action or the next read-ahead: as a block
                return _rows(self._read_until(t_s))
            p, i = self._hand_out(t_s)
            if i == p:
                return []
            if self._ahead_rows is None:
                self._ahead_rows = _rows(self._ahead)
            return self._ahead_rows[p:i]

    def _read_until(self, t_s: float) -> SampleBlock:
        """``read_until`` under the lock."""
        if t_s <= self.sensor.time_s:  # within what was read ahead
            block = self._take(t_s)
        else:
            rest = self._rest()
            blocks = [rest] if len(rest) else []
            self._rewind = self.sensor.sampling_state() if self.lookahead_s > 0 else None
            self._ahead = self.sensor.read_until(t_s + self.lookahead_s)
            self._ahead_t = self._ahead.t_s.tolist()
            self._ahead_rows = None
            self._pos = 0
            blocks.append(self._take(t_s))
            block = blocks[0] if len(blocks) == 1 else SampleBlock.concat(blocks)
        if self._pending:
            block = SampleBlock.concat([*self._pending, block])
            self._pending.clear()
        return block

    def _hand_out(self, t_s: float) -> tuple[int, int]:
        """The read-ahead samples [p, i) up to ``t_s`` not handed out yet, now handed out."""
        p = self._pos
        self._pos = i = bisect.bisect_right(self._ahead_t, t_s, p)
        return p, i

    def _take(self, t_s: float) -> SampleBlock:
        """The read-ahead samples up to ``t_s``, handed out (views: one block per call, nothing copied)."""
        ahead = self._ahead
        p, i = self._hand_out(t_s)
        if i == p:
            return _EMPTY
        if p == 0 and i == len(self._ahead_t):
            return ahead
        return SampleBlock(ahead.t_s[p:i], ahead.euler_deg[p:i], ahead.accel_g[p:i], ahead.fault[p:i],
                           ahead.stationary_truth[p:i])

    def _rest(self) -> SampleBlock:
        """The read-ahead samples not handed out yet."""
        ahead, p = self._ahead, self._pos
        if p == 0:
            return ahead
        return SampleBlock(ahead.t_s[p:], ahead.euler_deg[p:], ahead.accel_g[p:], ahead.fault[p:],
                           ahead.stationary_truth[p:])

    def act(self, t_s: float, action: Callable[[SimulatedSensor], None], keep: bool = True) -> None:
        """Run ``action`` on the sensor at simulated time ``t_s``; the samples before it not read yet are
        kept for the node (``keep``; a power cycle keeps none: the node that would read them is reset)."""
        with self.lock:
            if t_s < self.sensor.time_s and self._rewind is not None:
                kept = self._take(t_s)
                self.sensor.restore_sampling_state(self._rewind)
                self.sensor.read_until(t_s)  # the same samples again, up to now: the node has them (or ``kept``)
            else:
                kept = SampleBlock.concat([self._rest(), self.sensor.read_until(t_s)])
            self._ahead, self._ahead_t, self._ahead_rows, self._pos, self._rewind = _EMPTY, [], None, 0, None
            if not keep:
                self._pending.clear()
            elif len(kept):
                self._pending.append(kept)
            action(self.sensor)

    def close(self) -> None:
        self.closed = True


def _rows(block: SampleBlock) -> list[SampleRow]:
    """A block's samples as ``SampleRow``s (t, yaw, pitch, roll, ax, ay, az, fault)."""
    e, a = block.euler_deg.T.tolist(), block.accel_g.T.tolist()
    return list(zip(block.t_s.tolist(), e[0], e[1], e[2], a[0], a[1], a[2], block.fault.tolist()))


def _check_rate(rate_hz: float | None) -> None:
    if rate_hz is not None and not (isinstance(rate_hz, (int, float)) and not isinstance(rate_hz, bool)
                                    and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")


def _vehicle(vehicle: Vehicle | str | Path | Mapping[str, Any] | None) -> Vehicle:
    if vehicle is None:
        return Vehicle.demo()
    if isinstance(vehicle, Vehicle):
        return vehicle
    return Vehicle.from_json(vehicle)


class SimulatedSensorNode(WheelSensorNode):
    """A simulated wheel sensor for ``wheel`` with node id ``node_id``.

    ``sensor``: the simulator to use (else one is made, or restored from the
    state directory's world file); ``vehicle`` gives the 0x5F01 defaults.
    ``sample_thread=False``: the owner calls ``tick()`` (``SimulatedSensors`` does).
    """

    def __init__(
        self,
        node_id: int,
        wheel: str = "FL",
        *,
        vehicle: Vehicle | str | Path | Mapping[str, Any] | None = None,
        grade: str | None = None,
        seed: int = 0,
        misalignment_deg: float | None = None,
        state_dir: str | Path | None = None,
        sensor: SimulatedSensor | None = None,
        rate_hz: float | None = None,
        sample_thread: bool = True,
    ) -> None:
        if wheel not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.wheel = wheel
        self.vehicle = _vehicle(vehicle)
        self.world_path = None if state_dir is None else Path(state_dir) / f"node-{node_id}.world.json"
        self.boots = 0
        grade_name = grade or self.vehicle.imu_grade or "consumer"
        if grade_name not in GRADES:
            raise ValueError(f"unknown IMU grade {grade_name!r}; known grades: {', '.join(sorted(GRADES))}")
        _check_rate(rate_hz)
        if sensor is None:
            sensor = self._restore_world(node_id, grade_name, seed, rate_hz)
        if sensor is None:
            sensor = SimulatedSensor(
                grade_name,
                seed=np.random.SeedSequence([seed, node_id]),
                misalignment_deg=misalignment_deg,
                rate_hz=rate_hz,
                quantize=False,  # the IMU's own output: the node rounds it for its PDOs (0x2220 keeps it whole)
                name=f"{wheel} (node {node_id})",
            )
        self.sensor = sensor
        self.sim_source = SimSource(sensor)
        # SYNCs received on the Notifier thread, answered by the owner's tick thread (see ``defer_syncs``)
        self._syncs: deque[float] = deque()  # their timestamps
        self._sync_answering = threading.Lock()
        self._sync_wake: Callable[[], None] | None = None
        serial = (seed * 1000 + node_id) & 0xFFFFFFFF
        super().__init__(node_id, self.sim_source, state_dir=state_dir, simulated=True, serial_number=serial,
                         name=f"{wheel} (node {node_id})", sample_thread=sample_thread)
        self._last_action = SimAction.NONE
        self._action_error: SimActionState | None = None
        truth = self.vehicle.mount_kwargs(wheel)
        for sub, value in (
            (WheelTruthSub.WHEEL, WHEELS.index(wheel) + 1),
            (WheelTruthSub.TOE, truth["toe_deg"]),
            (WheelTruthSub.CAMBER, truth["camber_deg"]),
            (WheelTruthSub.RUNOUT, truth["runout_deg"]),
            (WheelTruthSub.VEHICLE_YAW, truth["vehicle_yaw_deg"]),
        ):
            self._store_value(SimObject.WHEEL_TRUTH, sub, value)
        if "caster_deg" in truth:  # a front wheel: its steering axis (0x5F06 defaults stay 0 on rear wheels)
            for steering_sub, value in (
                (SteeringSub.CASTER, truth["caster_deg"]),
                (SteeringSub.SAI, truth["sai_deg"]),
                (SteeringSub.TOE_OUT_ON_TURNS, truth["toe_out_on_turns_deg"]),
                (SteeringSub.SCRUB_OFFSET, truth["scrub_offset_m"] * 1000.0),
            ):
                self._store_value(SimObject.STEERING, steering_sub, value)
        self.add_object_hooks(SimObject.ACTION, read=self._read_action, write=self._write_action)
        self.add_object_hooks(SimObject.TRUE_MISALIGNMENT, read=self._read_truth)
        self.add_object_hooks(SimObject.STEERING_TRUTH, read=self._read_steering_truth)
        self.add_object_hooks(SimObject.LIVE_ADJUST, read=self._read_live_adjust)
        self.save_world()

    # ------------------------------------------------- SYNC off the Notifier thread
    def defer_syncs(self, wake: Callable[[], None] | None) -> None:
        """Answer SYNC on the owner's thread: a SYNC is queued and ``wake()`` called; the owner calls
        ``answer_syncs``. None: answer on the Notifier thread (the default).

        Why: a SYNC reads the simulator (the TPDOs carry the latest sample), which costs far more than
        any SDO answer. On the Notifier thread, four sensors at 100 Hz SYNC on a busy machine (or beside a
        master in the same process, sharing the GIL) left the Notifier behind its receive queue, and SDO
        requests waited seconds behind SYNCs (the master gave up: "no valid SDO answer"). A SYNC that
        arrives late (``SYNC_LATE_S`` after its timestamp: the Notifier is behind) or while others are
        queued is queued, and the tick thread answers them in order, those queued behind each other with
        one simulator read, so the Notifier catches up with its queue at once; a SYNC on time is
        answered at once (a thread switch per SYNC costs more than answering it). SDO and NMT requests
        answer the SYNCs queued before them first, so every client sees the same order of events.
        """
        self._sync_wake = wake

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        wake = self._sync_wake
        lag = time.time() - timestamp  # python-can stamps frames on the wall clock's epoch
        if wake is None or (not self._syncs and 0.0 <= lag < SYNC_LATE_S):
            super()._on_sync(can_id, data, timestamp)  # on time and nothing queued: at once, no thread switch
            return
        self._syncs.append(timestamp)  # late (the Notifier is behind) or behind queued ones: the tick thread's
        wake()

    def answer_syncs(self) -> int:
        """Answer the SYNCs queued when called, in order (TPDOs as the Notifier would have sent them); how many.

        Only those: SYNCs queued meanwhile wait for the next call, so a caller (an SDO request
        waiting its turn) is never held up by SYNCs that came after it.
        """
        due = len(self._syncs)
        if not due:
            return 0
        n = 0
        with self._sync_answering:
            due = min(due, len(self._syncs))  # another thread may have answered some meanwhile
            if due and self._running and self.nmt_state == NmtState.OPERATIONAL:
                self._sample()  # once: SYNCs queued behind each other carry the same latest sample
            while n < due and self._syncs:
                self._answer_sync()
                self._syncs.popleft()  # after its TPDOs are out: while one is queued, the Notifier queues too
                n += 1
        return n

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.answer_syncs()  # a SYNC before the request is answered before it
        super()._on_sdo_request(can_id, data, timestamp)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.answer_syncs()
        super()._on_nmt(can_id, data, timestamp)

    # ---------------------------------------------------------- world file
    def _restore_world(self, node_id: int, grade: str, seed: int, rate_hz: float | None) -> SimulatedSensor | None:
        if self.world_path is None:
            return None
        remove_stale_temporaries(self.world_path)  # a process killed while saving the world
        if not self.world_path.exists():
            return None
        try:
            data = read_json_file(self.world_path)
            if not isinstance(data, dict) or data.get("format") != WORLD_FORMAT or data.get("node_id") != node_id:
                raise ValueError("not this node's world file")
            boots = int(data.get("boots", 0)) + 1
            world = dict(data["world"])
            if world.get("grade") != grade:
                log.warning("%s: the restored sensor is of grade %r, not %r: keeping the unit's own",
                            self.world_path, world.get("grade"), grade)
            # the output rate is electronics: the one asked for now (else the unit's grade's), not the saved one
            unit_grade = GRADES.get(str(world.get("grade")))
            rate = rate_hz if rate_hz is not None else (unit_grade.rate_hz if unit_grade else world.get("rate_hz"))
            if rate != world.get("rate_hz"):
                log.info("%s: IMU rate %g Hz (the saved world had %s Hz)", self.world_path, rate, world.get("rate_hz"))
            world["rate_hz"] = rate
            sensor = SimulatedSensor.from_world_state(
                world, seed=np.random.SeedSequence([seed, node_id, boots]), name=f"{self.wheel} (node {node_id})",
                quantize=False,
            )
            self.boots = boots
        except Exception as exc:  # any content of the file is data: whatever is wrong, start afresh
            log.error("%s: cannot restore the simulated world (%s: %s): starting a fresh sensor",
                      self.world_path, type(exc).__name__, exc)
            return None
        log.info("%s: restored where it was: %s (boot %d)", sensor.name, self._where(sensor), self.boots)
        return sensor

    def save_world(self) -> None:
        """Write where the sensor physically is (a no-op without a state directory)."""
        if self.world_path is None:
            return
        with self.sim_source.lock:
            world = self.sensor.world_state()
        body = {"format": WORLD_FORMAT, "version": 1, "node_id": self.id, "wheel": self.wheel,
                "boots": self.boots, "world": world}
        try:
            atomic_write_text(self.world_path, json.dumps(body, indent=1) + "\n")
        except OSError as exc:
            log.error("%s: cannot save the simulated world: %s", self.name, exc)

    def stop(self) -> None:
        super().stop()
        self.save_world()

    @staticmethod
    def _where(sensor: SimulatedSensor) -> str:
        p = sensor.place
        if isinstance(p, WheelPlace):
            return f"on wheel {p.wheel}"
        assert isinstance(p, PlatformPlace)
        return "in the fixture" if p.fixture else f"on the platform, heading {p.heading_deg:.2f}°"

    # ------------------------------------------------------------- objects
    def _moving(self) -> bool:
        return self.source_time_s() < self.sensor.busy_until_s

    def placement(self) -> Placement:
        """Where the sensor is (0x5F00 sub6): in the hand while being carried."""
        with self.sim_source.lock:
            if self._last_action in _TRANSFERS and self._moving():
                return Placement.IN_HAND
            p = self.sensor.place
        if isinstance(p, WheelPlace):
            return Placement.WHEEL
        return Placement.FIXTURE if getattr(p, "fixture", False) else Placement.PLATFORM

    def action_state(self) -> SimActionState:
        if self._action_error is not None:
            return self._action_error
        with self.sim_source.lock:
            return SimActionState.MOVING if self._moving() else SimActionState.IDLE

    def _read_action(self, sub: int) -> int | None:
        if sub == SimActionSub.STATE:
            return int(self.action_state())
        if sub == SimActionSub.PLACEMENT:
            return int(self.placement())
        return None

    def _read_truth(self, sub: int) -> float | None:
        R = self.sensor.R_SG  # rows: the housing axes in G
        if sub in (TrueMisalignmentSub.Z_X, TrueMisalignmentSub.Z_Y, TrueMisalignmentSub.Z_Z):
            return float(R[2, sub - 1])
        if sub in (TrueMisalignmentSub.X_X, TrueMisalignmentSub.X_Y, TrueMisalignmentSub.X_Z):
            return float(R[0, sub - 4])
        if sub == TrueMisalignmentSub.ANGLE:
            return float(np.degrees(math.acos(max(-1.0, min(1.0, float(R[2, 2]))))))
        return None

    def _read_steering_truth(self, sub: int) -> float | int | None:
        truth = self.sensor.wheel_truth
        if sub == SteeringTruthSub.STEER_ANGLE:
            return 0.0 if truth is None else truth.steer_deg
        if sub == SteeringTruthSub.KNUCKLE_ANGLE:
            return 0.0 if truth is None else truth.knuckle_deg
        if sub == SteeringTruthSub.HEAD_LOCKED:
            return int(truth is not None and truth.head_locked)
        return None

    def _read_live_adjust(self, sub: int) -> float | None:
        """0x5F08: the mounted wheel's true toe and camber at the node's clock (mid-adjustment too), the toe
        adjusted since mounting."""
        if sub not in (LiveAdjustSub.TRUE_TOE, LiveAdjustSub.ADJUSTED, LiveAdjustSub.TRUE_CAMBER):
            return None
        with self.sim_source.lock:
            p = self.sensor.place
            if not isinstance(p, WheelPlace):
                return 0.0
            if sub == LiveAdjustSub.ADJUSTED:
                return float(p.toe_adjusted_deg)
            t = self.source_time_s()
            if sub == LiveAdjustSub.TRUE_TOE:
                toe = self.sensor.true_toe_deg(t)
                return float(p.toe_deg if toe is None else toe)
            camber = self.sensor.true_camber_deg(t)
            return float(p.camber_deg if camber is None else camber)

    def _p(self, index: int, sub: int) -> float:
        return float(self._param(index, sub))

    def _write_action(self, sub: int, value: int | float | bytes) -> None:
        if sub != SimActionSub.ACTION:
            return
        assert isinstance(value, int)
        try:
            action = SimAction(value)
        except ValueError:  # within the EDS range but no action (yet): refused, as a value above it is
            raise SdoAbortedError(int(SdoAbortCode.VALUE_RANGE)) from None
        angle = self._p(SimObject.ACTION, SimActionSub.ANGLE)
        duration = self._p(SimObject.ACTION, SimActionSub.DURATION)
        wobble = self._p(SimObject.ACTION, SimActionSub.WOBBLE)
        self._last_action = action
        self._action_error = None
        what: str
        do: Callable[[SimulatedSensor], None] | None
        if action == SimAction.NONE:
            return
        if action == SimAction.PLACE_ON_PLATFORM:
            tilt = self._p(SimObject.PLATFORM, PlatformSub.TILT)
            az = self._p(SimObject.PLATFORM, PlatformSub.TILT_AZIMUTH)
            what = f"place on the platform, heading {angle:.3f}°, tilt {tilt:.3f}° towards {az:.1f}°, {duration:.2f} s"
            do = lambda s: s.place_on_platform(angle, tilt, tilt_azimuth_deg=az, duration_s=duration)  # noqa: E731
        elif action == SimAction.TURN:
            what = f"turn {angle:+.3f}° over {duration:.2f} s, wobble {wobble:.3f}°"
            do = lambda s: s.turn(angle, duration, wobble)  # noqa: E731
        elif action == SimAction.PLACE_IN_FIXTURE:
            what = f"place in the reference fixture, {duration:.2f} s"
            do = lambda s: s.place_in_fixture(duration_s=duration)  # noqa: E731
        elif action == SimAction.MOUNT:
            wheel = WHEELS[int(self._param(SimObject.WHEEL_TRUTH, WheelTruthSub.WHEEL)) - 1]
            toe = self._p(SimObject.WHEEL_TRUTH, WheelTruthSub.TOE)
            camber = self._p(SimObject.WHEEL_TRUTH, WheelTruthSub.CAMBER)
            runout = self._p(SimObject.WHEEL_TRUTH, WheelTruthSub.RUNOUT)
            yaw = self._p(SimObject.WHEEL_TRUTH, WheelTruthSub.VEHICLE_YAW)
            steering = {
                "caster_deg": self._p(SimObject.STEERING, SteeringSub.CASTER),
                "sai_deg": self._p(SimObject.STEERING, SteeringSub.SAI),
                "toe_out_on_turns_deg": self._p(SimObject.STEERING, SteeringSub.TOE_OUT_ON_TURNS),
                "scrub_offset_m": self._p(SimObject.STEERING, SteeringSub.SCRUB_OFFSET) / 1000.0,
            }
            what = f"mount on wheel {wheel}: toe {toe:+.3f}°, camber {camber:+.3f}°, runout {runout:.3f}°, {duration:.2f} s"
            do = lambda s: s.mount(wheel, toe, camber, runout, yaw, duration_s=duration, **steering)  # noqa: E731
        elif action == SimAction.ROLL_WHEEL:
            what = f"roll the wheel {angle:+.1f}° over {duration:.2f} s"
            do = lambda s: s.roll_wheel(angle, duration)  # noqa: E731
        elif action == SimAction.ADJUST_TOE:
            what = f"adjust the toe by {angle:+.4f}° over {duration:.2f} s (a tie-rod turn)"
            do = lambda s: s.adjust_toe(angle, duration)  # noqa: E731
        elif action == SimAction.BUMP:
            what = f"bump, {angle:.3f}° over {duration:.2f} s"
            do = lambda s: s.bump(angle, duration)  # noqa: E731
        elif action == SimAction.TIP:
            sup = tuple(self._p(SimObject.SUPPORT, s) for s in SimSupportSub)
            what = f"tip onto support {sup[0]:.1f}/{sup[1]:.1f}/{sup[2]:.1f}° over {duration:.2f} s"
            do = lambda s: s.tip(sup, duration)  # noqa: E731
        elif action == SimAction.STEER:
            named = ("FL", "FR")[int(self._param(SimObject.STEERING, SteeringSub.STEERED_WHEEL)) - 1]
            what = f"steer until {named} is at {angle:+.3f}° over {duration:.2f} s"
            do = lambda s: s.steer(named, angle, duration)  # noqa: E731
        elif action == SimAction.LOCK_HEAD:
            what = f"lock the head, {duration:.2f} s"
            do = lambda s: s.lock_head(duration)  # noqa: E731
        elif action == SimAction.UNLOCK_HEAD:
            what = f"unlock the head, {duration:.2f} s"
            do = lambda s: s.unlock_head(duration)  # noqa: E731
        elif action == SimAction.INJECT_FAULT:
            what = "inject an IMU fault"
            do = lambda s: s.set_fault(True)  # noqa: E731
        elif action == SimAction.CLEAR_FAULT:
            what = "clear the IMU fault"
            do = lambda s: s.set_fault(False)  # noqa: E731
        else:  # POWER_CYCLE: answer the SDO first, then reboot
            log.info("%s: technician: power cycle", self.name)
            self.call_soon(self._power_cycle)
            return
        try:
            self.sim_source.act(self.source_time_s(), do)
        except SimStateError as exc:
            self._action_error = SimActionState.NOT_POSSIBLE
            log.warning("%s: technician: %s: not possible (%s)", self.name, what, exc)
            return
        except (ValueError, TypeError) as exc:
            self._action_error = SimActionState.BAD_PARAMETER
            log.warning("%s: technician: %s: bad parameter (%s)", self.name, what, exc)
            return
        log.info("%s: technician: %s", self.name, what)
        self.save_world()

    def _power_cycle(self) -> None:
        # the samples of before it, read after the reset, would be the reset node's first
        self.sim_source.act(self.source_time_s(), lambda s: s.power_on(), keep=False)
        self.reset_node()
        self.save_world()


def _filtered_network(bus: can.BusABC) -> canopen.Network:
    """A canopen ``Network`` whose bus lets through only the COB-IDs it is subscribed to.

    The nodes need NMT, SYNC and their SDO requests. On SocketCAN the filters
    act in the kernel, so the rest of the bus never reaches this process,
    whose Notifier thread (sharing the GIL with the tick thread) would
    otherwise fall behind a busy bus and answer SYNC and SDO late.
    """
    import canopen

    class FilteredNetwork(canopen.Network):
        def subscribe(self, can_id: int, callback: Callable[..., None]) -> None:
            super().subscribe(can_id, callback)
            self._refilter()

        def unsubscribe(self, can_id: int, callback: Callable[..., None] | None = None) -> None:
            super().unsubscribe(can_id, callback)
            self._refilter()

        def _refilter(self) -> None:
            if self.bus is not None:
                self.bus.set_filters(
                    [{"can_id": cob, "can_mask": 0x7FF, "extended": False} for cob in sorted(self.subscribers)]
                )

    return FilteredNetwork(bus)


def _batch_sync_answers(network: canopen.Network, sender: Any, nodes: Sequence[SimulatedSensorNode]) -> None:
    """Have the TPDOs every node sends for one SYNC go out in one system call (``UdpFrameSender.batch``).

    The Notifier thread hands a SYNC to each node in turn; each sends its TPDOs through the sender,
    which queues them while the SYNC is being dispatched and sends them all, in the same order, at
    the end. Only SYNC: an SDO answer and the EMCY of the same request keep their order on the bus.
    """
    notify = network.notify

    def batched_notify(can_id: int, data: bytearray, timestamp: float) -> None:
        if any(node._sync_cob == can_id for node in nodes):
            with sender.batch():
                notify(can_id, data, timestamp)
        else:
            notify(can_id, data, timestamp)

    network.notify = batched_notify  # type: ignore[method-assign]


def parse_wheels(text: str | Sequence[str]) -> list[str]:
    """``"FL,FR"`` or ``["FL", "FR"]`` → ``["FL", "FR"]``, checked (1–4 distinct wheels)."""
    items = [w.strip().upper() for w in (text.split(",") if isinstance(text, str) else text) if w.strip()]
    bad = [w for w in items if w not in WHEELS]
    if bad:
        raise ValueError(f"unknown wheel(s) {', '.join(bad)}; wheels are {', '.join(WHEELS)}")
    if not items or len(set(items)) != len(items):
        raise ValueError(f"give one to four distinct wheels of {', '.join(WHEELS)}, got {text!r}")
    return items


@dataclass(frozen=True)
class _BusSpec:
    interface: str | None
    channel: str | None
    kwargs: Mapping[str, Any]


class SimulatedSensors:
    """One to four simulated wheel sensors on one python-can bus; a context manager.

    The bus: an existing python-can ``bus`` (no Notifier on it yet; it is not
    shut down at stop), an existing connected canopen ``network`` (the nodes
    join it), or ``interface``/``channel`` (plus ``bus_kwargs``), else
    python-can's configuration (``~/.canrc``, ``CAN_INTERFACE``/``CAN_CHANNEL``).

    ``node_ids``: a mapping wheel → id or a sequence parallel to ``wheels``
    (default FL=1 FR=2 RL=3 RR=4). ``grade`` overrides the vehicle file's
    ``imu_grade`` (default "consumer"); ``misalignment_deg`` the grade's 1σ
    housing/gyro misalignment. ``tick_hz``: how often the tick thread reads
    every sensor's due samples when no SYNC or SDO does (it bounds the delay
    of an EMCY while the bus is quiet; the IMU rate is ``rate_hz``).
    """

    def __init__(
        self,
        bus: can.BusABC | None = None,
        *,
        network: canopen.Network | None = None,
        interface: str | None = None,
        channel: str | None = None,
        bus_kwargs: Mapping[str, Any] | None = None,
        vehicle: Vehicle | str | Path | Mapping[str, Any] | None = None,
        wheels: str | Sequence[str] = WHEELS,
        node_ids: Mapping[str, int] | Sequence[int] | None = None,
        grade: str | None = None,
        seed: int = 0,
        misalignment_deg: float | None = None,
        state_dir: str | Path | None = None,
        rate_hz: float | None = None,
        tick_hz: float = DEFAULT_TICK_HZ,
    ) -> None:
        if bus is not None and network is not None:
            raise ValueError("give a bus or a network, not both")
        if isinstance(tick_hz, bool) or not isinstance(tick_hz, (int, float)) or not 0 < tick_hz <= 1000:
            raise ValueError(f"tick_hz must be a number in (0, 1000] Hz, got {tick_hz!r}")
        self.wheels = parse_wheels(wheels)
        if node_ids is None:
            ids = {w: DEFAULT_NODE_IDS[w] for w in self.wheels}
        elif isinstance(node_ids, Mapping):
            missing = [w for w in self.wheels if w not in node_ids]
            if missing:
                raise ValueError(f"node_ids lacks wheel(s) {', '.join(missing)}")
            ids = {w: node_ids[w] for w in self.wheels}
        else:
            if len(node_ids) != len(self.wheels):
                raise ValueError(f"{len(node_ids)} node ids for {len(self.wheels)} wheels ({', '.join(self.wheels)})")
            ids = dict(zip(self.wheels, node_ids))
        for w, i in ids.items():
            if isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= 127:
                raise ValueError(f"node id of {w} must be 1..127, got {i!r}")
        if len(set(ids.values())) != len(ids):
            raise ValueError(f"node ids must be distinct, got {ids}")
        self.node_ids: dict[str, int] = ids
        try:
            self.vehicle = _vehicle(vehicle)
        except VehicleFileError:
            raise
        self.grade = grade or self.vehicle.imu_grade or "consumer"
        if self.grade not in GRADES:
            raise ValueError(f"unknown IMU grade {self.grade!r}; known grades: {', '.join(sorted(GRADES))}")
        self.seed = seed
        self.misalignment_deg = misalignment_deg
        self.state_dir = None if state_dir is None else Path(state_dir)
        _check_rate(rate_hz)
        self.rate_hz = rate_hz
        self.tick_hz = float(tick_hz)
        self._ticker: threading.Thread | None = None
        self._tick_stop = threading.Event()
        self._tick_wake = threading.Event()  # a SYNC is queued (or stop)
        self._bus = bus
        self._network = network
        self._spec = _BusSpec(interface, channel, dict(bus_kwargs or {}))
        self._own_bus = False
        self._own_network = False
        self._sender: Any = None  # toecan.udpsend.UdpFrameSender on an own udp_multicast bus
        self.nodes: dict[str, SimulatedSensorNode] = {}
        self.bus_label = ""

    # ----------------------------------------------------------- lifecycle
    def start(self) -> "SimulatedSensors":
        import can
        import canopen

        if self.nodes:
            raise RuntimeError("the simulated sensors are already running")
        nodes = {
            w: SimulatedSensorNode(
                self.node_ids[w], w, vehicle=self.vehicle, grade=self.grade, seed=self.seed,
                misalignment_deg=self.misalignment_deg, state_dir=self.state_dir, rate_hz=self.rate_hz,
                sample_thread=False,
            )
            for w in self.wheels
        }
        network = self._network
        if network is None:
            bus = self._bus
            if bus is None:
                given: dict[str, Any] = dict(self._spec.kwargs)
                if self._spec.interface is not None:
                    given["interface"] = self._spec.interface
                if self._spec.channel is not None:
                    given["channel"] = self._spec.channel
                from toecan.canbus import open_bus

                bus = open_bus(**given)  # udp_multicast: only this channel's group (toecan.canbus)
                self._own_bus = True
                config = can.util.load_config(config=given)
                self.bus_label = f"{config.get('interface')}:{config.get('channel')}"
            else:
                self.bus_label = f"{getattr(bus, 'channel_info', bus)}"
            own_filters = self._own_bus and "can_filters" not in self._spec.kwargs
            network = _filtered_network(bus) if own_filters else canopen.Network(bus)
            standard_frames_only(network)  # the filters do it on an own bus; on a given one this does
            network.NOTIFIER_CYCLE = 0.1  # receive timeout of the Notifier: bounds how long stop() waits for it
            self._own_network = True
            self._bus = bus
        else:
            self.bus_label = f"{getattr(network.bus, 'channel_info', 'network')}"
        try:
            for node in nodes.values():
                network.add_node(node)
            if self._own_network:
                # an own udp_multicast bus (no filters asked for): toecan's receive, which outlives junk datagrams
                from toecan.udpreceive import UdpReceiver

                if not (own_filters and UdpReceiver.attach(network)):
                    network.connect()
            self._network = network
            self.nodes = nodes
            if self._own_bus:  # on udp_multicast: the nodes' TPDOs and EMCYs sent cheaply, and not heard back
                from toecan.udpsend import open_frame_sender

                self._sender = open_frame_sender(network.bus)
            if self._sender is not None:
                _batch_sync_answers(network, self._sender, list(nodes.values()))
                network.send_periodic = self._sender.send_periodic  # type: ignore[method-assign]  # heartbeats
            for node in nodes.values():
                if self._sender is not None:
                    node.frame_sender = self._sender.send
                node.defer_syncs(self._tick_wake.set)
                node.start()
            self._tick_stop.clear()
            self._ticker = threading.Thread(target=self._run_ticks, args=(list(nodes.values()),),
                                            name="toecan-sim-tick", daemon=True)
            self._ticker.start()
        except BaseException:
            self.nodes = nodes
            self.stop()
            raise
        log.debug("%s", self.describe())
        return self

    def _run_ticks(self, nodes: list[SimulatedSensorNode]) -> None:
        """The one thread that answers every node's SYNCs as they come and samples them at ``tick_hz``.

        A tick skips the read of a node a SYNC or SDO request read within the tick period (it has
        nothing or a sample due, which the next SYNC or tick reads): at 100 Hz SYNC the ticks cost
        nothing, and while the bus is quiet they read as before."""
        period = 1.0 / self.tick_hz
        next_tick = time.monotonic()
        batch = self._sender.batch if self._sender is not None else contextlib.nullcontext
        while not self._tick_stop.is_set():
            self._tick_wake.clear()  # before answering: a SYNC queued from now on wakes the next wait
            with batch():  # every node's TPDOs of the queued SYNCs in one system call
                for node in nodes:
                    node.answer_syncs()
            now = time.monotonic()
            if now >= next_tick:
                for node in nodes:
                    node.tick(skip_within_s=period)
                next_tick += period
                if next_tick < now - 10 * period:  # fell far behind (machine busy): do not catch up tick by tick
                    next_tick = now
            self._tick_wake.wait(max(next_tick - time.monotonic(), 0.0))

    def stop(self) -> None:
        """Stop every node (heartbeats end), save their worlds, release what was opened here."""
        self._tick_stop.set()
        self._tick_wake.set()
        ticker, self._ticker = self._ticker, None
        if ticker is not None and ticker is not threading.current_thread():
            ticker.join(timeout=5)
        network = self._network
        for node in self.nodes.values():
            try:
                node.stop()
            except Exception:
                log.exception("%s: stopping failed", node.name)
            if network is not None and node.id in network:
                try:
                    del network[node.id]
                except Exception:
                    log.exception("%s: leaving the network failed", node.name)
        self.nodes = {}
        sender, self._sender = self._sender, None
        if sender is not None:
            sender.close()
        if network is not None and self._own_network:
            if self._own_bus:
                try:
                    network.disconnect()  # canopen re-raises what ended the receive thread, after closing the bus
                except Exception as exc:
                    log.debug("the receive had stopped with %s: %s (logged then)", type(exc).__name__, exc)
            elif network.notifier is not None:
                network.notifier.stop(network.NOTIFIER_SHUTDOWN_TIMEOUT)
            self._network = None
            if self._own_bus:
                self._bus = None
            self._own_network = self._own_bus = False

    def __enter__(self) -> "SimulatedSensors":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -------------------------------------------------------------- access
    @property
    def network(self) -> canopen.Network | None:
        return self._network

    def __getitem__(self, wheel: str) -> SimulatedSensorNode:
        return self.nodes[wheel]

    def sensor(self, wheel: str) -> SimulatedSensor:
        """The simulator (the truth) of ``wheel``'s sensor."""
        return self.nodes[wheel].sensor

    def describe(self) -> str:
        """The readiness line of ``toecan sim``."""
        n = len(self.wheels)
        ids = " ".join(f"{w}={self.node_ids[w]}" for w in self.wheels)
        return f"{n} sensor{'s' if n != 1 else ''} up on {self.bus_label} ({ids})"
