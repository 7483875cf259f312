"""A simulated wheel sensor: the truth of its motion and what its IMU reports.

Truth. The housing S moves through places and motions (``toecan.sim.motion``);
the gyro G sits in it with a fixed misalignment ``R_SG`` (gyro axes in housing
coordinates), so ``R_WG = R_WS · R_SG``. At power-on the gyro frame becomes G0,
and the true output is ``R_G0G = R_WG0ᵀ · R_WG``, whose Euler set (eq. 1 of
``toecan.geometry``) is what a perfect IMU would report.

Errors. The reported orientation is ``Exp(E) · R_G0G`` with E a small rotation
vector in G0 coordinates, exact to first order in E. E integrates, per time
interval h:

- gyro bias ``(b0 + b_rw)·h`` (turn-on bias b0, redrawn at power-on, plus a
  bias random walk of strength BI/√τ), rotated from G into G0;
- angle random walk ``ARW·√h·N(0, 1)``, in G rotated into G0;
- scale factor and cross-axis ``M·Δθ`` on the true rotation increments Δθ
  (precomputed along each motion path in W, so it is exact for any timing);
- optionally the vertical component of earth rotation,
  ``15.04 °/h · sin(latitude)`` about W up. Only the vertical part: a fusion
  filter's accelerometer tilt loop suppresses the horizontal part's effect on
  pitch and roll, and the vertical part is what yaw (and so toe against a
  fixed reference) sees; it is common to all four sensors and cancels in
  total toe.

Bias and ARW increments are sampled exactly (jointly Gaussian end-of-interval
bias and its integral) for any h, so ``advance(dt)`` is exact in distribution
while the sensor is still and matches sample-by-sample reading; during motion
the gyro-frame terms use the pose at the start of each interval (first order).
Then white noise is added to each Euler angle and the result is quantised to
the protocol's INTEGER16 180/32768 °. The accelerometer reports the specific
force in G in g, ``R_WGᵀ·(up + a/g)`` (+1 g up when still), plus turn-on bias
and white noise, quantised to 16/32768 g and clipped to the INTEGER16 range.
Not modelled: accelerometer bias drift, lever-arm accelerations, vibration
after a motion, the fusion filter's dynamics.

Time. Samples lie on a fixed grid ``t = k / rate_hz`` (k = 1, 2, …). ``read``
and ``read_until`` return grid samples; ``advance`` lets time pass without any.
Random numbers come from separate seeded streams per quantity, so reading the
same span in different chunk sizes gives the same samples.

Faults. While an IMU fault is on, samples are flagged ``fault`` and their
values are frozen at the last good sample (what a sensor with a stalled
fusion core or a hung I²C bus keeps in its registers); values stay finite so
they can always be encoded on the bus, and consumers must honour the flag.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from dataclasses import dataclass, replace
from typing import Any, Callable, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.errors import ToecanError
from toecan.geometry import matrix_to_euler, wrap_deg
from toecan.sim.grades import ImuGrade, get_grade
from toecan.sim.motion import (
    WHEEL_RADIUS_M,
    WHEELS,
    MotionSegment,
    Place,
    PlatformPlace,
    WheelPlace,
    heading_deg_of,
    interpolating_path,
    matrix_to_rotvec,
    place_from_dict,
    rotvec_to_matrix,
    smooth_step,
)
from toecan.sim.samples import SampleBlock, quantize_accel_g, quantize_euler_deg

__all__ = ["EARTH_RATE_DEG_PER_H", "SimStateError", "WheelTruth", "SimulatedSensor"]

Array = NDArray[np.float64]
_T = TypeVar("_T")
log = logging.getLogger("toecan.sim")

# Sidereal rotation rate of the earth, 7.292115e-5 rad/s.
EARTH_RATE_DEG_PER_H = math.degrees(7.292115e-5) * 3600.0

_UP = np.array([0.0, 0.0, 1.0])
_DEG_PER_H = math.radians(1.0) / 3600.0  # 1 °/h in rad/s
_SF_STEP_DEG = 0.5  # max path step of the scale-factor table
_TRANSFER_M = 1.5  # how far a technician carries a sensor between places
_BUMP_JOLT_DEG = 1.0  # how far a knock rocks the housing, peak
_BUMP_TRAVEL_M = 0.01
_TRANSFERS = ("place_on_platform", "place_in_fixture", "mount")


_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])  # flat (row-major) positions of the skew part of a 3×3 matrix
_SKEW_OF = np.array([2, 1, 2, 0, 1, 0])  # the rotation-vector component at each of them
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def _exp_rotvec(v: Array) -> Array:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3), radians: Rodrigues in a few array operations.

    ``cos θ·I + (sin θ/θ)·[v]× + ((1 − cos θ)/θ²)·v·vᵀ``; the same rotation as ``motion.rotvec_to_matrix``
    (to rounding), which costs ten times as much per call: this runs for every sample the sensor reports.
    """
    th2 = np.einsum("ni,ni->n", v, v)
    th = np.sqrt(th2)
    tiny = th < 1e-6
    if tiny.any():  # series: no 0/0 and no cancellation in 1 − cos θ
        safe = np.where(tiny, 1.0, th)
        a = np.where(tiny, 1.0 - th2 / 6.0, np.sin(safe) / safe)
        b = np.where(tiny, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
        c = np.where(tiny, 1.0 - th2 / 2.0, np.cos(safe))
    else:
        c = np.cos(th)
        a = np.sin(th) / th
        b = (1.0 - c) / th2
    R = (b[:, None] * v)[:, :, None] * v[:, None, :]
    flat = R.reshape(-1, 9)
    flat[:, ::4] += c[:, None]
    flat[:, _SKEW_AT] += (a[:, None] * v)[:, _SKEW_OF] * _SKEW_SIGN
    return R


def _euler_of(R: Array) -> Array:
    """``geometry.matrix_to_euler`` (degrees) with fewer temporaries; the same numbers, gimbal lock included."""
    r00, r10 = R[:, 0, 0], R[:, 1, 0]
    cos_pitch = np.hypot(r00, r10)
    if (cos_pitch < 1e-12).any():
        return matrix_to_euler(R)
    out = np.empty((R.shape[0], 3))
    np.arctan2(r10, r00, out=out[:, 0])
    np.arctan2(-R[:, 2, 0], cos_pitch, out=out[:, 1])
    np.arctan2(R[:, 2, 1], R[:, 2, 2], out=out[:, 2])
    return np.rad2deg(out, out=out)


class SimStateError(ToecanError, RuntimeError):
    """A technician action that makes no sense where the sensor is (e.g. turn() on a wheel)."""


@dataclass(frozen=True)
class WheelTruth:
    """What a sensor mounted on a wheel truly sees (degrees); heading/camber include runout at the current α."""

    wheel: str
    toe_deg: float
    camber_deg: float
    runout_deg: float
    runout_phase_deg: float
    vehicle_yaw_deg: float
    alpha_deg: float
    housing_heading_deg: float
    housing_camber_deg: float


def _number(name: str, value: object, *, lo: float | None = None, hi: float | None = None) -> float:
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


def _rotation(name: str, R: ArrayLike) -> Array:
    try:
        M = np.array(R, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3×3 rotation matrix") from None
    if M.shape != (3, 3) or not np.isfinite(M).all():
        raise ValueError(f"{name} must be a finite 3×3 rotation matrix, got shape {M.shape}")
    if np.abs(M.T @ M - np.eye(3)).max() > 1e-6 or np.linalg.det(M) < 0:
        raise ValueError(f"{name} is not a proper rotation matrix (RᵀR ≠ I or det < 0)")
    return M


def _seed_sequence(seed: "int | np.random.SeedSequence | None", rng: "np.random.Generator | None") -> np.random.SeedSequence:
    if seed is not None and rng is not None:
        raise ValueError("give seed or rng, not both")
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        return np.random.SeedSequence(rng.integers(0, 2**63, size=4).tolist())
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(None if seed is None else int(seed))


def _locked(method: Callable[..., _T]) -> Callable[..., _T]:
    """Serialise a public method: a node may act (SDO thread) and sample (timer thread) concurrently."""

    @functools.wraps(method)
    def wrapper(self: "SimulatedSensor", *args: Any, **kwargs: Any) -> _T:
        with self._lock:
            return method(self, *args, **kwargs)

    return wrapper


class SimulatedSensor:
    """One simulated wheel sensor (housing + gyro/accelerometer + fusion output), seeded.

    Starts at time 0 lying level on the platform, heading 0, powered on. See the
    module docstring for the error model. All angles in degrees, times in
    seconds (simulated time: the caller maps wall clock to it).
    """

    def __init__(
        self,
        grade: "str | ImuGrade" = "consumer",
        *,
        seed: "int | np.random.SeedSequence | None" = None,
        rng: "np.random.Generator | None" = None,
        R_SG: ArrayLike | None = None,
        misalignment_deg: float | None = None,
        scale_factor_matrix: ArrayLike | None = None,
        rate_hz: float | None = None,
        quantize: bool = True,
        latitude_deg: float | None = None,
        place: Place | None = None,
        name: str = "sensor",
    ) -> None:
        self._lock = threading.RLock()
        self.grade: ImuGrade = get_grade(grade)
        self.name = str(name)
        self.rate_hz = _number("rate_hz", self.grade.rate_hz if rate_hz is None else rate_hz, lo=1e-3)
        self.quantize = bool(quantize)
        self.latitude_deg = None if latitude_deg is None else _number("latitude_deg", latitude_deg, lo=-90, hi=90)
        ss = _seed_sequence(seed, rng)
        c_construct, c_power, c_gyro, c_output, c_accel, c_actions = ss.spawn(6)
        self._rng_power = np.random.default_rng(c_power)
        self._rng_gyro = np.random.default_rng(c_gyro)
        self._rng_output = np.random.default_rng(c_output)
        self._rng_accel = np.random.default_rng(c_accel)
        self._rng_actions = np.random.default_rng(c_actions)
        rc = np.random.default_rng(c_construct)

        # Physical properties of this unit: fixed at manufacture, survive power cycles.
        mis = self.grade.misalignment_deg if misalignment_deg is None else _number("misalignment_deg", misalignment_deg, lo=0)
        draw = rc.standard_normal(3)  # drawn even when given, so other draws don't shift
        self._R_SG = _rotation("R_SG", R_SG) if R_SG is not None else rotvec_to_matrix(np.deg2rad(mis * draw))
        m_draw = rc.standard_normal((3, 3))
        if scale_factor_matrix is not None:
            M = np.array(scale_factor_matrix, dtype=float)
            if M.shape != (3, 3) or not np.isfinite(M).all():
                raise ValueError("scale_factor_matrix must be a finite 3×3 matrix (dimensionless, e.g. 1e-4 = 100 ppm)")
            self._M = M
        else:
            sigma = np.full((3, 3), self.grade.cross_axis_ppm)
            np.fill_diagonal(sigma, self.grade.scale_factor_ppm)
            self._M = 1e-6 * sigma * m_draw
        self._has_sf = bool(np.any(self._M))

        start = place if place is not None else PlatformPlace()
        if not isinstance(start, (PlatformPlace, WheelPlace)):
            raise TypeError(f"place must be a PlatformPlace or WheelPlace, got {type(start).__name__}")
        self._place: Place = start
        R0 = start.pose()
        self._segments: list[MotionSegment] = [
            MotionSegment("initial", 0.0, 0.0, lambda u: R0, R0, R0, place_after=start)
        ]
        self._faults: list[list[float]] = []
        self.time_s = 0.0
        self._next_k = 1
        self._last_good: tuple[Array, Array] | None = None
        self._earth_G0 = np.zeros(3)
        self._rest_cache: tuple[Array, Array, Array, Array, Array] | None = None
        self.power_on()

    # ------------------------------------------------------------------ truth

    @property
    def R_SG(self) -> Array:
        """Gyro axes in housing coordinates (columns): ``v_S = R_SG · v_G``."""
        return self._R_SG.copy()

    @property
    def k_true(self) -> Array:
        """The housing z-axis in gyro coordinates, ``R_SGᵀ·e_z`` (what the calibration estimates)."""
        return self._R_SG[2, :].copy()

    @property
    def i_true(self) -> Array:
        """The housing x-axis in gyro coordinates, ``R_SGᵀ·e_x``."""
        return self._R_SG[0, :].copy()

    @property
    def misalignment_angle_deg(self) -> float:
        """Angle between the gyro z-axis and the housing z-axis (degrees)."""
        k = self._R_SG[2, :]
        return float(np.degrees(np.arctan2(np.hypot(k[0], k[1]), k[2])))

    @property
    def scale_factor_matrix(self) -> Array:
        """Gyro scale-factor/cross-axis error matrix M (dimensionless): measured rate = (I + M)·true rate."""
        return self._M.copy()

    @property
    def R_WS(self) -> Array:
        """Housing orientation in the world now (housing axes in W as columns)."""
        return self._pose_at(np.array([self.time_s]))[0]

    @property
    def R_WG0(self) -> Array:
        """The gyro frame at the last power-on, in W."""
        return self._R_WG0.copy()

    @property
    def heading_deg(self) -> float:
        """True housing heading now (housing x projected on the horizontal, CCW from the runway axis)."""
        return float(heading_deg_of(self.R_WS))

    @property
    def place(self) -> Place:
        """Where the sensor rests once any queued motion is over."""
        return self._place

    @property
    def wheel_truth(self) -> WheelTruth | None:
        """The wheel the sensor is (or is being) mounted on, with runout at the current α; None off a wheel."""
        p = self._place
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
        )

    @property
    def placement(self) -> str:
        """Where the sensor is now: "hand" (being carried between places), "platform", "fixture" or "wheel"."""
        t = np.array([self.time_s])
        seg, _ = self._segment_groups(t)[0]
        if seg.kind in _TRANSFERS and bool(seg.moving(t)[0]):
            return "hand"
        # turns, rolls and bumps keep the sensor where it is, so the place after them says where
        place = seg.place_after
        if isinstance(place, WheelPlace):
            return "wheel"
        return "fixture" if isinstance(place, PlatformPlace) and place.fixture else "platform"

    @property
    def stationary(self) -> bool:
        """Truth: is the housing at rest now?"""
        return not bool(self._moving_at(np.array([self.time_s]))[0])

    @property
    def busy_until_s(self) -> float:
        """Simulated time at which the last queued motion ends."""
        return self._segments[-1].t_end_s

    @property
    def faulted(self) -> bool:
        return bool(self._faults) and self._faults[-1][1] == math.inf

    @property
    def gyro_bias_deg_per_h(self) -> Array:
        """True gyro bias (turn-on + random walk) at the error state's time, in G, °/h."""
        return (self._b0 + self._b_rw) / _DEG_PER_H

    @property
    def accel_bias_g(self) -> Array:
        """True accelerometer bias (in G, g) since the last power-on."""
        return self._accel_bias.copy()

    @property
    def error_rotvec_deg(self) -> Array:
        """The accumulated gyro error E (rotation vector in G0, degrees) at the error state's time."""
        return np.rad2deg(self._E)

    @property
    def sample_period_s(self) -> float:
        return 1.0 / self.rate_hz

    @_locked
    def true_euler_deg(self, t_s: float | None = None) -> Array:
        """The error-free Euler set of G relative to G0 at ``t_s`` (default now)."""
        t = self.time_s if t_s is None else _number("t_s", t_s)
        R_WG = self._pose_at(np.array([t]))[0] @ self._R_SG
        return matrix_to_euler(self._R_WG0.T @ R_WG)

    # ------------------------------------------------------ technician actions

    @_locked
    def place_on_platform(
        self, heading_deg: float = 0.0, tilt_deg: float = 0.0, *, tilt_azimuth_deg: float = 0.0, duration_s: float = 2.0
    ) -> None:
        """Lay the sensor flat on the platform (normal tilted ``tilt_deg`` towards ``tilt_azimuth_deg``)."""
        new = PlatformPlace(
            heading_deg=_number("heading_deg", heading_deg),
            tilt_deg=_number("tilt_deg", tilt_deg, lo=-30, hi=30),
            tilt_azimuth_deg=_number("tilt_azimuth_deg", tilt_azimuth_deg),
        )
        self._transfer("place_on_platform", new, duration_s, f"heading {heading_deg:.3f}°, tilt {tilt_deg:.3f}°")

    @_locked
    def place_in_fixture(self, *, duration_s: float = 2.0) -> None:
        """Put the sensor in the zeroing fixture: housing level, x parallel to the runway (heading 0)."""
        self._transfer("place_in_fixture", PlatformPlace(fixture=True), duration_s, "level, heading 0")

    @_locked
    def turn(self, angle_deg: float, duration_s: float = 1.0, wobble_deg: float = 0.0) -> None:
        """Turn the sensor on the platform about its normal (+ = counter-clockwise from above).

        ``wobble_deg`` leaves it resting tilted by that much about a random
        horizontal axis afterwards (uneven surface, lifted edge); the next turn
        with wobble 0 lays it flat again.
        """
        angle = _number("angle_deg", angle_deg)
        wob = _number("wobble_deg", wobble_deg, lo=0, hi=10)
        dur = _number("duration_s", duration_s, lo=0)
        p = self._place
        if not isinstance(p, PlatformPlace) or p.fixture:
            raise SimStateError(f"{self.name}: turn() needs the sensor on the platform, it is {self._where()}")
        beta = self._rng_actions.uniform(0.0, 2.0 * math.pi)
        w1 = (wob * math.cos(beta), wob * math.sin(beta)) if wob > 0 else (0.0, 0.0)
        new = replace(p, heading_deg=p.heading_deg + angle, wobble_deg=w1)
        h0, w0, dw = p.heading_deg, np.array(p.wobble_deg), np.array(w1) - np.array(p.wobble_deg)

        def path(u: Array) -> Array:
            s = smooth_step(u)
            return p.poses(h0 + s * angle, w0 + s[..., None] * dw)

        self._schedule("turn", dur, path, new, np.zeros(3), f"{angle:+.3f}° over {dur:.2f} s, wobble {wob:.3f}°")

    @_locked
    def mount(
        self,
        wheel: str,
        toe_deg: float,
        camber_deg: float,
        runout_deg: float = 0.0,
        vehicle_yaw_deg: float = 0.0,
        *,
        runout_phase_deg: float | None = None,
        duration_s: float = 3.0,
    ) -> None:
        """Clamp the sensor on a wheel: heading ∓toe (+vehicle yaw), roll ∓camber (upper sign: left wheels).

        ``runout_phase_deg`` (φ0) is drawn from the seed when not given; the
        wheel angle α starts at 0.
        """
        if wheel not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}")
        toe = _number("toe_deg", toe_deg, lo=-10, hi=10)
        camber = _number("camber_deg", camber_deg, lo=-15, hi=15)
        runout = _number("runout_deg", runout_deg, lo=0, hi=5)
        yaw = _number("vehicle_yaw_deg", vehicle_yaw_deg, lo=-45, hi=45)
        drawn = self._rng_actions.uniform(0.0, 360.0)
        phase = drawn if runout_phase_deg is None else _number("runout_phase_deg", runout_phase_deg)
        new = WheelPlace(wheel, toe, camber, runout, phase, yaw)
        self._transfer(
            "mount", new, duration_s, f"{wheel}: toe {toe:+.3f}°, camber {camber:+.3f}°, runout {runout:.3f}° @ {phase:.1f}°"
        )

    @_locked
    def roll_wheel(self, angle_deg: float = 180.0, duration_s: float = 3.0) -> None:
        """Roll the vehicle so the wheel turns by ``angle_deg`` (forward positive); runout moves with it."""
        angle = _number("angle_deg", angle_deg)
        dur = _number("duration_s", duration_s, lo=0)
        p = self._place
        if not isinstance(p, WheelPlace):
            raise SimStateError(f"{self.name}: roll_wheel() needs the sensor on a wheel, it is {self._where()}")
        new = replace(p, alpha_deg=p.alpha_deg + angle)
        a0 = p.alpha_deg

        def path(u: Array) -> Array:
            return p.poses(a0 + smooth_step(u) * angle)

        travel = p.forward_W * WHEEL_RADIUS_M * math.radians(angle)
        self._schedule("roll_wheel", dur, path, new, travel, f"{angle:+.1f}° over {dur:.2f} s")

    @_locked
    def bump(self, magnitude_deg: float = 0.05, duration_s: float = 0.2) -> None:
        """A knock: a short jolt (about 1° peak, not still) that leaves a permanent offset of ``magnitude_deg``.

        On the platform or in the fixture the sensor slips in heading by
        ±magnitude; on a wheel the head is knocked about a random axis.
        """
        mag = _number("magnitude_deg", magnitude_deg, lo=0, hi=30)
        dur = _number("duration_s", duration_s, lo=0)
        r = self._rng_actions
        jolt = r.standard_normal(3)
        jolt *= math.radians(_BUMP_JOLT_DEG) / np.linalg.norm(jolt)
        axis = r.standard_normal(3)
        axis /= np.linalg.norm(axis)
        sign = 1.0 if r.uniform() < 0.5 else -1.0
        direction = r.standard_normal(3)
        travel = _BUMP_TRAVEL_M * direction / np.linalg.norm(direction)
        p = self._place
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

    @_locked
    def set_fault(self, on: bool) -> None:
        """Switch an IMU fault on or off (samples flagged ``fault``, values frozen at the last good sample)."""
        on = bool(on)
        if on and not self.faulted:
            self._faults.append([self.time_s, math.inf])
        elif not on and self.faulted:
            self._faults[-1][1] = self.time_s
        log.info("%s: IMU fault %s at t=%.3f s", self.name, "on" if on else "off", self.time_s)

    @_locked
    def power_on(self) -> None:
        """Power cycle: G0 becomes the gyro frame now; biases are redrawn, accumulated drift restarts.

        The physical pose, the misalignment and the scale-factor matrix persist.
        """
        t = self.time_s
        self._R_WG0 = self._pose_at(np.array([t]))[0] @ self._R_SG
        g = self.grade
        self._b0 = self._rng_power.standard_normal(3) * g.turn_on_bias_deg_per_h * _DEG_PER_H
        self._accel_bias = self._rng_power.standard_normal(3) * g.accel_bias_g
        self._b_rw = np.zeros(3)
        self._E = np.zeros(3)
        self._t_state = t
        self._F_state = self._sf_at(np.array([t]))[0]
        self._next_k = max(self._next_k, int(math.floor(t * self.rate_hz + 1e-9)) + 1)
        self._last_good = None
        if self.latitude_deg is not None:
            w_up = EARTH_RATE_DEG_PER_H * math.sin(math.radians(self.latitude_deg)) * _DEG_PER_H
            self._earth_G0 = self._R_WG0.T @ (w_up * _UP)
        log.info("%s: power on at t=%.3f s (%s grade)", self.name, t, g.name)

    # ------------------------------------------------------------- sampling

    @_locked
    def read(self, n: int) -> SampleBlock:
        """The next ``n`` samples at the output rate; simulated time moves to the last one."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        if n == 0:
            return SampleBlock.empty()
        times = np.arange(self._next_k, self._next_k + int(n)) / self.rate_hz
        self._next_k += int(n)
        self.time_s = max(self.time_s, float(times[-1]))
        return self._generate(times)

    @_locked
    def read_until(self, t_s: float) -> SampleBlock:
        """All samples up to simulated time ``t_s`` not yet read (empty if none); time moves to ``t_s``.

        For a real-time node: map the wall clock to simulated time and call this
        at any pace. A ``t_s`` earlier than now returns an empty block.
        """
        t = _number("t_s", t_s)
        k_last = int(math.floor(t * self.rate_hz + 1e-9))
        block = SampleBlock.empty()
        if k_last >= self._next_k:
            times = np.arange(self._next_k, k_last + 1) / self.rate_hz
            self._next_k = k_last + 1
            block = self._generate(times)
        self.time_s = max(self.time_s, t)
        return block

    @_locked
    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass without producing samples (exact in distribution while still)."""
        dt = _number("dt_s", dt_s, lo=0)
        t_new = self.time_s + dt
        times = self._advance_times(self._t_state, t_new)
        if times.size:
            self._propagate(times)
        self.time_s = t_new
        self._next_k = max(self._next_k, int(math.floor(t_new * self.rate_hz + 1e-9)) + 1)

    # ------------------------------------------------------- sampling state

    @_locked
    def sampling_state(self) -> dict[str, Any]:
        """What reading (``read``, ``read_until``, ``advance``) changes, for ``restore_sampling_state``.

        A reader that generates samples ahead of its clock (``toecan.simnode.SimSource``) winds the
        sensor back with it before a technician action, so the action happens at the reader's "now".
        Only valid while no action happens in between (actions change the motion plan, not this).
        """
        return {
            "time_s": self.time_s, "next_k": self._next_k, "last_good": self._last_good,
            "t_state": self._t_state, "E": self._E, "b_rw": self._b_rw, "F_state": self._F_state,
            "rng": tuple(r.bit_generator.state for r in (self._rng_gyro, self._rng_output, self._rng_accel)),
        }

    @_locked
    def restore_sampling_state(self, state: dict[str, Any]) -> None:
        """Go back to a ``sampling_state``: the samples after it are generated again, the same ones."""
        self.time_s, self._next_k, self._last_good = state["time_s"], state["next_k"], state["last_good"]
        self._t_state, self._E, self._b_rw, self._F_state = state["t_state"], state["E"], state["b_rw"], state["F_state"]
        for r, st in zip((self._rng_gyro, self._rng_output, self._rng_accel), state["rng"]):
            r.bit_generator.state = st

    # ----------------------------------------------------------- world state

    @_locked
    def world_state(self) -> dict:
        """Where the sensor physically is (JSON-able), for a restarted node process to restore.

        A motion in progress is taken as completed; the electronic state
        (G0, biases, drift) is not included: it restarts with the electronics.
        """
        return {
            "version": 1,
            "name": self.name,
            "grade": self.grade.name,
            "rate_hz": self.rate_hz,
            "R_SG": self._R_SG.tolist(),
            "scale_factor_matrix": self._M.tolist(),
            "place": self._place.to_dict(),
            "fault": self.faulted,
            "R_WS": self._place.pose().tolist(),
        }

    @classmethod
    def from_world_state(
        cls,
        state: dict,
        *,
        grade: "str | ImuGrade | None" = None,
        seed: "int | np.random.SeedSequence | None" = None,
        rng: "np.random.Generator | None" = None,
        quantize: bool = True,
        latitude_deg: float | None = None,
        name: str | None = None,
    ) -> "SimulatedSensor":
        """A freshly powered-on sensor resting where ``state`` (from ``world_state``) says, same unit."""
        if not isinstance(state, dict):
            raise ValueError(f"world state must be a dict, got {type(state).__name__}")
        if state.get("version") != 1:
            raise ValueError(f"unsupported world state version {state.get('version')!r} (expected 1)")
        missing = [k for k in ("grade", "rate_hz", "R_SG", "scale_factor_matrix", "place") if k not in state]
        if missing:
            raise ValueError(f"world state lacks {', '.join(missing)}")
        if grade is None:
            try:
                grade = get_grade(state["grade"])
            except ValueError as exc:
                raise ValueError(f"{exc}; pass grade= to restore a sensor of a custom grade") from None
        sensor = cls(
            grade,
            seed=seed,
            rng=rng,
            R_SG=state["R_SG"],
            scale_factor_matrix=state["scale_factor_matrix"],
            rate_hz=state["rate_hz"],
            quantize=quantize,
            latitude_deg=latitude_deg,
            place=place_from_dict(state["place"]),
            name=state.get("name", "sensor") if name is None else name,
        )
        if state.get("fault"):
            sensor.set_fault(True)
        return sensor

    # -------------------------------------------------------------- internals

    def _where(self) -> str:
        p = self._place
        if isinstance(p, WheelPlace):
            return f"on wheel {p.wheel}"
        return "in the fixture" if p.fixture else "on the platform"

    def _transfer(self, kind: str, new: Place, duration_s: float, what: str) -> None:
        dur = _number("duration_s", duration_s, lo=0)
        R_start, R_end = self._place.pose(), new.pose()
        az = self._rng_actions.uniform(0.0, 2.0 * math.pi)
        travel = _TRANSFER_M * np.array([math.cos(az), math.sin(az), 0.0])
        self._schedule(kind, dur, interpolating_path(R_start, R_end), new, travel, what)

    def _schedule(self, kind: str, duration_s: float, path, new: Place, travel: Array, what: str) -> None:
        prev = self._segments[-1]
        # On the sample grid, at the last sample time reached (the path's u = 0 is the pose that sample shows):
        # a node acts between its ticks, at any fraction of a sample period after a sample, and that fraction
        # must not change the truth or the noise. Never before the error state's time or the previous motion.
        t_grid = math.floor(self.time_s * self.rate_hz + 1e-9) / self.rate_hz
        t0 = max(t_grid, self._t_state, prev.t_end_s)
        R_start, R_end = self._place.pose(), new.pose()
        seg = MotionSegment(
            kind, t0, float(duration_s), path, R_start, R_end, np.asarray(travel, dtype=float), place_after=new
        )
        seg.sf_start = prev.sf_total
        if self._has_sf:
            self._fill_sf(seg)
        # Drop motions that can no longer be sampled: all before the one governing the error state's time.
        j = len(self._segments) - 1
        while j > 0 and self._segments[j].t0_s > self._t_state:
            j -= 1
        self._segments = self._segments[j:] + [seg]
        self._place = new
        log.info("%s: %s at t=%.3f s: %s", self.name, kind, t0, what)

    def _fill_sf(self, seg: MotionSegment) -> None:
        """Cumulative world-frame M·Δθ along the path, fine enough for linear interpolation."""
        n = max(65, int(math.ceil(seg.duration_s * self.rate_hz)) + 1)
        for _ in range(2):
            u = np.linspace(0.0, 1.0, n)
            R_WG = seg.path(u) @ self._R_SG
            dtheta = matrix_to_rotvec(np.swapaxes(R_WG[:-1], -1, -2) @ R_WG[1:])  # in G
            step = np.rad2deg(np.linalg.norm(dtheta, axis=-1))
            if step.max() <= _SF_STEP_DEG:
                break
            n = min(200_001, int(math.ceil(step.sum() / _SF_STEP_DEG * 1.2)) + 2)
        R_mid = R_WG[:-1] @ rotvec_to_matrix(0.5 * dtheta)
        inc_W = np.einsum("nij,nj->ni", R_mid, dtheta @ self._M.T)
        seg.sf_u = u
        seg.sf_table = np.concatenate([np.zeros((1, 3)), np.cumsum(inc_W, axis=0)])

    def _segment_groups(self, times: Array) -> list[tuple[MotionSegment, Array]]:
        t0s = np.array([s.t0_s for s in self._segments])
        idx = np.clip(np.searchsorted(t0s, times, side="right") - 1, 0, None)
        if idx.size and idx[0] == idx[-1]:
            return [(self._segments[int(idx[0])], np.ones(times.shape, dtype=bool))]
        return [(self._segments[int(i)], idx == i) for i in np.unique(idx)]

    def _pose_at(self, times: Array) -> Array:
        out = np.empty(times.shape + (3, 3))
        for seg, mask in self._segment_groups(times):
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

    def _moving_at(self, times: Array) -> NDArray[np.bool_]:
        out = np.zeros(times.shape, dtype=bool)
        for seg, mask in self._segment_groups(times):
            out[mask] = seg.moving(times[mask])
        return out

    def _accel_motion_at(self, times: Array) -> Array:
        out = np.zeros(times.shape + (3,))
        for seg, mask in self._segment_groups(times):
            out[mask] = seg.accel_W_g(times[mask])
        return out

    def _sf_at(self, times: Array) -> Array:
        out = np.zeros(times.shape + (3,))
        if not self._has_sf:
            return out
        for seg, mask in self._segment_groups(times):
            out[mask] = seg.sf_at(times[mask])
        return out

    def _advance_times(self, t_a: float, t_b: float) -> Array:
        """Propagation points in (t_a, t_b]: t_b, motion boundaries, and the sample grid inside motions."""
        pts = [np.array([t_b])]
        for seg in self._segments:
            if seg.t_end_s <= t_a or seg.t0_s >= t_b:
                continue
            pts.append(np.array([seg.t0_s, seg.t_end_s]))
            if seg.duration_s > 0:
                lo, hi = max(t_a, seg.t0_s), min(t_b, seg.t_end_s)
                k = np.arange(math.floor(lo * self.rate_hz) + 1, math.ceil(hi * self.rate_hz))
                pts.append(k / self.rate_hz)
        t = np.unique(np.concatenate(pts))
        return t[(t > t_a) & (t <= t_b)]

    def _rest_pose(self, t_a: float, t_b: float) -> Array | None:
        """R_WS if the housing rests, unmoved, over all of [t_a, t_b]; else None (the fast path's test)."""
        segs = self._segments
        i = len(segs) - 1
        while i > 0 and segs[i].t0_s > t_a:
            i -= 1
        seg = segs[i]
        # strictly after the motion's end: a motion ending at t_a (say an instantaneous one scheduled
        # at the state time) still has to pass its scale-factor error through the slow path
        if t_a <= seg.t_end_s or (i + 1 < len(segs) and segs[i + 1].t0_s <= t_b):
            return None
        return seg.R_end

    def _propagate(self, times: Array) -> tuple[Array, Array, Array, bool]:
        """Carry the error state to each of ``times`` (increasing, after the state time).

        Returns the true R_WG and R_G0G and the error E at each time, and
        whether the housing rested throughout (then R_WG and R_G0G are single
        3×3 matrices).
        """
        n = times.shape[0]
        all_t = np.concatenate([[self._t_state], times])
        h = np.maximum(np.diff(all_t), 0.0)
        R_rest = self._rest_pose(float(all_t[0]), float(all_t[-1]))
        rest = R_rest is not None
        if rest:
            assert R_rest is not None
            R_WG_all, R_G0G_all = self._rest_frames(R_rest)
            R_G0G_start = R_G0G_all
        else:
            R_WG_all = self._pose_at(all_t) @ self._R_SG
            R_G0G_all = self._R_WG0.T @ R_WG_all
            R_G0G_start = R_G0G_all[:-1]  # the pose at each interval's start (exact for jumps and rest)
        g = self.grade
        arw = math.radians(g.arw_deg_per_rt_h) / 60.0  # rad/√s
        s_rw = g.bias_random_walk_deg_per_h_per_rt_s * _DEG_PER_H  # rad/s per √s
        dtheta = (self._b0[None, :] + self._b_rw[None, :]) * h[:, None]
        if arw > 0.0 or s_rw > 0.0:
            z = self._rng_gyro.standard_normal((n, 9))
            sq = np.sqrt(h)[:, None]
            if s_rw > 0.0:
                dW = sq * z[:, 0:3]
                integral = 0.5 * h[:, None] * dW + np.sqrt(h**3 / 12.0)[:, None] * z[:, 3:6]
                walk_start = np.cumsum(dW, axis=0) - dW
                dtheta += s_rw * (walk_start * h[:, None] + integral)
                self._b_rw = self._b_rw + s_rw * dW.sum(axis=0)
            if arw > 0.0:
                dtheta += arw * sq * z[:, 6:9]
        inc = dtheta @ R_G0G_start.T if rest else np.einsum("nij,nj->ni", R_G0G_start, dtheta)
        if self._has_sf and not rest:
            F = self._sf_at(times)
            dF = np.diff(np.concatenate([self._F_state[None, :], F]), axis=0)
            inc += dF @ self._R_WG0  # rows: R_WG0ᵀ·ΔF
            self._F_state = F[-1]
        if self.latitude_deg is not None:
            inc += h[:, None] * self._earth_G0
        E = self._E + np.cumsum(inc, axis=0)
        self._E = E[-1]
        self._t_state = float(times[-1])
        if rest:
            return R_WG_all, R_G0G_all, E, True
        return R_WG_all[1:], R_G0G_all[1:], E, False

    def _rest_frames(self, R_rest: Array) -> tuple[Array, Array]:
        """R_WG and R_G0G of a resting housing; cached, as every sample of a long rest needs the same two."""
        cache = self._rest_cache
        if cache is not None and cache[0] is R_rest and cache[1] is self._R_WG0:
            return cache[2], cache[3]
        R_WG = R_rest @ self._R_SG
        R_G0G = self._R_WG0.T @ R_WG
        self._rest_cache = (R_rest, self._R_WG0, R_WG, R_G0G, R_WG.T @ _UP)
        return R_WG, R_G0G

    def _generate(self, times: Array) -> SampleBlock:
        n = times.shape[0]
        R_WG, R_G0G, E, rest = self._propagate(times)
        g = self.grade
        euler = _euler_of(_exp_rotvec(E) @ R_G0G)
        if g.euler_noise_deg > 0.0:
            euler += g.euler_noise_deg * self._rng_output.standard_normal((n, 3))
            euler[:, ::2] = wrap_deg(euler[:, ::2])  # yaw and roll
            np.clip(euler[:, 1], -90.0, 90.0, out=euler[:, 1])
        if rest:
            assert self._rest_cache is not None
            accel = np.broadcast_to(self._rest_cache[4] + self._accel_bias, (n, 3))
        else:
            f_W = _UP + self._accel_motion_at(times)
            accel = np.einsum("nji,nj->ni", R_WG, f_W) + self._accel_bias
        if g.accel_noise_g > 0.0:
            accel = accel + g.accel_noise_g * self._rng_accel.standard_normal((n, 3))
        if self.quantize:
            euler = quantize_euler_deg(euler)
            accel = quantize_accel_g(accel)
        fault = np.zeros(n, dtype=bool)
        for start, end in self._faults:
            if end > times[0] and start <= times[-1]:
                fault |= (times >= start) & (times < end)
        if self._faults and fault.any():
            euler, accel = self._freeze(euler, accel, fault)
        elif n:
            self._last_good = (euler[-1].copy(), accel[-1].copy())
        stationary = np.ones(n, dtype=bool) if rest else ~self._moving_at(times)
        return SampleBlock(times, euler, np.array(accel), fault, stationary)

    def _freeze(self, euler: Array, accel: Array, fault: NDArray[np.bool_]) -> tuple[Array, Array]:
        """Replace faulty samples by the last good one (before this block if need be)."""
        n = fault.shape[0]
        good_idx = np.maximum.accumulate(np.where(~fault, np.arange(n), -1))
        prev = self._last_good if self._last_good is not None else (euler[0].copy(), accel[0].copy())
        e_ext = np.concatenate([prev[0][None, :], euler])
        a_ext = np.concatenate([prev[1][None, :], accel])
        src = good_idx + 1  # index into the extended arrays; 0 = the carried last good sample
        euler, accel = e_ext[src], a_ext[src]
        self._last_good = (euler[-1].copy(), accel[-1].copy())
        return euler, accel
