"""The alignment procedure, step by step: calibrate, zero, mount, runout, measure.

Each step runs in the caller's thread, talks SDO to one node at a time
(through the master's per-node locks), hands instructions to the operator
and waits on the live-reading stream for the sensors to settle. A step that
fails raises a ``ProcedureError`` subclass whose message tells the
technician what to do, and stores nothing. A recoverable slip (a turn too
small, a sensor moved or a platform not level, a capture not still after its
attempts, not at rest in time) is first offered to the operator for a redo
of that pose, that sensor's calibration or that wait (``offer_retry``, see
``toecan.master.operator``); a redo keeps what is done. A wheel lost (or rebooted) during
a step ends it with ``NodeLostError``. A sensor whose status says IMU fault
(bit 3) fails the wait, dwell or capture it is in at once with
``ImuFaultError`` naming the wheel (its samples are refused, so waiting out
the step's timeout would only hide why), offered for a redo the same way:
the redo goes on once the fault has cleared, and fails again at once while
it lasts.

Steps and what they need:

1. ``calibrate(wheels)`` — on the calibration platform: ZERO, a pose capture
   before the first and after each of the plan's turns (a capture that ends
   "not still", 0x81, is repeated), the poses read by SDO, the z-axis from
   ``estimate_z_axis`` (Theorem 1 computed beside it for comparison),
   plausibility: every turn at least ``min_turn_deg`` (TurnTooSmallError),
   every pose on the common axis (SensorMovedError), the platform normal
   within ``max_platform_tilt_deg`` of the vertical (PlatformNotLevelError:
   the accelerometer's vertical over all poses, its bias fitted out, against
   the fitted normal). Then 0x2200 written in PRE-OPERATIONAL, stored with
   0x1010 "save", the node started again.
2. ``zero(wheels)`` — all four in the zeroing fixture: ZERO by SDO, a
   reference window averaged from the stream (the common heading
   reference), then ``fixture_dwell_s`` still for the drift estimator.
3. ``mount(wheels)`` — on the wheels, settled.
4. ``runout(wheels)`` — a reading, the vehicle rolled so the wheels turn
   180°, a reading: mean = value, half-difference = runout; from then on the
   readings are compensated at the wheels' new position.
5. ``measure()`` — the first reading with all four wheels valid.
6. ``caster(plan)`` — the caster sweep of the front wheels (brake lock, head
   lock, live-guided turns, caster, SAI, included angle, toe-out on turns):
   ``toecan.master.caster``.
7. ``adjust_toe(wheel, target_deg, tolerance_deg)`` — live adjustment of one
   wheel's toe (a tie-rod turn) while the master measures: the drift rate of
   that wheel frozen (``WheelEstimator``, "Live adjustment": a slow turn
   would otherwise be fitted as gyro drift), the technician prompted to turn
   until the live toe is in the band, its reading valid while it turns; then
   the wheel at rest for a whole window of samples after the turn, the
   drift estimator running again, and a reading of all four wheels.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np

from toecan.alignment import WHEELS, AlignmentResult, format_sigma
from toecan.calibration import (
    CalibrationError,
    GravityReference,
    ZAxisEstimate,
    check_plausible,
    estimate_z_axis,
    fit_gravity_reference,
    quantisation_bias_deg,
    sensor_frame,
    theorem1_z_axis,
)
from toecan.estimators import EstimatorError
from toecan.estimators.fullres import FullResWindow
from toecan.geometry import angle_between_deg, axis_angle, euler_to_matrix
from toecan.protocol import (
    ACCEL_G_PER_LSB,
    EULER_DEG_PER_LSB,
    FULLRES_G_PER_LSB,
    POSE_DEG_PER_LSB,
    STORE_SIGNATURE,
    CalibrationCommand,
    CalibrationState,
    CalibrationSub,
    CalResultSub,
    NmtCommand,
    PoseSub,
    SensorObject,
    StdObject,
    pose_index,
)

from .caster import CasterResult, SweepState, run_sweep
from .config import CalibrationPlan, CasterPlan
from .context import ProcedureContext
from .errors import (
    CaptureNotStillError,
    ImuFaultError,
    MeasurementError,
    NodeLostError,
    NotCalibratedError,
    PlatformNotLevelError,
    PoseTableFullError,
    ProcedureAborted,
    ProcedureError,
    SensorMovedError,
    SettleTimeoutError,
    StepOrderError,
    TurnTooSmallError,
)
from .events import EventKind
from .intrinsicstep import IntrinsicPlan, IntrinsicResult, run_intrinsic
from .operator import Action, Instruction
from .readings import LiveReading
from .supervision import StoredCalibration

__all__ = [
    "PoseRecord",
    "CalibrationResult",
    "ZeroResult",
    "RunoutResult",
    "AdjustResult",
    "ProcedureResult",
    "Procedure",
]

log = logging.getLogger("toecan.master.procedure")
T = TypeVar("T")

_POLL_S = 0.02


@dataclass(frozen=True)
class PoseRecord:
    """One captured pose as read from 0x2110+n: mean Euler set (deg), spread (deg), samples, accel (g;
    ``accel_full_res``: the sensor's own mean, 0x2220, else the mean of its PDO samples).

    ``capture_s``: (start, end) on the master's clock (s) bracketing the capture, CAPTURE written to
    the state read back; the pose's samples lie within. What the z-axis drift model needs
    (``calibration.estimate_z_axis``'s ``pose_windows_s``: the gyro's drift grows with the time since
    the reference); None where the pose was not timed.
    """

    index: int
    euler_deg: tuple[float, float, float]
    std_deg: float
    samples: int
    accel_g: tuple[float, float, float] | None
    attempts: int
    accel_full_res: bool = False
    capture_s: tuple[float, float] | None = None


@dataclass(frozen=True)
class CalibrationResult:
    """A sensor's z-axis calibration: what was stored in 0x2200, and how it was judged.

    ``k``/``x_axis``: housing axes in gyro coordinates; ``sigma_deg`` 1σ of
    k's direction (per tangential axis); ``residual_deg`` RMS pose residual;
    ``theorem1_k`` the paper's Theorem 1 from the first counter-clockwise and
    the first clockwise pose (None when the plan has no such pair), and
    ``theorem1_vs_estimate_deg`` the angle between the two;
    ``platform_tilt_deg`` the platform normal against the accelerometer's
    vertical (None without acceleration samples); ``gravity`` the
    accelerometer's view of the housing normal for camber from gravity
    (``calibration.fit_gravity_reference``; None without acceleration samples
    or when the poses do not tell it), valid until the sensor reboots.
    """

    wheel: str
    k: tuple[float, float, float]
    x_axis: tuple[float, float, float]
    sigma_deg: float
    residual_deg: float
    pose_residuals_deg: tuple[float, ...]
    turn_angles_deg: tuple[float, ...]
    poses: tuple[PoseRecord, ...]
    theorem1_k: tuple[float, float, float] | None
    theorem1_vs_estimate_deg: float | None
    platform_tilt_deg: float | None
    stored: bool
    gravity: GravityReference | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "wheel": self.wheel,
            "k": list(self.k),
            "x_axis": list(self.x_axis),
            "sigma_deg": self.sigma_deg,
            "residual_deg": self.residual_deg,
            "turn_angles_deg": list(self.turn_angles_deg),
            "theorem1_k": None if self.theorem1_k is None else list(self.theorem1_k),
            "theorem1_vs_estimate_deg": self.theorem1_vs_estimate_deg,
            "platform_tilt_deg": self.platform_tilt_deg,
            "poses": len(self.poses),
            "stored": self.stored,
        }


@dataclass(frozen=True)
class ZeroResult:
    """The common heading reference: per wheel the reference's standard error and the drift seen in the fixture."""

    wheels: tuple[str, ...]
    reference_sem_deg: Mapping[str, float]
    drift_deg_per_s: Mapping[str, float]
    drift_sigma_deg_per_s: Mapping[str, float]
    dwell_s: float


@dataclass(frozen=True)
class RunoutResult:
    """Two-point runout of a wheel's clamp: half-difference of heading and camber (deg) at position 0."""

    wheel: str
    heading_runout_deg: float
    camber_runout_deg: float


@dataclass(frozen=True)
class AdjustResult:
    """A live toe adjustment (``Procedure.adjust_toe``): the alignment before and after, the band, the change asked.

    Toe values are against the reference the specification judges: front
    wheels against the thrust line, rear wheels against the geometric
    centreline (``AlignmentResult.toe_thrust_deg``).
    """

    wheel: str
    target_deg: float
    tolerance_deg: float
    asked_deg: float  # the toe change from the reading before to the band's middle, as prompted
    before: AlignmentResult
    after: AlignmentResult
    reading: LiveReading  # the reading after

    @property
    def toe_before_deg(self) -> float:
        return float(self.before.toe_thrust_deg[self.wheel])

    @property
    def toe_after_deg(self) -> float:
        return float(self.after.toe_thrust_deg[self.wheel])

    @property
    def in_band(self) -> bool:
        """The toe after is valid and within ``target_deg ± tolerance_deg``."""
        v = self.toe_after_deg
        return bool(self.after.valid["toe_thrust_deg"][self.wheel]) and abs(v - self.target_deg) <= self.tolerance_deg


@dataclass(frozen=True)
class ProcedureResult:
    """Everything the whole procedure produced."""

    calibrations: Mapping[str, CalibrationResult]
    zero: ZeroResult
    runout: Mapping[str, RunoutResult]
    result: AlignmentResult
    reading: LiveReading
    timings_s: Mapping[str, float] = field(default_factory=dict)
    caster: CasterResult | None = None  # the caster sweep, when it was asked for


def _turn_between(e0: Iterable[float], e1: Iterable[float]) -> float:
    a, b = np.asarray(tuple(e0), float), np.asarray(tuple(e1), float)
    R0, R1 = euler_to_matrix(*a), euler_to_matrix(*b)
    return float(axis_angle(R0.T @ R1)[1])


def platform_tilt_deg(poses: list[PoseRecord], k: np.ndarray) -> float | None:
    """Angle between the platform normal (``R_i·k`` in G0) and the vertical from the accelerometer.

    At pose i the still accelerometer reads ``a_i = R_iᵀ·u + b`` (u the
    upward vertical in G0, b its bias in G), so ``R_i·a_i = u + R_i·b``: the
    bias turns with the sensor while u does not, and a least-squares fit of
    u and b over the poses removes it (poses spread around the circle).
    """
    k = np.asarray(k, float) / np.linalg.norm(k)
    # b's component along k is constant in G0 (R_i·k is the platform normal for every flat pose), so it
    # cannot be told from u: fit only b's two components perpendicular to k.
    helper = np.array([1.0, 0.0, 0.0]) if abs(k[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = helper - (helper @ k) * k
    b1 /= np.linalg.norm(b1)
    B = np.column_stack([b1, np.cross(k, b1)])
    rows, rhs = [], []
    normals = []
    for p in poses:
        if p.accel_g is None:
            return None
        R = euler_to_matrix(*p.euler_deg)
        a = np.asarray(p.accel_g, float)
        rows.append(np.hstack([np.eye(3), R @ B]))
        rhs.append(R @ a)
        normals.append(R @ k)
    A = np.vstack(rows)
    y = np.concatenate(rhs)
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    u = sol[:3]
    n = np.mean(normals, axis=0)
    if np.linalg.norm(u) < 0.5:
        return None
    return float(angle_between_deg(n, u))


class Procedure:
    """The procedure's steps over the master's services (integrators use the master's methods of the same names).

    It holds the procedure's own state (what is calibrated, zeroed, mounted);
    everything it does on the bus or the estimators goes through ``context``.
    """

    def __init__(self, context: ProcedureContext) -> None:
        self.ctx = context
        self.calibrations: dict[str, CalibrationResult] = {}
        self.zeroed: set[str] = set()
        self.mounted: set[str] = set()
        self.runout_done: set[str] = set()
        self.last_zero: ZeroResult | None = None
        self.last_runout: dict[str, RunoutResult] = {}
        self.step: str | None = None
        self.last_caster: CasterResult | None = None  # the last caster sweep's results (toecan.master.caster)
        self.sweep_state = SweepState()  # the caster sweep as it runs (master object 0x3027)
        self._abort = threading.Event()  # set by abort() while a step runs; cleared when the next one begins
        self._abort_reason = ""
        self._step_lock = threading.Lock()

    def abort(self, reason: str = "aborted") -> bool:
        """Ask the running step to stop: it raises ``ProcedureAborted`` at its next check.

        Every wait of a step checks between live readings (at most 0.25 s
        apart), the fixture dwell every 0.05 s, a capture's polling every
        0.02 s; a running SDO transfer or operator instruction finishes
        first. Stores nothing the step had not stored yet. Returns False
        (and does nothing) when no step is running. Any thread.
        """
        with self._step_lock:
            if self.step is None:
                return False
            self._abort_reason = reason
            self._abort.set()
        return True

    # -- helpers -------------------------------------------------------------

    def _wheels(self, wheels: str | Iterable[str] | None) -> tuple[str, ...]:
        if wheels is None:
            return WHEELS
        ws = (wheels,) if isinstance(wheels, str) else tuple(wheels)
        for w in ws:
            if w not in WHEELS:
                raise ProcedureError(f"unknown wheel {w!r}; wheels are {', '.join(WHEELS)}")
        if not ws:
            raise ProcedureError("no wheel given")
        return tuple(w for w in WHEELS if w in ws)

    def _event(self, kind: EventKind, message: str, wheel: str | None = None, **data: Any) -> None:
        self.ctx.emit(kind, message, wheel=wheel, **data)

    def _progress(self, message: str) -> None:
        self._event(EventKind.PROGRESS, message, step=self.step)
        op = self.ctx.operator()
        if op is not None:
            op.inform(message)

    def _guard(self, wheels: tuple[str, ...]) -> Callable[[], None]:
        """A check that raises ProcedureAborted once ``abort()`` was called, NodeLostError once a wheel of the
        step is lost or rebooted."""
        boots = {w: self.ctx.links[w].boots for w in wheels}

        def check() -> None:
            if self._abort.is_set():
                raise ProcedureAborted(f"{self._abort_reason} during the {self.step} step",
                                       hint="nothing of this step was stored; repeat it")
            for w in wheels:
                link = self.ctx.links[w]
                if not link.alive or link.boots != boots[w] or not link.configured:
                    why = "rebooted" if link.boots != boots[w] else "lost (no heartbeat)"
                    raise NodeLostError(
                        f"sensor {why} during the {self.step} step", wheel=w,
                        hint="check its power and cable, then repeat the step",
                    )

        return check

    def _perform(self, action: Action, wheels: tuple[str, ...], angle: float = 0.0, index: int = 0, *,
                 target_deg: float = math.nan, tolerance_deg: float = math.nan) -> None:
        op = self.ctx.operator()
        if op is None:
            raise ProcedureError("no operator: the procedure cannot ask the technician for anything",
                                 hint="pass operator= to the master (TerminalOperator, SimOperator, …)")
        ins = Instruction(action, wheels, angle, self.step or "", index, target_deg=target_deg,
                          tolerance_deg=tolerance_deg)
        self._event(EventKind.PROMPT, ins.text, instruction=ins)
        op.perform(ins)

    def _offer_retry(self, error: ProcedureError, what: str, check: Callable[[], None]) -> bool:
        """After a recoverable slip: ask the operator whether to redo ``what`` (False: let ``error`` end the step).

        Operators without ``offer_retry`` never retry. An abort asked for
        meanwhile wins (``check`` raises ProcedureAborted).
        """
        check()
        offer = getattr(self.ctx.operator(), "offer_retry", None)
        if offer is None:
            return False
        self._event(EventKind.WARNING, f"{error.detail} — offering to redo {what}", wheel=error.wheel,
                    code=error.code, retry=what)
        redo = bool(offer(error, what))
        if redo:
            check()  # an abort asked for while the offer was open wins over the redo
            self._event(EventKind.WARNING, f"redoing {what} (what is done is kept)", wheel=error.wheel,
                        code=error.code, retry=what)
        return redo

    def _faulted(self, wheels: Iterable[str]) -> list[str]:
        """The wheels whose latest sample says IMU fault (status bit 3): nothing they send is usable now."""
        tracks = self.ctx.engine.tracks
        return [w for w in wheels if tracks[w].fault]

    def _fault_gate(self, wheels: Iterable[str], what: str, check: Callable[[], None]) -> None:
        """Return at once when no wheel is faulted; else offer ``what`` for a redo (after the fault clears) or
        raise ``ImuFaultError`` naming the wheel."""
        while faulted := self._faulted(wheels):
            also = f"; also {', '.join(faulted[1:])}" if len(faulted) > 1 else ""
            error = ImuFaultError(
                f"IMU fault during {what} in the {self.step} step: the sensor's status says its IMU failed "
                f"(status bit 3, EMCY 0x5000), its samples are refused{also}",
                wheel=faulted[0], hint="check the sensor; RETRY once its fault has cleared, or repeat the step",
            )
            if not self._offer_retry(error, what, check):
                raise error

    def _wait(self, wheels: tuple[str, ...], predicate: Callable[[Any], bool], what: str,
              check: Callable[[], None], timeout_s: float | None = None, since_t_s: float = -np.inf) -> LiveReading:
        """The first fresh reading where ``predicate`` holds for every wheel (and ``t_s ≥ since_t_s``).

        The timeout counts the samples too (``timeout × sync_hz`` sample sets): a process that a loaded
        machine stalls gets them late, and the sensors need their samples' time to settle, not the wall
        clock's (``ReadingsEngine.wait_for``)."""
        timeout = self.ctx.config.step_timeout_s if timeout_s is None else timeout_s
        while True:
            self._fault_gate(wheels, f"the wait for {what}", check)
            try:
                r = self.ctx.engine.wait_for(
                    lambda r: bool(self._faulted(wheels)) or (
                        r.t_s >= since_t_s and all(predicate(r.wheels[w]) for w in wheels)), timeout,
                    check, fresh=True, sets=math.ceil(timeout * self.ctx.config.sync_hz))  # the samples' time
                if not self._faulted(wheels):
                    return r
                continue  # a fault ended the wait: the gate above offers it
            except TimeoutError:
                latest = self.ctx.engine.latest
                detail = ""
                bad_wheels: list[str] = list(wheels)
                if latest is not None:
                    bad = {w: latest.wheels[w].reasons for w in wheels if not predicate(latest.wheels[w])}
                    detail = "; ".join(f"{w}: {', '.join(r) or 'not ready'}" for w, r in bad.items())
                    bad_wheels = list(bad) or bad_wheels
                error = SettleTimeoutError(
                    f"{what} not reached within {timeout:g} s ({detail})",
                    wheel=bad_wheels[0] if len(bad_wheels) == 1 else None,
                    hint="make sure the sensors rest undisturbed",
                )
            if not self._offer_retry(error, f"the wait for {what}", check):
                raise error

    def _wait_settled(self, wheels: tuple[str, ...], check: Callable[[], None]) -> LiveReading:
        return self._wait(wheels, lambda lw: lw.settled and lw.alive, "sensors at rest", check)

    def _when_ready(self, what: str, attempt: Callable[[], T], hint: str) -> T:
        """``attempt()``: a wait for the wheels, then estimator work on the readings worker; again while the
        estimators refuse the work because a wheel was not ready when it ran.

        The worker takes sample sets between the reading the wait returned and the work (a full-resolution
        latch by SDO lies between them too): a stall of the samples then (a loaded machine, the sensors
        answering late) leaves a window that cannot say "still" for a moment, and the estimators refuse.
        That is no failure of the sensor: the wheels are waited for again. The step timeout bounds the
        attempts; after it the estimators' refusal is the error.
        """
        deadline = time.monotonic() + self.ctx.config.step_timeout_s
        while True:
            try:
                return attempt()
            except EstimatorError as exc:
                if time.monotonic() >= deadline:
                    raise SettleTimeoutError(str(exc), hint=hint) from None
                log.info("%s: %s; waiting for the wheels again", what, exc)

    def _begin(self, step: str, wheels: tuple[str, ...]) -> float:
        with self._step_lock:
            self.step = step
            self._abort.clear()
        self._event(EventKind.STEP_STARTED, f"{step} {', '.join(wheels)}", step=step, wheels=wheels)
        for w in wheels:
            link = self.ctx.links[w]
            if not (link.alive and link.configured):
                raise NodeLostError(f"sensor not on the bus (node {link.node_id})", wheel=w,
                                    hint="power it and wait for its boot-up")
        return time.monotonic()

    def _done(self, step: str, t0: float, **data: Any) -> None:
        self._event(EventKind.STEP_DONE, f"{step} done in {time.monotonic() - t0:.1f} s", step=step, **data)
        self.step = None

    def _run(self, step: str, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except ProcedureError as exc:
            self._event(EventKind.STEP_FAILED, str(exc), wheel=exc.wheel, step=step, code=exc.code)
            self.step = None
            raise
        except Exception as exc:  # SdoError, NodeLostError, …
            code = getattr(exc, "code", "error")
            self._event(EventKind.STEP_FAILED, str(exc), wheel=getattr(exc, "wheel", None), step=step, code=code)
            self.step = None
            raise

    def _zero_sensor(self, wheel: str) -> None:
        """ZERO (new G0) and restart the wheel's estimators on samples after it.

        The wheel's samples are held out from before the write until the restart: between the sensor's
        answer and the restart (this thread stalled under load) samples of the new G0 reach the readings,
        and the step from the old G0's values to them is no jump of the sensor. Restarted whatever the
        write did (a timeout may still have zeroed it)."""
        link = self.ctx.links[wheel]
        eng = self.ctx.engine
        eng.call(lambda: eng.tracks[wheel].hold_samples())
        try:
            link.write(SensorObject.CALIBRATION, CalibrationSub.COMMAND, "B", CalibrationCommand.ZERO)
        finally:
            epoch = self.ctx.epoch() + 1  # a frame of the old G0 may still be in flight
            eng.call(lambda: eng.tracks[wheel].restart(epoch))

    # -- 1. calibrate ------------------------------------------------------------

    def calibrate(self, wheels: str | Iterable[str] | None = None,
                  plan: CalibrationPlan | None = None) -> dict[str, CalibrationResult]:
        ws = self._wheels(wheels)
        return self._run("calibrate", lambda: self._calibrate(ws, plan or self.ctx.config.calibration))

    def _calibrate(self, wheels: tuple[str, ...], plan: CalibrationPlan) -> dict[str, CalibrationResult]:
        t0 = self._begin("calibrate", wheels)
        check = self._guard(wheels)
        cfg = self.ctx.config
        if plan != cfg.calibration:
            for w in wheels:
                link = self.ctx.links[w]
                link.write(SensorObject.CALIBRATION, CalibrationSub.SAMPLES_PER_CAPTURE, "H", plan.samples_per_capture)
                link.write(SensorObject.CALIBRATION, CalibrationSub.STATIONARITY_LIMIT, "H",
                           int(round(plan.stationarity_limit_deg * 1000)))
        results: dict[str, CalibrationResult] = {}
        todo = wheels
        while todo:  # a sensor whose poses do not fit (moved, platform not level, …) is calibrated again alone
            try:
                done, failed = self._calibrate_round(todo, plan, check)
            except PoseTableFullError as exc:  # retries used the sensor's 8 pose slots: start it again
                if not self._offer_retry(exc, f"the calibration of {', '.join(todo)}", check):
                    raise
                continue
            if failed:  # nothing of this round is stored unless the technician redoes the failed sensors
                first = failed[0][1]
                again = tuple(w for w, _ in failed)
                if not self._offer_retry(first, f"the calibration of {', '.join(again)}", check):
                    raise first
            results.update(self._store_all(done, check))
            todo = tuple(w for w, _ in failed)
        self._done("calibrate", t0)
        return {w: results[w] for w in wheels}

    def _calibrate_round(self, wheels: tuple[str, ...], plan: CalibrationPlan, check: Callable[[], None]
                         ) -> tuple[dict[str, CalibrationResult], list[tuple[str, ProcedureError]]]:
        """Platform, ZERO, every pose, the z-axis: the sensors whose poses fit, and those that do not (nothing stored).

        A pose whose turn came out too small is offered for a redo (those
        sensors only, turned again); the sensor's pose table keeps the
        rejected capture, so each redo uses one of its 8 slots.
        """
        cfg = self.ctx.config
        self._perform(Action.PLACE_ON_PLATFORM, wheels, 0.0, 0)
        self._progress("waiting for the sensors to rest on the platform")
        self._wait_settled(wheels, check)
        for w in wheels:
            self._zero_sensor(w)
        poses: dict[str, list[PoseRecord]] = {w: [] for w in wheels}
        slots = {w: 0 for w in wheels}  # poses in each sensor's table (ZERO cleared it)
        for i in range(plan.n_poses):
            todo = wheels
            while todo:
                if i > 0:
                    self._perform(Action.TURN, todo, plan.turns_deg[i - 1], i)
                    self._progress(f"pose {i}: waiting for the sensors to rest")
                    self._wait_settled(todo, check)
                self._progress(f"pose {i}: capturing {plan.samples_per_capture} samples")
                records = self._capture_all(todo, i, slots, plan, check)
                short: list[tuple[str, TurnTooSmallError]] = []
                for w in todo:
                    if i > 0:
                        got = _turn_between(poses[w][i - 1].euler_deg, records[w].euler_deg)
                        want = abs(((plan.turns_deg[i - 1] + 180.0) % 360.0) - 180.0)
                        if got < cfg.min_turn_deg and want >= cfg.min_turn_deg:
                            short.append((w, TurnTooSmallError(
                                f"pose {i} is only {got:.2f}° from pose {i - 1}; a turn of "
                                f"{plan.turns_deg[i - 1]:+.0f}° was expected (at least {cfg.min_turn_deg:g}°)",
                                wheel=w, hint=f"turn the sensor by {plan.turns_deg[i - 1]:+.0f}° and repeat "
                                              "the calibration",
                            )))
                            continue
                    poses[w].append(records[w])
                if short:
                    again = tuple(w for w, _ in short)
                    if not self._offer_retry(short[0][1], f"pose {i} of {', '.join(again)}", check):
                        raise short[0][1]
                    todo = again
                else:
                    todo = ()
            self._progress(f"pose {i} captured ({', '.join(wheels)})")
        results: dict[str, CalibrationResult] = {}
        failed: list[tuple[str, ProcedureError]] = []
        for w in wheels:
            try:
                results[w] = self._evaluate(w, poses[w])
            except (TurnTooSmallError, SensorMovedError, PlatformNotLevelError) as exc:
                failed.append((w, exc))
        return results, failed

    def _store_all(self, results: dict[str, CalibrationResult], check: Callable[[], None]
                   ) -> dict[str, CalibrationResult]:
        """Store each calibration in its sensor and use it from now on; returns them flagged stored."""
        results = dict(results)
        eng = self.ctx.engine
        for w in results:
            check()
            self._store(w, results[w])
            results[w] = replace(results[w], stored=True)
            frame = sensor_frame(np.array(results[w].k))
            # mypy cannot infer a lambda with default arguments (they bind w and frame now)
            eng.call(lambda w=w, frame=frame: eng.tracks[w].set_frame(  # type: ignore[misc]
                frame, results[w].sigma_deg, gravity=results[w].gravity))
            self.calibrations[w] = results[w]
            self.zeroed.discard(w)
            self.mounted.discard(w)
            self.runout_done.discard(w)
            self._event(EventKind.CALIBRATION_STORED,
                        f"z-axis stored: σ {format_sigma(results[w].sigma_deg, minimum=4)}°, "
                        f"residual {format_sigma(results[w].residual_deg, minimum=4)}°"
                        + (f", Theorem 1 differs by {format_sigma(t1, minimum=4)}°"
                           if (t1 := results[w].theorem1_vs_estimate_deg) is not None else ""),
                        wheel=w, result=results[w].to_dict())
        return results

    def _capture_all(self, wheels: tuple[str, ...], index: int, slots: dict[str, int], plan: CalibrationPlan,
                     check: Callable[[], None]) -> dict[str, PoseRecord]:
        attempts = {w: 0 for w in wheels}
        out: dict[str, PoseRecord] = {}
        pending = list(wheels)
        capture_s = plan.samples_per_capture / 100.0
        while pending:
            self._fault_gate(pending, f"the capture of pose {index}", check)  # the sensor refuses CAPTURE then
            t_start = time.time()
            for w in pending:
                attempts[w] += 1
                self.ctx.links[w].write(SensorObject.CALIBRATION, CalibrationSub.COMMAND, "B",
                                        CalibrationCommand.CAPTURE)
            states = self._poll_capture(pending, capture_s + 5.0, check)
            t_end = time.time()
            retry = []
            for w in pending:
                state = states[w]
                if state == CalibrationState.CAPTURED:
                    out[w] = self._read_pose(w, index, slots[w], attempts[w], t_start, t_end)
                    slots[w] += 1
                elif state == CalibrationState.NOT_STATIONARY:
                    if self._faulted((w,)):  # the fault spoiled the capture, not the technician
                        self._fault_gate((w,), f"the capture of pose {index} of {w}", check)
                        attempts[w] -= 1
                    elif attempts[w] >= plan.capture_attempts:
                        error = CaptureNotStillError(
                            f"pose {index}: the sensor was not still during {attempts[w]} capture attempts (state 0x81)",
                            wheel=w, hint="make sure nothing touches the sensor or the platform during a capture",
                        )
                        if not self._offer_retry(error, f"the capture of pose {index} of {w}", check):
                            raise error
                        attempts[w] = 0
                    else:
                        self._event(EventKind.WARNING, f"pose {index}: capture not still, repeating", wheel=w)
                    retry.append(w)
                elif state == CalibrationState.POSE_TABLE_FULL:
                    raise PoseTableFullError(
                        f"pose {index}: the sensor's pose table is full (state 0x82)",
                        wheel=w, hint="repeat the calibration (it starts with ZERO, which clears the table)",
                    )
                else:
                    raise ProcedureError(f"pose {index}: unexpected calibration state 0x{state:02X}", wheel=w)
            if retry:
                self._wait_settled(tuple(retry), check)
            pending = retry
        return out

    def _poll_capture(self, wheels: list[str], timeout_s: float, check: Callable[[], None]) -> dict[str, int]:
        deadline = time.monotonic() + timeout_s
        states: dict[str, int] = {}
        left = list(wheels)
        while left:
            check()
            for w in list(left):
                s = int(self.ctx.links[w].read(SensorObject.CALIBRATION, CalibrationSub.STATE, "B"))
                if s != CalibrationState.CAPTURING:
                    states[w] = s
                    left.remove(w)
            if left:
                if time.monotonic() > deadline:
                    raise ProcedureError(f"capture still running after {timeout_s:g} s", wheel=left[0],
                                         hint="check the sensor (capture state stuck at 1)")
                time.sleep(_POLL_S)
        return states

    def _read_pose(self, wheel: str, index: int, slot: int, attempts: int, t0: float, t1: float) -> PoseRecord:
        """Pose ``index`` of the procedure, in the sensor's table at ``slot`` (after redone poses: further on)."""
        link = self.ctx.links[wheel]
        count = int(link.read(SensorObject.CALIBRATION, CalibrationSub.POSE_COUNT, "B"))
        if count != slot + 1:
            raise ProcedureError(f"the pose table holds {count} poses after capture {index}; {slot + 1} expected",
                                 wheel=wheel, hint="another client may be calibrating this sensor; repeat")
        obj = pose_index(slot)
        e = tuple(float(link.read(obj, s, "i")) * POSE_DEG_PER_LSB for s in (PoseSub.YAW, PoseSub.PITCH, PoseSub.ROLL))
        std = float(link.read(obj, PoseSub.STD_DEV, "I")) * POSE_DEG_PER_LSB
        n = int(link.read(obj, PoseSub.SAMPLES, "H"))
        # the accelerometer over the pose (the gravity reference): the sensor's own mean of its last
        # samples-per-capture samples, latched now (the sensor still rests where it was captured), else
        # the mean of its PDO samples over the capture
        fine = link.read_full_res(max(n, 2)) if self.ctx.config.full_resolution and n >= 2 else None
        if fine is not None:
            return PoseRecord(index, e, std, n, tuple(float(x) for x in fine.accel_mean_g),  # type: ignore[arg-type]
                              attempts, accel_full_res=True, capture_s=(t0, t1))
        track = self.ctx.engine.tracks[wheel]
        acc = self.ctx.engine.call(lambda: track.accel_mean(t0, t1))
        a = None if acc is None else (float(acc[0]), float(acc[1]), float(acc[2]))
        return PoseRecord(index, e, std, n, a, attempts, capture_s=(t0, t1))  # type: ignore[arg-type]

    def _evaluate(self, wheel: str, poses: list[PoseRecord]) -> CalibrationResult:
        cfg = self.ctx.config
        eulers = np.array([p.euler_deg for p in poses])
        try:
            # the datasheet's gyro matrix and the bus LSB's quantisation bias (the residuals show neither);
            # a sensor with 0x2220 averages its own unrounded samples: its poses carry their 1e-4° step
            if all(p.accel_full_res for p in poses):
                floor = quantisation_bias_deg(0.0, POSE_DEG_PER_LSB)
            elif cfg.euler_noise_deg is not None:
                floor = quantisation_bias_deg(cfg.euler_noise_deg, EULER_DEG_PER_LSB)
            else:
                floor = max(quantisation_bias_deg(p.std_deg, EULER_DEG_PER_LSB) for p in poses)
            est: ZAxisEstimate = estimate_z_axis(
                eulers, gyro_scale_ppm=cfg.gyro_scale_ppm or 0.0, gyro_cross_axis_ppm=cfg.gyro_cross_axis_ppm or 0.0,
                pose_floor_deg=floor)
        except CalibrationError as exc:
            text = str(exc)
            if "too small" in text:
                raise TurnTooSmallError(text, wheel=wheel, hint="turn the sensor further (90° steps)") from None
            raise SensorMovedError(text, wheel=wheel, hint="lay the sensor flat and repeat the calibration") from None
        try:
            check_plausible(est, max_residual_deg=cfg.max_residual_deg, min_turn_deg=cfg.min_turn_deg)
        except CalibrationError as exc:
            text = str(exc)
            if "too small" in text:
                raise TurnTooSmallError(text, wheel=wheel, hint="turn the sensor further (90° steps)") from None
            raise SensorMovedError(
                text, wheel=wheel,
                hint="keep the sensor flat on a clean, flat platform and do not lift it while turning; repeat",
            ) from None
        tilt = platform_tilt_deg(poses, est.k)
        if tilt is not None and tilt > cfg.max_platform_tilt_deg:
            raise PlatformNotLevelError(
                f"the platform is {tilt:.2f}° out of level (limit {cfg.max_platform_tilt_deg:g}°)",
                wheel=wheel, hint="level the calibration platform and repeat the calibration",
            )
        t1k: tuple[float, float, float] | None = None
        t1diff: float | None = None
        ccw = next((p for p in poses[1:] if 10.0 < p.euler_deg[0] < 170.0), None)
        cw = next((p for p in poses[1:] if -170.0 < p.euler_deg[0] < -10.0), None)
        if ccw is not None and cw is not None:
            try:
                kt = theorem1_z_axis(ccw.euler_deg, cw.euler_deg)
                kt = kt if kt[2] >= 0 else -kt
                t1k = (float(kt[0]), float(kt[1]), float(kt[2]))
                t1diff = float(angle_between_deg(kt, est.k))
            except CalibrationError as exc:
                log.info("%s: Theorem 1 not computed: %s", wheel, exc)
        gravity: GravityReference | None = None
        if all(p.accel_g is not None for p in poses):
            noise = cfg.accel_noise_g
            try:
                gravity = fit_gravity_reference(eulers, np.array([p.accel_g for p in poses]), est.k)
                if all(p.accel_full_res for p in poses):  # the sensors' own means: their 1e-6 g steps
                    floor = quantisation_bias_deg(0.0, FULLRES_G_PER_LSB)
                elif noise is None:  # the bus LSB's bias, for the noise the residuals show per sample
                    n = min(p.samples for p in poses) or 1
                    floor = quantisation_bias_deg(gravity.sigma_pose_g * np.sqrt(n), ACCEL_G_PER_LSB)
                else:
                    floor = quantisation_bias_deg(noise, ACCEL_G_PER_LSB)
                gravity = fit_gravity_reference(eulers, np.array([p.accel_g for p in poses]), est.k, floor_g=floor)
            except CalibrationError as exc:
                log.info("%s: no gravity reference: %s", wheel, exc)
                gravity = None
        frame = sensor_frame(est.k)
        return CalibrationResult(
            wheel=wheel,
            k=tuple(float(x) for x in frame.k),  # type: ignore[arg-type]
            x_axis=tuple(float(x) for x in frame.i),  # type: ignore[arg-type]
            sigma_deg=float(est.sigma_deg),
            residual_deg=float(est.residual_deg),
            pose_residuals_deg=tuple(float(x) for x in est.pose_residuals_deg),
            turn_angles_deg=tuple(float(x) for x in est.turn_angles_deg),
            poses=tuple(poses),
            theorem1_k=t1k,
            theorem1_vs_estimate_deg=t1diff,
            platform_tilt_deg=tilt,
            stored=False,
            gravity=gravity,
        )

    def _store(self, wheel: str, r: CalibrationResult) -> None:
        """0x2200 in PRE-OPERATIONAL (the node refuses it otherwise), 0x1010 'save', NMT start."""
        link = self.ctx.links[wheel]
        link.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        try:
            values = list(r.k) + list(r.x_axis) + [r.sigma_deg]
            for sub, v in zip(range(CalResultSub.Z_X, CalResultSub.UNCERTAINTY + 1), values):
                link.write(SensorObject.CAL_RESULT, sub, "f", float(v))
            link.write(SensorObject.CAL_RESULT, CalResultSub.VALID, "B", 1)
            link.write(StdObject.STORE_PARAMETERS, 1, "I", STORE_SIGNATURE)
            if int(link.read(SensorObject.CAL_RESULT, CalResultSub.VALID, "B")) != 1:
                raise ProcedureError("the calibration did not read back as valid", wheel=wheel)
            link.calibration = StoredCalibration(r.k, r.x_axis, r.sigma_deg, True)
        finally:
            link.nmt(NmtCommand.START)

    # -- intrinsic IMU calibration (rare: factory, yearly; toecan.master.intrinsicstep) ----------

    def intrinsic_calibrate(self, wheels: str | Iterable[str] | None = None,
                            plan: IntrinsicPlan | None = None) -> dict[str, IntrinsicResult]:
        """The sensors on their faces on the platform, the fit on each node, stored; the z-axis must follow."""
        ws = self._wheels(wheels)
        return self._run("intrinsic", lambda: run_intrinsic(self, ws, plan or IntrinsicPlan()))

    # -- 2. zero -------------------------------------------------------------------

    def zero(self, wheels: str | Iterable[str] | None = None) -> ZeroResult:
        ws = self._wheels(wheels)
        return self._run("zero", lambda: self._zero(ws))

    def _zero(self, wheels: tuple[str, ...]) -> ZeroResult:
        t0 = self._begin("zero", wheels)
        check = self._guard(wheels)
        missing = [w for w in wheels if self.ctx.engine.tracks[w].frame is None]
        if missing:
            raise NotCalibratedError(f"no z-axis calibration for {', '.join(missing)}",
                                     hint="run the calibration first (it is stored in the sensor)")
        self._perform(Action.PLACE_IN_FIXTURE, wheels)
        self._progress("waiting for the sensors to rest in the fixture")
        self._wait_settled(wheels, check)
        for w in wheels:
            self._zero_sensor(w)
        self._progress("averaging the reference")

        def reference() -> dict[str, float]:
            self._wait_settled(wheels, check)
            fine = self._full_res(wheels, check)

            def take() -> dict[str, float]:
                out = {}
                for w in wheels:
                    tr = self.ctx.engine.tracks[w]
                    assert tr.estimator is not None
                    window = tr.estimator.window.estimate()  # the window set_reference takes
                    tr.set_reference(fine[w])
                    out[w] = window.sem_about_deg(tr.estimator.frame.k)
                return out

            return self.ctx.engine.call(take)

        sem = self._when_ready("the reference", reference, hint="keep the sensors still in the fixture")
        for w in wheels:
            self.zeroed.add(w)
            self.mounted.discard(w)
            self.runout_done.discard(w)
        dwell = self.ctx.config.fixture_dwell_s
        if dwell > 0:
            text = f"holding still {dwell:g} s for the gyro drift estimate"
            self._progress(text)
            start = time.monotonic()
            end = start + dwell
            shown = start
            while time.monotonic() < end:
                check()
                if self._faulted(wheels):  # the drift estimate gets no samples: the dwell starts again after it
                    self._fault_gate(wheels, "the fixture dwell", check)
                    start = shown = time.monotonic()
                    end = start + dwell
                time.sleep(min(0.05, max(end - time.monotonic(), 0.0)))
                now = time.monotonic()
                if now - shown >= 0.25:  # a progress bar's updates: events only, the operator heard it once
                    shown = now
                    self._event(EventKind.PROGRESS, text, step=self.step, fraction=min((now - start) / dwell, 1.0))
            self._event(EventKind.PROGRESS, text, step=self.step, fraction=1.0)  # the bar ends full
        drift = self.ctx.engine.call(lambda: {w: self.ctx.engine.tracks[w].estimator.drift.estimate()  # type: ignore[union-attr]
                                              for w in wheels})
        result = ZeroResult(
            wheels=wheels,
            reference_sem_deg=MappingProxyType(sem),
            drift_deg_per_s=MappingProxyType({w: drift[w][0] for w in wheels}),
            drift_sigma_deg_per_s=MappingProxyType({w: drift[w][1] for w in wheels}),
            dwell_s=dwell,
        )
        self.last_zero = result
        self._done("zero", t0)
        return result

    # -- 3. mount --------------------------------------------------------------------

    def mount(self, wheels: str | Iterable[str] | None = None) -> LiveReading:
        ws = self._wheels(wheels)
        return self._run("mount", lambda: self._mount(ws))

    def _mount(self, wheels: tuple[str, ...]) -> LiveReading:
        t0 = self._begin("mount", wheels)
        check = self._guard(wheels)
        missing = [w for w in wheels if w not in self.zeroed]
        if missing:
            raise StepOrderError(f"{', '.join(missing)} not zeroed", hint="zero all sensors in the fixture first")
        self._perform(Action.MOUNT, wheels)
        self._progress("waiting for the sensors to settle on the wheels")
        r = self._wait(wheels, lambda lw: lw.valid, "valid readings on the wheels", check)
        self.mounted.update(wheels)
        self.runout_done.difference_update(wheels)
        self._done("mount", t0)
        return r

    # -- 4. runout ---------------------------------------------------------------------

    def runout(self, wheels: str | Iterable[str] | None = None, angle_deg: float = 180.0) -> dict[str, RunoutResult]:
        ws = self._wheels(wheels)
        return self._run("runout", lambda: self._runout(ws, angle_deg))

    def _runout(self, wheels: tuple[str, ...], angle: float) -> dict[str, RunoutResult]:
        t0 = self._begin("runout", wheels)
        check = self._guard(wheels)
        missing = [w for w in wheels if w not in self.mounted]
        if missing:
            raise StepOrderError(f"{', '.join(missing)} not mounted", hint="mount the sensors first")
        eng = self.ctx.engine

        def clear() -> None:
            for w in wheels:
                tr = eng.tracks[w]
                tr.estimator.runout.clear()  # type: ignore[union-attr]
                tr.position = 0

        eng.call(clear)

        def first() -> None:
            self._wait(wheels, lambda lw: lw.valid, "valid readings", check)
            fine = self._full_res(wheels, check)

            def take() -> None:
                # (a re-anchored wheel's offsets cancel in the half-difference and stay in the mean)
                for w in wheels:
                    tr = eng.tracks[w]
                    tr.estimator.capture_runout(0, fine=tr.set_fine(fine[w]))  # type: ignore[union-attr]

            eng.call(take)

        self._when_ready("the first runout reading", first, hint="let the vehicle rest")
        self._progress("first runout reading taken")
        self._perform(Action.ROLL_WHEEL, wheels, angle)
        self._progress("waiting for the wheels to rest")

        def second() -> dict[str, RunoutResult]:
            self._wait(wheels, lambda lw: lw.settled and lw.alive and lw.reasons == (), "wheels at rest", check)
            fine = self._full_res(wheels, check)

            def take() -> dict[str, RunoutResult]:
                out = {}
                for w in wheels:
                    tr = eng.tracks[w]
                    est = tr.estimator
                    assert est is not None
                    est.capture_runout(1, fine=tr.set_fine(fine[w]))
                    tr.position = 1
                    out[w] = RunoutResult(w, est.runout.runout_heading_deg, est.runout.runout_camber_deg)
                return out

            return eng.call(take)

        result = self._when_ready("the second runout reading", second, hint="let the vehicle rest")
        self.runout_done.update(wheels)
        self.last_runout.update(result)
        self._done("runout", t0)
        return result

    # -- 5. measure ---------------------------------------------------------------------

    def measure(self, timeout_s: float | None = None) -> AlignmentResult:
        return self._run("measure", lambda: self._measure(timeout_s).result)

    def measure_reading(self, timeout_s: float | None = None) -> LiveReading:
        return self._run("measure", lambda: self._measure(timeout_s))

    def _measure(self, timeout_s: float | None) -> LiveReading:
        t0 = self._begin("measure", WHEELS)
        check = self._guard(WHEELS)
        missing = [w for w in WHEELS if w not in self.mounted]
        if missing:
            raise StepOrderError(f"{', '.join(missing)} not mounted", hint="zero and mount all four sensors first")
        try:
            r = self._final_reading(check, timeout_s)
        except SettleTimeoutError as exc:
            raise MeasurementError(exc.detail, hint=exc.hint) from None
        self._done("measure", t0)
        return r

    def _final_reading(self, check: Callable[[], None], timeout_s: float | None) -> LiveReading:
        """Valid readings on all four wheels, then (``full_resolution``) the same at the sensors' own resolution.

        A wheel whose window could not say "still" for a moment after the latch (a stall of the samples on a
        loaded machine) has dropped its latched window: its reading is from the PDOs' counts again. The
        windows are latched again then, within the step timeout; after it the reading at the PDOs'
        resolution stands (valid, and its σ includes that resolution)."""
        r = self._wait(WHEELS, lambda lw: lw.valid, "valid readings on all four wheels", check, timeout_s)
        if not self.ctx.config.full_resolution:
            return r
        eng = self.ctx.engine
        deadline = time.monotonic() + (self.ctx.config.step_timeout_s if timeout_s is None else timeout_s)

        def keep(fine: dict[str, FullResWindow | None]) -> None:
            for w in WHEELS:
                eng.tracks[w].set_fine(fine[w])

        while True:
            fine = self._full_res(WHEELS, check)
            eng.call(lambda: keep(fine))  # noqa: B023 (called at once)
            r = self._wait(WHEELS, lambda lw: lw.valid, "valid readings on all four wheels", check, timeout_s)
            dropped = [w for w in WHEELS if fine[w] is not None and not r.wheels[w].full_resolution]
            if not dropped:
                return r
            if time.monotonic() >= deadline:
                log.info("%s: no full-resolution window held still until a reading; PDO resolution",
                         ", ".join(dropped))
                return r
            log.info("%s: the full-resolution window was dropped (not still for a moment); latching again",
                     ", ".join(dropped))

    def _full_res(self, wheels: tuple[str, ...], check: Callable[[], None]) -> dict[str, FullResWindow | None]:
        """Each sensor's full-resolution mean of the master's window (0x2220, latched now), or None per
        wheel where it is off in the config or the sensor has none (its PDOs then); each stamped with
        its window's mean time on the master's clock (the last sample then, less half a window).

        The SDO burst may hold samples up (a SYNC answered late, a window that cannot say "still" for a
        moment): the wheels are waited for to settle again before the caller uses the means."""
        cfg = self.ctx.config
        out: dict[str, FullResWindow | None] = {w: None for w in wheels}
        if not cfg.full_resolution:
            return out
        for w in wheels:
            fine = self.ctx.links[w].read_full_res(cfg.window_samples)
            last_t = self.ctx.engine.tracks[w].last_t  # (a float the readings thread writes: read as is)
            if fine is not None and last_t is not None:
                half = 0.5 * (cfg.window_samples - 1) / cfg.sample_rate_hz
                out[w] = replace(fine, t_mean_s=last_t - half)
        if any(f is not None for f in out.values()):
            self._wait_settled(wheels, check)
        return out

    # -- 6. caster ---------------------------------------------------------------------

    def caster(self, plan: CasterPlan | None = None) -> CasterResult:
        """The caster sweep of the front wheels (``toecan.master.caster``); all four mounted first."""
        return self._run("caster", lambda: run_sweep(self, plan or self.ctx.config.caster))
    # -- 7. live toe adjustment -----------------------------------------------------------

    def adjust_toe(self, wheel: str, target_deg: float, tolerance_deg: float,
                   timeout_s: float | None = None) -> AdjustResult:
        ws = self._wheels(wheel)
        if len(ws) != 1:
            raise ProcedureError("a live adjustment is of one wheel", hint="name one of FL, FR, RL, RR")
        for name, v in (("target_deg", target_deg), ("tolerance_deg", tolerance_deg)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ProcedureError(f"{name} must be a finite number of degrees, got {v!r}")
        if tolerance_deg <= 0:
            raise ProcedureError(f"tolerance_deg must be positive, got {tolerance_deg!r}")
        return self._run("adjust", lambda: self._adjust_toe(ws[0], float(target_deg), float(tolerance_deg),
                                                            timeout_s))

    def _adjust_toe(self, wheel: str, target: float, tolerance: float, timeout_s: float | None) -> AdjustResult:
        t0 = self._begin("adjust", (wheel,))
        check = self._guard(WHEELS)  # the thrust line needs the rear wheels
        missing = [w for w in WHEELS if w not in self.mounted]
        if missing:
            raise StepOrderError(f"{', '.join(missing)} not mounted", hint="zero and mount all four sensors first")
        eng = self.ctx.engine
        before = self._wait(WHEELS, lambda lw: lw.valid, "valid readings on all four wheels", check, timeout_s)
        asked = target - float(before.result.toe_thrust_deg[wheel])
        track = eng.tracks[wheel]
        eng.call(track.begin_adjust)
        try:
            self._progress(f"live adjustment of {wheel}: drift frozen, the live toe follows the tie rod")
            self._perform(Action.ADJUST_TOE, (wheel,), asked, target_deg=target, tolerance_deg=tolerance)
            # the turn is over when the technician says so; the wheel at rest for a whole window after that
            # (its window then holds no sample of the turn) before the drift estimator takes samples again
            done = self._wait((wheel,), lambda lw: lw.valid, f"a valid reading of {wheel}", check, timeout_s)
            self._wait((wheel,), lambda lw: lw.valid and lw.still, f"{wheel} at rest after the adjustment", check,
                       timeout_s, since_t_s=done.t_s + self.ctx.config.window_s)
        finally:
            eng.call(track.end_adjust)
        after = self._final_reading(check, timeout_s)
        result = AdjustResult(wheel, target, tolerance, asked, before.result, after.result, after)
        self._done("adjust", t0, wheel=wheel, toe_before_deg=result.toe_before_deg,
                   toe_after_deg=result.toe_after_deg)
        return result
