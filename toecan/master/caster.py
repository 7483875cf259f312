"""The caster sweep: a procedure step that swings the front wheels and measures their steering axes.

The product's procedure (``CasterPlan``, the math in ``toecan.steering``):

1. Brake lock (the pedal depressor: the wheels must not roll while they
   steer), then the sensor heads locked to their clamps if the plan says so
   (a pendulum head hides the knuckle's rotation about the spindle).
2. Straight ahead: all four sensors at rest, the centre pose captured (the
   live window of each front sensor: mean Euler set, mean acceleration;
   the rear sensors' heading for the "moved" check).
3. A left turn until FL (the inner wheel) is at ``+sweep_deg``, a right turn
   until FR is at ``−sweep_deg``, then back to straight ahead; each turn is
   guided live: while the technician turns, the front wheels' steer angle
   (the heading of the latest sample against the centre pose) is published
   (``SweepState``, master object 0x3027, PROGRESS events, an operator's
   optional ``steer_feedback``) and "stop, you are there" once the wheel is
   within ``stop_window_deg`` of the target. After each turn the wheels come
   to rest and the pose is captured.
4. The heads unlocked again, the readings valid again; caster and SAI per front wheel from the poses
   (``toecan.steering.steering_axis``, the plan's method), included angle,
   cross caster/SAI and, when the sweep reached 20°, toe-out on turns
   (``toecan.steeringresult.SteeringResult``).

Errors follow the procedure's pattern (``ProcedureError`` subclasses,
offered for a redo that keeps what is done): a turn more than
``max_short_deg`` short of the target (``TurnTooSmallError``, redo that
turn), a wheel not at rest in time (``SettleTimeoutError``, from the
wait), a sweep whose end pose is not back at the centre
(``NotCentredError``, redo the sweep), a rear sensor whose heading or
camber changed (``SensorMovedError``: the vehicle rolled, redo the sweep),
poses that are not one rotation about one axis (``SensorMovedError``: head
not locked, clamp slipped).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from toecan.alignment import WHEELS, Quantity
from toecan.calibration import quantisation_bias_deg
from toecan.protocol import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB, SweepPhase
from toecan.steering import SteeringError, steering_axis, toe_out_on_turns
from toecan.steeringresult import FRONT_WHEELS, SteeringResult

from .config import CasterPlan
from .errors import (
    NodeLostError,
    NotCentredError,
    ProcedureError,
    SensorMovedError,
    SettleTimeoutError,
    StepOrderError,
    TurnTooSmallError,
)
from .events import EventKind
from .operator import Action

if TYPE_CHECKING:
    from .procedure import Procedure

__all__ = ["SweepPose", "SweepState", "CasterResult", "run_sweep", "METHOD_CODES"]

log = logging.getLogger("toecan.master.caster")

REAR_WHEELS = ("RL", "RR")
#: The plan's method → 0x3027 sub7.
METHOD_CODES: Mapping[str, int] = MappingProxyType({"direct": 1, "camber_change": 2})
#: Inner wheel and sign of each turn: a left turn swings FL out to +sweep, a right turn FR to −sweep.
_TURNS: tuple[tuple[Literal["left", "right"], str, float], ...] = (("left", "FL", +1.0), ("right", "FR", -1.0))


@dataclass(frozen=True)
class SweepPose:
    """One still pose of a front wheel (or the rear wheels' check values) in the sweep.

    ``label``: centre, left, right, return. ``steer_deg``: heading change from
    the centre pose (+ = left). ``euler_deg``/``accel_g``: the live window's
    mean Euler set (G → G0) and mean acceleration (g, in G), with their
    standard errors; ``t_s`` the window's mean time.
    """

    wheel: str
    label: str
    heading_deg: float
    heading_sigma_deg: float
    camber_deg: float
    camber_sigma_deg: float
    steer_deg: float
    euler_deg: tuple[float, float, float]
    euler_sem_deg: float
    accel_g: tuple[float, float, float]
    accel_sem_g: float
    t_s: float
    anchor: tuple[bool, float] = (False, 0.0)  # (re-anchored, its heading offset): a change = lost meanwhile


@dataclass(frozen=True)
class SweepState:
    """The sweep as a lift controller follows it (0x3027): phase, target, live steer angles, "you are there"."""

    phase: SweepPhase = SweepPhase.IDLE
    target_deg: float = 0.0
    steer_deg: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({w: math.nan for w in FRONT_WHEELS}))
    at_target: bool = False
    counter: int = 0


@dataclass(frozen=True)
class CasterResult:
    """The sweep's outcome: the results (``steering``), the steering axes behind them, the poses."""

    steering: SteeringResult
    axes: Mapping[str, Any]  # wheel → toecan.steering.SteeringAxis
    poses: Mapping[str, tuple[SweepPose, ...]]
    rear_change_deg: Mapping[str, float]
    plan: CasterPlan
    duration_s: float

    def to_dict(self) -> dict[str, Any]:
        """A summary for reports' ``meta``: method, sweep, each wheel's steer angles, residual, rear change."""
        return {
            "method": self.plan.method,
            "sweep_deg": self.plan.sweep_deg,
            "heads_locked": self.plan.lock_heads,
            "wheels": {w: {"steer_deg": [round(p.steer_deg, 3) for p in self.poses[w]],
                           "residual_deg": round(float(getattr(self.axes[w], "residual_deg", math.nan)), 5)}
                       for w in FRONT_WHEELS if w in self.axes},
            "rear_change_deg": {w: round(v, 4) for w, v in self.rear_change_deg.items()},
            "duration_s": round(self.duration_s, 1),
        }


def _state(proc: Procedure, **changes: Any) -> None:
    old: SweepState = proc.sweep_state
    proc.sweep_state = SweepState(**{**old.__dict__, **changes})


def run_sweep(proc: Procedure, plan: CasterPlan) -> CasterResult:
    """The caster step (module docstring); ``proc`` is the master's ``Procedure``."""
    t0 = proc._begin("caster", WHEELS)
    check = proc._guard(WHEELS)
    missing = [w for w in WHEELS if w not in proc.mounted]
    if missing:
        raise StepOrderError(f"{', '.join(missing)} not mounted",
                             hint="mount all four sensors (runout done) before the caster sweep")
    _state(proc, phase=SweepPhase.PREPARING, target_deg=0.0, at_target=False)
    try:
        proc._perform(Action.LOCK_BRAKE, FRONT_WHEELS, 0.0, 0)
        if plan.lock_heads:
            proc._perform(Action.LOCK_HEADS, FRONT_WHEELS, 0.0, 1)
        while True:  # a sweep that did not come back, or a vehicle that rolled, is swept again whole
            try:
                result = _sweep(proc, plan, check, t0)
                break
            except (NotCentredError, SensorMovedError) as exc:
                if not proc._offer_retry(exc, "the caster sweep", check):
                    raise
        if plan.lock_heads:
            proc._perform(Action.UNLOCK_HEADS, FRONT_WHEELS, 0.0, 99)
        # the step ends with the readings live again (a freed head swings down to hang level)
        proc._progress("waiting for valid readings after the sweep")
        proc._wait(WHEELS, lambda lw: lw.valid, "valid readings after the caster sweep", check)
    except BaseException:
        _state(proc, phase=SweepPhase.FAILED, at_target=False)
        raise
    proc.last_caster = result
    _state(proc, phase=SweepPhase.DONE, target_deg=0.0, at_target=False,
           counter=(proc.sweep_state.counter + 1) & 0xFF)
    s = result.steering
    proc._done("caster", t0, steering=s.to_dict())
    log.info("caster sweep: caster FL %.3f FR %.3f, SAI FL %.3f FR %.3f", s.value("caster_deg", "FL"),
             s.value("caster_deg", "FR"), s.value("sai_deg", "FL"), s.value("sai_deg", "FR"))
    return result


def _sweep(proc: Procedure, plan: CasterPlan, check: Callable[[], None], t0: float) -> CasterResult:
    index = 2
    centre = _capture(proc, plan, "centre", None, check)
    poses: dict[str, list[SweepPose]] = {w: [centre[w]] for w in FRONT_WHEELS}
    rear0 = {w: centre[w] for w in REAR_WHEELS}
    for label, inner, sign in _TURNS:
        target = sign * plan.sweep_deg
        while True:
            _steer(proc, plan, (inner,), target, centre, index, check)
            index += 1
            got = _capture(proc, plan, label, centre, check)
            _check_rear(plan, rear0, got)
            steer = got[inner].steer_deg
            if sign * steer < plan.sweep_deg - plan.max_short_deg:
                error = TurnTooSmallError(
                    f"the {label} turn reached {steer:+.2f}° at {inner}; {target:+.0f}° was asked "
                    f"(at least {plan.sweep_deg - plan.max_short_deg:g}° to the {label})", wheel=inner,
                    hint=f"turn the steering further to the {label}, until told to stop")
                if proc._offer_retry(error, f"the {label} turn", check):
                    continue
                raise error
            break
        for w in FRONT_WHEELS:
            poses[w].append(got[w])
    _steer(proc, plan, FRONT_WHEELS, 0.0, centre, index, check)
    end = _capture(proc, plan, "return", centre, check)
    _check_rear(plan, rear0, end)
    for w in FRONT_WHEELS:
        off = end[w].steer_deg
        limit = max(plan.centre_limit_deg, 4.0 * math.hypot(end[w].heading_sigma_deg, centre[w].heading_sigma_deg))
        if abs(off) > limit:
            raise NotCentredError(
                f"the sweep ended {off:+.2f}° from its centre pose (limit {limit:.2f}°)", wheel=w,
                hint="turn the steering back to straight ahead when told, and let go; the sweep is repeated")
        poses[w].append(end[w])
    rear_change = {w: abs(end[w].heading_deg - rear0[w].heading_deg) for w in REAR_WHEELS}
    steering, axes = _estimate(proc, plan, poses, centre)
    return CasterResult(steering, MappingProxyType(axes), MappingProxyType({w: tuple(p) for w, p in poses.items()}),
                        MappingProxyType(rear_change), plan, time.monotonic() - t0)


def _check_rear(plan: CasterPlan, rear0: Mapping[str, SweepPose], now: Mapping[str, SweepPose]) -> None:
    """A rear sensor whose heading changed since the centre pose: the vehicle moved.

    The heading only: the camber of a still rear wheel carries the gravity estimate's noise, which a
    camber limit tight enough to see a move would mistake for one. (A step by the wheel's runout that
    was seen here came from a pose snapped while its window was in transition, uncompensated: fixed in
    ``WheelEstimator.reading`` and ``_capture``.)
    """
    for w in REAR_WHEELS:
        a, b = rear0[w], now[w]
        d = b.heading_deg - a.heading_deg
        s = math.hypot(a.heading_sigma_deg, b.heading_sigma_deg)
        limit = max(plan.rear_limit_deg, 4.0 * s) if math.isfinite(s) else plan.rear_limit_deg
        if abs(d) > limit:
            raise SensorMovedError(
                f"the rear sensor's heading changed by {d:+.3f}° during the caster sweep (limit {limit:.3f}°): "
                f"the vehicle moved", wheel=w,
                hint="lock the brakes with the pedal depressor and keep the vehicle still; the sweep is repeated")


def _capture(proc: Procedure, plan: CasterPlan, label: str, centre: Mapping[str, SweepPose] | None,
             check: Callable[[], None]) -> dict[str, SweepPose]:
    """All four at rest, then each wheel's live window: the pose (``steer_deg`` against ``centre``)."""
    _state(proc, phase=SweepPhase.HOLDING, at_target=False)
    proc._progress(f"{label}: waiting for the wheels to rest")
    eng = proc.ctx.engine
    cfg = proc.ctx.config

    def snap() -> dict[str, SweepPose] | list[str]:
        """The poses, or the wheels whose window is in transition now (the reading the wait saw was
        published before the snapshot: a stall, a gap or a motion since can leave a window that cannot
        say "still"; its numbers are not a pose)."""
        readings, moving = {}, []
        for w in WHEELS:  # each reading computed once: its check here, its numbers below
            tr = eng.tracks[w]
            r = tr.estimator.reading(tr.position) if tr.estimator is not None else None
            if r is None or not (r.valid and tr.settled):
                moving.append(w)
            readings[w] = r
        if moving:
            return moving
        out = {}
        for w in WHEELS:
            tr = eng.tracks[w]
            est = tr.estimator
            r = readings[w]
            assert est is not None and r is not None
            win = est.window.estimate()
            gravity = tr.gravity
            accel = np.asarray(win.accel_mean_g, float) - (np.asarray(gravity.bias_g, float) if gravity is not None
                                                           else 0.0)
            e_floor = quantisation_bias_deg(cfg.euler_noise_deg if cfg.euler_noise_deg is not None
                                            else float(np.max(win.std_deg)), EULER_DEG_PER_LSB,
                                            observed=cfg.euler_noise_deg is None)
            a_floor = quantisation_bias_deg(cfg.accel_noise_g if cfg.accel_noise_g is not None
                                            else float(np.max(win.accel_std_g)), ACCEL_G_PER_LSB,
                                            observed=cfg.accel_noise_g is None)
            h0 = centre[w].heading_deg if centre is not None else r.heading_deg
            out[w] = SweepPose(
                w, label, float(r.heading_deg), float(r.heading_sigma_deg), float(r.camber_deg),
                float(r.camber_sigma_deg), float(r.heading_deg - h0),
                (float(win.euler_mean_deg[0]), float(win.euler_mean_deg[1]), float(win.euler_mean_deg[2])),
                float(math.hypot(float(np.max(win.sem_deg)), e_floor)),
                (float(accel[0]), float(accel[1]), float(accel[2])),
                float(math.hypot(float(np.max(win.accel_sem_g)), a_floor)), float(win.t_mean_s),
                (bool(tr.reanchored), float(tr.reanchor_offset_deg)))
        return out

    timeout = cfg.step_timeout_s if plan.rest_timeout_s is None else plan.rest_timeout_s
    deadline = time.monotonic() + timeout
    while True:
        reading = proc._wait(WHEELS, lambda lw: lw.settled and lw.valid, f"the wheels at rest ({label})", check,
                             plan.rest_timeout_s)
        got = eng.call(snap)
        if isinstance(got, dict):
            break
        if time.monotonic() > deadline:
            raise SettleTimeoutError(f"the wheels at rest ({label}) not held for a pose within {timeout:g} s "
                                     f"({'; '.join(f'{w}: in transition' for w in got)})",
                                     wheel=got[0] if len(got) == 1 else None,
                                     hint="make sure the sensors rest undisturbed")
    poses = got
    if centre is not None:
        for w in WHEELS:  # lost and back since the centre pose: its heading continues on an assumption
            if poses[w].anchor != centre[w].anchor:
                raise NodeLostError(
                    "sensor lost during the caster sweep (its heading was re-anchored assuming it did not move)",
                    wheel=w, hint="check its power and cable, then repeat the caster sweep")
    proc._event(EventKind.PROGRESS, f"{label} pose captured: " + ", ".join(
        f"{w} {poses[w].steer_deg:+.2f}°" for w in FRONT_WHEELS), step=proc.step, pose=label,
        steer_deg={w: poses[w].steer_deg for w in FRONT_WHEELS}, epoch=reading.epoch)
    return poses


def _steer(proc: Procedure, plan: CasterPlan, wheels: tuple[str, ...], target: float,
           centre: Mapping[str, SweepPose], index: int, check: Callable[[], None]) -> None:
    """Ask for a steering turn to ``target`` at ``wheels`` and guide it live until the operator is done."""
    _state(proc, phase=SweepPhase.TURNING, target_deg=target, at_target=False)
    stop = threading.Event()
    guide = threading.Thread(target=_guide, args=(proc, plan, wheels, target, centre, stop),
                             name="toecan-caster-guide", daemon=True)
    guide.start()
    try:
        proc._perform(Action.STEER, wheels, target, index)
    finally:
        stop.set()
        guide.join(timeout=2.0)
    check()


def _guide(proc: Procedure, plan: CasterPlan, wheels: tuple[str, ...], target: float,
           centre: Mapping[str, SweepPose], stop: threading.Event) -> None:
    """While the technician turns: the live steer angle, and "stop, you are there" once within the window."""
    eng = proc.ctx.engine
    feedback = getattr(proc.ctx.operator(), "steer_feedback", None)
    was_there = False
    last_told = 0.0
    try:
        while not stop.wait(plan.feedback_s):
            heads = eng.call(lambda: {w: eng.tracks[w].heading_now_deg() for w in FRONT_WHEELS}, timeout_s=2.0)
            steer = {w: heads[w] - centre[w].heading_deg for w in FRONT_WHEELS}
            there = all(math.isfinite(steer[w]) and abs(steer[w] - target) <= plan.stop_window_deg for w in wheels)
            _state(proc, steer_deg=MappingProxyType(steer), at_target=there)
            now = time.monotonic()
            if there != was_there or now - last_told >= 1.0:
                where = ", ".join(f"{w} {steer[w]:+.1f}°" for w in wheels)
                text = (f"stop, you are there: {where}" if there else f"{where} (target {target:+.0f}°)")
                proc._event(EventKind.PROGRESS, text, step=proc.step, steer_deg=steer, target_deg=target,
                            at_target=there)
                if callable(feedback):
                    feedback(text, there)
                was_there, last_told = there, now
    except Exception:  # the guide only informs: a failure here must not end the step
        log.exception("caster sweep: live steer feedback failed")


def _estimate(proc: Procedure, plan: CasterPlan, poses: Mapping[str, list[SweepPose]],
              centre: Mapping[str, SweepPose]) -> tuple[SteeringResult, dict[str, Any]]:
    """Caster and SAI per front wheel (``toecan.steering``), then the derived results."""
    eng = proc.ctx.engine
    cfg = proc.ctx.config
    latest = eng.latest
    thrust, thrust_sigma = 0.0, 0.0
    if latest is not None and latest.result.valid["thrust_angle_deg"]:
        thrust = float(latest.result.thrust_angle_deg)
        thrust_sigma = float(latest.result.sigma["thrust_angle_deg"])
    frames = eng.call(lambda: {w: (eng.tracks[w].frame, None if eng.tracks[w].estimator is None
                                   else eng.tracks[w].estimator.R_ref) for w in FRONT_WHEELS})  # type: ignore[union-attr]
    axes: dict[str, Any] = {}
    caster: dict[str, Quantity] = {}
    sai: dict[str, Quantity] = {}
    camber: dict[str, Quantity] = {}
    for w in FRONT_WHEELS:
        ps = poses[w][:-1]  # centre, left, right (the return pose only checks the centre)
        frame, R_ref = frames[w]
        if frame is None or R_ref is None:
            raise ProcedureError("no calibration or reference for the caster sweep", wheel=w,
                                 hint="calibrate and zero the sensor first")
        try:
            axis = steering_axis(
                w, [p.euler_deg for p in ps], [p.accel_g for p in ps], frame, R_ref,
                method=plan.method, thrust_deg=thrust, euler_sem_deg=[p.euler_sem_deg for p in ps],
                accel_sem_g=[p.accel_sem_g for p in ps], vertical_sigma_deg=centre[w].camber_sigma_deg,
                heading_sigma_deg=thrust_sigma, frame_yaw_sigma_deg=plan.frame_yaw_sigma_deg,
                pose_times_s=[p.t_s for p in ps],
                gyro_bias_sigma_deg_per_h=cfg.bias_prior_deg_per_h or 0.0, gyro_scale_ppm=cfg.gyro_scale_ppm or 0.0,
                gyro_cross_axis_ppm=cfg.gyro_cross_axis_ppm or 0.0,
                # the accelerometer's matrix scales the camber change's tilts; the direct method's vertical is
                # gravity-referenced (toecan.steering: leave them at 0 there)
                accel_scale_ppm=plan.accel_scale_ppm if plan.method == "camber_change" else 0.0,
                accel_cross_axis_ppm=plan.accel_cross_axis_ppm if plan.method == "camber_change" else 0.0)
        except SteeringError as exc:
            text = str(exc)
            if "too small" in text:
                raise TurnTooSmallError(text, wheel=w, hint="turn the steering further, until told to stop") from None
            raise SensorMovedError(text, wheel=w, hint="lock the sensor head to its clamp and the brakes, keep the "
                                   "wheel still at each pose; the sweep is repeated") from None
        axes[w] = axis
        caster[w] = Quantity(float(axis.caster_deg), float(axis.caster_sigma_deg), True)
        sai[w] = Quantity(float(axis.sai_deg), float(axis.sai_sigma_deg), True)
        camber[w] = Quantity(centre[w].camber_deg, centre[w].camber_sigma_deg, True)
    toot: dict[str, Quantity] = {}
    inner_at = math.nan
    if plan.measures_toe_out_on_turns:
        inners = []
        for i, (turn, inner, _) in enumerate(_TURNS, start=1):
            outer = "FR" if inner == "FL" else "FL"
            pi, po = poses[inner][i], poses[outer][i]
            try:
                t = toe_out_on_turns(turn, abs(pi.steer_deg), abs(po.steer_deg),
                                     inner_sigma_deg=math.hypot(pi.heading_sigma_deg, centre[inner].heading_sigma_deg),
                                     outer_sigma_deg=math.hypot(po.heading_sigma_deg, centre[outer].heading_sigma_deg),
                                     at_inner_deg=plan.toot_deg)
            except SteeringError as exc:
                proc._event(EventKind.WARNING, f"toe-out on turns ({turn}) not measured: {exc}", step=proc.step)
                continue
            toot[turn] = Quantity(float(t.outer_at_deg), float(t.outer_at_sigma_deg), True)
            inners.append(float(t.at_inner_deg))
        inner_at = float(np.mean(inners)) if inners else math.nan
    steering = SteeringResult.from_wheels(caster, sai, camber, toe_out_on_turns=toot, toot_inner_deg=inner_at,
                                          method=plan.method, sweep_deg=plan.sweep_deg)
    return steering, axes
