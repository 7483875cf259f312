"""Caster, SAI, included angle and toe-out on turns from a steering sweep (issue 15). Pure math.

API (what the master's caster step consumes)::

    steering_axis(wheel, eulers_deg, up_G, frame, R_ref, *, method=SHIPPED_METHOD, thrust_deg=0.0,
                  euler_sem_deg=0.0, accel_sem_g=0.0, vertical_sigma_deg=0.0, heading_sigma_deg=0.0,
                  frame_yaw_sigma_deg=0.0, pose_times_s=None, gyro_bias_sigma_deg_per_h=0.0, gyro_scale_ppm=0.0,
                  gyro_cross_axis_ppm=0.0, accel_scale_ppm=0.0, accel_cross_axis_ppm=0.0,
                  max_residual_deg=DEFAULT_MAX_RESIDUAL_DEG, min_swing_deg=MIN_SWING_DEG,
                  min_sai_deg=MIN_PLAUSIBLE_SAI_DEG) -> SteeringAxis
    direct_axis(...)         = steering_axis(..., method="direct")
    camber_change_axis(...)  = steering_axis(..., method="camber_change")
    runway_G0(frame, R_ref) -> (3,)            the runway's forward direction in G0 (the zeroing fixture)
    thrust_frame(up_G0, runway_G0, thrust_deg) -> (3, 3)   columns: forward, left, up in G0
    axis_from_angles(wheel, caster_deg, sai_deg) -> (3,)   the unit axis in the thrust-line frame
    angles_from_axis(wheel, axis_V) -> (caster_deg, sai_deg)
    included_angle(axis, camber_deg, camber_sigma_deg) -> (deg, σ)     SAI + camber
    cross_caster(fl, fr) -> (deg, σ);  cross_sai(fl, fr) -> (deg, σ)   FL − FR
    toe_out_on_turns(turn, inner_deg, outer_deg, *, inner_sigma_deg, outer_sigma_deg,
                     at_inner_deg=20.0) -> ToeOutOnTurns
    january_caster_deg(camber_inner_deg, camber_outer_deg, swing_deg) -> deg   SAE 850219's approximation
    january_sai_deg(rise_inner_deg, rise_outer_deg, swing_deg) -> deg
    ackermann_outer_deg(inner_deg, k) -> deg     cot(outer) − cot(inner) = k
    SteeringError (a ToecanError, ValueError); constants SHIPPED_METHOD, METHODS, MIN_SWING_DEG,
    DEFAULT_MAX_RESIDUAL_DEG, MIN_PLAUSIBLE_SAI_DEG, TOOT_REFERENCE_DEG, MAX_TOOT_GAP_DEG.

Inputs per front wheel: the still poses of one sweep with the **head locked** to the wheel (the
product's procedure: the pendulum head hangs level at straight ahead, the technician locks it, the
brakes are held by the pedal depressor, the wheels are swung to ±10° or ±20° and back): pose 0 is
straight ahead, the others turned; ``eulers_deg`` (N, 3) their mean Euler sets (G → G0, eq. 1),
``up_G`` (N, 3) the upward vertical in G at each (the mean accelerometer vector minus the gravity
reference's bias, ``calibration.GravityReference.bias_g``), ``frame`` the housing frame S in G
(``calibration.sensor_frame_from_side_faces``, see below), ``R_ref`` the eq. (1) matrix of the zeroing
pose (the fixture holds the housing x-axis along the runway) and the measured thrust angle.

The housing x-axis. Toe is a heading *change* of one body vector from the fixture to the wheel, so any
body vector near the housing x serves (the paper's ``sensor_frame``: the gyro x projected on the
platform). Caster needs the runway's direction in G0 itself, ``R_ref·i_S``: an error ε of ``i_S``
about k (the gyro's yaw misalignment in the housing, which Theorem 1 does not see; 0.5–1.5° per the
grades) turns the thrust-line frame by ε and mixes ``ε·tan SAI`` (≈ 0.2·ε) into caster and
``ε·tan caster`` into SAI. The housing's y-axis measured by gravity on its two side faces
(``calibration.sensor_frame_from_side_faces``, bias-free by the difference) removes it; otherwise
state the misalignment as ``frame_yaw_sigma_deg``.

Conventions (README "Caster and SAI"):

- The thrust-line frame V: x forward along the thrust line (horizontal), y to the left, z up
  (gravity). The thrust line's heading is ``−thrust_deg`` from the runway (positive thrust points right).
- The steering axis ``a`` is a unit vector pointing up. **Caster** is its tilt in the side view
  (the vertical plane through the thrust line): ``caster = atan2(−a_x, a_z)``, positive when the
  axis's top leans rearward. **SAI** is its tilt in the front view: ``SAI = atan2(∓a_y, a_z)``
  (upper sign: left wheels), positive when the top leans inboard. So for a left wheel
  ``a ∝ (−tan caster, −tan SAI, 1)``, for a right wheel ``a ∝ (−tan caster, +tan SAI, 1)``.
- Steer angle of a wheel: the change of its heading (the horizontal direction perpendicular to the
  clamp axis, housing y) from pose 0, positive when it turned left (counter-clockwise from above).
  A wheel is the *inner* wheel of a turn to its own side (FL of a left turn): toe-out.
- Included angle = SAI + camber; cross caster and cross SAI = FL − FR; toe-out on turns = the inner
  wheel's angle (20°) minus the outer wheel's at that moment (the specification's "inner 20°, outer
  18.5°"); σ are 1σ, the wheels' errors independent.

The two methods, one fit. Steering about the axis moves the locked head rigidly:
``R_i = Rot(a, δ_i)·R_0`` with ``a`` fixed in space, so every relative rotation between two poses
is a rotation about ``a`` — the problem Theorem 1 and ``calibration.estimate_z_axis`` solve for the
housing z-axis, there with the axis fixed in the body. Writing ``R_i = A·Rot(k, δ_i)`` (``k = R_0ᵀ·a``
in the body), the same Gauss–Newton fit gives A, k and the δ_i; then ``a = A·k``. The methods differ
in where the orientations ``R_i`` come from:

- **direct** (the camera aligners' anchor): the gyro's orientations ``E_i`` (the full relative
  rotations), carried into V by one vertical (the mean of ``E_i·up_G_i``) and the runway direction.
  An error of that vertical tilts ``a`` and so caster and SAI one to one; gyro drift during the sweep
  adds a rotation that is not about ``a``.
- **camber_change** (D. B. January, SAE 850219): the orientations assembled from what gravity says at
  each pose — the head's roll (camber) and pitch from ``up_S = R_GSᵀ·up_G`` — and the gyro's heading
  of the housing x-axis: ``R_i = Tψ(h_i)·Tθ(θ_i)·Tφ(φ_i)`` with ``θ = asin(−up_S,x)``,
  ``φ = atan2(up_S,y, up_S,z)``. To first order in the swing α the fit is January's:
  ``caster ≈ (camber_inner − camber_outer) / (2 sin α)`` (2.88 × Δcamber at 10°, 1.46 × at 20°) and
  ``SAI ≈ (rise_inner − rise_outer) / (2 sin α)`` where the rise is the locked head's x-axis tilt
  above horizontal (−θ). The fit is exact where the formula errs by ~0.15° (the formula ignores the
  axis's other tilt and the difference between the turn about the axis and the steer angle; see
  ``january_caster_deg``). An accelerometer bias is fixed in the head, so it turns every assembled
  pose by the same body-fixed rotation, which cancels from the relative rotations; gyro drift only
  touches the headings, i.e. the scale of the turns. That is why it ships (README "Caster and SAI").

A pendulum head left free during the sweep hides the knuckle's rotation about the clamp axis (gravity
keeps the housing x-axis level): its poses are not one rotation about one axis, but nearly (the hidden
turn grows with the steer angle), so both methods read an SAI near 0 and caster ~0.1° off with
residuals of only 0.1° at ±10° (0.4° at ±20°); they refuse it (``min_sai_deg``, ``max_residual_deg``).
The free head's camber, and with it January's caster, would still be right.

Uncertainty: the pose noise (``euler_sem_deg`` per axis of each mean Euler set, ``accel_sem_g`` per
axis of each mean accelerometer vector, floors such as quantisation included by the caller) through
the fit's normal matrix; the vertical (direct: its noise over N poses and ``vertical_sigma_deg``), the
thrust-line direction (``heading_sigma_deg``), the housing x-axis about k (``frame_yaw_sigma_deg``), a
constant gyro bias over the sweep (``gyro_bias_sigma_deg_per_h`` with ``pose_times_s``), and the gyro's
and accelerometer's scale-factor/cross-axis matrices (ppm, 1σ per entry). The camber change needs the
accelerometer's: M_a scales its tilt changes (1 % of 2° of camber change is 0.06° of caster). For the
direct method leave them at 0 when ``up_G`` is corrected by a gravity reference fitted with the head
upright: its bias absorbs ``M_a·k``, and ``M_a·(up − k)`` is ppm of a degree. Each source is
propagated by assembling the poses with the source perturbed and passing the change through the fit's
first-order response (independent sources; a test holds it to a full re-fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .calibration import SensorFrame
from .errors import ToecanError
from .geometry import (
    T_phi,
    T_psi,
    T_theta,
    euler_to_matrix,
    right_jacobian,
    rotation_about,
    skew,
    so3_exp,
    so3_log,
    tangent_basis,
    wrap_deg,
)

__all__ = [
    "SteeringError",
    "SHIPPED_METHOD",
    "METHODS",
    "MIN_SWING_DEG",
    "DEFAULT_MAX_RESIDUAL_DEG",
    "MIN_PLAUSIBLE_SAI_DEG",
    "TOOT_REFERENCE_DEG",
    "MAX_TOOT_GAP_DEG",
    "SteeringAxis",
    "ToeOutOnTurns",
    "steering_axis",
    "direct_axis",
    "camber_change_axis",
    "runway_G0",
    "thrust_frame",
    "axis_from_angles",
    "angles_from_axis",
    "included_angle",
    "cross_caster",
    "cross_sai",
    "toe_out_on_turns",
    "ackermann_outer_deg",
    "january_caster_deg",
    "january_sai_deg",
]

Array = NDArray[np.float64]
Method = Literal["direct", "camber_change"]
METHODS: tuple[str, ...] = ("direct", "camber_change")
#: The method toecan ships (README "Caster and SAI": the benchmark's figures decide).
SHIPPED_METHOD: Method = "camber_change"
#: Smallest swing accepted to each side (degrees of steer angle). Caster's error grows as 1/sin α:
#: the procedure asks for 10° (or 20°); below 5° the sweep is a "turn too small".
MIN_SWING_DEG = 5.0
#: A pose further than this (degrees) from the one-axis model was not a rigid steering motion: the head
#: was not locked (a free pendulum head leaves residuals of degrees), the wheel rolled, the clamp
#: slipped, or the wheel was not still. Noise leaves ~0.001–0.02° (consumer gyro drift over a sweep).
DEFAULT_MAX_RESIDUAL_DEG = 0.05
#: Smallest plausible SAI (degrees). Road vehicles have 5–18°; a pendulum head left free during the
#: sweep keeps its x-axis level, so both methods read SAI ≈ 0 (and caster ~0.1° off) with residuals that
#: a 10° sweep leaves near noise (0.1°). Below this the sweep is refused as "head not locked".
MIN_PLAUSIBLE_SAI_DEG = 3.0
#: Toe-out on turns is quoted at this inner-wheel angle (the specifications' "inner 20°").
TOOT_REFERENCE_DEG = 20.0
#: The sweep's inner wheel must be within this of ``at_inner_deg`` for the Ackermann interpolation.
MAX_TOOT_GAP_DEG = 3.0

_LEFT = ("FL", "RL")
_FRONT = ("FL", "FR")
_TINY_RAD = 1e-12  # a pose noise floor that keeps the weights finite for exact (test) poses


class SteeringError(ToecanError, ValueError):
    """A sweep that cannot give a steering axis, or bad input to the steering math; the message says why."""


# ------------------------------------------------------------------ conventions


def _check_wheel(wheel: str) -> str:
    if wheel not in _FRONT:
        raise SteeringError(f"caster and SAI are measured on the front wheels FL, FR, got {wheel!r}")
    return wheel


def _sign(wheel: str) -> float:
    """−1 on left wheels, +1 on right wheels: SAI = atan2(sign·a_y, a_z)."""
    return -1.0 if wheel in _LEFT else 1.0


def axis_from_angles(wheel: str, caster_deg: float, sai_deg: float) -> Array:
    """The unit steering axis in the thrust-line frame V (forward, left, up) of a caster and an SAI.

    ``a ∝ (−tan caster, ∓tan SAI, 1)`` (upper sign: left wheels; module docstring).
    """
    _check_wheel(wheel)
    for name, v in (("caster_deg", caster_deg), ("sai_deg", sai_deg)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and abs(v) < 60.0):
            raise SteeringError(f"{name} must be a finite angle within ±60°, got {v!r}")
    a = np.array([-math.tan(math.radians(caster_deg)), _sign(wheel) * math.tan(math.radians(sai_deg)), 1.0])
    return a / np.linalg.norm(a)


def angles_from_axis(wheel: str, axis_V: ArrayLike) -> tuple[float, float]:
    """(caster_deg, sai_deg) of an axis in V: ``atan2(−a_x, a_z)``, ``atan2(∓a_y, a_z)``; the axis is turned up."""
    _check_wheel(wheel)
    a = np.asarray(axis_V, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or float(np.linalg.norm(a)) == 0.0:
        raise SteeringError(f"axis_V must be a finite non-zero 3-vector, got {a!r}")
    if a[2] < 0.0:
        a = -a
    return (math.degrees(math.atan2(-a[0], a[2])), math.degrees(math.atan2(_sign(wheel) * a[1], a[2])))


def _angles_jacobian(wheel: str, a: Array) -> Array:
    """d(caster, SAI)/d(a) in rad per unit, (2, 3)."""
    ax, ay, az = a
    s = _sign(wheel)
    dc = np.array([-az, 0.0, ax]) / (ax * ax + az * az)
    ds = np.array([0.0, s * az, -s * ay]) / (ay * ay + az * az)
    return np.stack([dc, ds])


def runway_G0(frame: SensorFrame, R_ref: ArrayLike) -> Array:
    """The runway's forward direction in G0: the housing x-axis in the zeroing fixture, ``R_ref·i_S``."""
    R = np.asarray(R_ref, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise SteeringError("R_ref must be a finite 3×3 rotation matrix (the zeroing pose, eq. 1)")
    return R @ frame.i


def thrust_frame(up_G0: ArrayLike, runway: ArrayLike, thrust_deg: float = 0.0) -> Array:
    """The thrust-line frame V in G0: columns forward (thrust line, horizontal), left, up.

    ``up_G0`` the upward vertical in G0, ``runway`` the runway's forward direction in G0 (projected
    on the horizontal), ``thrust_deg`` the thrust angle (positive: the thrust line points right, so
    its heading is ``−thrust_deg``).
    """
    u = np.asarray(up_G0, dtype=float)
    r = np.asarray(runway, dtype=float)
    if u.shape != (3,) or r.shape != (3,) or not (np.all(np.isfinite(u)) and np.all(np.isfinite(r))):
        raise SteeringError("up_G0 and the runway direction must be finite 3-vectors")
    if not math.isfinite(thrust_deg) or abs(thrust_deg) > 45.0:
        raise SteeringError(f"thrust_deg must be a finite angle within ±45°, got {thrust_deg!r}")
    nu = float(np.linalg.norm(u))
    if nu == 0.0:
        raise SteeringError("up_G0 is a zero vector")
    u = u / nu
    r = r - (r @ u) * u
    nr = float(np.linalg.norm(r))
    if nr < 1e-3:
        raise SteeringError("the runway direction is vertical: no thrust line is defined")
    f = rotation_about(u, -float(thrust_deg)) @ (r / nr)
    return np.column_stack([f, np.cross(u, f), u])


# ------------------------------------------------------------------ results


@dataclass(frozen=True, eq=False)
class SteeringAxis:
    """One front wheel's steering axis from one sweep (``steering_axis``); angles in degrees, σ 1σ.

    Attributes:
        wheel: "FL" or "FR". method: "direct" or "camber_change".
        caster_deg, caster_sigma_deg: caster (top rearward positive) and its 1σ.
        sai_deg, sai_sigma_deg: SAI (top inboard positive) and its 1σ.
        cov_deg2: (2, 2) covariance of (caster, SAI).
        axis_V: the unit axis in the thrust-line frame (forward, left, up), pointing up.
        swing_left_deg, swing_right_deg: the largest steer angle reached to the left and to the right
            (both ≥ 0); ``inner_swing_deg``/``outer_swing_deg`` name them by this wheel's side.
        steer_deg: (N,) steer angle of each pose from pose 0 (left positive).
        turn_deg: (N,) the fitted rotation about the axis of each pose from pose 0 (right-handed about
            the upward axis; a little larger than the steer angle, the axis being tilted).
        pose_residuals_deg: (N,) each pose's distance from the one-axis model; ``residual_deg`` their RMS.
        n_poses: N.
        sigma_noise_deg: (caster, SAI) 1σ from the pose noise alone (the rest is systematic sources).
    """

    wheel: str
    method: str
    caster_deg: float
    caster_sigma_deg: float
    sai_deg: float
    sai_sigma_deg: float
    cov_deg2: Array
    axis_V: Array
    swing_left_deg: float
    swing_right_deg: float
    steer_deg: Array
    turn_deg: Array
    pose_residuals_deg: Array
    residual_deg: float
    n_poses: int
    sigma_noise_deg: tuple[float, float]

    @property
    def inner_swing_deg(self) -> float:
        """The swing toward the wheel's own side (toe-out: left for FL, right for FR)."""
        return self.swing_left_deg if self.wheel in _LEFT else self.swing_right_deg

    @property
    def outer_swing_deg(self) -> float:
        """The swing away from the wheel's own side."""
        return self.swing_right_deg if self.wheel in _LEFT else self.swing_left_deg


@dataclass(frozen=True)
class ToeOutOnTurns:
    """Toe-out on turns from one turn of the sweep (degrees; steer angles as magnitudes).

    ``inner_deg``/``outer_deg``: the two wheels' steer angles at the turned pose; ``outer_at_deg`` the
    outer wheel's angle when the inner one is at ``at_inner_deg``, from the Ackermann relation
    ``cot(outer) − cot(inner) = const`` fitted to the pose (exact for an ideal Ackermann linkage, and
    the pose is within ``MAX_TOOT_GAP_DEG`` of the reference); ``toe_out_deg = at_inner_deg −
    outer_at_deg`` (e.g. 20 − 18.51 = 1.49).
    """

    turn: str
    inner_wheel: str
    outer_wheel: str
    inner_deg: float
    outer_deg: float
    at_inner_deg: float
    outer_at_deg: float
    outer_at_sigma_deg: float
    toe_out_deg: float
    toe_out_sigma_deg: float


# ------------------------------------------------------------------ the fit







def _fit_axis(Rs: Array, W: Array, iterations: int = 30) -> tuple[Array, Array, Array, Array, Array]:
    """Weighted fit of ``R_i = A·Rot(k, ψ_i)`` (ψ_0 = 0) to orientations Rs (N, 3, 3) in one space frame.

    ``W`` (N, 3, 3): inverse covariance of each pose's error, as a body rotation vector (radians),
    ``R_i,measured = R_i·Exp(ε_i)``. Returns the space-fixed axis ``a = A·k`` (pointing up, z > 0), the
    turns ψ (N,), the residual vectors (N, 3), the covariance (3, 3) of ``a``'s error and the gain
    (3, 3N): ``δa = gain·vec(ε)`` for small pose perturbations ε (first order; what the systematic
    sources are propagated with). Start: k from the all-pairs closed form (the eigenvector of
    Σ (Q − I)ᵀ(Q − I), as ``calibration.estimate_z_axis``), A = R_0; then Gauss–Newton.
    """
    n = len(Rs)
    i, j = np.triu_indices(n, 1)
    D = np.swapaxes(Rs[i], -1, -2) @ Rs[j] - np.eye(3)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->ij", D, D))
    k = vecs[:, 0]
    A = Rs[0].copy()
    if (A @ k)[2] < 0.0:
        k = -k
    Q = np.swapaxes(A, -1, -2) @ Rs
    v = np.stack([Q[:, 2, 1] - Q[:, 1, 2], Q[:, 0, 2] - Q[:, 2, 0], Q[:, 1, 0] - Q[:, 0, 1]], -1)
    psi = np.arctan2(0.5 * (v @ k), 0.5 * (np.trace(Q, axis1=-2, axis2=-1) - 1.0))
    psi[0] = 0.0
    L = np.linalg.cholesky(W)  # W = L·Lᵀ: whitened residual Lᵀ·r

    def residuals(A: Array, k: Array, psi: Array) -> Array:
        P = rotation_about(k, psi, degrees=False)
        return so3_log(np.swapaxes(A @ P, -1, -2) @ Rs)

    def jacobian(k: Array, psi: Array, basis: Array) -> Array:
        P = rotation_about(k, psi, degrees=False)
        J = np.zeros((3 * n, n + 4))
        for m in range(n):
            rows = slice(3 * m, 3 * m + 3)
            J[rows, 0:3] = P[m].T
            J[rows, 3:5] = psi[m] * right_jacobian(psi[m] * k) @ basis.T
            if m > 0:
                J[rows, 4 + m] = k
        return J

    def whiten(x: Array) -> Array:  # (3n,) or (3n, p) → Lᵀ per pose
        xs = x.reshape(n, 3, -1)
        return np.einsum("nji,njp->nip", L, xs).reshape(x.shape)

    basis = tangent_basis(k)
    for _ in range(iterations):
        r = residuals(A, k, psi).reshape(-1)
        J = jacobian(k, psi, basis)
        step, *_ = np.linalg.lstsq(whiten(J), whiten(r), rcond=None)
        A = A @ so3_exp(step[0:3])
        k = k + basis.T @ step[3:5]
        k /= np.linalg.norm(k)
        psi[1:] += step[5:]
        basis = tangent_basis(k)
        if float(np.max(np.abs(step))) < 1e-14:
            break
    res = residuals(A, k, psi)
    Jw = whiten(jacobian(k, psi, basis))
    N_inv = np.linalg.pinv(Jw.T @ Jw)
    # a = A·k; A → A·Exp(δa), k → k + Bᵀ·δk: δ(a) = A·(−[k]×·δa + Bᵀ·δk)
    G = A @ np.hstack([-skew(k), basis.T])
    cov_a = G @ N_inv[0:5, 0:5] @ G.T
    # a pose perturbation ε moves the residual by +ε, so the step by pinv(Jw)·whiten(ε)
    P_w = (N_inv @ Jw.T)[0:5]  # (5, 3n) on whitened residuals
    Lt = np.zeros((3 * n, 3 * n))
    for m in range(n):
        Lt[3 * m:3 * m + 3, 3 * m:3 * m + 3] = L[m].T
    gain = G @ P_w @ Lt
    a = A @ k
    if a[2] < 0.0:
        a, psi, gain = -a, -psi, -gain
    return a, psi, res, cov_a, gain


def _as_per_pose(value: ArrayLike, n: int, name: str) -> Array:
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise SteeringError(f"{name} must be a number ≥ 0 or one per pose ({n}), got shape {v.shape}")
    return v


def _check_number(name: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(float(v)):
        raise SteeringError(f"{name} must be a finite number, got {v!r}")
    if float(v) < 0.0:
        raise SteeringError(f"{name} must be ≥ 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class _Solution:
    a_V: Array
    caster_deg: float
    sai_deg: float
    cov_rad2: Array  # (2, 2) of (caster, SAI) from the pose noise, rad²
    gain: Array  # (2, 3N): δ(caster, SAI) in rad per body perturbation of the assembled poses
    Rs: Array  # the assembled poses (N, 3, 3) in V
    steer_deg: Array
    turn_deg: Array
    residuals_deg: Array


def _assemble(method: str, E: Array, up_G: Array, frame: SensorFrame, runway: Array, thrust_deg: float,
              euler_sem_rad: Array, accel_sem_g: Array, frame_tilt_rad: Array | None = None
              ) -> tuple[Array, Array]:
    """The housing's orientations in V (N, 3, 3) by ``method`` and their body-frame inverse covariances."""
    n = len(E)
    up_unit = up_G / np.linalg.norm(up_G, axis=1, keepdims=True)
    up_G0 = np.mean(E @ up_unit[:, :, None], axis=0)[:, 0]
    R_G0V = thrust_frame(up_G0, runway, thrust_deg)
    if frame_tilt_rad is not None:  # a perturbed V (for the vertical's and the heading's σ)
        R_G0V = R_G0V @ so3_exp(frame_tilt_rad)
    R_VG0 = R_G0V.T
    R_GS = frame.R_GS
    if method == "direct":
        Rs = R_VG0 @ E @ R_GS  # the housing in V, from the gyro alone
        var = euler_sem_rad**2 + _TINY_RAD**2
        return Rs, np.eye(3)[None, :, :] / var[:, None, None]
    up_S = up_unit @ R_GS  # row form of R_GSᵀ·up_G
    x_V = (R_VG0 @ E @ frame.i[:, None])[:, :, 0]
    h = np.arctan2(x_V[:, 1], x_V[:, 0])
    theta = np.arcsin(np.clip(-up_S[:, 0], -1.0, 1.0))
    phi = np.arctan2(up_S[:, 1], up_S[:, 2])
    Tt, Tf = T_theta(theta, degrees=False), T_phi(phi, degrees=False)
    Rs = T_psi(h, degrees=False) @ Tt @ Tf
    # body-frame error of the assembled pose: R·Exp(J_e·(dψ, dθ, dφ))
    ez, ey = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    c_psi = np.swapaxes(Tf, -1, -2) @ np.swapaxes(Tt, -1, -2) @ ez
    c_theta = np.swapaxes(Tf, -1, -2) @ ey
    c_phi = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3))
    Je = np.stack([c_psi, c_theta, c_phi], axis=-1)  # (n, 3, 3)
    var_h = euler_sem_rad**2 + _TINY_RAD**2
    var_t = accel_sem_g**2 + _TINY_RAD**2  # per axis of a unit vector: radians of tilt
    S = Je @ (np.stack([var_h, var_t, var_t], -1)[:, :, None] * np.swapaxes(Je, -1, -2))
    return Rs, np.linalg.inv(S)


def _solve(wheel: str, Rs: Array, W: Array) -> _Solution:
    """Axis fit of the assembled poses → caster, SAI, their noise covariance and gain, steer angles."""
    a, psi, res, cov_a, gain = _fit_axis(Rs, W)
    caster, sai = angles_from_axis(wheel, a)
    Jc = _angles_jacobian(wheel, a)
    j_V = Rs[:, :, 1]  # the clamp axis (housing y) in V
    h_w = np.degrees(np.arctan2(-j_V[:, 0], j_V[:, 1]))
    steer = wrap_deg(h_w - h_w[0])
    return _Solution(a, caster, sai, Jc @ cov_a @ Jc.T, Jc @ gain, Rs, steer, np.degrees(psi),
                     np.degrees(np.linalg.norm(res, axis=1)))


def steering_axis(
    wheel: str,
    eulers_deg: ArrayLike,
    up_G: ArrayLike,
    frame: SensorFrame,
    R_ref: ArrayLike,
    *,
    method: Method = SHIPPED_METHOD,
    thrust_deg: float = 0.0,
    euler_sem_deg: ArrayLike = 0.0,
    accel_sem_g: ArrayLike = 0.0,
    vertical_sigma_deg: float = 0.0,
    heading_sigma_deg: float = 0.0,
    frame_yaw_sigma_deg: float = 0.0,
    pose_times_s: ArrayLike | None = None,
    gyro_bias_sigma_deg_per_h: float = 0.0,
    gyro_scale_ppm: float = 0.0,
    gyro_cross_axis_ppm: float = 0.0,
    accel_scale_ppm: float = 0.0,
    accel_cross_axis_ppm: float = 0.0,
    max_residual_deg: float | None = DEFAULT_MAX_RESIDUAL_DEG,
    min_swing_deg: float = MIN_SWING_DEG,
    min_sai_deg: float | None = MIN_PLAUSIBLE_SAI_DEG,
) -> SteeringAxis:
    """Caster and SAI of one front wheel from the still poses of a locked-head sweep (module docstring).

    ``eulers_deg`` (N ≥ 3, 3): mean Euler sets, pose 0 straight ahead; ``up_G`` (N, 3): the upward
    vertical in G at each pose (bias-corrected mean accelerometer vector, any length); ``frame``: the
    housing frame in G; ``R_ref``: the zeroing pose (eq. 1 matrix; the runway is ``R_ref·i_S``);
    ``thrust_deg``: the measured thrust angle; ``frame_yaw_sigma_deg``: 1σ of ``i_S`` about k. Noise and systematic figures: module docstring ("Uncertainty").
    ``euler_sem_deg``/``accel_sem_g`` are scalars or one per pose.

    Raises SteeringError for bad input, a swing under ``min_swing_deg`` to either side ("turn too
    small"), a pose more than ``max_residual_deg`` off the one-axis model, or an SAI under ``min_sai_deg``
    (a free head; None switches either check off).
    """
    _check_wheel(wheel)
    if method not in METHODS:
        raise SteeringError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    try:
        e = np.asarray(eulers_deg, dtype=float)
        up = np.asarray(up_G, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SteeringError(f"eulers_deg and up_G must be (N, 3) arrays of numbers: {exc}") from None
    if e.ndim != 2 or e.shape[1] != 3 or e.shape[0] < 3:
        raise SteeringError(f"eulers_deg must be (N, 3) with N ≥ 3 poses (straight ahead and both turns), got {e.shape}")
    n = len(e)
    if up.shape != e.shape:
        raise SteeringError(f"up_G must be one vertical per pose, shape {e.shape}, got {up.shape}")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(up))):
        raise SteeringError("a pose's Euler set or vertical is not finite")
    if np.any(np.linalg.norm(up, axis=1) < 1e-6):
        raise SteeringError("a pose's vertical up_G is a zero vector")
    r = runway_G0(frame, R_ref)
    if not isinstance(thrust_deg, (int, float, np.floating)) or not math.isfinite(thrust_deg):
        raise SteeringError(f"thrust_deg must be a finite number, got {thrust_deg!r}")
    sem_e = np.radians(_as_per_pose(euler_sem_deg, n, "euler_sem_deg"))
    sem_a = _as_per_pose(accel_sem_g, n, "accel_sem_g")
    figures = {name: _check_number(name, v) for name, v in (
        ("vertical_sigma_deg", vertical_sigma_deg), ("heading_sigma_deg", heading_sigma_deg),
        ("frame_yaw_sigma_deg", frame_yaw_sigma_deg),
        ("gyro_bias_sigma_deg_per_h", gyro_bias_sigma_deg_per_h), ("gyro_scale_ppm", gyro_scale_ppm),
        ("gyro_cross_axis_ppm", gyro_cross_axis_ppm), ("accel_scale_ppm", accel_scale_ppm),
        ("accel_cross_axis_ppm", accel_cross_axis_ppm), ("min_swing_deg", min_swing_deg))}
    times: Array | None = None
    if pose_times_s is not None:
        times = np.asarray(pose_times_s, dtype=float)
        if times.shape != (n,) or not np.all(np.isfinite(times)):
            raise SteeringError(f"pose_times_s must be one finite time per pose ({n})")
    E = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])

    def assemble(E_: Array = E, up_: Array = up, tilt: Array | None = None, frame_: SensorFrame = frame) -> Array:
        return _assemble(method, E_, up_, frame_, runway_G0(frame_, R_ref), float(thrust_deg), sem_e, sem_a,
                         tilt)[0]

    sol = _solve(wheel, *_assemble(method, E, up, frame, r, float(thrust_deg), sem_e, sem_a))
    left, right = float(np.max(sol.steer_deg)), float(-np.min(sol.steer_deg))
    if min(left, right) < figures["min_swing_deg"]:
        raise SteeringError(
            f"turn too small: the sweep reached {left:.2f}° left and {right:.2f}° right, at least "
            f"{figures['min_swing_deg']:g}° each way is needed (the procedure asks for 10° or 20°)")
    worst = int(np.argmax(sol.residuals_deg))
    if max_residual_deg is not None and float(sol.residuals_deg[worst]) > max_residual_deg:
        raise SteeringError(
            f"pose {worst} is {float(sol.residuals_deg[worst]):.3f}° off a rotation about one axis (limit "
            f"{max_residual_deg:g}°): the head was not locked, the wheel rolled (brakes), the clamp slipped "
            "or the wheel was not still")
    if min_sai_deg is not None and sol.sai_deg < min_sai_deg:
        raise SteeringError(
            f"SAI {sol.sai_deg:.2f}° is implausible (at least {min_sai_deg:g}°): the head was not locked for the "
            "sweep (a free pendulum head hides the knuckle's rotation about the clamp)")

    # systematic sources, each by re-solving with the source perturbed (first order)
    var = np.degrees(np.degrees(sol.cov_rad2))
    noise = (math.sqrt(var[0, 0]), math.sqrt(var[1, 1]))

    def add(Rs_p: Array, sigma: float) -> None:
        """Add the variance of a source that turns the assembled poses into ``Rs_p`` per ``1/sigma`` of it."""
        nonlocal var
        d = np.degrees(sol.gain @ so3_log(np.swapaxes(sol.Rs, -1, -2) @ Rs_p).reshape(-1)) * sigma
        var = var + np.outer(d, d)

    eps = 1e-4  # rad: small against the angles, large against round-off
    # the vertical: its noise over N poses (direct) plus the stated bias σ; the heading of the thrust line
    v_sig = math.radians(figures["vertical_sigma_deg"])
    if method == "direct":
        v_sig = math.hypot(v_sig, float(np.sqrt(np.mean(sem_a**2) / n)))
    for axis, sig in ((0, v_sig), (1, v_sig), (2, math.radians(figures["heading_sigma_deg"]))):
        if sig > 0.0:
            w = np.zeros(3)
            w[axis] = eps
            add(assemble(tilt=w), sig / eps)
    # the housing x-axis about k (the fixture's runway direction in the body; README "Caster and SAI")
    y_sig = math.radians(figures["frame_yaw_sigma_deg"])
    if y_sig > 0.0:
        turn = rotation_about(frame.k, math.degrees(eps))
        turned = SensorFrame(k=frame.k, i=turn @ frame.i, j=turn @ frame.j)
        add(assemble(frame_=turned), y_sig / eps)
    # a constant gyro bias over the sweep: E_i → E_i·Exp(b·(t_i − t_0))
    b_sig = math.radians(figures["gyro_bias_sigma_deg_per_h"]) / 3600.0
    if b_sig > 0.0 and times is not None:
        dt = times - times[0]
        rate = eps / max(float(np.max(np.abs(dt))), 1e-9)
        for axis in range(3):
            w = np.zeros(3)
            w[axis] = rate
            E_p = np.stack([E[m] @ so3_exp(w * dt[m]) for m in range(n)])
            add(assemble(E_=E_p), b_sig / rate)
    # the gyro's matrix M: a turn ψ about k reads as Exp(ψ·(I + M)·k) from pose 0
    g_sc, g_cr = 1e-6 * figures["gyro_scale_ppm"], 1e-6 * figures["gyro_cross_axis_ppm"]
    a_sc, a_cr = 1e-6 * figures["accel_scale_ppm"], 1e-6 * figures["accel_cross_axis_ppm"]
    rel = [so3_log(E[0].T @ E[m]) for m in range(n)]
    for row in range(3):
        for col in range(3):
            M = np.zeros((3, 3))
            M[row, col] = eps
            sg = g_sc if row == col else g_cr
            if sg > 0.0:
                E_p = np.stack([E[0] @ so3_exp((np.eye(3) + M) @ rel[m]) for m in range(n)])
                add(assemble(E_=E_p), sg / eps)
            sa = a_sc if row == col else a_cr
            if sa > 0.0:
                add(assemble(up_=up @ (np.eye(3) + M).T), sa / eps)
    return SteeringAxis(
        wheel=wheel, method=method,
        caster_deg=sol.caster_deg, caster_sigma_deg=float(math.sqrt(var[0, 0])),
        sai_deg=sol.sai_deg, sai_sigma_deg=float(math.sqrt(var[1, 1])), cov_deg2=var,
        axis_V=sol.a_V, swing_left_deg=left, swing_right_deg=right, steer_deg=sol.steer_deg,
        turn_deg=sol.turn_deg, pose_residuals_deg=sol.residuals_deg,
        residual_deg=float(np.sqrt(np.mean(sol.residuals_deg**2))), n_poses=n, sigma_noise_deg=noise,
    )


def direct_axis(*args: object, **kwargs: object) -> SteeringAxis:
    """``steering_axis(..., method="direct")``: the axis of the gyro's relative rotations."""
    return steering_axis(*args, **{**kwargs, "method": "direct"})  # type: ignore[arg-type]


def camber_change_axis(*args: object, **kwargs: object) -> SteeringAxis:
    """``steering_axis(..., method="camber_change")``: gravity's camber and pitch with the gyro's heading."""
    return steering_axis(*args, **{**kwargs, "method": "camber_change"})  # type: ignore[arg-type]


# ------------------------------------------------------------------ derived quantities


def included_angle(axis: SteeringAxis, camber_deg: float, camber_sigma_deg: float) -> tuple[float, float]:
    """Included angle = SAI + camber (degrees, the wheel's camber at straight ahead) and its 1σ."""
    if not (math.isfinite(camber_deg) and math.isfinite(camber_sigma_deg) and camber_sigma_deg >= 0):
        raise SteeringError(f"camber must be finite with σ ≥ 0, got {camber_deg!r} ± {camber_sigma_deg!r}")
    return axis.sai_deg + camber_deg, math.hypot(axis.sai_sigma_deg, camber_sigma_deg)


def _pair(fl: SteeringAxis, fr: SteeringAxis) -> None:
    if fl.wheel != "FL" or fr.wheel != "FR":
        raise SteeringError(f"cross values need FL then FR, got {fl.wheel} and {fr.wheel}")


def cross_caster(fl: SteeringAxis, fr: SteeringAxis) -> tuple[float, float]:
    """Cross caster FL − FR (degrees) and its 1σ."""
    _pair(fl, fr)
    return fl.caster_deg - fr.caster_deg, math.hypot(fl.caster_sigma_deg, fr.caster_sigma_deg)


def cross_sai(fl: SteeringAxis, fr: SteeringAxis) -> tuple[float, float]:
    """Cross SAI FL − FR (degrees) and its 1σ."""
    _pair(fl, fr)
    return fl.sai_deg - fr.sai_deg, math.hypot(fl.sai_sigma_deg, fr.sai_sigma_deg)


def _cot(x_deg: float) -> float:
    return 1.0 / math.tan(math.radians(x_deg))


def ackermann_outer_deg(inner_deg: float, k: float) -> float:
    """The outer wheel's angle (degrees) for an inner angle under ``cot(outer) − cot(inner) = k``."""
    if not (0.0 < inner_deg < 90.0) or not math.isfinite(k):
        raise SteeringError(f"inner angle must be in (0°, 90°) and k finite, got {inner_deg!r}, {k!r}")
    return math.degrees(math.atan2(1.0, _cot(inner_deg) + k))


def toe_out_on_turns(
    turn: Literal["left", "right"],
    inner_deg: float,
    outer_deg: float,
    *,
    inner_sigma_deg: float,
    outer_sigma_deg: float,
    at_inner_deg: float = TOOT_REFERENCE_DEG,
) -> ToeOutOnTurns:
    """Toe-out on turns from the two front wheels' steer angles at one turned pose (see ``ToeOutOnTurns``).

    ``turn`` "left" (FL inner) or "right" (FR inner); the angles are magnitudes in degrees.
    """
    if turn not in ("left", "right"):
        raise SteeringError(f"turn must be 'left' or 'right', got {turn!r}")
    vals = (inner_deg, outer_deg, inner_sigma_deg, outer_sigma_deg, at_inner_deg)
    if not all(isinstance(v, (int, float, np.floating)) and math.isfinite(v) for v in vals):
        raise SteeringError(f"toe-out on turns needs finite angles and σ, got {vals!r}")
    if min(inner_sigma_deg, outer_sigma_deg) < 0:
        raise SteeringError("σ must be ≥ 0")
    if not (0.0 < outer_deg <= inner_deg < 90.0):
        raise SteeringError(
            f"the inner wheel must turn further than the outer one (0 < outer ≤ inner < 90°), got "
            f"inner {inner_deg:.3f}°, outer {outer_deg:.3f}°")
    if abs(inner_deg - at_inner_deg) > MAX_TOOT_GAP_DEG:
        raise SteeringError(
            f"turn too small for toe-out on turns: the inner wheel reached {inner_deg:.2f}°, "
            f"within {MAX_TOOT_GAP_DEG:g}° of {at_inner_deg:g}° is needed")
    def outer_at(i: float, o: float) -> float:
        return ackermann_outer_deg(at_inner_deg, _cot(o) - _cot(i))

    o_at = outer_at(inner_deg, outer_deg)
    h = 1e-4
    di = (outer_at(inner_deg + h, outer_deg) - outer_at(inner_deg - h, outer_deg)) / (2 * h)
    do = (outer_at(inner_deg, outer_deg + h) - outer_at(inner_deg, outer_deg - h)) / (2 * h)
    sigma = math.hypot(di * inner_sigma_deg, do * outer_sigma_deg)
    inner_w, outer_w = ("FL", "FR") if turn == "left" else ("FR", "FL")
    return ToeOutOnTurns(turn, inner_w, outer_w, float(inner_deg), float(outer_deg), float(at_inner_deg),
                         o_at, sigma, at_inner_deg - o_at, sigma)


def january_caster_deg(camber_inner_deg: float, camber_outer_deg: float, swing_deg: float) -> float:
    """SAE 850219's caster: ``(camber_inner − camber_outer) / (2·sin α)`` (degrees in, degrees out).

    The textbook approximation (2.88 × Δcamber at α = 10°, 1.46 × at 20°): for caster 6° and SAI 13°
    it reads ~0.1–0.2° low, which is why ``steering_axis`` fits the whole model instead.
    """
    if not (0.0 < swing_deg < 90.0):
        raise SteeringError(f"swing_deg must be in (0°, 90°), got {swing_deg!r}")
    return (camber_inner_deg - camber_outer_deg) / (2.0 * math.sin(math.radians(swing_deg)))


def january_sai_deg(rise_inner_deg: float, rise_outer_deg: float, swing_deg: float) -> float:
    """SAI the same way from the locked head's rise (x-axis tilt above horizontal, −pitch θ) at the two turns."""
    return january_caster_deg(rise_inner_deg, rise_outer_deg, swing_deg)
