"""Intrinsic IMU calibration without external equipment (Tedaldi, Pretto & Menegatti, ICRA 2014).

The sensor rests in many still poses on the level platform (on its faces and
tilted between them), turned and tipped by hand in between. The fit finds
what makes the IMU's outputs agree with two facts: gravity has magnitude
1 g, and the rotation the gyro measured between two still poses carries the
first pose's gravity vector onto the second's.

Models (``raw`` = what the IMU reports, primes = calibrated):

- accelerometer: ``a' = C_a · (a_raw − b_a)``; ``C_a`` is a general 3×3
  matrix (scale, misalignment and the rotation of the accelerometer triad),
  ``b_a`` the bias in g;
- gyro: the sensor reports a fused orientation, not rates. With a gyro of
  scale-factor/cross-axis matrix M and bias b_g, each body-frame increment
  between two samples is ``dθ_m = (I + M)·dθ + b_g·dt`` (exact for small
  increments: ``dθ_m = Log(R_kᵀ·R_k+1)`` of consecutive reported
  orientations). The calibrated orientation re-integrates the increments
  through ``C_g = (I + M)⁻¹``: ``R'_k+1 = R'_k · Exp(C_g·dθ_m)``. For a
  rotation about a fixed axis n by φ the reported relative rotation is
  ``Exp((I + M)·φn)``: the apparent axis is ``(I + M)·n``, which is what
  the z-axis calibration finds without this step.

Gauge. Gravity and rotations fix the two triads only up to one common
rotation of the calibrated frame G'. toecan fixes it by taking ``C_g``
symmetric (6 parameters): G' is the gyro frame G turned by the rotation
part of ``(I + M)``, the nearest frame to G that the data can define. The
calibrated accelerations and orientations are both expressed in G', so the
z-axis calibration that follows finds the housing axes in G'. For a gyro
with true ``I + M = S·U`` (S symmetric, U a rotation), the true values in this
gauge are ``C_g = S⁻¹`` and ``C_a = U·(I + M_a)⁻¹``.

Parameters (21): C_a (9), b_a (3), C_g (6), and the gyro bias b_g (3, in
the measured frame) during the procedure. b_g is a nuisance: the turn-on
bias changes at every power-on, so the node corrects only with C_a, b_a,
C_g. Extra constraints toecan has and the paper does not: the return to the
start pose (a closure: the calibrated rotation around the loop is the
identity, which pins the scale about the vertical of a full 360° of turns).

The fit is Gauss-Newton with Levenberg–Marquardt damping on the exact
forward model (no linearisation in M), so noiseless data is recovered to
rounding; each parameter's σ comes from the fit's covariance scaled by the
residuals (χ²/dof). Pure numpy, no CAN.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.errors import ToecanError
from toecan.geometry import axis_angle, euler_to_matrix, matrix_to_euler, mean_rotation

__all__ = [
    "IntrinsicCalibrationError",
    "StillPose",
    "IntrinsicCalibration",
    "OrientationCorrector",
    "still_pose",
    "fit_intrinsic",
    "calibrate_recording",
    "gauge_truth",
    "faces_procedure",
    "find_closures",
    "support_name",
    "direction_spread",
    "CLOSURE_WITHIN_DEG",
    "N_PARAMS",
    "MIN_POSES",
]

Array = NDArray[np.float64]

N_PARAMS = 21
MIN_POSES = 9
#: a pose whose accelerations scatter more than this (1σ per axis) was not still
DEFAULT_MAX_ACCEL_STD_G = 0.02
#: ... or whose orientation strays further than this from its mean
DEFAULT_MAX_SPREAD_DEG = 0.2
#: the gravity directions of the poses must span all three axes: the smallest eigenvalue of their
#: scatter matrix Σ u·uᵀ / N (1/3 for directions spread evenly, 0 for poses all on one face)
MIN_DIRECTION_SPREAD = 0.05
#: a pose within this of an earlier one returns to it (a closure; ``find_closures``)
CLOSURE_WITHIN_DEG = 20.0
_DEG_PER_H = math.radians(1.0) / 3600.0  # 1 °/h in rad/s
_SEM_FLOOR = 1e-9  # g and rad
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


class IntrinsicCalibrationError(ToecanError, ValueError):
    """Input the intrinsic calibration cannot use, or a fit that must not be used; the message says why."""


# ------------------------------------------------------------------ rotations


def _exp(v: Array) -> Array:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) in radians: ``cos θ·I + a·[v]× + b·v·vᵀ``."""
    th2 = np.sum(v * v, axis=-1)
    small = th2 < 1e-8
    safe = np.where(small, 1.0, th2)
    th = np.sqrt(safe)
    c = np.where(small, 1.0 - th2 / 2.0 + th2 * th2 / 24.0, np.cos(th))
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(th)) / safe)
    R = (b[..., None] * v)[..., :, None] * v[..., None, :]
    av = a[..., None] * v
    R[..., 0, 0] += c
    R[..., 1, 1] += c
    R[..., 2, 2] += c
    R[..., 0, 1] -= av[..., 2]
    R[..., 1, 0] += av[..., 2]
    R[..., 0, 2] += av[..., 1]
    R[..., 2, 0] -= av[..., 1]
    R[..., 1, 2] -= av[..., 0]
    R[..., 2, 1] += av[..., 0]
    return R


def _log(R: Array) -> Array:
    """Rotation vectors (..., 3) in radians of rotations (..., 3, 3) well inside 180° (increments, residuals)."""
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    th = np.arctan2(s, c)
    small = s < 1e-8
    f = np.where(small, 0.5 + th * th / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    return f[..., None] * v


def _chain(Rs: Array) -> Array:
    """Products ``Rs[..., 0, :, :] @ Rs[..., 1, :, :] @ …`` over the second-last-but-two axis, by halving."""
    while Rs.shape[-3] > 1:
        if Rs.shape[-3] % 2:
            Rs = np.concatenate([Rs, np.broadcast_to(np.eye(3), Rs.shape[:-3] + (1, 3, 3))], axis=-3)
        Rs = Rs[..., 0::2, :, :] @ Rs[..., 1::2, :, :]
    return Rs[..., 0, :, :]


def _cumchain(Rs: Array) -> Array:
    """Running products ``Rs[0] @ … @ Rs[k]`` for every k (a parallel prefix scan, vectorised)."""
    out = np.array(Rs, dtype=float, copy=True)
    n = out.shape[0]
    step = 1
    while step < n:
        out[step:] = out[:-step] @ out[step:]
        step *= 2
    return out


def _sym(d: Array) -> Array:
    D = np.zeros((3, 3))
    for (i, j), x in zip(_SYM, d):
        D[i, j] = D[j, i] = x
    return D


# ------------------------------------------------------------------ inputs


@dataclass(frozen=True)
class StillPose:
    """One still pose: means of the raw samples and their standard errors.

    ``R`` is the mean reported orientation (G relative to G0), ``t_s`` the
    mean sample time, ``accel_sem_g`` and ``rot_sem_rad`` the standard errors
    of the means (per axis). ``drift_rad_per_s`` is the orientation's drift
    rate while still (body frame: the gyro bias), ``drift_sem_rad_per_s`` its
    standard error from the scatter about the line (0: not used).
    """

    accel_g: Array
    accel_sem_g: float
    R: Array
    rot_sem_rad: float
    t_s: float
    samples: int
    drift_rad_per_s: Array = field(default_factory=lambda: np.zeros(3))
    drift_sem_rad_per_s: float = 0.0
    duration_s: float = 0.0


def _quantisation_sem(std: float, lsb: float) -> float:
    """Error of a mean of samples on a grid of ``lsb`` with noise ``std``: ~lsb/√12 undithered, ~0 when std ≳ lsb/2."""
    if lsb <= 0.0:
        return 0.0
    return lsb / math.sqrt(12.0) * math.exp(-2.0 * math.pi**2 * (std / lsb) ** 2)


def still_pose(
    t_s: ArrayLike,
    euler_deg: ArrayLike,
    accel_g: ArrayLike,
    *,
    index: int = 0,
    max_accel_std_g: float = DEFAULT_MAX_ACCEL_STD_G,
    max_spread_deg: float = DEFAULT_MAX_SPREAD_DEG,
    accel_lsb_g: float = 0.0,
    euler_lsb_deg: float = 0.0,
) -> StillPose:
    """Average a block of samples the procedure says are still; a moving block raises (naming ``index``)."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    e = np.asarray(euler_deg, dtype=float).reshape(-1, 3)
    a = np.asarray(accel_g, dtype=float).reshape(-1, 3)
    n = t.shape[0]
    if n < 2 or e.shape[0] != n or a.shape[0] != n:
        raise IntrinsicCalibrationError(f"pose {index}: need ≥ 2 samples with t, Euler and acceleration each, got "
                                        f"{t.shape[0]}, {e.shape[0]}, {a.shape[0]}")
    if not (np.isfinite(t).all() and np.isfinite(e).all() and np.isfinite(a).all()):
        raise IntrinsicCalibrationError(f"pose {index}: samples must be finite")
    std_a = a.std(axis=0, ddof=1)
    if std_a.max() > max_accel_std_g:
        raise IntrinsicCalibrationError(f"pose {index}: the sensor was moving (acceleration scatter "
                                        f"{std_a.max():.4f} g > {max_accel_std_g:g} g)")
    Rs = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])
    R_mean = mean_rotation(Rs)
    dev = _log(np.swapaxes(R_mean, -1, -2) @ Rs)
    spread = float(np.degrees(np.linalg.norm(dev, axis=-1).max()))
    if spread > max_spread_deg:
        raise IntrinsicCalibrationError(f"pose {index}: the sensor was moving (orientation strays {spread:.3f}° "
                                        f"from its mean > {max_spread_deg:g}°)")
    sem_a = float(np.sqrt(np.mean(std_a**2) / n + _quantisation_sem(float(np.mean(std_a)), accel_lsb_g) ** 2))
    # the scatter about a straight line: a drifting gyro bias moves the orientation, the mean stays at t̄
    tc = t - t.mean()
    slope = (tc @ (dev - dev.mean(axis=0))) / max(float(tc @ tc), 1e-300)
    std_r = (dev - dev.mean(axis=0) - tc[:, None] * slope).std(axis=0, ddof=2 if n > 2 else 1)
    sem_r = float(np.sqrt(np.mean(std_r**2) / n
                          + _quantisation_sem(float(np.degrees(np.mean(std_r))), euler_lsb_deg) ** 2 * (math.pi / 180) ** 2))
    # floors: noiseless data (tests) must not weigh one kind of residual a million times the other
    sxx = max(float(tc @ tc), 1e-300)
    sem_drift = float(np.sqrt(np.mean(std_r**2) / sxx))
    return StillPose(a.mean(axis=0), max(sem_a, _SEM_FLOOR), R_mean, max(sem_r, _SEM_FLOOR), float(t.mean()), n,
                     slope, max(sem_drift, _SEM_FLOOR), float(t[-1] - t[0]))


# ------------------------------------------------------------------ result


@dataclass(frozen=True)
class IntrinsicCalibration:
    """The fitted intrinsic calibration: what the node applies to its raw samples, with 1σ and the date.

    ``accel_matrix`` C_a and ``accel_bias_g`` b_a: ``a' = C_a·(a_raw − b_a)``.
    ``gyro_matrix`` C_g (symmetric): measured orientation increments are
    re-integrated through it (``OrientationCorrector``). ``gyro_bias_deg_per_h``
    is the bias seen during the procedure (not applied: it changes at power-on).
    """

    accel_matrix: Array
    accel_bias_g: Array
    gyro_matrix: Array
    gyro_bias_deg_per_h: Array
    accel_matrix_sigma: Array
    accel_bias_sigma_g: Array
    gyro_matrix_sigma: Array
    gyro_bias_sigma_deg_per_h: Array
    covariance: Array = field(repr=False)
    date: str
    poses: int
    rms_norm_g: float
    rms_direction_deg: float
    chi2_per_dof: float

    @property
    def scale_factor_matrix(self) -> Array:
        """The gyro's M in this gauge: ``C_g⁻¹ − I`` (symmetric)."""
        return np.linalg.inv(self.gyro_matrix) - np.eye(3)

    def apply_accel(self, raw_g: ArrayLike) -> Array:
        """Calibrated accelerations (..., 3) in G' (g) of raw ones."""
        a = np.asarray(raw_g, dtype=float)
        return (a - self.accel_bias_g) @ self.accel_matrix.T

    def correct_increment(self, rotvec_rad: ArrayLike) -> Array:
        """A measured body-frame rotation increment (..., 3) re-expressed through C_g."""
        return np.asarray(rotvec_rad, dtype=float) @ self.gyro_matrix.T

    def orientation_corrector(self) -> "OrientationCorrector":
        """A fresh stream corrector for the reported orientations (start it at power-on)."""
        return OrientationCorrector(self.gyro_matrix)

    def to_dict(self) -> dict:
        """JSON-able (for the node's NVM and reports); ``from_dict`` reads it back."""
        return {
            "version": 1, "date": self.date, "poses": self.poses,
            "accel_matrix": self.accel_matrix.tolist(), "accel_bias_g": self.accel_bias_g.tolist(),
            "gyro_matrix": self.gyro_matrix.tolist(), "gyro_bias_deg_per_h": self.gyro_bias_deg_per_h.tolist(),
            "covariance": self.covariance.tolist(), "rms_norm_g": self.rms_norm_g,
            "rms_direction_deg": self.rms_direction_deg, "chi2_per_dof": self.chi2_per_dof,
        }

    @classmethod
    def from_dict(cls, d: object) -> "IntrinsicCalibration":
        """The calibration ``to_dict`` wrote; anything else is an ``IntrinsicCalibrationError`` saying what."""
        if not isinstance(d, dict) or d.get("version") != 1:
            raise IntrinsicCalibrationError("not an intrinsic calibration (version 1 dict expected)")

        def arr(key: str, shape: tuple[int, ...]) -> Array:
            try:
                a = np.array(d[key], dtype=float)
            except (KeyError, TypeError, ValueError):
                raise IntrinsicCalibrationError(f"intrinsic calibration lacks a numeric {key}") from None
            if a.shape != shape or not np.isfinite(a).all():
                raise IntrinsicCalibrationError(f"intrinsic calibration {key} must be finite, shape {shape}")
            return a

        C_a, b_a, C_g = arr("accel_matrix", (3, 3)), arr("accel_bias_g", (3,)), arr("gyro_matrix", (3, 3))
        b_g, cov = arr("gyro_bias_deg_per_h", (3,)), arr("covariance", (N_PARAMS, N_PARAMS))
        if np.abs(C_g - C_g.T).max() > 1e-12:
            raise IntrinsicCalibrationError("intrinsic calibration gyro_matrix must be symmetric (the fit's gauge)")
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        sg = np.zeros((3, 3))
        for (i, j), x in zip(_SYM, sig[12:18]):
            sg[i, j] = sg[j, i] = x
        try:
            return cls(C_a, b_a, C_g, b_g, sig[0:9].reshape(3, 3), sig[9:12], sg, sig[18:21], cov, str(d["date"]),
                       int(d["poses"]), float(d["rms_norm_g"]), float(d["rms_direction_deg"]),
                       float(d["chi2_per_dof"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise IntrinsicCalibrationError(f"intrinsic calibration is incomplete: {exc}") from None

    def values(self) -> Array:
        """The 18 numbers the node applies: C_a (row-major), b_a, C_g (xx yy zz xy xz yz); ``sigmas()[:18]`` their 1σ."""
        return np.concatenate([self.accel_matrix.reshape(9), self.accel_bias_g,
                               [self.gyro_matrix[i, j] for i, j in _SYM]])

    def parameters(self) -> Array:
        """The 21 parameters in the fit's order: C_a − I (9, row-major), b_a, C_g − I (xx yy zz xy xz yz), b_g °/h."""
        D = self.gyro_matrix - np.eye(3)
        return np.concatenate([(self.accel_matrix - np.eye(3)).reshape(9), self.accel_bias_g,
                               [D[i, j] for i, j in _SYM], self.gyro_bias_deg_per_h])

    def sigmas(self) -> Array:
        """1σ of ``parameters()``."""
        return np.sqrt(np.diag(self.covariance))


class OrientationCorrector:
    """Re-integrates a stream of reported orientations through C_g: ``R'_k+1 = R'_k · Exp(C_g·Log(R_kᵀ·R_k+1))``.

    The first orientation it sees is taken as reached by one fixed-axis
    rotation from G0 (exact when the stream starts at power-on, R = I).
    Increments must stay below 180° between consecutive samples.
    """

    def __init__(self, gyro_matrix: ArrayLike) -> None:
        C = np.asarray(gyro_matrix, dtype=float)
        if C.shape != (3, 3) or not np.isfinite(C).all():
            raise IntrinsicCalibrationError("gyro matrix must be a finite 3×3 matrix")
        self.C = C
        self._R_raw: Array | None = None
        self._R_cor: Array | None = None

    def push_matrices(self, R_raw: ArrayLike) -> Array:
        """Corrected orientations (n, 3, 3) of reported ones (n, 3, 3)."""
        R = np.asarray(R_raw, dtype=float).reshape(-1, 3, 3)
        if R.shape[0] == 0:
            return R.copy()
        if self._R_raw is None:
            first = _exp(_log(R[0]) @ self.C.T)
            prev_raw, prev_cor = R[0], first
            R_rest = R[1:]
            lead = [first]
        else:
            assert self._R_cor is not None  # set together with _R_raw
            prev_raw, prev_cor = self._R_raw, self._R_cor
            R_rest = R
            lead = []
        if R_rest.shape[0]:
            chain = np.concatenate([prev_raw[None], R_rest])
            inc = _log(np.swapaxes(chain[:-1], -1, -2) @ chain[1:]) @ self.C.T
            steps = _exp(inc)
            steps[0] = prev_cor @ steps[0]
            cor = _cumchain(steps)
            out = np.concatenate([np.array(lead).reshape(-1, 3, 3), cor])
        else:
            out = np.array(lead)
        # keep the running orientation a rotation (rounding over millions of samples)
        U, _, Vt = np.linalg.svd(out[-1])
        self._R_raw, self._R_cor = R[-1].copy(), U @ Vt
        return out

    def push_euler(self, euler_deg: ArrayLike) -> Array:
        """Corrected Euler sets (n, 3) in degrees of reported ones (eq. 1 both ways)."""
        e = np.asarray(euler_deg, dtype=float).reshape(-1, 3)
        return matrix_to_euler(self.push_matrices(euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])))


# ------------------------------------------------------------------ the fit


@dataclass
class _Problem:
    accel: Array  # (N, 3) raw means
    sem_a: Array  # (N,)
    sem_r: Array  # (N,)
    inc: Array  # (K, L, 3) measured increments per interval, zero-padded
    dt: Array  # (K, L)
    closures: list[tuple[int, int]]
    sig_dir: Array  # (K,) rad
    sig_clo: Array  # (C,) rad
    gravity: float
    drift: Array  # (N, 3) rad/s, the still poses' drift rates
    sig_drift: Array  # (N,) rad/s; inf: not used


def _unpack(p: Array) -> tuple[Array, Array, Array, Array]:
    C_a = np.eye(3) + p[0:9].reshape(3, 3)
    b_a = p[9:12]
    C_g = np.eye(3) + _sym(p[12:18])
    b_g = p[18:21] * _DEG_PER_H
    return C_a, b_a, C_g, b_g


def _intervals(prob: _Problem, p: Array) -> Array:
    _, _, C_g, b_g = _unpack(p)
    v = (prob.inc - b_g * prob.dt[..., None]) @ C_g.T
    v[prob.dt == 0.0] = 0.0  # padding stays the identity
    return _chain(_exp(v))


def _residuals(prob: _Problem, p: Array, dR: Array | None = None) -> Array:
    """Weighted residuals; ``dR`` (the calibrated interval rotations) when already known for these gyro parameters."""
    C_a, b_a, _, _ = _unpack(p)
    a = (prob.accel - b_a) @ C_a.T
    norm = np.linalg.norm(a, axis=-1)
    r_norm = (norm - prob.gravity) / prob.sem_a
    u = a / norm[:, None]
    if dR is None:
        dR = _intervals(prob, p)
    pred = np.einsum("kji,kj->ki", dR, u[:-1])  # dRᵀ·u_k: pose k's gravity seen from pose k+1
    r_dir = np.cross(u[1:], pred) / prob.sig_dir[:, None]
    parts = [r_norm, r_dir.reshape(-1)]
    for c, (i, j) in enumerate(prob.closures):
        parts.append(_log(_chain(dR[i:j])) / prob.sig_clo[c])
    # still poses drift at the bias alone (in the measured frame, as C_g·(drift − b_g) = 0)
    b_g = p[18:21] * _DEG_PER_H
    parts.append(((prob.drift - b_g) / prob.sig_drift[:, None]).reshape(-1))
    return np.concatenate(parts)


def _jacobian(prob: _Problem, p: Array, r0: Array) -> Array:
    """Forward differences; the accelerometer's 12 columns reuse the interval rotations (they do not move them)."""
    J = np.empty((r0.shape[0], p.shape[0]))
    dR = _intervals(prob, p)
    for k in range(p.shape[0]):
        h = 1e-7 if k < 18 else 1e-4
        dp = np.zeros_like(p)
        dp[k] = h
        J[:, k] = (_residuals(prob, p + dp, dR if k < 12 else None) - r0) / h
    return J


def direction_spread(accel_g: ArrayLike) -> float:
    """Smallest eigenvalue of the scatter Σ u·uᵀ / N of the poses' gravity directions (1/3 even, 0 one face)."""
    a = np.asarray(accel_g, dtype=float).reshape(-1, 3)
    if a.shape[0] == 0:
        return 0.0
    u = a / np.linalg.norm(a, axis=1)[:, None]
    return float(np.linalg.eigvalsh((u.T @ u) / u.shape[0])[0])


def _check_spread(u: Array) -> None:
    lam = direction_spread(u)
    if lam < MIN_DIRECTION_SPREAD:
        raise IntrinsicCalibrationError(
            f"the poses' gravity directions do not span all three axes (smallest spread {lam:.3f} < "
            f"{MIN_DIRECTION_SPREAD}): put the sensor on its faces, not all on one face"
        )


def fit_intrinsic(
    poses: Sequence[StillPose],
    paths: Sequence[tuple[ArrayLike, ArrayLike]] | None = None,
    *,
    closures: Sequence[tuple[int, int]] = (),
    gravity_g: float = 1.0,
    arw_deg_per_rt_h: float = 0.0,
    date: str | None = None,
    max_iterations: int = 50,
) -> IntrinsicCalibration:
    """Fit the 21 parameters to still poses and the reported orientations between consecutive ones.

    ``paths[k]`` is ``(t_s, R)``: the times and reported orientations (m, 3, 3)
    of the samples between pose k's mean time and pose k+1's (best from pose
    k's last sample to pose k+1's first; m may be 0: then the motion is taken
    as one fixed-axis rotation). ``closures`` lists pose pairs
    (i, j), i < j, that are physically the same pose (the return to the start).
    ``arw_deg_per_rt_h`` adds the gyro's angle random walk to the weights.
    """
    n = len(poses)
    if n < MIN_POSES:
        raise IntrinsicCalibrationError(f"need at least {MIN_POSES} still poses, got {n}")
    if paths is None:
        paths = [(np.zeros(0), np.zeros((0, 3, 3)))] * (n - 1)
    if len(paths) != n - 1:
        raise IntrinsicCalibrationError(f"need {n - 1} paths between {n} poses, got {len(paths)}")
    accel = np.array([p.accel_g for p in poses], dtype=float)
    if accel.shape != (n, 3) or not np.isfinite(accel).all():
        raise IntrinsicCalibrationError("pose accelerations must be finite 3-vectors")
    norms = np.linalg.norm(accel, axis=1)
    if (np.abs(norms - gravity_g) > 0.3 * gravity_g).any():
        bad = int(np.argmax(np.abs(norms - gravity_g)))
        raise IntrinsicCalibrationError(f"pose {bad}: |a| = {norms[bad]:.3f} g is not gravity (was it still?)")
    _check_spread(accel / norms[:, None])
    clo = []
    for i, j in closures:
        if not (0 <= int(i) < int(j) < n):
            raise IntrinsicCalibrationError(f"closure ({i}, {j}) must name two poses i < j of the {n}")
        clo.append((int(i), int(j)))

    # measured increments per interval: pose k's mean → the samples between → pose k+1's mean
    incs, dts = [], []
    for k, (pt, pR) in enumerate(paths):
        t = np.asarray(pt, dtype=float).reshape(-1)
        R = np.asarray(pR, dtype=float).reshape(-1, 3, 3)
        if R.shape[0] != t.shape[0]:
            raise IntrinsicCalibrationError(f"path {k}: {t.shape[0]} times but {R.shape[0]} orientations")
        chain = np.concatenate([poses[k].R[None], R, poses[k + 1].R[None]])
        times = np.concatenate([[poses[k].t_s], t, [poses[k + 1].t_s]])
        if (np.diff(times) < 0).any():
            raise IntrinsicCalibrationError(f"path {k}: times must increase from pose {k} to pose {k + 1}")
        inc = _log(np.swapaxes(chain[:-1], -1, -2) @ chain[1:])
        if np.linalg.norm(inc, axis=-1).max() > math.radians(120.0):
            raise IntrinsicCalibrationError(f"path {k}: a step between samples turns more than 120°; "
                                            "give the samples of the motion")
        incs.append(inc)
        dts.append(np.diff(times))
    L = max(x.shape[0] for x in incs)
    inc_arr = np.zeros((n - 1, L, 3))
    dt_arr = np.zeros((n - 1, L))
    for k, (x, d) in enumerate(zip(incs, dts)):
        inc_arr[k, : x.shape[0]] = x
        dt_arr[k, : d.shape[0]] = np.where(d > 0, d, 1e-12)  # a zero step is still a step, not padding
    q = math.radians(arw_deg_per_rt_h) / 60.0
    sem_a = np.array([p.accel_sem_g for p in poses])
    sem_r = np.array([p.rot_sem_rad for p in poses])
    span = dt_arr.sum(axis=1)
    sig_dir = np.sqrt((sem_a[:-1] ** 2 + sem_a[1:] ** 2) / gravity_g**2 + sem_r[:-1] ** 2 + sem_r[1:] ** 2
                      + q * q * span)
    sig_clo = np.array([math.sqrt(sem_r[i] ** 2 + sem_r[j] ** 2 + q * q * span[i:j].sum()) for i, j in clo])
    drift = np.array([np.asarray(p.drift_rad_per_s, dtype=float) for p in poses])
    # the least-squares slope of a random walk (ARW q) over T seconds scatters by q·√(6/(5T))
    sig_drift = np.array([math.sqrt(p.drift_sem_rad_per_s**2 + 1.2 * q * q / p.duration_s)
                          if p.drift_sem_rad_per_s > 0 and p.duration_s > 0 else np.inf for p in poses])
    prob = _Problem(accel, sem_a, sem_r, inc_arr, dt_arr, clo, sig_dir, sig_clo, float(gravity_g), drift, sig_drift)

    # start: identity matrices, zero accelerometer bias, gyro bias from the drift of the whole run
    p = np.zeros(N_PARAMS)
    r = _residuals(prob, p)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(max_iterations):
        J = _jacobian(prob, p, r)
        A = J.T @ J
        g = J.T @ r
        improved = False
        for _ in range(20):
            try:
                step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-30), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            r_new = _residuals(prob, p + step)
            c_new = float(r_new @ r_new)
            if np.isfinite(c_new) and c_new <= cost:
                p, r, improved = p + step, r_new, True
                done = cost - c_new <= 1e-14 * max(cost, 1e-300) or np.abs(step).max() < 1e-13
                cost = c_new
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
        if not improved or done:
            break

    J = _jacobian(prob, p, r)
    A = J.T @ J
    d = np.sqrt(np.diag(A))
    if not (d > 0).all():
        raise IntrinsicCalibrationError("the poses do not make every parameter observable (a parameter changes "
                                        "no residual); use the faces procedure")
    A_n = A / np.outer(d, d)  # scale-free: the condition is about the geometry, not the units
    w = np.linalg.eigvalsh(A_n)
    if w[0] <= w[-1] * 1e-10:
        raise IntrinsicCalibrationError("the poses do not make every parameter observable (too few distinct "
                                        "orientations or rotations); use the faces procedure")
    n_res = n + 2 * (n - 1) + 3 * len(clo) + 3 * int(np.isfinite(sig_drift).sum())
    dof = n_res - N_PARAMS
    if dof <= 0:
        raise IntrinsicCalibrationError(f"{n} poses give {n_res} constraints for {N_PARAMS} parameters")
    chi2 = cost / dof
    cov = np.linalg.inv(A_n) / np.outer(d, d) * chi2
    sig = np.sqrt(np.diag(cov))
    C_a, b_a, C_g, b_g = _unpack(p)
    a = (accel - b_a) @ C_a.T
    rms_norm = float(np.sqrt(np.mean((np.linalg.norm(a, axis=1) - gravity_g) ** 2)))
    r_dir = r[n : n + 3 * (n - 1)].reshape(-1, 3) * sig_dir[:, None]
    rms_dir = float(np.degrees(np.sqrt(np.mean(np.sum(r_dir**2, axis=1)))))
    sg = np.zeros((3, 3))
    for (i, j), s in zip(_SYM, sig[12:18]):
        sg[i, j] = sg[j, i] = s
    return IntrinsicCalibration(
        accel_matrix=C_a,
        accel_bias_g=b_a.copy(),
        gyro_matrix=C_g,
        gyro_bias_deg_per_h=b_g / _DEG_PER_H,
        accel_matrix_sigma=sig[0:9].reshape(3, 3),
        accel_bias_sigma_g=sig[9:12],
        gyro_matrix_sigma=sg,
        gyro_bias_sigma_deg_per_h=sig[18:21],
        covariance=cov,
        date=date if date is not None else _dt.date.today().isoformat(),
        poses=n,
        rms_norm_g=rms_norm,
        rms_direction_deg=rms_dir,
        chi2_per_dof=float(chi2),
    )


def calibrate_recording(
    t_s: ArrayLike,
    euler_deg: ArrayLike,
    accel_g: ArrayLike,
    windows: Sequence[tuple[int, int]],
    *,
    closures: Sequence[tuple[int, int]] = (),
    max_accel_std_g: float = DEFAULT_MAX_ACCEL_STD_G,
    max_spread_deg: float = DEFAULT_MAX_SPREAD_DEG,
    accel_lsb_g: float = 0.0,
    euler_lsb_deg: float = 0.0,
    path_stride: int = 5,
    **fit_options: object,
) -> IntrinsicCalibration:
    """The calibration of one continuous recording whose still poses are the sample ranges ``windows``.

    ``windows`` are ``(start, stop)`` index ranges, in time order and not
    overlapping; the samples between two windows are the motion between them,
    of which every ``path_stride``-th is used (exact for a motion about one
    fixed axis, as a turn on the platform or a roll over an edge is; 1 uses
    every sample, for motions that wander).
    """
    if isinstance(path_stride, bool) or not isinstance(path_stride, int) or path_stride < 1:
        raise IntrinsicCalibrationError(f"path_stride must be a positive integer, got {path_stride!r}")
    t = np.asarray(t_s, dtype=float).reshape(-1)
    e = np.asarray(euler_deg, dtype=float).reshape(-1, 3)
    a = np.asarray(accel_g, dtype=float).reshape(-1, 3)
    if e.shape[0] != t.shape[0] or a.shape[0] != t.shape[0]:
        raise IntrinsicCalibrationError(f"t, Euler and acceleration differ in length: {t.shape[0]}, {e.shape[0]}, "
                                        f"{a.shape[0]}")
    prev_stop = 0
    for k, (s, f) in enumerate(windows):
        if not (prev_stop <= s < f <= t.shape[0]):
            raise IntrinsicCalibrationError(f"window {k} ({s}, {f}) must lie in the recording, after the previous one")
        prev_stop = f
    poses = [still_pose(t[s:f], e[s:f], a[s:f], index=k, max_accel_std_g=max_accel_std_g,
                        max_spread_deg=max_spread_deg, accel_lsb_g=accel_lsb_g, euler_lsb_deg=euler_lsb_deg)
             for k, (s, f) in enumerate(windows)]
    paths = []
    for (_, f0), (s1, _) in zip(windows[:-1], windows[1:]):
        # from pose k's last sample to pose k+1's first: each step is then either drift alone or one sample
        # period of the motion, never half a pose's drift combined with a step of the motion
        idx = np.unique(np.concatenate([np.arange(f0 - 1, s1 + 1, path_stride), [s1]]))
        seg = e[idx]
        paths.append((t[idx], euler_to_matrix(seg[:, 0], seg[:, 1], seg[:, 2])))
    return fit_intrinsic(poses, paths, closures=closures, **fit_options)  # type: ignore[arg-type]


def gauge_truth(M: ArrayLike, M_a: ArrayLike | None = None) -> tuple[Array, Array, Array]:
    """What a perfect fit returns for a gyro ``I + M`` and an accelerometer ``I + M_a`` (tests, benchmarks).

    Returns ``(C_g, C_a, U)``: with ``I + M = S·U`` (S symmetric positive, U a
    rotation), ``C_g = S⁻¹`` and ``C_a = U·(I + M_a)⁻¹``; U takes vectors from
    G into the calibrated frame G'.
    """
    F = np.eye(3) + np.asarray(M, dtype=float)
    W, s, Vt = np.linalg.svd(F)
    S = W @ np.diag(s) @ W.T  # F = S·U with U = W·Vt
    U = W @ Vt
    Fa = np.eye(3) + (np.zeros((3, 3)) if M_a is None else np.asarray(M_a, dtype=float))
    return np.linalg.inv(S), U @ np.linalg.inv(Fa), U


def faces_procedure(stop_deg: float = 45.0) -> tuple[list[tuple[str, float | tuple[float, float, float]]], list[tuple[int, int]]]:
    """The recommended still poses on the level platform, each reached by one step from the last.

    Steps are ``("turn", angle_deg)`` (about the platform normal) or ``("tip",
    support_rotvec_deg)`` (rolled over an edge onto a face or a 45° wedge:
    ``PlatformPlace.support_rotvec_deg``). Pose 0 lies on the base at the
    start; then four 90° turns back to the start (a closure: scale about z),
    a roll in ``stop_deg`` stops about the housing y axis back onto the base, one
    about x that stops on the side to roll about z in ``stop_deg`` stops round to that
    side again, and on back onto the base. Gravity then visits every face (and with
    45° stops the diagonals of all three planes); the closures are the returns.
    ``stop_deg`` 45 (the default) gives 29 poses, 90 the quick 17-pose variant
    (faces only: σ about 1.5× larger). Returns the steps and the closures (pairs of pose indices).
    """
    if stop_deg not in (45.0, 90.0):
        raise IntrinsicCalibrationError(f"stop_deg must be 45 or 90, got {stop_deg!r}")
    n = int(round(360.0 / stop_deg))
    quarter = n // 4
    steps: list[tuple[str, float | tuple[float, float, float]]] = [("turn", 90.0)] * 4
    closures = [(0, 4)]

    def support(R: Array) -> tuple[float, float, float]:
        axis, angle = axis_angle(R)
        v = np.round(axis * angle, 9) + 0.0  # no −0.0
        return (float(v[0]), float(v[1]), float(v[2]))

    def rot(axis: int, deg: float) -> Array:
        v = np.zeros(3)
        v[axis] = math.radians(deg)
        return _exp(v)

    start_y = 4
    for k in range(1, n + 1):
        steps.append(("tip", support(rot(1, stop_deg * k)) if k < n else (0.0, 0.0, 0.0)))
    closures.append((start_y, start_y + n))
    base = start_y + n
    for k in range(1, quarter + 1):
        steps.append(("tip", support(rot(0, stop_deg * k))))
    side = base + quarter
    for k in range(1, n + 1):
        steps.append(("tip", support(rot(0, 90.0) @ rot(2, stop_deg * k)) if k < n else support(rot(0, 90.0))))
    closures.append((side, side + n))
    for k in range(quarter + 1, n + 1):
        steps.append(("tip", support(rot(0, stop_deg * k)) if k < n else (0.0, 0.0, 0.0)))
    closures.append((base, side + n + n - quarter))
    return steps, closures


def find_closures(rotations: Sequence[ArrayLike], within_deg: float = CLOSURE_WITHIN_DEG) -> list[tuple[int, int]]:
    """Closures from the poses' reported orientations: each pose that lies within ``within_deg`` of an
    earlier one (not the one just before) returns to the latest such pose.

    Distinct poses of the faces procedure are at least 45° apart, and the
    reported orientation strays from the truth only by the gyro's scale and
    cross-axis error and drift (a consumer unit's 1 %: 3.6° per turn round),
    so 20° tells a return from a new pose on every grade. The node finds
    its closures so, without being told the procedure.
    """
    Rs = [np.asarray(R, dtype=float).reshape(3, 3) for R in rotations]
    out = []
    lim = math.radians(within_deg)
    for j in range(len(Rs)):
        for i in range(j - 2, -1, -1):
            if float(np.linalg.norm(_log(Rs[i].T @ Rs[j]))) < lim:
                out.append((i, j))
                break
    return out


_FACES = {(0, 0, -1): "base", (0, 0, 1): "top", (0, 1, 0): "left side", (0, -1, 0): "right side",
          (1, 0, 0): "front", (-1, 0, 0): "back"}


def support_name(support_rotvec_deg: ArrayLike) -> str:
    """What a support rests the housing on, in words: "its left side", "a 45° wedge between its base and its front"…

    The face down is the housing axis along gravity (x forward, y left, z up
    when it lies on its base); a support between two faces is a 45° wedge.
    """
    v = np.radians(np.asarray(support_rotvec_deg, dtype=float).reshape(3))
    down = _exp(v).T @ np.array([0.0, 0.0, -1.0])  # gravity in housing coordinates
    near = [(axis, down[axis]) for axis in range(3) if abs(down[axis]) > 0.3]
    faces = []
    for axis, c in sorted(near, key=lambda ac: -abs(ac[1])):
        key = [0, 0, 0]
        key[axis] = 1 if c > 0 else -1
        faces.append(_FACES[tuple(key)])  # type: ignore[index]
    if len(faces) == 1:
        return f"its {faces[0]}"
    if len(faces) == 2:
        return f"a 45° wedge between its {faces[0]} and its {faces[1]}"
    return "a corner"
