"""The truth of where a sensor housing is: places, and the smooth motions between them.

Frames follow the README conventions: world W (x forward along the runway, y
left, z up) and housing S. A *place* says where the housing rests and gives
``R_WS`` (housing axes in W as columns); a *motion* carries the housing from
one place to the next along a smooth minimum-jerk path, during which the
sensor is not still. Everything here is deterministic; the seeded choices
(wobble axis, runout phase, …) are made by the caller and stored in the place,
so a place is plain data and round-trips through JSON.

Degrees everywhere on the API; radians only inside the rotation-vector helpers.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.geometry import T_phi, T_psi, T_theta, axis_angle, rotation_about
from toecan.protocol.objects import WHEELS  # the one list of wheels (the v1 contract's order)
from toecan.sim.knuckle import knuckle_angle_deg, rotate_about_steering_axis, steering_axis_W

__all__ = [
    "WHEELS",
    "LEFT_WHEELS",
    "WHEEL_RADIUS_M",
    "PlatformPlace",
    "WheelPlace",
    "Place",
    "MotionSegment",
    "place_from_dict",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
    "smooth_step",
    "smooth_step_accel",
    "heading_deg_of",
]

Array = NDArray[np.float64]

LEFT_WHEELS = ("FL", "RL")
# Rolling radius of a typical passenger-car wheel (205/55 R16 ≈ 0.63 m across):
# only used for how far the car moves (and so the accelerometer's jolt) when a
# wheel is rolled.
WHEEL_RADIUS_M = 0.315


def rotvec_to_matrix(rotvec_rad: ArrayLike) -> Array:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3) in radians (zero vector → identity)."""
    v = np.asarray(rotvec_rad, dtype=float)
    angle = np.linalg.norm(v, axis=-1)
    safe = np.where(angle > 0.0, angle, 1.0)
    axis = np.where((angle > 0.0)[..., None], v / safe[..., None], np.array([0.0, 0.0, 1.0]))
    return rotation_about(axis, angle, degrees=False)


def matrix_to_rotvec(R: ArrayLike) -> Array:
    """Rotation vectors (..., 3) in radians of rotation matrices (..., 3, 3)."""
    axis, angle = axis_angle(R, degrees=False)
    return axis * np.asarray(angle)[..., None]


def smooth_step(u: ArrayLike) -> Array:
    """Minimum-jerk profile 10u³ − 15u⁴ + 6u⁵: 0 → 1 with zero rate and acceleration at both ends."""
    x: Array = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def smooth_step_accel(u: ArrayLike) -> Array:
    """Second derivative of ``smooth_step`` with respect to u (peak ≈ 5.77)."""
    x: Array = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return x * (60.0 + x * (-180.0 + 120.0 * x))


def heading_deg_of(R_WS: ArrayLike) -> Array:
    """Heading h: angle of the housing x-axis projected on the horizontal plane, CCW from W x."""
    R = np.asarray(R_WS, dtype=float)
    return np.rad2deg(np.arctan2(R[..., 1, 0], R[..., 0, 0]))


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class PlatformPlace:
    """Lying flat on a platform (or held in the zeroing fixture).

    ``R_WS = R_WP · Exp(wobble) · Rz(heading) · Exp(support)``: the platform
    normal is tilted by ``tilt_deg`` towards the azimuth ``tilt_azimuth_deg``;
    ``wobble_deg`` is a small tilt of the housing on the platform about a
    horizontal axis of the platform (an uneven surface, a lifted edge); the
    heading is about the platform normal, counter-clockwise seen from above.
    ``support_rotvec_deg`` says what the housing rests on: zero on its base,
    else its rotation from there (housing coordinates, a rotation vector in
    degrees): (180, 0, 0) on its top, (90, 0, 0) on its −y side... (45, 0, 0)
    leaning on a 45° wedge (the intrinsic calibration's faces).
    """

    heading_deg: float = 0.0
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    wobble_deg: tuple[float, float] = (0.0, 0.0)
    fixture: bool = False
    support_rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    kind = "platform"

    @property
    def R_WP(self) -> Array:
        """Platform axes in W: the level frame tilted by tilt_deg towards tilt_azimuth_deg."""
        az = self.tilt_azimuth_deg
        return T_psi(az) @ T_theta(self.tilt_deg) @ T_psi(-az)

    def poses(self, heading_deg: ArrayLike, wobble_deg: ArrayLike) -> Array:
        """R_WS for arrays of headings (n,) and wobble vectors (n, 2), degrees."""
        h = np.asarray(heading_deg, dtype=float)
        w = np.asarray(wobble_deg, dtype=float)
        w3 = np.concatenate([w, np.zeros(w.shape[:-1] + (1,))], axis=-1)
        R = self.R_WP @ rotvec_to_matrix(np.deg2rad(w3)) @ T_psi(h)
        if any(self.support_rotvec_deg):
            R = R @ rotvec_to_matrix(np.deg2rad(np.asarray(self.support_rotvec_deg, dtype=float)))
        return R

    def pose(self) -> Array:
        """R_WS at rest."""
        return self.poses(np.array(self.heading_deg), np.array(self.wobble_deg))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["kind"] = self.kind
        d["wobble_deg"] = list(self.wobble_deg)
        d["support_rotvec_deg"] = list(self.support_rotvec_deg)
        return d


@dataclass(frozen=True)
class WheelPlace:
    """On a wheel clamp (pendulum head: pitch 0), the vehicle standing on the runway.

    Housing heading ``h = ∓toe + vehicle_yaw`` and roll ``∓camber`` (upper sign
    for left wheels: toe-in positive, camber positive = top outward, README
    conventions). Runout: at wheel rotation angle α the clamp's wobble cone
    adds ``r·cos(α+φ0)`` to the heading and ``r·sin(α+φ0)`` to the camber, so
    two readings 180° apart average to the truth. ``offset_rotvec_deg`` is a
    permanent knock of the head (housing frame, applied last).

    Steering (front wheels, ``toecan.sim.knuckle``): the knuckle turns about the steering axis of
    ``caster_deg``/``sai_deg`` (against the vehicle body, yawed by ``vehicle_yaw_deg``) so that the
    wheel's heading changes by ``steer_deg`` (left positive); the clamp and head turn with it. The
    head is free about the clamp axis (``head_lock_deg`` None: the pendulum re-levels its x-axis) or
    locked at that pendulum angle. ``toe_out_on_turns_deg`` (at an inner 20°) sets the Ackermann
    relation to the other front wheel, ``scrub_offset_m`` where the head travels (the jolt).
    """

    wheel: str
    toe_deg: float
    camber_deg: float
    runout_deg: float = 0.0
    runout_phase_deg: float = 0.0
    vehicle_yaw_deg: float = 0.0
    alpha_deg: float = 0.0
    offset_rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    caster_deg: float = 0.0
    sai_deg: float = 0.0
    toe_out_on_turns_deg: float = 0.0
    scrub_offset_m: float = 0.0
    steer_deg: float = 0.0
    head_lock_deg: float | None = None
    toe_adjusted_deg: float = 0.0  # the sum of the toe adjustments (tie-rod turns) since mounting; in toe_deg

    kind = "wheel"

    def __post_init__(self) -> None:
        if self.wheel not in WHEELS:
            raise ValueError(f"unknown wheel {self.wheel!r}; wheels are {', '.join(WHEELS)}")

    @property
    def side(self) -> float:
        """+1 on right wheels, −1 on left wheels (the sign of h for toe, and of roll for camber)."""
        return -1.0 if self.wheel in LEFT_WHEELS else 1.0

    def heading_error_deg(self, alpha_deg: ArrayLike) -> Array:
        """Runout's heading error at wheel angle α."""
        return self.runout_deg * np.cos(np.deg2rad(np.asarray(alpha_deg, dtype=float) + self.runout_phase_deg))

    def camber_error_deg(self, alpha_deg: ArrayLike) -> Array:
        """Runout's camber error at wheel angle α."""
        return self.runout_deg * np.sin(np.deg2rad(np.asarray(alpha_deg, dtype=float) + self.runout_phase_deg))

    def housing_heading_deg(self, alpha_deg: ArrayLike) -> Array:
        """Heading of the (un-knocked) head at wheel angle α: nominal heading plus runout."""
        return self.side * self.toe_deg + self.vehicle_yaw_deg + self.heading_error_deg(alpha_deg)

    def housing_camber_deg(self, alpha_deg: ArrayLike) -> Array:
        """Camber the (un-knocked) head shows at wheel angle α: camber plus runout."""
        return self.camber_deg + self.camber_error_deg(alpha_deg)

    @property
    def steers(self) -> bool:
        """A front wheel: it turns about a steering axis."""
        return self.wheel in ("FL", "FR")

    @property
    def axis_W(self) -> Array:
        """The steering axis in W (``knuckle.steering_axis_W``)."""
        return steering_axis_W(self.wheel, self.caster_deg, self.sai_deg, self.vehicle_yaw_deg)

    def wheel_pose(self) -> Array:
        """The wheel's own frame straight ahead (no runout): Rz(∓toe + yaw) · Rx(∓camber)."""
        return T_psi(self.side * self.toe_deg + self.vehicle_yaw_deg) @ T_phi(self.side * self.camber_deg)

    def knuckle_deg(self, steer_deg: ArrayLike | None = None) -> Array:
        """The knuckle's turn about the steering axis for a steer angle (default: the current one)."""
        s = np.asarray(self.steer_deg if steer_deg is None else steer_deg, dtype=float)
        if not self.steers:
            return np.zeros_like(s)
        return knuckle_angle_deg(self.axis_W, self.wheel_pose(), s)

    def poses(self, alpha_deg: ArrayLike, steer_deg: ArrayLike | None = None) -> Array:
        """R_WS = Rot(a, δ(steer)) · Rz(h(α)) · Rx(roll(α)) [· Ry(β)] · Exp(offset) for arrays of α (and steer).

        Without steering and with a free head this is ``Rz(h(α)) · Rx(roll(α)) · Exp(offset)``.
        """
        a = np.asarray(alpha_deg, dtype=float)
        h = self.housing_heading_deg(a)
        roll = self.side * self.housing_camber_deg(a)
        off = rotvec_to_matrix(np.deg2rad(np.asarray(self.offset_rotvec_deg, dtype=float)))
        R = T_psi(h) @ T_phi(roll)
        s = np.asarray(self.steer_deg if steer_deg is None else steer_deg, dtype=float)
        if self.steers and (np.any(s != 0.0) or self.head_lock_deg is not None):
            R = rotate_about_steering_axis(R, self.axis_W, self.knuckle_deg(s), self.head_lock_deg)
        return R @ off

    def pose(self) -> Array:
        """R_WS at rest."""
        return self.poses(np.array(self.alpha_deg))

    @property
    def forward_W(self) -> Array:
        """Direction the vehicle rolls forward, in W."""
        y = math.radians(self.vehicle_yaw_deg)
        return np.array([math.cos(y), math.sin(y), 0.0])

    def to_dict(self) -> dict:
        d = asdict(self)
        d["kind"] = self.kind
        d["offset_rotvec_deg"] = list(self.offset_rotvec_deg)
        return d


Place = Union[PlatformPlace, WheelPlace]


def place_from_dict(d: dict) -> Place:
    """Inverse of ``Place.to_dict`` with clear errors for malformed state."""
    if not isinstance(d, dict):
        raise ValueError(f"place must be a JSON object, got {type(d).__name__}")
    kind = d.get("kind")
    body = {k: v for k, v in d.items() if k != "kind"}
    try:
        if kind == "platform":
            wob = body.get("wobble_deg", (0.0, 0.0))
            if len(wob) != 2:
                raise ValueError("wobble_deg must have 2 components")
            body["wobble_deg"] = tuple(_finite("wobble_deg", float(x)) for x in wob)
            sup = body.get("support_rotvec_deg", (0.0, 0.0, 0.0))
            if len(sup) != 3:
                raise ValueError("support_rotvec_deg must have 3 components")
            body["support_rotvec_deg"] = tuple(_finite("support_rotvec_deg", float(x)) for x in sup)
            for k in ("heading_deg", "tilt_deg", "tilt_azimuth_deg"):
                if k in body:
                    body[k] = _finite(k, body[k])
            body["fixture"] = bool(body.get("fixture", False))
            return PlatformPlace(**body)
        if kind == "wheel":
            off = body.get("offset_rotvec_deg", (0.0, 0.0, 0.0))
            if len(off) != 3:
                raise ValueError("offset_rotvec_deg must have 3 components")
            body["offset_rotvec_deg"] = tuple(_finite("offset_rotvec_deg", float(x)) for x in off)
            for k in ("toe_deg", "camber_deg", "runout_deg", "runout_phase_deg", "vehicle_yaw_deg", "alpha_deg",
                      "caster_deg", "sai_deg", "toe_out_on_turns_deg", "scrub_offset_m", "steer_deg",
                      "toe_adjusted_deg"):
                if k in body:
                    body[k] = _finite(k, body[k])
            if body.get("head_lock_deg") is not None:
                body["head_lock_deg"] = _finite("head_lock_deg", body["head_lock_deg"])
            return WheelPlace(**body)
    except TypeError as exc:
        raise ValueError(f"malformed {kind} place {d!r}: {exc}") from None
    raise ValueError(f"unknown place kind {kind!r}; expected 'platform' or 'wheel'")


@dataclass
class MotionSegment:
    """One smooth motion: from ``t0_s`` for ``duration_s``, housing pose ``path(u)`` for u in [0, 1].

    ``translation_W_m`` is how far the housing travels (minimum-jerk profile);
    it only shapes the accelerometer's motion term. ``sf_*`` belong to the IMU
    model (``toecan.sim.imu``): its scale-factor error along the path.
    """

    kind: str
    t0_s: float
    duration_s: float
    path: Callable[[Array], Array]
    R_start: Array
    R_end: Array
    translation_W_m: Array = field(default_factory=lambda: np.zeros(3))
    sf_u: Array | None = None
    sf_table: Array | None = None  # (m, 3) rotation vectors of the world-frame error rotation W(u), radians
    sf_start: Array = field(default_factory=lambda: np.eye(3))  # the cumulative error rotation Ω at t0
    place_after: "Place | None" = None
    #: a toe adjustment's truth: the wheel's (toe, camber) in deg before and after it, linear in u
    #: (``World.wheel_angles_at``)
    wheel_change_deg: tuple[tuple[float, float], tuple[float, float]] | None = None

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def u_of(self, t_s: Array) -> Array:
        """Path parameter for times (clipped to [0, 1]; a zero-duration motion is complete at once)."""
        if self.duration_s <= 0.0:
            return np.where(t_s >= self.t0_s, 1.0, 0.0)
        return np.clip((t_s - self.t0_s) / self.duration_s, 0.0, 1.0)

    def moving(self, t_s: Array) -> NDArray[np.bool_]:
        """True strictly inside the motion (the end points are at rest)."""
        return (t_s > self.t0_s) & (t_s < self.t_end_s)

    def accel_W_g(self, t_s: Array) -> Array:
        """Linear acceleration of the housing in W, in g (zero outside the motion)."""
        out = np.zeros(np.shape(t_s) + (3,))
        if self.duration_s <= 0.0 or not np.any(self.translation_W_m):
            return out
        u = self.u_of(t_s)
        a = smooth_step_accel(u) / (self.duration_s**2 * 9.80665)
        inside = self.moving(t_s)
        out[inside] = a[inside, None] * self.translation_W_m
        return out


def interpolating_path(R_start: Array, R_end: Array) -> Callable[[Array], Array]:
    """The shortest rotation from R_start to R_end about a fixed housing axis, minimum-jerk in time."""
    phi = matrix_to_rotvec(R_start.T @ R_end)

    def path(u: Array) -> Array:
        s = smooth_step(u)
        return R_start @ rotvec_to_matrix(s[..., None] * phi)

    return path
