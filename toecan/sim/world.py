"""The world a simulated sensor lives in: where its housing is, and what the technician does with it.

The housing S rests in places (``toecan.sim.motion``: the platform, the
zeroing fixture, a wheel) and moves between them along smooth motions. A
``World`` keeps that motion plan and answers the truth questions the IMU
model needs (housing pose, whether it moves, its linear acceleration at any
time), and each technician action is one method here that turns the current
place into a new one and schedules the motion to it.

It knows nothing of the IMU's errors: the IMU model may annotate each new
motion (``annotate(new, previous)``: the scale-factor error along its path), and the sensor
that composes both says when a new motion may start (``timing``). Seeded
choices (carrying direction, wobble axis, runout phase, the knock) come from
the world's own random stream, so they never shift the IMU's noise.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from toecan.errors import ToecanError
from toecan.geometry import T_phi, T_psi, rotation_about
from toecan.sim.knuckle import front_steer_deg, head_offset_W, knuckle_angle_deg, pendulum_angle_deg
from toecan.sim.motion import (
    WHEEL_RADIUS_M,
    WHEELS,
    MotionSegment,
    Place,
    PlatformPlace,
    WheelPlace,
    interpolating_path,
    matrix_to_rotvec,
    rotvec_to_matrix,
    smooth_step,
)

__all__ = ["SimStateError", "WheelTruth", "World", "check_number"]

Array = NDArray[np.float64]
log = logging.getLogger("toecan.sim")

_TRANSFER_M = 1.5  # how far a technician carries a sensor between places
_BUMP_JOLT_DEG = 1.0  # how far a knock rocks the housing, peak
_BUMP_TRAVEL_M = 0.01
TRANSFERS = ("place_on_platform", "place_in_fixture", "mount")


class SimStateError(ToecanError, RuntimeError):
    """A technician action that makes no sense where the sensor is (e.g. turn() on a wheel)."""


@dataclass(frozen=True)
class WheelTruth:
    """What a sensor mounted on a wheel truly sees (degrees); heading/camber include runout at the current α.

    Heading and camber are those straight ahead; ``steer_deg`` (left positive) and ``knuckle_deg`` say how
    far the wheel is steered, ``caster_deg``/``sai_deg`` its steering axis (against the vehicle body).
    """

    wheel: str
    toe_deg: float
    camber_deg: float
    runout_deg: float
    runout_phase_deg: float
    vehicle_yaw_deg: float
    alpha_deg: float
    housing_heading_deg: float
    housing_camber_deg: float
    caster_deg: float = 0.0
    sai_deg: float = 0.0
    steer_deg: float = 0.0
    knuckle_deg: float = 0.0
    head_locked: bool = False


def check_number(name: str, value: object, *, lo: float | None = None, hi: float | None = None) -> float:
    """``value`` as a finite float within [lo, hi], or a clear TypeError/ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be >= {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} must be <= {hi:g}, got {v:g}")
    return v


Path = Callable[[Array], Array]


def tie_rod_change(place: WheelPlace, delta_toe_deg: float) -> tuple[float, float]:
    """(toe, camber) of ``place``'s wheel after a tie-rod turn that changes its toe by ``delta_toe_deg``.

    A front wheel turns about its steering axis (``toecan.sim.knuckle``: caster and SAI, the knuckle angle
    that changes the wheel's heading by exactly the toe change): its camber changes with caster (about
    sin(caster) per degree of toe); the wheel frame's turn about its own axle that a tilted axis adds is
    absorbed by the pendulum head (and would shift the runout phase by as much: left out). A rear wheel's
    toe link turns it about the vertical: camber unchanged. Straight-ahead values (``steer_deg`` stays).
    """
    toe = place.toe_deg + delta_toe_deg
    if not place.steers:
        return toe, place.camber_deg
    W0 = place.wheel_pose()
    knuckle = knuckle_angle_deg(place.axis_W, W0, place.side * delta_toe_deg)
    W1 = rotation_about(place.axis_W, float(knuckle)) @ W0
    # W = Rz(h)·Rx(roll)·Ry(β): the axle's (column y's) height is sin(roll); camber = side·roll
    roll = math.degrees(math.asin(max(-1.0, min(1.0, float(W1[2, 1])))))
    return toe, place.side * roll


class World:
    """The motion plan of one housing: the place it rests in and the motions queued to get there.

    ``timing()`` returns ``(earliest_start_s, state_time_s)``: a new motion
    starts no earlier than the first, and motions that ended before the one
    governing the second can no longer be sampled and are dropped.
    """

    def __init__(
        self,
        start: Place,
        rng: np.random.Generator,
        *,
        name: str,
        timing: Callable[[], tuple[float, float]],
        annotate: Callable[[MotionSegment, MotionSegment], None] | None = None,
    ) -> None:
        if not isinstance(start, (PlatformPlace, WheelPlace)):
            raise TypeError(f"place must be a PlatformPlace or WheelPlace, got {type(start).__name__}")
        self.name = name
        self._rng = rng
        self._timing = timing
        self._annotate = annotate
        self.place: Place = start
        R0 = start.pose()
        self.segments: list[MotionSegment] = [
            MotionSegment("initial", 0.0, 0.0, lambda u: R0, R0, R0, place_after=start)
        ]

    # ------------------------------------------------------------------ truth

    @property
    def busy_until_s(self) -> float:
        """Time at which the last queued motion ends."""
        return self.segments[-1].t_end_s

    def where(self) -> str:
        p = self.place
        if isinstance(p, WheelPlace):
            return f"on wheel {p.wheel}"
        return "in the fixture" if p.fixture else "on the platform"

    def wheel_truth(self) -> WheelTruth | None:
        """The wheel the sensor is (or is being) mounted on, with runout at the current α; None off a wheel."""
        p = self.place
        if not isinstance(p, WheelPlace):
            return None
        return WheelTruth(
            p.wheel,
            p.toe_deg,
            p.camber_deg,
            p.runout_deg,
            p.runout_phase_deg,
            p.vehicle_yaw_deg,
            p.alpha_deg,
            float(p.housing_heading_deg(p.alpha_deg)),
            float(p.housing_camber_deg(p.alpha_deg)),
            p.caster_deg,
            p.sai_deg,
            p.steer_deg,
            float(p.knuckle_deg()),
            p.head_lock_deg is not None,
        )

    def placement_at(self, t_s: float) -> str:
        """Where the sensor is at ``t_s``: "hand" (carried between places), "platform", "fixture" or "wheel"."""
        t = np.array([t_s])
        seg, _ = self.segment_groups(t)[0]
        if seg.kind in TRANSFERS and bool(seg.moving(t)[0]):
            return "hand"
        # turns, rolls and bumps keep the sensor where it is, so the place after them says where
        place = seg.place_after
        if isinstance(place, WheelPlace):
            return "wheel"
        return "fixture" if isinstance(place, PlatformPlace) and place.fixture else "platform"

    def segment_groups(self, times: Array) -> list[tuple[MotionSegment, NDArray[np.bool_]]]:
        """The motions governing ``times`` (increasing), each with the mask of the times it governs."""
        t0s = np.array([s.t0_s for s in self.segments])
        idx = np.clip(np.searchsorted(t0s, times, side="right") - 1, 0, None)
        if idx.size and idx[0] == idx[-1]:
            return [(self.segments[int(idx[0])], np.ones(times.shape, dtype=bool))]
        return [(self.segments[int(i)], idx == i) for i in np.unique(idx)]

    def pose_at(self, times: Array) -> Array:
        """R_WS (n, 3, 3) at ``times``."""
        out = np.empty(times.shape + (3, 3))
        for seg, mask in self.segment_groups(times):
            t = times[mask]
            if seg.duration_s <= 0.0:
                out[mask] = seg.R_end
                continue
            u = seg.u_of(t)
            moving = u < 1.0
            R = np.empty(t.shape + (3, 3))
            R[~moving] = seg.R_end
            if moving.any():
                R[moving] = seg.path(u[moving])
            out[mask] = R
        return out

    def moving_at(self, times: Array) -> NDArray[np.bool_]:
        out = np.zeros(times.shape, dtype=bool)
        for seg, mask in self.segment_groups(times):
            out[mask] = seg.moving(times[mask])
        return out

    def accel_motion_at(self, times: Array) -> Array:
        """The housing's linear acceleration in W (g) at ``times``: zero at rest."""
        out = np.zeros(times.shape + (3,))
        for seg, mask in self.segment_groups(times):
            out[mask] = seg.accel_W_g(times[mask])
        return out

    def motion_times(self, t_a: float, t_b: float, rate_hz: float) -> Array:
        """Propagation points in (t_a, t_b]: t_b, motion boundaries, and the sample grid inside motions."""
        pts = [np.array([t_b])]
        for seg in self.segments:
            if seg.t_end_s <= t_a or seg.t0_s >= t_b:
                continue
            pts.append(np.array([seg.t0_s, seg.t_end_s]))
            if seg.duration_s > 0:
                lo, hi = max(t_a, seg.t0_s), min(t_b, seg.t_end_s)
                k = np.arange(math.floor(lo * rate_hz) + 1, math.ceil(hi * rate_hz))
                pts.append(k / rate_hz)
        t = np.unique(np.concatenate(pts))
        return t[(t > t_a) & (t <= t_b)]

    def rest_pose(self, t_a: float, t_b: float) -> Array | None:
        """R_WS if the housing rests, unmoved, over all of [t_a, t_b]; else None (the fast path's test)."""
        segs = self.segments
        i = len(segs) - 1
        while i > 0 and segs[i].t0_s > t_a:
            i -= 1
        seg = segs[i]
        # strictly after the motion's end: a motion ending at t_a (say an instantaneous one scheduled
        # at the state time) still has to pass its scale-factor error through the slow path
        if t_a <= seg.t_end_s or (i + 1 < len(segs) and segs[i + 1].t0_s <= t_b):
            return None
        return seg.R_end

    # ------------------------------------------------------ technician actions

    def place_on_platform(self, heading_deg: float, tilt_deg: float, tilt_azimuth_deg: float, duration_s: float) -> None:
        """Lay the sensor flat on the platform (normal tilted ``tilt_deg`` towards ``tilt_azimuth_deg``)."""
        new = PlatformPlace(
            heading_deg=check_number("heading_deg", heading_deg),
            tilt_deg=check_number("tilt_deg", tilt_deg, lo=-30, hi=30),
            tilt_azimuth_deg=check_number("tilt_azimuth_deg", tilt_azimuth_deg),
        )
        self._transfer("place_on_platform", new, duration_s, f"heading {heading_deg:.3f}°, tilt {tilt_deg:.3f}°")

    def place_in_fixture(self, duration_s: float) -> None:
        """Put the sensor in the zeroing fixture: housing level, x parallel to the runway (heading 0)."""
        self._transfer("place_in_fixture", PlatformPlace(fixture=True), duration_s, "level, heading 0")

    def turn(self, angle_deg: float, duration_s: float, wobble_deg: float) -> None:
        """Turn the sensor on the platform about its normal (+ = counter-clockwise from above).

        ``wobble_deg`` leaves it resting tilted by that much about a random
        horizontal axis afterwards (uneven surface, lifted edge); the next turn
        with wobble 0 lays it flat again.
        """
        angle = check_number("angle_deg", angle_deg)
        wob = check_number("wobble_deg", wobble_deg, lo=0, hi=10)
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, PlatformPlace) or p.fixture:
            raise SimStateError(f"{self.name}: turn() needs the sensor on the platform, it is {self.where()}")
        beta = self._rng.uniform(0.0, 2.0 * math.pi)
        w1 = (wob * math.cos(beta), wob * math.sin(beta)) if wob > 0 else (0.0, 0.0)
        new = replace(p, heading_deg=p.heading_deg + angle, wobble_deg=w1)
        h0, w0, dw = p.heading_deg, np.array(p.wobble_deg), np.array(w1) - np.array(p.wobble_deg)

        def path(u: Array) -> Array:
            s = smooth_step(u)
            return p.poses(h0 + s * angle, w0 + s[..., None] * dw)

        self._schedule("turn", dur, path, new, np.zeros(3), f"{angle:+.3f}° over {dur:.2f} s, wobble {wob:.3f}°")

    def tip(self, support_rotvec_deg: "tuple[float, float, float] | list[float]", duration_s: float) -> None:
        """Tip the sensor over on the platform to rest on another support: a face, or a wedge between faces.

        ``support_rotvec_deg`` is the housing's rotation from lying on its base
        (``PlatformPlace.support_rotvec_deg``); the motion is the shortest
        rotation there, about one fixed housing axis, as when a box is rolled
        over its edge. The heading about the platform normal stays.
        """
        try:
            sup = tuple(check_number("support_rotvec_deg", x) for x in support_rotvec_deg)
        except TypeError:
            raise TypeError("support_rotvec_deg must be three numbers (a rotation vector in degrees)") from None
        if len(sup) != 3 or math.hypot(*sup) > 180.0 + 1e-6:
            raise ValueError(f"support_rotvec_deg must be a rotation vector of 3 components, at most 180°, got {sup}")
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, PlatformPlace) or p.fixture:
            raise SimStateError(f"{self.name}: tip() needs the sensor on the platform, it is {self.where()}")
        new = replace(p, support_rotvec_deg=sup, wobble_deg=(0.0, 0.0))
        R_start, R_end = p.pose(), new.pose()
        self._schedule("tip", dur, interpolating_path(R_start, R_end), new, np.zeros(3),
                       f"onto support {sup[0]:.1f}/{sup[1]:.1f}/{sup[2]:.1f}° over {dur:.2f} s")

    def mount(
        self,
        wheel: str,
        toe_deg: float,
        camber_deg: float,
        runout_deg: float,
        vehicle_yaw_deg: float,
        runout_phase_deg: float | None,
        duration_s: float,
        *,
        caster_deg: float = 0.0,
        sai_deg: float = 0.0,
        toe_out_on_turns_deg: float = 0.0,
        scrub_offset_m: float = 0.0,
    ) -> None:
        """Clamp the sensor on a wheel: heading ∓toe (+vehicle yaw), roll ∓camber (upper sign: left wheels).

        ``runout_phase_deg`` (φ0) is drawn from the seed when not given; the
        wheel angle α starts at 0, the wheel straight ahead, the head free. A front wheel steers about
        the axis of ``caster_deg``/``sai_deg`` (``WheelPlace``).
        """
        if wheel not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}")
        toe = check_number("toe_deg", toe_deg, lo=-10, hi=10)
        camber = check_number("camber_deg", camber_deg, lo=-15, hi=15)
        runout = check_number("runout_deg", runout_deg, lo=0, hi=5)
        yaw = check_number("vehicle_yaw_deg", vehicle_yaw_deg, lo=-45, hi=45)
        caster = check_number("caster_deg", caster_deg, lo=-15, hi=20)
        sai = check_number("sai_deg", sai_deg, lo=-10, hi=30)
        toot = check_number("toe_out_on_turns_deg", toe_out_on_turns_deg, lo=0, hi=10)
        scrub = check_number("scrub_offset_m", scrub_offset_m, lo=-0.2, hi=0.2)
        drawn = self._rng.uniform(0.0, 360.0)
        phase = drawn if runout_phase_deg is None else check_number("runout_phase_deg", runout_phase_deg)
        new = WheelPlace(wheel, toe, camber, runout, phase, yaw, caster_deg=caster, sai_deg=sai,
                         toe_out_on_turns_deg=toot, scrub_offset_m=scrub)
        self._transfer(
            "mount", new, duration_s, f"{wheel}: toe {toe:+.3f}°, camber {camber:+.3f}°, runout {runout:.3f}° @ {phase:.1f}°"
        )

    def roll_wheel(self, angle_deg: float, duration_s: float) -> None:
        """Roll the vehicle so the wheel turns by ``angle_deg`` (forward positive); runout moves with it."""
        angle = check_number("angle_deg", angle_deg)
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, WheelPlace):
            raise SimStateError(f"{self.name}: roll_wheel() needs the sensor on a wheel, it is {self.where()}")
        new = replace(p, alpha_deg=p.alpha_deg + angle)
        a0 = p.alpha_deg

        def path(u: Array) -> Array:
            return p.poses(a0 + smooth_step(u) * angle)

        travel = p.forward_W * WHEEL_RADIUS_M * math.radians(angle)
        self._schedule("roll_wheel", dur, path, new, travel, f"{angle:+.1f}° over {dur:.2f} s")

    def steer(self, named_wheel: str, steer_deg: float, duration_s: float) -> None:
        """Turn the steering wheel until ``named_wheel`` is steered ``steer_deg`` from straight ahead (left +).

        This sensor's front wheel follows by the Ackermann relation (``knuckle.front_steer_deg``): the
        same command sent to both front sensors moves them as the linkage does. The knuckle turns about
        the steering axis (the brakes held: the wheel does not roll), the head with it, free or locked.
        """
        if named_wheel not in ("FL", "FR"):
            raise ValueError(f"the named wheel of a steering command is FL or FR, got {named_wheel!r}")
        target = check_number("steer_deg", steer_deg, lo=-45, hi=45)
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, WheelPlace) or not p.steers:
            raise SimStateError(f"{self.name}: steer() needs the sensor on a front wheel, it is {self.where()}")
        new_steer = front_steer_deg(p.wheel, named_wheel, target, p.toe_out_on_turns_deg)
        new = replace(p, steer_deg=new_steer)
        s0, a0 = p.steer_deg, p.alpha_deg

        def path(u: Array) -> Array:
            return p.poses(np.full(np.shape(u), a0), s0 + smooth_step(u) * (new_steer - s0))

        axis = p.axis_W
        offset = head_offset_W(p.wheel, p.wheel_pose(), p.sai_deg, p.scrub_offset_m)
        d0, d1 = float(p.knuckle_deg()), float(new.knuckle_deg())
        travel = (rotation_about(axis, d1) - rotation_about(axis, d0)) @ offset
        self._schedule("steer", dur, path, new, travel,
                       f"{named_wheel} to {target:+.3f}°: this wheel {s0:+.3f}° → {new_steer:+.3f}° over {dur:.2f} s")

    def lock_head(self, duration_s: float) -> None:
        """Lock the head to its clamp at the angle it hangs at (the technician's hand: not still meanwhile)."""
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, WheelPlace):
            raise SimStateError(f"{self.name}: lock_head() needs the sensor on a wheel, it is {self.where()}")
        if p.head_lock_deg is not None:
            new = p
        else:
            # the free head hangs at the pendulum angle of the knuckle's pose: lock it there
            R_hang = T_psi(p.housing_heading_deg(p.alpha_deg)) @ T_phi(p.side * p.housing_camber_deg(p.alpha_deg))
            R_knuckle = rotation_about(p.axis_W, float(p.knuckle_deg())) @ R_hang if p.steers else R_hang
            new = replace(p, head_lock_deg=float(pendulum_angle_deg(R_knuckle)))
        R0 = p.pose()
        self._schedule("lock_head", dur, lambda u: np.broadcast_to(R0, np.shape(u) + (3, 3)).copy(), new,
                       np.zeros(3), f"head locked over {dur:.2f} s")

    def unlock_head(self, duration_s: float) -> None:
        """Free the head: the pendulum swings level about the clamp axis over ``duration_s``."""
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, WheelPlace):
            raise SimStateError(f"{self.name}: unlock_head() needs the sensor on a wheel, it is {self.where()}")
        new = replace(p, head_lock_deg=None)
        self._schedule("unlock_head", dur, interpolating_path(p.pose(), new.pose()), new, np.zeros(3),
                       f"head unlocked over {dur:.2f} s")

    def adjust_toe(self, delta_toe_deg: float, duration_s: float) -> None:
        """Turn the mounted wheel's tie rod: its toe changes by ``delta_toe_deg`` (toe-in positive) at a steady
        rate over ``duration_s``; the wheel, and the sensor clamped on it, turn about its steering axis
        (``tie_rod_change``: a front wheel's camber changes with its caster).

        The wheel's true toe and camber follow linearly (``wheel_angles_at``; the place's after the
        motion). The rate is constant (a technician turning a tie rod steadily): ``delta / duration``.
        """
        delta = check_number("delta_toe_deg", delta_toe_deg, lo=-10, hi=10)
        dur = check_number("duration_s", duration_s, lo=0)
        p = self.place
        if not isinstance(p, WheelPlace):
            raise SimStateError(f"{self.name}: adjust_toe() needs the sensor on a wheel, it is {self.where()}")
        check_number("the adjusted toe", p.toe_deg + delta, lo=-10, hi=10)
        toe, camber = tie_rod_change(p, delta)
        new = replace(p, toe_deg=toe, camber_deg=camber, toe_adjusted_deg=p.toe_adjusted_deg + delta)
        toe0, cam0, a0 = p.toe_deg, p.camber_deg, p.alpha_deg

        steered = p.steers and (p.steer_deg != 0.0 or p.head_lock_deg is not None)
        off = rotvec_to_matrix(np.deg2rad(np.asarray(p.offset_rotvec_deg, dtype=float)))

        def path(u: Array) -> Array:
            """The place with toe and camber on their way (``WheelPlace.poses``, vectorised for a wheel straight
            ahead with its head free; place by place otherwise)."""
            u = np.asarray(u, dtype=float)
            if steered:
                return np.stack([replace(p, toe_deg=toe0 + x * (toe - toe0), camber_deg=cam0 + x * (camber - cam0))
                                 .poses(a0) for x in u.reshape(-1).tolist()]).reshape(u.shape + (3, 3))
            h = p.side * (toe0 + u * (toe - toe0)) + p.vehicle_yaw_deg + p.heading_error_deg(a0)
            roll = p.side * (cam0 + u * (camber - cam0) + p.camber_error_deg(a0))
            return T_psi(h) @ T_phi(roll) @ off

        self._schedule("adjust_toe", dur, path, new, np.zeros(3),
                       f"{p.wheel}: toe {toe0:+.4f}° → {toe:+.4f}°, camber {cam0:+.4f}° → {camber:+.4f}° over {dur:.2f} s",
                       wheel_change=((toe0, cam0), (toe, camber)))

    def wheel_angles_at(self, t_s: float) -> tuple[float, float] | None:
        """The true (toe, camber) in deg of the wheel the sensor is on at ``t_s``, on their way during an
        adjustment; None off a wheel."""
        seg, _ = self.segment_groups(np.array([float(t_s)]))[0]
        p = seg.place_after
        if not isinstance(p, WheelPlace):
            return None
        if seg.wheel_change_deg is None:
            return p.toe_deg, p.camber_deg
        (toe0, cam0), (toe1, cam1) = seg.wheel_change_deg
        u = float(seg.u_of(np.array([float(t_s)]))[0])
        return toe0 + u * (toe1 - toe0), cam0 + u * (cam1 - cam0)

    def bump(self, magnitude_deg: float, duration_s: float) -> None:
        """A knock: a short jolt (about 1° peak, not still) that leaves a permanent offset of ``magnitude_deg``.

        On the platform or in the fixture the sensor slips in heading by
        ±magnitude; on a wheel the head is knocked about a random axis.
        """
        mag = check_number("magnitude_deg", magnitude_deg, lo=0, hi=30)
        dur = check_number("duration_s", duration_s, lo=0)
        r = self._rng
        jolt = r.standard_normal(3)
        jolt *= math.radians(_BUMP_JOLT_DEG) / np.linalg.norm(jolt)
        axis = r.standard_normal(3)
        axis /= np.linalg.norm(axis)
        sign = 1.0 if r.uniform() < 0.5 else -1.0
        direction = r.standard_normal(3)
        travel = _BUMP_TRAVEL_M * direction / np.linalg.norm(direction)
        p = self.place
        if isinstance(p, PlatformPlace):
            delta = np.array([0.0, 0.0, sign * math.radians(mag)])
            new: Place = replace(p, heading_deg=p.heading_deg + sign * mag)
        else:
            delta = axis * math.radians(mag)
            off = matrix_to_rotvec(rotvec_to_matrix(np.deg2rad(p.offset_rotvec_deg)) @ rotvec_to_matrix(delta))
            ox, oy, oz = (float(x) for x in np.rad2deg(off))
            new = replace(p, offset_rotvec_deg=(ox, oy, oz))
        R_start = p.pose()

        def path(u: Array) -> Array:
            peak = np.sin(np.pi * np.asarray(u, dtype=float)) ** 2
            return R_start @ rotvec_to_matrix(peak[..., None] * jolt) @ rotvec_to_matrix(smooth_step(u)[..., None] * delta)

        self._schedule("bump", dur, path, new, travel, f"{mag:.3f}° over {dur:.2f} s")

    # -------------------------------------------------------------- internals

    def _transfer(self, kind: str, new: Place, duration_s: float, what: str) -> None:
        """Carry the sensor by hand to ``new``: the shortest rotation, 1.5 m in a random horizontal direction."""
        dur = check_number("duration_s", duration_s, lo=0)
        R_start, R_end = self.place.pose(), new.pose()
        az = self._rng.uniform(0.0, 2.0 * math.pi)
        travel = _TRANSFER_M * np.array([math.cos(az), math.sin(az), 0.0])
        self._schedule(kind, dur, interpolating_path(R_start, R_end), new, travel, what)

    def _schedule(self, kind: str, duration_s: float, path: Path, new: Place, travel: Array, what: str,
                  wheel_change: tuple[tuple[float, float], tuple[float, float]] | None = None) -> None:
        prev = self.segments[-1]
        earliest, t_state = self._timing()
        t0 = max(earliest, prev.t_end_s)
        R_start, R_end = self.place.pose(), new.pose()
        seg = MotionSegment(
            kind, t0, float(duration_s), path, R_start, R_end, np.asarray(travel, dtype=float), place_after=new,
            wheel_change_deg=wheel_change,
        )
        if self._annotate is not None:
            self._annotate(seg, prev)
        # Drop motions that can no longer be sampled: all before the one governing the error state's time.
        j = len(self.segments) - 1
        while j > 0 and self.segments[j].t0_s > t_state:
            j -= 1
        self.segments = self.segments[j:] + [seg]
        self.place = new
        log.info("%s: %s at t=%.3f s: %s", self.name, kind, t0, what)
