"""The z-axis calibration: Theorem 1 as published, a better estimator, the sensor frame.

The paper (Young & Hsu, Theorem 1, eq. 2) finds the housing z-axis ``k`` — the
upward normal of the platform the housing lies on — in gyro coordinates from
two turns on the platform. ``theorem1_z_axis`` is that formula, unchanged: it
is the reference. ``estimate_z_axis`` is the estimator toecan uses: every
relative rotation between two flat poses on the platform is a rotation about
the same body-fixed axis ``k``, so it fits that axis to the whole relative
rotations of all poses, with an honest uncertainty and residuals that name a
pose that was not flat. Given the capture times it also models the gyro's drift between the
poses (issue 10): a constant bias as two nuisance parameters, and the angle random walk's
covariance (generalised least squares); turns that go one way at a steady pace cannot tell the
drift from a tilted axis, a procedure that turns back and forth can.

From ``k`` the rest follows (the frames of the paper, README "Conventions"): ``sensor_frame`` completes
the housing frame S in G, ``heading_deg`` and ``camber_deg`` turn gyro
orientations and the vertical into the README's heading and camber.

The same platform poses give camber from gravity (issue 10): ``fit_gravity_reference`` takes their
mean accelerometer vectors apart into the housing normal plus the accelerometer bias (fixed in the
sensor) and the platform's tilt (fixed in the world), and ``gravity_camber_deg`` measures a wheel's
camber against it, free of drift. Every σ states what it covers: ``estimate_z_axis`` adds the gyro's
datasheet scale-factor/cross-axis matrix and the bus quantisation (``quantisation_bias_deg``).

Pure math: no CAN, no I/O. Angles in degrees on the API.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ToecanError
from .geometry import (
    angle_between_deg,
    axis_angle,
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
    "CalibrationError",
    "MIN_TURN_DEG",
    "MAX_GYRO_TILT_DEG",
    "DEFAULT_MAX_RESIDUAL_DEG",
    "theorem1_z_axis",
    "ZAxisEstimate",
    "estimate_z_axis",
    "quantisation_bias_deg",
    "check_plausible",
    "SensorFrame",
    "sensor_frame",
    "sensor_frame_from_side_faces",
    "heading_deg",
    "camber_deg",
    "GravityReference",
    "fit_gravity_reference",
    "gravity_camber_deg",
]

Array = NDArray[np.float64]

#: Smallest accepted relative rotation (degrees) between the poses a z-axis is
#: computed from. Theorem 1's error grows as the noise over the square of the
#: turn (ΔV1 and ΔV2 become nearly parallel chords): measured with 0.01°
#: white noise per Euler angle, ±10° turns err by 0.36° on average, ±30° by
#: 0.045°, ±90° by 0.009°. Below 10° a calibration is worthless for a ±0.02°
#: instrument whatever the averaging, and the limit keeps a pose captured
#: before the sensor was turned from passing silently.
MIN_TURN_DEG = 10.0

#: The housing z-axis must be within this angle of the gyro z-axis. The sign of
#: ``k`` is chosen so that it points along +z of the gyro (``k·e_z > 0``); far
#: from it that choice becomes ambiguous, and a gyro mounted on its side or
#: upside down is not a use case (assembly misalignment is a few degrees).
MAX_GYRO_TILT_DEG = 45.0

#: Default limit for ``check_plausible``: a pose further than this from the
#: fitted common-axis model was not flat on the platform. Averaged poses have
#: ~0.001° of noise (0.01° per sample over 200 samples), so 0.05° is far above
#: noise yet well below the tilt a chip under the housing produces.
DEFAULT_MAX_RESIDUAL_DEG = 0.05


class CalibrationError(ToecanError, ValueError):
    """A calibration input or result that must not be used; the message says why."""


# ---------------------------------------------------------------------------
# input checks


def _euler_set(value: ArrayLike, name: str) -> Array:
    try:
        e = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name} must be an Euler set (yaw, pitch, roll) in degrees: {exc}") from None
    if e.shape != (3,):
        raise CalibrationError(f"{name} must be one Euler set (yaw, pitch, roll) in degrees, got shape {e.shape}")
    if not np.all(np.isfinite(e)):
        raise CalibrationError(f"{name} is not finite: {e.tolist()} (a NaN or infinite angle)")
    return e


def _pose_array(poses: ArrayLike) -> Array:
    try:
        p = np.asarray(poses, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"poses must be an (N, 3) array of Euler sets in degrees: {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise CalibrationError(f"poses must be an (N, 3) array of Euler sets (yaw, pitch, roll), got shape {p.shape}")
    if p.shape[0] < 3:
        raise CalibrationError(
            f"too few poses: {p.shape[0]} given, at least 3 needed (a reference and two turns; "
            "with two poses nothing would check that they turned about one axis)"
        )
    bad = ~np.all(np.isfinite(p), axis=1)
    if bad.any():
        raise CalibrationError(f"pose {int(np.argmax(bad))} is not finite: {p[int(np.argmax(bad))].tolist()}")
    return p


def _vectors(value: ArrayLike, name: str) -> Array:
    v = np.asarray(value, dtype=float)
    if v.ndim < 1 or v.shape[-1] != 3:
        raise CalibrationError(f"{name} must be a 3-vector (or an array of them), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise CalibrationError(f"{name} is not finite")
    if np.any(np.linalg.norm(v, axis=-1) == 0.0):
        raise CalibrationError(f"{name} is a zero vector")
    return v


def _matrices(value: ArrayLike, name: str) -> Array:
    R = np.asarray(value, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise CalibrationError(f"{name} must be a 3×3 rotation matrix (or an array of them), got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise CalibrationError(f"{name} is not finite")
    return R


# ---------------------------------------------------------------------------
# Theorem 1


def theorem1_z_axis(euler1: ArrayLike, euler2: ArrayLike) -> Array:
    """Theorem 1 (eq. 2) exactly as published: the housing z-axis ``k_S0`` in G0.

    ``euler1`` is the Euler set (yaw, pitch, roll, degrees) read after the
    counter-clockwise turn, ``euler2`` after the clockwise turn, both relative
    to G0 (the power-on / ZERO pose on the platform). With V0 = (1, 0, 0) and
    Vi = Tψ·Tθ·Tφ·(1, 0, 0)ᵀ (eq. 1), ΔVi = Vi − V0 and
    ``k_S0 = ΔV1 × ΔV2 / ‖ΔV1 × ΔV2‖``. G0 is G at power-on, so the result is
    the housing z-axis in gyro coordinates. No averaging, no sign fixing: this
    is the reference the better estimator is measured against.

    Raises CalibrationError for non-finite input, a CCW turn whose yaw is not
    positive or a CW turn whose yaw is not negative, any of the three
    relative rotations (G0→1, G0→2, 1→2) smaller than ``MIN_TURN_DEG``, or a
    gyro x-axis more than ``MAX_GYRO_TILT_DEG`` out of the platform plane
    (then ΔV1, ΔV2 are short and k drowns in noise).
    """
    e1 = _euler_set(euler1, "euler1 (after the counter-clockwise turn)")
    e2 = _euler_set(euler2, "euler2 (after the clockwise turn)")
    if not e1[0] > 0.0:
        raise CalibrationError(
            f"the first turn must be counter-clockwise (yaw > 0), got yaw {e1[0]:.3f}°: "
            "turns on the same side, or the turns were swapped"
        )
    if not e2[0] < 0.0:
        raise CalibrationError(
            f"the second turn must be clockwise (yaw < 0), got yaw {e2[0]:.3f}°: "
            "turns on the same side, or the turns were swapped"
        )
    R1 = euler_to_matrix(*e1)
    R2 = euler_to_matrix(*e2)
    for label, R in (("G0 to pose 1", R1), ("G0 to pose 2", R2), ("pose 1 to pose 2", R1.T @ R2)):
        angle = float(axis_angle(R)[1])
        if angle < MIN_TURN_DEG:
            raise CalibrationError(
                f"turn too small: the rotation {label} is {angle:.3f}°, at least {MIN_TURN_DEG:g}° is needed "
                "(Theorem 1's error grows as the noise divided by the square of the turn)"
            )
    V0 = np.array([1.0, 0.0, 0.0])
    dV1 = R1 @ V0 - V0
    dV2 = R2 @ V0 - V0
    # For a turn by ψ about k, ‖ΔV‖ = 2·sin(ψ/2)·sin∠(e_x, k): the chord shrinks with the cosine
    # of the gyro x-axis' elevation out of the platform plane, and the noise does not.
    for label, dV, R in (("first", dV1, R1), ("second", dV2, R2)):
        ratio = float(np.linalg.norm(dV)) / (2.0 * np.sin(np.deg2rad(float(axis_angle(R)[1])) / 2.0))
        elevation = float(np.rad2deg(np.arccos(np.clip(ratio, 0.0, 1.0))))
        if elevation > MAX_GYRO_TILT_DEG:
            raise CalibrationError(
                f"the gyro x-axis is {elevation:.1f}° out of the platform plane in the {label} turn "
                f"(at most {MAX_GYRO_TILT_DEG:g}°): Theorem 1 needs it near the plane, "
                "the sensor is not lying flat or the gyro is mounted on its side"
            )
    cross = np.cross(dV1, dV2)
    norm = float(np.linalg.norm(cross))
    return cross / norm


# ---------------------------------------------------------------------------
# the better estimator


@dataclass(frozen=True, eq=False)
class ZAxisEstimate:
    """Result of ``estimate_z_axis``.

    Attributes:
        k: housing z-axis in G (unit 3-vector), signed so that ``k·e_z > 0``
            (it points along the gyro's +z; an upside-down gyro is not supported).
        sigma_deg: 1σ uncertainty of k's direction in degrees, **per tangential
            axis**: ``sqrt(trace(cov_tangent_deg2) / 2)``. The error of k is a
            2-D vector perpendicular to k; with near-isotropic covariance (the
            recommended procedure gives that) ~39% of errors fall within 1σ,
            ~86% within 2σ and 95% within 2.45σ.
        cov_tangent_deg2: 2×2 covariance (deg²) of k's error along
            ``tangent_basis`` rows (first-order, from the Gauss–Newton normal
            matrix scaled by ``sigma_pose_deg²``).
        tangent_basis: (2, 3) orthonormal vectors perpendicular to k, in G.
        residual_deg: RMS over poses of ``pose_residuals_deg``.
        pose_residuals_deg: (N,) for each pose, the angle (degrees) between the
            measured orientation and the fitted model "reference orientation
            turned about k"; at the optimum it is entirely off-axis (the turn
            about k is fitted). Large for the pose that was not flat, was
            lifted, or was captured badly.
        n_poses: N.
        turn_angles_deg: (N,) signed turn of each pose about k relative to the
            reference pose 0 (counter-clockwise positive seen from above,
            i.e. right-handed about k), wrapped to (−180°, 180°]; the first is 0.
        sigma_pose_deg: the per-axis 1σ orientation noise of one averaged pose
            used for the uncertainty (given, or estimated from the residuals).
        sigma_estimated: True when ``sigma_pose_deg`` was estimated from the
            residuals (then ``dof`` says how well).
        dof: residual degrees of freedom, ``3N − (N + 4) = 2N − 4``: 3 per pose
            measured; fitted are the reference orientation (3), k (2) and the
            N − 1 turns.
        k_eig: the closed-form all-pairs eigenvector estimate the fit starts from.
        sigma_noise_deg: the part of ``sigma_deg`` from the pose noise alone (per tangential axis).
        sigma_gyro_deg: the part from the gyro's scale-factor/cross-axis matrix M, propagated from the
            datasheet figures given (0 when none were): the fit sees the apparent axis, not k.
        coverage_factor: the factor the pose-noise part was widened by so that 2.45σ holds 95% of the
            errors although σ_pose was estimated from the residual degrees of freedom (1 when given).
        gyro_drift_deg_per_h: with ``pose_windows_s``: the fitted constant gyro bias (drift rate) in G,
            °/h, perpendicular to k (its part along k only shifts the turns); None without.
        arw_deg_per_rt_h: the angle random walk the poses were weighted by (0: independent poses).
    """

    k: Array
    sigma_deg: float
    cov_tangent_deg2: Array
    tangent_basis: Array
    residual_deg: float
    pose_residuals_deg: Array
    n_poses: int
    turn_angles_deg: Array
    sigma_pose_deg: float
    sigma_estimated: bool
    dof: int
    k_eig: Array
    sigma_noise_deg: float = 0.0
    sigma_gyro_deg: float = 0.0
    coverage_factor: float = 1.0
    gyro_drift_deg_per_h: Array | None = None
    arw_deg_per_rt_h: float = 0.0







def _turn_about(Q: Array, k: Array) -> Array:
    """Signed angle (radians) of relative rotations Q (..., 3, 3) about k."""
    v = np.stack([Q[..., 2, 1] - Q[..., 1, 2], Q[..., 0, 2] - Q[..., 2, 0], Q[..., 1, 0] - Q[..., 0, 1]], -1)
    s = 0.5 * (v @ k)
    c = 0.5 * (np.trace(Q, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def _eigen_axis(Rs: Array) -> Array:
    """All-pairs closed form: k = eigenvector of the smallest eigenvalue of Σ (Qij − I)ᵀ(Qij − I).

    Each term is 2(1 − cos ψij)(I − a aᵀ) for a rotation by ψij about a, so the
    sum is smallest along the common axis, and big turns weigh more.
    """
    i, j = np.triu_indices(len(Rs), 1)
    D = np.swapaxes(Rs[i], -1, -2) @ Rs[j] - np.eye(3)
    M = np.einsum("nki,nkj->ij", D, D)
    _, vecs = np.linalg.eigh(M)
    k = vecs[:, 0]
    return k if k[2] >= 0.0 else -k


def _model_residuals(Rs: Array, A: Array, k: Array, psi: Array, drift: Array | None = None) -> Array:
    """Log((A·Pᵢ·Exp(Pᵢᵀ·e_i))ᵀ·Rᵢ); ``drift``: (N, 3) the gyro-bias error Dᵢ·b of each pose (rad, in G)."""
    P = rotation_about(k, psi, degrees=False)
    model = A @ P
    if drift is not None:
        model = model @ np.stack([so3_exp(np.swapaxes(P, -1, -2)[i] @ drift[i]) for i in range(len(P))])
    return so3_log(np.swapaxes(model, -1, -2) @ Rs)


def _pose_windows(value: ArrayLike, n: int) -> Array:
    """(N, 2) capture windows (start, end) in s, one clock, in capture order, not overlapping."""
    try:
        w = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"pose_windows_s must be an (N, 2) array of (start, end) times in s: {exc}") from None
    if w.shape != (n, 2):
        raise CalibrationError(f"pose_windows_s must have shape ({n}, 2), one (start, end) per pose, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise CalibrationError("pose_windows_s is not finite")
    if np.any(w[:, 1] < w[:, 0]):
        i = int(np.argmax(w[:, 1] < w[:, 0]))
        raise CalibrationError(f"pose {i}'s capture window ends before it starts: {w[i].tolist()} s")
    if np.any(w[1:, 0] < w[:-1, 1]):
        i = int(np.argmax(w[1:, 0] < w[:-1, 1])) + 1
        raise CalibrationError(f"pose {i}'s capture window starts before pose {i - 1}'s ends (give the poses "
                               "in capture order, windows not overlapping)")
    return w


def _turn_mean(k: Array, a: float, b: float) -> Array:
    """Mean of Rot(k, ψ) over a turn at constant rate from ψ = a to b (rad)."""
    d = b - a
    if abs(d) < 1e-9:
        return rotation_about(k, a, degrees=False)
    kk = np.outer(k, k)
    return kk + ((np.sin(b) - np.sin(a)) * (np.eye(3) - kk) + (np.cos(a) - np.cos(b)) * skew(k)) / d


def _headings(psi: Array, planned_rad: Array | None) -> Array:
    """The turns' path: ψᵢ unwrapped pose by pose, each turn the shortest way or the planned one's."""
    d = np.angle(np.exp(1j * np.diff(psi)))
    if planned_rad is not None:
        d = d + 2.0 * np.pi * np.round((planned_rad - d) / (2.0 * np.pi))
    return np.concatenate([[psi[0]], psi[0] + np.cumsum(d)])


def _drift_maps(k: Array, psi: Array, windows: Array, planned_rad: Array | None,
                turn_windows: Array | None = None) -> Array:
    """(N, 3, 3) Dᵢ (s): a constant gyro bias b (rad/s, in G) leaves pose i's mean turned by A·Dᵢ·b in G0.

    Dᵢ = mean over capture window i of ∫_{s₀}^{t} Rot(k, ψ(t')) dt': the bias integrates in the body,
    which the turns rotate. ψ is constant outside the turns and changes at a constant rate during
    them; ``turn_windows`` (N − 1, 2) says when each turn started and ended (default: the whole gap
    between two captures; a turn that takes part of it leaves an error ∝ the rest of the gap).
    """
    h = _headings(psi, planned_rad)
    out = np.empty((len(psi), 3, 3))
    W = np.zeros((3, 3))
    for i in range(len(psi)):
        if i:
            e0, s1 = windows[i - 1, 1], windows[i, 0]
            a, b = (e0, s1) if turn_windows is None else (turn_windows[i - 1, 0], turn_windows[i - 1, 1])
            W = W + ((a - e0) * rotation_about(k, h[i - 1], degrees=False) + (b - a) * _turn_mean(k, h[i - 1], h[i])
                     + (s1 - b) * rotation_about(k, h[i], degrees=False))
        P = rotation_about(k, h[i], degrees=False)
        L = windows[i, 1] - windows[i, 0]
        out[i] = W + 0.5 * L * P
        W = W + L * P
    return out


def _arw_shape(windows: Array) -> Array:
    """(N, N) cov(ēᵢ, ēⱼ)/ARW² (s) of the window means of a random walk (per axis).

    The walk's increments are independent and isotropic whatever the turns, so in G0 its covariance is
    E[min(t, t')] over the two windows (s₀ − 1 s as origin: a common offset is absorbed by A).
    """
    s, e = windows[:, 0], windows[:, 1]
    mid = 0.5 * (s + e)
    i, j = np.meshgrid(np.arange(len(s)), np.arange(len(s)), indexing="ij")
    m = np.where(i < j, mid[i], mid[j])
    m[np.diag_indices(len(s))] = s + (e - s) / 3.0
    return m - s[0] + 1.0


def _jacobian(k: Array, psi: Array, basis: Array, maps: Array | None = None) -> Array:
    """d(residual)/d(δa, δk, δψ1..N−1[, δb ⊥ k]), stacked (3N, N + 4 [+ 2]); residual ≈ r − J·Δ.

    ``maps``: the drift maps Dᵢ (``_drift_maps``), which add the bias's two tangential components.
    """
    n = len(psi)
    P = rotation_about(k, psi, degrees=False)
    J = np.zeros((3 * n, n + 4 + (0 if maps is None else 2)))
    B = basis.T
    for i in range(n):
        rows = slice(3 * i, 3 * i + 3)
        J[rows, 0:3] = P[i].T
        J[rows, 3:5] = psi[i] * right_jacobian(psi[i] * k) @ B
        if i > 0:
            J[rows, 4 + i] = k
        if maps is not None:
            J[rows, n + 4:] = P[i].T @ maps[i] @ B
    return J


def _f2_quantile(p: float, dof: int) -> float:
    """Quantile of the F(2, dof) law (closed form: P(F ≤ x) = 1 − (1 + 2x/dof)^(−dof/2))."""
    return 0.5 * dof * ((1.0 - p) ** (-2.0 / dof) - 1.0)


#: The 2-D 95% radius in units of the per-axis σ: √(χ²₂(0.95)) = √(−2 ln 0.05) ≈ 2.45.
_R95 = float(np.sqrt(-2.0 * np.log(0.05)))


def quantisation_bias_deg(std_deg: float, resolution_deg: float, observed: bool = False) -> float:
    """1σ bias of the mean of samples quantised to ``resolution_deg`` steps with noise ``std_deg``.

    The mean's bias is a periodic function of where the truth falls between steps, with harmonics of
    amplitude ``Δ/(πm)·exp(−2π²m²σ²/Δ²)``; this is their RMS over that position (Δ/√12 at σ = 0,
    negligible for σ ≳ Δ). Averaging more samples does not remove it. Any unit (degrees, g).
    ``observed``: ``std_deg`` is the standard deviation of the quantised samples themselves, which
    the steps inflate; Sheppard's correction σ² − Δ²/12 recovers the sensor's own noise.
    """
    if resolution_deg <= 0.0:
        return 0.0
    var = float(std_deg) ** 2 - (resolution_deg**2 / 12.0 if observed else 0.0)
    r = max(var, 0.0) / resolution_deg**2
    total = 0.0
    for m in range(1, 40):
        term = float(np.exp(-4.0 * np.pi**2 * m * m * r))
        if term == 0.0:
            break
        total += term / (2.0 * np.pi**2 * m * m)
    return float(np.sqrt(total) * resolution_deg)


def _gyro_matrix_sensitivity(k: Array, psi: Array, basis: Array, J: Array, whiten: Array | None = None) -> Array:
    """d(k's tangential error, rad)/d(u = M·k, rad/rad): (2, 3).

    A gyro that reports (I + M)·ω turns the pose reached after a turn ψ about k by the extra rotation
    E = A·W(ψ)·M·k (in G0), W(ψ) = ∫₀^ψ Rot(k, ψ') dψ' = sin ψ·I + (1 − cos ψ)·[k]× + (ψ − sin ψ)·k·kᵀ.
    Its tangential part depends only on ψ mod 360° (the path does not matter), its part along k only
    shifts the turn. The pose's residual moves by Pᵢᵀ·W(ψᵢ)·u, and the fit's least-squares solution
    maps that onto k (``whiten``: the fit's L⁻¹, for a weighted fit).
    """
    K = skew(k)
    kk = np.outer(k, k)
    rows = []
    for p_i in psi:
        W = np.sin(p_i) * np.eye(3) + (1.0 - np.cos(p_i)) * K + (p_i - np.sin(p_i)) * kk
        P = rotation_about(k, float(p_i), degrees=False)
        rows.append(P.T @ W)
    D = np.vstack(rows)  # (3N, 3): residual change per unit u
    if whiten is not None:
        J, D = whiten @ J, whiten @ D
    step = np.linalg.pinv(J) @ D  # parameter change per unit u
    return step[3:5, :]


#: Smallest accepted eigenvalue of the drift fit's column-normalised normal matrix. Turns that all go
#: one way at a steady pace (0, 90, 180, 270, 360°, equal times) make the bias's drift exactly a
#: tilt of the axis (time ∝ angle: Dᵢ ∝ W(ψᵢ)), which no fit can take apart.
_MIN_DRIFT_EIGENVALUE = 1e-6


def _check_drift_identifiable(J: Array) -> None:
    Jn = J / np.linalg.norm(J, axis=0)
    if float(np.linalg.eigvalsh(Jn.T @ Jn)[0]) < _MIN_DRIFT_EIGENVALUE:
        raise CalibrationError(
            "the poses cannot tell the gyro drift from a tilt of the z-axis (turns all one way at a steady pace "
            "look like a tilted axis): turn back and forth, e.g. headings 0°, 90°, −90°, 180°, 0°, or pass "
            "gyro_drift=False")


def estimate_z_axis(
    poses: ArrayLike,
    sigma_deg: float | None = None,
    max_iterations: int = 20,
    *,
    gyro_scale_ppm: float = 0.0,
    gyro_cross_axis_ppm: float = 0.0,
    pose_floor_deg: float = 0.0,
    pose_windows_s: ArrayLike | None = None,
    arw_deg_per_rt_h: float = 0.0,
    planned_turns_deg: ArrayLike | None = None,
    turn_windows_s: ArrayLike | None = None,
    gyro_drift: bool = True,
    gyro_matrix_sigma: ArrayLike | None = None,
) -> ZAxisEstimate:
    """The housing z-axis ``k`` in G from N ≥ 3 flat poses on the platform, with its uncertainty.

    ``poses``: (N, 3) averaged Euler sets (yaw, pitch, roll, degrees) relative
    to one G0, as read from the pose table 0x2110..; pose 0 is the reference
    (not necessarily zero), the others after turns of any size and sign about
    the platform normal.

    Model: for flat poses, Ri = A·Rot(k, ψi) (Ri = eq. (1) matrix, A the
    reference orientation, ψ0 = 0), so every relative rotation Riᵀ·Rj is a
    rotation about the body-fixed k. The start is the closed form over all
    pairs (``k_eig``); Gauss–Newton then minimises Σ‖Log(R̂iᵀ·Ri)‖² over A, k
    and the turns — the maximum-likelihood fit for isotropic pose noise, which
    treats every pose alike (the reference's noise is not shared by every
    term) and yields the covariance of k, the residuals and the turns from one
    consistent fit. Measured (scratch Monte Carlo, 1000 trials, 0.01°/√200
    per pose): the refinement does not change the accuracy — p50/p95 equal
    the closed form's to three digits on 0/90/180/270/0 and on ±30° — so it is
    kept for the uncertainty, not for accuracy. The platform need not be
    level: only its flatness matters to k.

    The drift between poses (issue 10). Theorem 1's model takes the poses as independent; an
    integrated gyro is not: its orientation error is a random walk (ARW) plus the integral of the
    bias left after start-up, both growing with the time since the reference. ``pose_windows_s``
    ((N, 2) start and end of each capture, s, one clock, in capture order) switches on:

    - with ``gyro_drift`` (default): a constant gyro bias b ⊥ k (2 nuisance parameters, rad/s in G):
      pose i's mean is turned by A·Dᵢ·b (``_drift_maps``; the bias integrates in the body, which
      the turns rotate), Ri = A·Rot(k, ψi)·Exp(Rot(k, ψi)ᵀ·Dᵢ·b). Needs N ≥ 4 and poses at three
      headings or more; its part along k is a turn and stays in ψ. A known constant drift is removed
      exactly (to first order in b). ``planned_turns_deg`` (N − 1): the turns' planned signs/sizes,
      so a +270° turn is not taken for −90° (default: each turn the shortest way). ``turn_windows_s``
      (N − 1, 2): when each turn started and ended, each within the gap between its two captures
      (default: the whole gap, at a constant rate; a 1 s turn in a 1.5 s gap then leaves ~10% of
      the drift's effect);
    - with ``arw_deg_per_rt_h`` > 0: generalised least squares with the walk's covariance between
      poses, ARW²·E[min(t, t')] over their windows (``_arw_shape``) plus the white pose noise
      ``sigma_deg`` (or 0 when it is estimated) and ``pose_floor_deg`` on the diagonal. With
      ``sigma_deg`` given this covariance is taken as known; with None its overall scale is
      estimated from the whitened residuals (and widened by the F factor below).

    ``sigma_deg``: 1σ noise of each averaged pose orientation, degrees, per
    axis (≈ the standard error of each averaged Euler angle: sample std dev /
    √samples for white noise; the Euler angles of near-flat poses perturb the
    orientation about nearly orthogonal axes). If None it is estimated from
    the residuals: ``sqrt(Σ‖ri‖² / dof)`` with ``dof = 2N − 4`` (2N − 6 with the
    drift; only two degrees of freedom at N = 3: then the uncertainty itself is rough).

    Raises CalibrationError for fewer than 3 poses (4 with the drift), non-finite input, a
    non-positive ``sigma_deg``, turns that all stay below ``MIN_TURN_DEG`` of
    each other, poses that cannot tell the drift from the axis, or a fitted k more than
    ``MAX_GYRO_TILT_DEG`` from the gyro z-axis.
    ``gyro_scale_ppm`` / ``gyro_cross_axis_ppm``: the gyro's 1σ scale-factor and cross-axis errors
    (datasheet figures, ppm), which no fit of Euler sets can remove: the turns are about the apparent
    axis (I + M)·k. Their effect on k (``_gyro_matrix_sensitivity``) is added to the covariance.
    ``gyro_matrix_sigma``: instead, the 1σ of each entry of M (3×3, e.g. the residual uncertainty an
    intrinsic calibration states, ``IntrinsicCalibration.gyro_matrix_sigma``), entries independent.
    With ``sigma_deg`` None the pose-noise part is widened by √(2·F₂,dof(0.95))/2.45 (1.310 at five
    poses), so that 2.45σ still holds 95% of the errors with σ estimated from few residuals.
    ``pose_floor_deg``: a per-pose, per-axis error the residuals cannot show (e.g. the quantisation
    bias of averaged bus samples, ``quantisation_bias_deg``: the same at the 0° and 360° poses),
    added in quadrature to the pose noise.

    It does not judge the residuals: call ``check_plausible`` for that.
    """
    for name, v in (("gyro_scale_ppm", gyro_scale_ppm), ("gyro_cross_axis_ppm", gyro_cross_axis_ppm),
                    ("pose_floor_deg", pose_floor_deg), ("arw_deg_per_rt_h", arw_deg_per_rt_h)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v >= 0.0):
            raise CalibrationError(f"{name} must be a finite number ≥ 0 (1σ), got {v!r}")
    p = _pose_array(poses)
    if sigma_deg is not None:
        if not (np.isfinite(sigma_deg) and sigma_deg > 0.0):
            raise CalibrationError(f"sigma_deg must be a positive number of degrees, got {sigma_deg!r}")
    n = len(p)
    windows = None if pose_windows_s is None else _pose_windows(pose_windows_s, n)
    if windows is None and arw_deg_per_rt_h > 0.0:
        raise CalibrationError("arw_deg_per_rt_h needs pose_windows_s (the walk grows with the time between poses)")
    drift = windows is not None and gyro_drift
    if drift and n < 4:
        raise CalibrationError(f"too few poses for the drift model: {n} given, at least 4 needed "
                               "(or pass gyro_drift=False)")
    planned = None
    if planned_turns_deg is not None:
        planned = np.deg2rad(np.asarray(planned_turns_deg, dtype=float))
        if planned.shape != (n - 1,) or not np.all(np.isfinite(planned)):
            raise CalibrationError(f"planned_turns_deg must be {n - 1} finite turns in degrees, "
                                   f"got shape {planned.shape}")
    turn_windows = None
    if turn_windows_s is not None:
        if windows is None:
            raise CalibrationError("turn_windows_s needs pose_windows_s")
        try:
            turn_windows = np.asarray(turn_windows_s, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"turn_windows_s must be an (N − 1, 2) array of times in s: {exc}") from None
        if turn_windows.shape != (n - 1, 2) or not np.all(np.isfinite(turn_windows)):
            raise CalibrationError(f"turn_windows_s must be {n - 1} finite (start, end) pairs in s, "
                                   f"got shape {turn_windows.shape}")
        if (np.any(turn_windows[:, 0] < windows[:-1, 1] - 1e-9) or np.any(turn_windows[:, 1] > windows[1:, 0] + 1e-9)
                or np.any(turn_windows[:, 1] < turn_windows[:, 0])):
            raise CalibrationError("each turn must start after the capture before it ends and end before "
                                   "the capture after it starts (turn_windows_s)")
    Rs = euler_to_matrix(p[:, 0], p[:, 1], p[:, 2])

    i, j = np.triu_indices(n, 1)
    pair_angles = axis_angle(np.swapaxes(Rs[i], -1, -2) @ Rs[j])[1]
    widest = float(np.max(pair_angles))
    if widest < MIN_TURN_DEG:
        raise CalibrationError(
            f"turns too small: the largest rotation between any two poses is {widest:.3f}°, "
            f"at least {MIN_TURN_DEG:g}° is needed (turn the sensor further; 90° steps are best)"
        )

    # the poses' covariance in G0 (per axis, rad²): a shape C; the white part alone without windows
    white = (0.0 if sigma_deg is None or arw_deg_per_rt_h == 0.0 else float(np.deg2rad(sigma_deg)) ** 2)
    if arw_deg_per_rt_h > 0.0:
        q = float(np.deg2rad(arw_deg_per_rt_h / 60.0)) ** 2  # rad²/s
        C = q * _arw_shape(windows) + (white + float(np.deg2rad(pose_floor_deg)) ** 2) * np.eye(n)  # type: ignore[arg-type]
    else:
        C = np.eye(n)
    gls = arw_deg_per_rt_h > 0.0

    def whitener(A: Array, P: Array) -> Array:
        """L⁻¹ of the residuals' covariance in the body frames, T·(C ⊗ I₃)·Tᵀ, T = diag((A·Pᵢ)ᵀ)."""
        if not gls:
            return np.eye(3 * n)
        T = np.zeros((3 * n, 3 * n))
        for m in range(n):
            T[3 * m:3 * m + 3, 3 * m:3 * m + 3] = (A @ P[m]).T
        V = T @ np.kron(C, np.eye(3)) @ T.T
        return np.asarray(np.linalg.inv(np.linalg.cholesky(V)))

    k_eig = _eigen_axis(Rs)
    k = k_eig.copy()
    A = Rs[0].copy()
    psi = _turn_about(np.swapaxes(Rs[0], -1, -2) @ Rs, k)
    psi[0] = 0.0
    basis = tangent_basis(k)
    b = np.zeros(3)  # gyro bias, rad/s in G, ⊥ k

    def maps_now() -> Array | None:
        return _drift_maps(k, psi, windows, planned, turn_windows) if drift else None  # type: ignore[arg-type]

    if drift:
        _check_drift_identifiable(_jacobian(k, psi, basis, maps_now()))

    for _ in range(max_iterations):
        D = maps_now()
        e = None if D is None else D @ b
        r = _model_residuals(Rs, A, k, psi, e).reshape(-1)
        J = _jacobian(k, psi, basis, D)
        Li = whitener(A, rotation_about(k, psi, degrees=False))
        step, *_ = np.linalg.lstsq(Li @ J, Li @ r, rcond=None)
        A = A @ so3_exp(step[0:3])
        k = k + basis.T @ step[3:5]
        k /= np.linalg.norm(k)
        psi[1:] += step[5:n + 4]
        if drift:
            b = b + basis.T @ step[n + 4:]
            b -= (b @ k) * k
        basis = tangent_basis(k)
        if float(np.max(np.abs(step))) < 1e-13:
            break
    if k[2] < 0.0:  # the fit never flips k, but keep the documented sign regardless
        k = -k
        psi = -psi
        basis = tangent_basis(k)
    tilt = float(angle_between_deg(k, [0.0, 0.0, 1.0]))
    if tilt > MAX_GYRO_TILT_DEG:
        raise CalibrationError(
            f"the fitted housing z-axis is {tilt:.1f}° from the gyro z-axis (at most {MAX_GYRO_TILT_DEG:g}° "
            "is supported): the sensor was not lying flat, or the gyro is mounted on its side"
        )

    D = maps_now()
    res = _model_residuals(Rs, A, k, psi, None if D is None else D @ b)
    per_pose = np.rad2deg(np.linalg.norm(res, axis=1))
    dof = 2 * n - 4 - (2 if drift else 0)
    J = _jacobian(k, psi, basis, D)
    Li = whitener(A, rotation_about(k, psi, degrees=False))
    Jw = Li @ J
    normal = Jw.T @ Jw
    if drift:
        _check_drift_identifiable(J)
    rss = float(np.sum((Li @ res.reshape(-1)) ** 2))
    factor = float(np.sqrt(2.0 * _f2_quantile(0.95, dof)) / _R95) if sigma_deg is None else 1.0
    inv_normal = np.linalg.inv(normal)[3:5, 3:5]
    if gls:
        scale = rss / dof if sigma_deg is None else 1.0  # C's scale, estimated or known
        cov_noise = np.rad2deg(np.rad2deg(inv_normal)) * scale * factor**2
        sigma_pose = float(np.rad2deg(np.sqrt(scale * np.mean(np.diag(C)))))
    else:
        # Full rank once two poses are MIN_TURN_DEG apart (checked above).
        sigma_pose = float(np.rad2deg(np.sqrt(rss / dof))) if sigma_deg is None else float(sigma_deg)
        cov_noise = inv_normal * ((factor * sigma_pose) ** 2 + float(pose_floor_deg) ** 2)
    cov_gyro = np.zeros((2, 2))
    s_m = np.full((3, 3), 1e-6 * float(gyro_cross_axis_ppm))
    np.fill_diagonal(s_m, 1e-6 * float(gyro_scale_ppm))
    if gyro_matrix_sigma is not None:
        s_m = np.asarray(gyro_matrix_sigma, dtype=float)
        if s_m.shape != (3, 3) or not np.all(np.isfinite(s_m)) or np.any(s_m < 0.0):
            raise CalibrationError(f"gyro_matrix_sigma must be a 3×3 array of finite 1σ ≥ 0, got shape {s_m.shape}")
    if np.any(s_m > 0.0):
        cov_u = np.diag((s_m**2) @ (k**2))  # u = M·k, M's entries independent
        G = _gyro_matrix_sensitivity(k, psi, basis, J, Li)
        cov_gyro = np.rad2deg(np.rad2deg(G @ cov_u @ G.T))
    cov = cov_noise + cov_gyro
    return ZAxisEstimate(
        k=k,
        sigma_deg=float(np.sqrt(np.trace(cov) / 2.0)),
        cov_tangent_deg2=cov,
        tangent_basis=basis,
        residual_deg=float(np.sqrt(np.mean(per_pose**2))),
        pose_residuals_deg=per_pose,
        n_poses=n,
        turn_angles_deg=wrap_deg(np.rad2deg(psi)),
        sigma_pose_deg=sigma_pose,
        sigma_estimated=sigma_deg is None,
        dof=dof,
        k_eig=k_eig,
        sigma_noise_deg=float(np.sqrt(np.trace(cov_noise) / 2.0)),
        sigma_gyro_deg=float(np.sqrt(np.trace(cov_gyro) / 2.0)),
        coverage_factor=factor,
        gyro_drift_deg_per_h=np.rad2deg(b) * 3600.0 if drift else None,
        arw_deg_per_rt_h=float(arw_deg_per_rt_h),
    )


def check_plausible(
    est: ZAxisEstimate,
    max_residual_deg: float = DEFAULT_MAX_RESIDUAL_DEG,
    min_turn_deg: float = MIN_TURN_DEG,
    max_sigma_deg: float | None = None,
) -> None:
    """Raise CalibrationError if a z-axis estimate must not be stored; return None if it may.

    Checks, worst pose first: every pose within ``max_residual_deg`` of the
    common-axis model (else the sensor moved or the platform is not flat),
    the turns spanning at least ``min_turn_deg`` about k, and, if given, the
    uncertainty ``sigma_deg`` under ``max_sigma_deg``. Pose numbers are the
    pose-table indices (pose n is object 0x2110 + n).
    """
    worst = int(np.argmax(est.pose_residuals_deg))
    r = float(est.pose_residuals_deg[worst])
    if r > max_residual_deg:
        raise CalibrationError(
            f"pose {worst} (0x{0x2110 + worst:04X}) is {r:.3f}° off the common axis (limit {max_residual_deg:g}°): "
            "the sensor moved or the platform is not flat"
        )
    t = np.asarray(est.turn_angles_deg, dtype=float)
    span = float(np.max(np.abs(wrap_deg(t[:, None] - t[None, :]))))
    if span < min_turn_deg:
        raise CalibrationError(
            f"turns too small: the poses span only {span:.3f}° about the z-axis (minimum {min_turn_deg:g}°)"
        )
    if max_sigma_deg is not None and est.sigma_deg > max_sigma_deg:
        raise CalibrationError(
            f"z-axis uncertainty {est.sigma_deg:.4f}° (1σ) exceeds {max_sigma_deg:g}°: "
            "average longer per pose or turn further"
        )


# ---------------------------------------------------------------------------
# the sensor frame, heading and camber


@dataclass(frozen=True, eq=False)
class SensorFrame:
    """The housing frame S in gyro coordinates G: unit vectors ``i``, ``j``, ``k`` (right-handed)."""

    k: Array
    i: Array
    j: Array

    @property
    def R_GS(self) -> Array:
        """Columns [i j k]: ``v_G = R_GS · v_S``."""
        return np.column_stack([self.i, self.j, self.k])


def sensor_frame(k: ArrayLike) -> SensorFrame:
    """Complete S from its z-axis k in G (the housing frame of README "Conventions").

    ``i_S ∝ i_G − (i_G·k)k`` (the gyro x-axis projected on the platform plane),
    ``j_S = k × i_S``. k is normalised; it must not lie along the gyro x-axis.
    """
    kv = _vectors(k, "k")
    if kv.shape != (3,):
        raise CalibrationError(f"k must be one 3-vector, got shape {kv.shape}")
    kv = kv / np.linalg.norm(kv)
    ex = np.array([1.0, 0.0, 0.0])
    i = ex - (ex @ kv) * kv
    ni = float(np.linalg.norm(i))
    if ni < 1e-3:
        raise CalibrationError("k lies along the gyro x-axis: the housing x-axis is undefined")
    i /= ni
    return SensorFrame(k=kv, i=i, j=np.cross(kv, i))


def sensor_frame_from_side_faces(k: ArrayLike, accel_y_up_g: ArrayLike, accel_y_down_g: ArrayLike) -> SensorFrame:
    """S from its z-axis k and its y-axis measured by gravity on the housing's two side faces (issue 15).

    ``accel_y_up_g``/``accel_y_down_g``: the mean accelerometer vectors (G) with the housing resting on
    its side faces, +y pointing up and down. A still accelerometer reads ``±j·1 g + b``, so
    ``(a_up − a_down)/2`` is j free of the bias b. j is made perpendicular to k, ``i_S = j × k``.
    Unlike ``sensor_frame`` (the gyro x projected on the platform), this is the housing's own x-axis:
    what caster needs (``toecan.steering``), where a yaw misalignment of the gyro would enter.
    """
    kv = _vectors(k, "k")
    up = _vectors(accel_y_up_g, "accel_y_up_g")
    down = _vectors(accel_y_down_g, "accel_y_down_g")
    if kv.shape != (3,) or up.shape != (3,) or down.shape != (3,):
        raise CalibrationError("k and the two side faces' accelerometer means must be 3-vectors")
    kv = kv / np.linalg.norm(kv)
    j = (up - down) / 2.0
    j = j - (j @ kv) * kv
    nj = float(np.linalg.norm(j))
    if nj < 0.5:
        raise CalibrationError(
            f"the side faces' gravity difference is {nj:.3f} g across k (about 1 g expected): the housing did not "
            "rest on its two side faces")
    j /= nj
    return SensorFrame(k=kv, i=np.cross(j, kv), j=j)


def heading_deg(
    frame: SensorFrame, R_ref: ArrayLike, R_now: ArrayLike, up_G0: ArrayLike | None = None
) -> Array | float:
    """Heading h (degrees): the housing x-axis on the horizontal plane, relative to the reference.

    ``R_ref`` and ``R_now`` are eq. (1) matrices (G → G0) of the reference pose
    (sensor in the zeroing fixture) and now; both broadcast, so an array
    (..., 3, 3) of ``R_now`` gives an array of headings. The housing x-axis in
    G0 is ``R·i_S``; both directions are projected on the plane normal to the
    upward vertical ``up_G0`` (e.g. from the accelerometer) and h is the
    signed angle from the reference to now, counter-clockwise seen from above
    positive, in (−180°, 180°]. Without ``up_G0`` the vertical is
    ``R_ref·k``: the fixture is level and the housing lies flat in it.
    """
    Rr = _matrices(R_ref, "R_ref")
    Rn = _matrices(R_now, "R_now")
    up = Rr @ frame.k if up_G0 is None else _vectors(up_G0, "up_G0")
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    x_ref = Rr @ frame.i
    x_now = Rn @ frame.i

    def horizontal(v: Array) -> Array:
        return v - np.sum(v * up, axis=-1, keepdims=True) * up

    a, b = horizontal(x_ref), horizontal(x_now)
    if np.any(np.linalg.norm(a, axis=-1) < 1e-6) or np.any(np.linalg.norm(b, axis=-1) < 1e-6):
        raise CalibrationError("the housing x-axis is vertical: no heading is defined")
    h = np.rad2deg(np.arctan2(np.sum(np.cross(a, b) * up, axis=-1), np.sum(a * b, axis=-1)))
    out = wrap_deg(h)
    return float(out) if out.ndim == 0 else out


def camber_deg(frame: SensorFrame, up_G: ArrayLike, side: Literal["left", "right"]) -> Array | float:
    """Camber (degrees, positive when the wheel top leans outward) from the vertical in G.

    ``up_G``: the upward vertical in the current gyro frame G, any length —
    the accelerometer average (a still accelerometer reads +1 g upward) or the
    gyro's ``R_nowᵀ·up_G0``; an array (..., 3) gives an array of cambers.
    With ``up_S = R_GSᵀ·up_G``: left wheels ``atan2(−up_S[1], up_S[2])``,
    right wheels ``atan2(up_S[1], up_S[2])``.

    Why: the pendulum head hangs on the clamp shaft, which lies along the
    axle, so gravity levels it about the axle (housing x stays horizontal,
    forward) while the wheel plane's tilt turns it about x. In the world frame
    (x forward, y left, z up) a left wheel whose top leans outward (+y) by c
    is rotated by Rx(−c), so ``up_S = Rx(c)·e_z = (0, −sin c, cos c)``; a
    right wheel leaning outward (−y) is Rx(+c), ``up_S = (0, sin c, cos c)``.
    """
    if side not in ("left", "right"):
        raise CalibrationError(f"side must be 'left' or 'right', got {side!r}")
    up = _vectors(up_G, "up_G")
    up_S = up @ frame.R_GS  # row form of R_GSᵀ·up_G
    y = -up_S[..., 1] if side == "left" else up_S[..., 1]
    out = np.rad2deg(np.arctan2(y, up_S[..., 2]))
    return float(out) if np.ndim(out) == 0 else out


# ---------------------------------------------------------------------------
# gravity: the housing normal as the accelerometer sees it, and camber from it


@dataclass(frozen=True, eq=False)
class GravityReference:
    """The accelerometer's reading of the housing normal on the platform, for camber from gravity.

    On the platform the still accelerometer reads ``a_i = c + R_iᵀ·v`` in G: ``c = k·cos τ + b`` is
    fixed in the housing (the housing normal seen by gravity, plus the accelerometer bias b) and
    ``v`` (in G0, perpendicular to the platform normal) is the platform's tilt τ, which turns with
    the sensor. On a wheel the same accelerometer reads ``up_G + b``; with ``b̂ = c − ‖c‖·k̂``
    (k̂ the gyro's z-axis), ``a − b̂ = up_G + (k̂ − k)`` to first order, so camber in the frame of k̂
    comes out free of both b and k̂'s error (the gyro's scale-factor/cross-axis tilt of k̂ cancels).
    The bias must be the same as on the platform: one power cycle (ZERO keeps it, a reboot does not).

    Attributes: ``c_g`` (3,) in G, g; ``cov_c_g2`` (3, 3), g²; ``bias_g`` = b̂;
    ``tilt_deg`` the platform's tilt from the vertical (τ) and ``tilt_sigma_deg``;
    ``sigma_pose_g`` the per-axis noise of one pose's mean accelerometer vector (given or from the
    residuals, ``dof`` = 3N − 5); ``floor_g`` the per-axis bias the residuals cannot show
    (quantisation), included in ``cov_c_g2``.
    """

    c_g: Array
    cov_c_g2: Array
    bias_g: Array
    tilt_deg: float
    tilt_sigma_deg: float
    sigma_pose_g: float
    dof: int
    floor_g: float


def fit_gravity_reference(
    poses_deg: ArrayLike,
    accel_g: ArrayLike,
    k: ArrayLike,
    *,
    sigma_pose_g: float | None = None,
    floor_g: float = 0.0,
) -> GravityReference:
    """Fit ``a_i = c + R_iᵀ·v`` to the platform poses' mean accelerometer vectors (see ``GravityReference``).

    ``poses_deg``: (N, 3) Euler sets of the z-axis calibration; ``accel_g``: (N, 3) their mean
    accelerometer vectors in G; ``k``: the fitted housing z-axis in G. N ≥ 3 poses that turn by
    at least ``MIN_TURN_DEG`` (the tilt is told from the housing-fixed c by the turns). σ of each
    pose's mean: given, or from the residuals widened by the F(3, dof) bound's Student-like
    factor √(dof/(dof − 2)) (few residuals underestimate it).
    """
    p = _pose_array(poses_deg)
    a = np.asarray(accel_g, dtype=float)
    if a.shape != p.shape or not np.all(np.isfinite(a)):
        raise CalibrationError(f"accel_g must be a finite (N, 3) array like the poses, got shape {a.shape}")
    kv = _vectors(k, "k")
    kv = kv / np.linalg.norm(kv)
    n = len(p)
    Rs = euler_to_matrix(p[:, 0], p[:, 1], p[:, 2])
    normal = np.mean(Rs @ kv, axis=0)  # the platform normal in G0
    normal /= np.linalg.norm(normal)
    B = tangent_basis(normal).T  # (3, 2): v = B·w
    rows = np.zeros((3 * n, 5))
    for i in range(n):
        rows[3 * i:3 * i + 3, 0:3] = np.eye(3)
        rows[3 * i:3 * i + 3, 3:5] = Rs[i].T @ B
    y = a.reshape(-1)
    N = rows.T @ rows
    if np.linalg.cond(N) > 1e8:
        raise CalibrationError("the poses do not turn enough to tell the platform's tilt from the housing's normal")
    sol = np.linalg.solve(N, rows.T @ y)
    resid = y - rows @ sol
    dof = 3 * n - 5
    if sigma_pose_g is None:
        s2 = float(resid @ resid) / dof if dof > 0 else 0.0
        widen = dof / (dof - 2.0) if dof > 2 else 3.0
        sigma = float(np.sqrt(s2 * widen))
    else:
        if not (np.isfinite(sigma_pose_g) and sigma_pose_g >= 0):
            raise CalibrationError(f"sigma_pose_g must be ≥ 0, got {sigma_pose_g!r}")
        sigma = float(sigma_pose_g)
    if not (np.isfinite(floor_g) and floor_g >= 0):
        raise CalibrationError(f"floor_g must be ≥ 0, got {floor_g!r}")
    cov = np.linalg.inv(N) * sigma**2
    c = sol[0:3]
    v = B @ sol[3:5]
    # the floor: along k (≈1 g at every pose) the same step bias at every pose; across k the poses'
    # tilts put the truth at different places between steps, so those biases average over the poses
    kk = np.outer(kv, kv)
    cov_c = cov[0:3, 0:3] + float(floor_g) ** 2 * (kk + (np.eye(3) - kk) / n)
    tilt = float(np.degrees(np.arcsin(min(float(np.linalg.norm(v)), 1.0))))  # |v| = sin τ in units of 1 g
    tilt_sigma = float(np.degrees(np.sqrt(np.trace(cov[3:5, 3:5]) / 2.0)))
    # gravity is 1 g: the bias along k is c's excess over cos τ (a bias along k would scale camber)
    return GravityReference(c_g=c, cov_c_g2=cov_c, bias_g=c - np.cos(np.radians(tilt)) * kv, tilt_deg=tilt,
                            tilt_sigma_deg=tilt_sigma, sigma_pose_g=sigma, dof=dof, floor_g=float(floor_g))


def gravity_camber_deg(
    frame: SensorFrame,
    ref: GravityReference,
    accel_mean_g: ArrayLike,
    side: Literal["left", "right"],
    accel_sem_g: ArrayLike | float = 0.0,
    floor_g: float = 0.0,
    accel_matrix_sigma: ArrayLike | None = None,
) -> tuple[float, float]:
    """Camber (degrees) and its 1σ from a wheel's mean accelerometer vector and the platform's gravity.

    ``camber_deg(frame, a − b̂)`` (``GravityReference``). σ: the lateral (housing y) error of the
    wheel's mean (``accel_sem_g`` per G axis, plus a quantisation ``floor_g``) and of c, over 1 g;
    and the accelerometer matrix error left uncalibrated, ``accel_matrix_sigma`` (3×3, 1σ of each
    element of M_a, dimensionless): c absorbs M_a·k, so what remains is M_a·(u − k) with u the
    direction of gravity on the wheel, whose lateral part is Σᵢⱼ jᵢ·δMᵢⱼ·(u − k)ⱼ.
    """
    a = _vectors(accel_mean_g, "accel_mean_g")
    if a.shape != (3,):
        raise CalibrationError(f"accel_mean_g must be one 3-vector, got shape {a.shape}")
    up = a - ref.bias_g
    c = float(camber_deg(frame, up, side))
    g = float(np.linalg.norm(up))
    j = frame.j
    sem = np.broadcast_to(np.asarray(accel_sem_g, dtype=float), (3,))
    var_now = float(np.sum((sem * j) ** 2)) + float(floor_g) ** 2
    var_ref = float(j @ ref.cov_c_g2 @ j)
    if accel_matrix_sigma is not None:
        S = np.broadcast_to(np.asarray(accel_matrix_sigma, dtype=float), (3, 3))
        d = up / g - frame.k
        var_now += float(np.sum((j[:, None] * S * d[None, :]) ** 2)) * g * g
    return c, float(np.degrees(np.sqrt(var_now + var_ref) / g))
