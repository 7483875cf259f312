"""Per-wheel streaming estimators: decoded samples → averaged orientation → wheel readings.

A sample is ``(t_s, euler_deg, accel_g)``: time in seconds, the Euler set
(yaw, pitch, roll, degrees, G relative to G0, eq. 1) and the acceleration in
G (g). One class per concept, each fed sample by sample (``push``) or by a
block the caller knows to be one still period (``push_block``, the fast path
the accuracy benchmark uses):

- ``AveragingWindow``: the last N samples → mean orientation
  (``geometry.mean_rotation``), mean acceleration, spread, standard error.
- ``StationarityDetector``: "settled" when the spread stays under a limit with
  no trend over a time window (0.03° over 1.5 s, the rule an open-source phone-based
  aligner uses for a "settled" reading).
- ``DriftEstimator``: the slope (°/s) of an angle while the sensor is still,
  with its uncertainty, combined over several still periods.
- ``RunoutCompensator``: two readings 180° of wheel rotation apart; mean =
  true value, half-difference = runout.
- ``WheelEstimator``: ties them to ``calibration.heading_deg``/``camber_deg``
  and yields ``alignment.WheelReading``.

Pure math, no CAN. Deviations of samples from a mean orientation are rotation
vectors in the gyro body frame G, in degrees.

Cost (the master runs four wheels at 100 Hz on one thread): a streamed sample
costs a few microseconds of scalar ``math`` — eq. (1) and the heading through
the optimised twins below, one row written into each sample buffer, O(1)
running sums for the open drift period. Window statistics are vectorised over
the buffered array, and only when asked for (a published reading, a
stationarity check every ``check_interval_s``); every answer is cached until
the next sample.
"""

from __future__ import annotations

import heapq
import math
from array import array
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .alignment import WheelReading, side as wheel_side
from .calibration import CalibrationError, SensorFrame, camber_deg, heading_deg
from .errors import ToecanError
from .geometry import axis_angle, euler_to_matrix

__all__ = [
    "EstimatorError",
    "EULER_BUS_LSB_DEG",
    "WindowEstimate",
    "window_estimate",
    "AveragingWindow",
    "StationarityDetector",
    "DriftPeriod",
    "fit_drift_period",
    "DriftEstimator",
    "RunoutCompensator",
    "WheelEstimator",
    "rotation_step_deg",
    "rotation_between_deg",
    "euler_rows",
    "Rot9",
]

Array = NDArray[np.float64]
_T = TypeVar("_T")

#: The v1 bus resolution of an Euler angle (INTEGER16, 180/32768 ° per LSB, object 0x2000).
EULER_BUS_LSB_DEG = 180.0 / 32768.0

#: Variance factor of a least-squares slope over a random walk: Var(b̂) = (6/5)·q²/T
#: for a Wiener process of strength q (°/√s) observed over T seconds.
_RW_SLOPE_FACTOR = 6.0 / 5.0


class EstimatorError(ToecanError, ValueError):
    """Bad samples or a request the estimator's state cannot answer; the message says why."""


# ---------------------------------------------------------------------------
# samples


def _samples(t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[Array, Array, Array]:
    try:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        e = np.asarray(euler_deg, dtype=float)
        a = np.asarray(accel_g, dtype=float)
    except (TypeError, ValueError) as exc:
        raise EstimatorError(f"samples must be numbers: {exc}") from None
    e = e.reshape(1, 3) if e.shape == (3,) else e
    a = a.reshape(1, 3) if a.shape == (3,) else a
    if t.ndim != 1 or e.ndim != 2 or a.ndim != 2 or e.shape[1:] != (3,) or a.shape[1:] != (3,) \
            or not (len(t) == len(e) == len(a)) or len(t) == 0:
        raise EstimatorError(
            "samples must be t (n,) seconds, euler_deg (n, 3) and accel_g (n, 3) with the same n ≥ 1; got shapes "
            f"{np.shape(t_s)}, {np.shape(euler_deg)}, {np.shape(accel_g)}"
        )
    for name, v in (("t_s", t), ("euler_deg", e), ("accel_g", a)):
        if not np.all(np.isfinite(v)):
            raise EstimatorError(f"sample {name} is not finite (NaN or infinite)")
    if len(t) > 1 and np.any(np.diff(t) < 0.0):
        raise EstimatorError("sample times go backwards")
    return t, e, a


_SCALAR = (int, float, np.floating, np.integer)
Vec3 = tuple[float, float, float]


def _one_sample(t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[float, Vec3, Vec3]:
    """One sample as plain floats, with ``_samples``' checks and messages (its fast path for numbers)."""
    if isinstance(t_s, _SCALAR) and isinstance(euler_deg, Sequence | np.ndarray) \
            and isinstance(accel_g, Sequence | np.ndarray) and len(euler_deg) == 3 and len(accel_g) == 3:
        y, p, r = euler_deg
        ax, ay, az = accel_g
        if all(isinstance(v, _SCALAR) for v in (y, p, r, ax, ay, az)):
            t = float(t_s)
            e = (float(y), float(p), float(r))
            a = (float(ax), float(ay), float(az))
            for name, vs in (("t_s", (t,)), ("euler_deg", e), ("accel_g", a)):
                if not all(math.isfinite(v) for v in vs):
                    raise EstimatorError(f"sample {name} is not finite (NaN or infinite)")
            return t, e, a
    t_arr, e_arr, a_arr = _samples([t_s], [euler_deg], [accel_g])  # raises the specific error
    e0, a0 = e_arr[0].tolist(), a_arr[0].tolist()
    return float(t_arr[0]), (e0[0], e0[1], e0[2]), (a0[0], a0[1], a0[2])


# ---------------------------------------------------------------------------
# optimised scalar twins of the pure math, for the per-sample path
#
# ``toecan.geometry`` and ``toecan.calibration`` stay the single definition of
# eq. (1) and of the heading; these twins compute the same thing with plain
# floats (no numpy objects for one 3×3 matrix), and tests/test_estimators.py
# verifies them against those modules to 1e-12 on random inputs.

Rot9 = tuple[float, float, float, float, float, float, float, float, float]


def _euler_rows(yaw_deg: float, pitch_deg: float, roll_deg: float) -> Rot9:
    """Eq. (1) ``Tψ·Tθ·Tφ`` row-major as 9 floats: an optimised twin of ``geometry.euler_to_matrix``."""
    p, t, f = math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg)
    cp, sp, ct, st, cf, sf = math.cos(p), math.sin(p), math.cos(t), math.sin(t), math.cos(f), math.sin(f)
    return (
        cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * st * cf,
        sp * ct, cp * cf + sp * st * sf, -cp * sf + sp * st * cf,
        -st, ct * sf, ct * cf,
    )


def rotation_step_deg(euler_a_deg: Sequence[float], euler_b_deg: Sequence[float]) -> float:
    """The rotation angle (deg, 0..180) between two Euler sets of eq. (1): how far the sensor turned.

    Taken on the rotations, not per angle, so the ±180° seam and the
    yaw/roll coupling near pitch ±90° do not look like motion.
    """
    return rotation_between_deg(_euler_rows(*euler_a_deg), _euler_rows(*euler_b_deg))


def rotation_between_deg(a: Rot9, b: Rot9) -> float:
    """``rotation_step_deg`` of two rotations given as ``euler_rows`` (row-major 9-tuples)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    trace = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 + a4 * b4 + a5 * b5 + a6 * b6 + a7 * b7 + a8 * b8  # tr(AᵀB)
    return math.degrees(math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0))))


#: Eq. (1) as a row-major 9-tuple (the scalar twin of ``geometry.euler_to_matrix``), for ``rotation_between_deg``.
euler_rows = _euler_rows


def _rows(R: Array) -> Rot9:
    return tuple(np.asarray(R, dtype=float).reshape(9).tolist())  # type: ignore[return-value]


def _mul(R: Rot9, v: Vec3) -> Vec3:
    x, y, z = v
    return (R[0] * x + R[1] * y + R[2] * z, R[3] * x + R[4] * y + R[5] * z, R[6] * x + R[7] * y + R[8] * z)


class _HeadingPlane:
    """Headings against one reference orientation and vertical: an optimised twin of ``calibration.heading_deg``.

    ``heading_deg(frame, R_ref, R_now, up_G0)`` projects the housing x-axis of
    both orientations on the plane normal to the vertical and takes the signed
    angle between them; everything that depends only on the reference and the
    vertical is computed here once, so a heading costs one 3×3 product with a
    vector and two dot products in plain floats. Same checks and error.
    """

    __slots__ = ("_i", "_up", "_a", "_w")

    def __init__(self, frame: SensorFrame, R_ref: Rot9, up_G0: Vec3) -> None:
        n = math.sqrt(up_G0[0] ** 2 + up_G0[1] ** 2 + up_G0[2] ** 2)
        up = (up_G0[0] / n, up_G0[1] / n, up_G0[2] / n)
        self._i: Vec3 = (float(frame.i[0]), float(frame.i[1]), float(frame.i[2]))
        self._up = up
        a = self._horizontal(_mul(R_ref, self._i))
        if math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2) < 1e-6:
            raise CalibrationError("the housing x-axis is vertical: no heading is defined")
        self._a = a
        self._w: Vec3 = (up[1] * a[2] - up[2] * a[1], up[2] * a[0] - up[0] * a[2], up[0] * a[1] - up[1] * a[0])

    def _horizontal(self, v: Vec3) -> Vec3:
        u = self._up
        d = v[0] * u[0] + v[1] * u[1] + v[2] * u[2]
        return (v[0] - d * u[0], v[1] - d * u[1], v[2] - d * u[2])

    def heading_deg(self, R_now: Rot9) -> float:
        b = self._horizontal(_mul(R_now, self._i))
        if math.sqrt(b[0] ** 2 + b[1] ** 2 + b[2] ** 2) < 1e-6:
            raise CalibrationError("the housing x-axis is vertical: no heading is defined")
        a, w = self._a, self._w
        # (a × b)·up = (up × a)·b
        h = math.degrees(math.atan2(w[0] * b[0] + w[1] * b[1] + w[2] * b[2], a[0] * b[0] + a[1] * b[1] + a[2] * b[2]))
        return 180.0 if h == -180.0 else h


def _euler_of(R: Array) -> Array:
    """Inverse of eq. (1) for one matrix: an optimised twin of ``geometry.matrix_to_euler``."""
    (r00, r01, _), (r10, r11, _), (r20, r21, r22) = R.tolist()
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch < 1e-12:  # gimbal lock: roll reported as 0
        return np.array([math.degrees(math.atan2(-r01, r11)), math.degrees(pitch), 0.0])
    return np.array([math.degrees(math.atan2(r10, r00)), math.degrees(pitch), math.degrees(math.atan2(r21, r22))])


def _mean_rotation_of(M: Array) -> Array:
    """The rotation nearest the mean matrix M (3, 3): an optimised twin of ``geometry.mean_rotation``."""
    return _mean_rotations_of(M[None])[0]


def _mean_rotations_of(M: Array) -> Array:
    """``_mean_rotation_of`` for a stack (k, 3, 3): the same SVD projection as ``geometry.mean_rotation``,
    in one LAPACK call for the stack, the determinants' signs from plain floats."""
    U, _, Vt = np.linalg.svd(M)
    for n, (u, vt) in enumerate(zip(U.tolist(), Vt.tolist())):
        if _det3(u) * _det3(vt) < 0.0:
            U[n, :, 2] = -U[n, :, 2]
    return np.matmul(U, Vt)


def _det3(m: list[list[float]]) -> float:
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def _wrap(angle_deg: float) -> float:
    """``geometry.wrap_deg`` for one float: into (−180, 180]."""
    w = (angle_deg + 180.0) % 360.0 - 180.0
    return 180.0 if w == -180.0 else w


def _camber_of(frame: SensorFrame, up_G: Vec3, side: str) -> float:
    """``calibration.camber_deg`` for one vertical in plain floats (an optimised twin, verified by tests)."""
    j, k = frame.j.tolist(), frame.k.tolist()
    y = j[0] * up_G[0] + j[1] * up_G[1] + j[2] * up_G[2]
    z = k[0] * up_G[0] + k[1] * up_G[1] + k[2] * up_G[2]
    return math.degrees(math.atan2(-y if side == "left" else y, z))


def _skew_trace_weights(R_means: Array) -> Array:
    """(k, 9, 4) W with ``vec(R)·W`` = the antisymmetric part (Q21 − Q12, Q02 − Q20, Q10 − Q01) and the
    trace of ``Q = R_meanᵀ·R``, for each of k means (k, 3, 3) and R flattened row-major: what axis_angle
    reads from Q, in one product."""
    out = []
    for m in R_means.tolist():
        W = [[0.0] * 4 for _ in range(9)]
        for l in range(3):
            W[3 * l + 1][0], W[3 * l + 2][0] = m[l][2], -m[l][1]
            W[3 * l + 2][1], W[3 * l + 0][1] = m[l][0], -m[l][2]
            W[3 * l + 0][2], W[3 * l + 1][2] = m[l][1], -m[l][0]
            for j in range(3):
                W[3 * l + j][3] = m[l][j]
        out.append(W)
    return np.array(out)


def _deviations_of_blocks(R_means: Array, R9: Array) -> Array:
    """Rotation vectors (k, n, 3), degrees, of ``R_meanᵀ·R_i`` for k means (k, 3, 3) and their blocks of
    matrices flattened row-major (k, n, 9).

    ``geometry.axis_angle`` of each relative rotation times its angle. A
    window's deviations are small, where axis_angle takes the axis from the
    antisymmetric part; that branch alone is evaluated here (an optimised
    twin, verified by tests), from one product with ``_skew_trace_weights``,
    for every block whose deviations are all under 90°, and axis_angle
    itself for the others.
    """
    P = np.matmul(R9, _skew_trace_weights(R_means))
    c = 0.5 * (P[..., 3] - 1.0)  # cos(angle)
    v = P[..., :3]
    s = 0.5 * np.sqrt(np.einsum("kni,kni->kn", v, v))  # sin(angle)
    angle = np.degrees(np.arctan2(s, c))
    tiny = s < 1e-15  # axis_angle's convention there: about z
    out = v * np.divide(angle, 2.0 * s, out=np.zeros_like(s), where=~tiny)[..., None]
    if bool(tiny.any()):
        out[tiny, 2] = angle[tiny]
    small = np.all(c > 0.0, axis=1)
    if not bool(small.all()):
        for b in np.flatnonzero(~small).tolist():
            axis, ang = axis_angle(np.matmul(R_means[b].T, R9[b].reshape(-1, 3, 3)), degrees=True)
            out[b] = axis * np.asarray(ang)[..., None]
    return out


def _deviations_deg(R_mean: Array, Rs: Array) -> Array:
    """Rotation vectors (n, 3), degrees, body frame, of each sample relative to the mean."""
    return _deviations_of_blocks(R_mean[None], np.reshape(Rs, (1, -1, 9)))[0]


# ---------------------------------------------------------------------------
# averaging


@dataclass(frozen=True, eq=False)
class WindowEstimate:
    """Statistics of a window of samples.

    ``R_mean``: eq. (1) matrix (G → G0) of the chordal mean orientation;
    ``euler_mean_deg`` its Euler set. ``spread_deg``: RMS angle of the samples
    from the mean orientation (≈ σ·√3 for white noise σ per Euler angle; not a
    peak-to-peak figure, which would grow with the sample count).
    ``trend_deg``: change across the window of a straight line fitted to the
    deviations (length of the 3-vector). ``cov_deg2``: sample covariance of the
    deviations (body axes of G, deg²); ``std_deg`` its diagonal's root;
    ``sem_deg`` = std/√n, the standard error of the mean orientation per axis
    (honest for white noise; correlated noise makes it optimistic).
    """

    n: int
    t_mean_s: float
    duration_s: float
    R_mean: Array
    euler_mean_deg: Array
    accel_mean_g: Array
    accel_std_g: Array
    spread_deg: float
    trend_deg: float
    cov_deg2: Array

    @property
    def std_deg(self) -> Array:
        return np.sqrt(np.diag(self.cov_deg2))

    @property
    def sem_deg(self) -> Array:
        return self.std_deg / math.sqrt(self.n)

    @property
    def accel_sem_g(self) -> Array:
        return self.accel_std_g / math.sqrt(self.n)

    def std_about_deg(self, axis_G: ArrayLike) -> float:
        """Per-sample standard deviation (degrees) of the rotation about a unit axis in G."""
        x, y, z = axis_G.tolist() if isinstance(axis_G, np.ndarray) else np.asarray(axis_G, dtype=float).tolist()
        (cxx, cxy, cxz), (cyx, cyy, cyz), (czx, czy, czz) = self.cov_deg2.tolist()
        quad = x * (cxx * x + cxy * y + cxz * z) + y * (cyx * x + cyy * y + cyz * z) + z * (czx * x + czy * y + czz * z)
        return math.sqrt(max(quad / (x * x + y * y + z * z), 0.0))  # uᵀ·cov·u for u = axis/‖axis‖

    def sem_about_deg(self, axis_G: ArrayLike) -> float:
        """Standard error (degrees) of the mean orientation's rotation about a unit axis in G."""
        return self.std_about_deg(axis_G) / math.sqrt(self.n)

    def mean_error_about_deg(self, axis_G: ArrayLike, resolution_deg: float = 0.0) -> float:
        """1σ error of the mean about an axis: the standard error plus the quantisation bias.

        Samples quantised to a step Δ average to the truth only when their noise
        σ dithers the steps; the mean's bias is a periodic function of where the
        truth falls between steps, with harmonics of amplitude
        ``Δ/(πm)·exp(−2π²m²σ²/Δ²)``; their RMS over that position is used
        (Δ/√12 at σ = 0). Negligible for σ ≳ Δ (0.01° noise on the 0.0055°
        bus LSB: e^−65), but ≈0.0012° for a 0.001° sensor, which averaging
        cannot remove. The sample σ itself includes the quantisation noise.
        """
        sem = self.sem_about_deg(axis_G)
        if resolution_deg <= 0.0:
            return sem
        r = (self.std_about_deg(axis_G) / resolution_deg) ** 2
        total = 0.0
        for m in range(1, 40):  # harmonics m = 1..39; once a term underflows to 0 so do the rest
            term = math.exp(-4.0 * math.pi**2 * m * m * r)
            if term == 0.0:
                break
            total += term / (2.0 * math.pi**2 * m * m)
        return math.sqrt(sem**2 + total * resolution_deg**2)


#: a sample as a row: t, eq. (1) matrix row-major (9), acceleration (3)
_ROW = 13


def _window_from_matrices(t: Array, Rs: Array, a: Array) -> WindowEstimate:
    rows = np.empty((len(t), _ROW))
    rows[:, 0] = t
    rows[:, 1:10] = np.reshape(Rs, (-1, 9))
    rows[:, 10:13] = a
    return _window_from_rows(rows)


def _window_from_rows(rows: Array) -> WindowEstimate:
    """The window statistics of samples given as rows (``_ROW`` columns)."""
    return _windows_from_blocks(rows[None])[0]


def _windows_from_blocks(blocks: Array) -> list[WindowEstimate]:
    """The statistics of k windows of n samples each, given as rows: ``blocks`` (k, n, ``_ROW``).

    After the mean orientations, one Gram matrix per window of [deviations,
    t − t0, 1, a − a0] gives every sum the statistics need (means, scatter,
    the trend's slope, the acceleration's spread), so the cost is a few
    vectorised passes whatever the window length, and one set of them for
    all k windows. The acceleration is taken relative to its first sample
    and the time relative to the first time, so the sums of squares do not
    cancel.
    """
    k, n = blocks.shape[0], blocks.shape[1]
    if n == 0:
        raise EstimatorError("no samples in the window")
    R9 = blocks[:, :, 1:10]
    R_means = _mean_rotations_of(R9.mean(axis=1).reshape(k, 3, 3))  # chordal means (geometry.mean_rotation)
    Z = np.empty((k, n, 8))
    Z[:, :, 0:3] = _deviations_of_blocks(R_means, R9)
    Z[:, :, 3] = blocks[:, :, 0] - blocks[:, :1, 0]
    Z[:, :, 4] = 1.0
    Z[:, :, 5:8] = blocks[:, :, 10:13] - blocks[:, :1, 10:13]
    grams = np.matmul(Z.transpose(0, 2, 1), Z).tolist()
    t_means = blocks[:, :, 0].mean(axis=1).tolist()
    durations = (blocks[:, -1, 0] - blocks[:, 0, 0]).tolist()
    a0s = blocks[:, 0, 10:13].tolist()
    out = []
    for b in range(k):
        G, duration, a0 = grams[b], durations[b], a0s[b]
        sd = G[4][0:3]  # Σ deviations
        scatter = [[G[j][i] - sd[j] * sd[i] / n for i in range(3)] for j in range(3)]  # Σ centred·centredᵀ
        spread = math.sqrt(max(scatter[0][0] + scatter[1][1] + scatter[2][2], 0.0) / n)
        trend = 0.0
        if n >= 3 and duration > 0.0:
            su = G[4][3]
            stt = G[3][3] - su * su / n  # Σ (t − t̄)²
            slope = [(G[3][j] - sd[j] * su / n) / stt for j in range(3)]  # deg/s per body axis
            trend = math.sqrt(slope[0] ** 2 + slope[1] ** 2 + slope[2] ** 2) * duration
        sa = G[4][5:8]
        if n > 1:
            cov = np.array(scatter) / (n - 1)
            a_std = [math.sqrt(max(G[5 + j][5 + j] - sa[j] * sa[j] / n, 0.0) / (n - 1)) for j in range(3)]
        else:
            cov, a_std = np.zeros((3, 3)), [0.0, 0.0, 0.0]
        out.append(WindowEstimate(
            n=n,
            t_mean_s=t_means[b],
            duration_s=duration,
            R_mean=R_means[b],
            euler_mean_deg=_euler_of(R_means[b]),
            accel_mean_g=np.array([a0[j] + sa[j] / n for j in range(3)]),
            accel_std_g=np.array(a_std),
            spread_deg=spread,
            trend_deg=trend,
            cov_deg2=cov,
        ))
    return out


def window_estimate(t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> WindowEstimate:
    """Statistics of a block of samples (vectorised; what ``AveragingWindow.estimate`` computes)."""
    t, e, a = _samples(t_s, euler_deg, accel_g)
    return _window_from_matrices(t, euler_to_matrix(e[:, 0], e[:, 1], e[:, 2]), a)


class _Buffer:
    """The most recent samples, bounded by count and/or age (seconds), as rows of one array.

    A row is (t, eq. (1) matrix row-major, acceleration): a streamed sample
    writes one row, and statistics read one contiguous block. Dropped rows
    are skipped by an index and compacted away when the array is full.
    """

    _COLS = _ROW

    def __init__(self, max_samples: int | None = None, max_age_s: float | None = None) -> None:
        self.max_samples = max_samples
        self.max_age_s = max_age_s
        self._d = np.empty((2 * max_samples if max_samples else 256, self._COLS))
        self._start = 0
        self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def _room(self, k: int) -> None:
        """Make room for ``k`` more rows at the end (compact, or grow when more than half is live)."""
        if self._end + k <= len(self._d):
            return
        n = len(self)
        cap = len(self._d)
        target = self._d if 2 * (n + k) <= cap else np.empty((max(2 * cap, 2 * (n + k)), self._COLS))
        target[:n] = self._d[self._start : self._end]
        self._d, self._start, self._end = target, 0, n

    def _check_order(self, t: float) -> None:
        if self._end > self._start:
            last = float(self._d[self._end - 1, 0])
            if t < last:
                raise EstimatorError(f"sample time {t} s is before the previous sample ({last} s)")

    def _trim(self) -> None:
        if self.max_samples is not None and len(self) > self.max_samples:
            self._start = self._end - self.max_samples
        if self.max_age_s is not None and self._end > self._start:
            oldest = float(self._d[self._end - 1, 0]) - self.max_age_s - 1e-9
            d, i = self._d, self._start
            while i < self._end and d[i, 0] < oldest:
                i += 1
            self._start = i

    def append(self, t: float, R: Rot9, a: Vec3) -> None:
        """One sample (the streaming path)."""
        self._check_order(t)
        self._room(1)
        self._d[self._end] = (t, *R, *a)
        self._end += 1
        self._trim()

    def extend(self, t: Array, Rs: Array, a: Array) -> None:
        """A block of samples in time order (vectorised)."""
        if not len(t):
            return
        self._check_order(float(t[0]))
        if self.max_age_s is not None:
            keep = t >= t[-1] - self.max_age_s - 1e-9  # what would be dropped at once is never stored
            t, Rs, a = t[keep], Rs[keep], a[keep]
        if self.max_samples is not None:
            t, Rs, a = t[-self.max_samples :], Rs[-self.max_samples :], a[-self.max_samples :]
        k = len(t)
        self._room(k)
        rows = self._d[self._end : self._end + k]
        rows[:, 0] = t
        rows[:, 1:10] = np.reshape(Rs, (k, 9))
        rows[:, 10:13] = a
        self._end += k
        self._trim()

    def clear(self) -> None:
        self._start = self._end = 0

    @property
    def last_t(self) -> float | None:
        return float(self._d[self._end - 1, 0]) if self._end > self._start else None

    @property
    def span_s(self) -> float:
        return float(self._d[self._end - 1, 0] - self._d[self._start, 0]) if self._end > self._start else 0.0

    def rows(self) -> Array:
        """The samples as rows (a view: valid until the next change)."""
        return self._d[self._start : self._end]

    def arrays(self) -> tuple[Array, Array, Array]:
        """Copies of the times (n,), matrices (n, 3, 3) and accelerations (n, 3)."""
        d = self.rows()
        return d[:, 0].copy(), d[:, 1:10].reshape(-1, 3, 3).copy(), d[:, 10:13].copy()


class AveragingWindow:
    """The last ``length`` samples: mean orientation, mean acceleration, spread, standard error."""

    def __init__(self, length: int) -> None:
        if isinstance(length, bool) or not isinstance(length, int) or length < 2:
            raise EstimatorError(f"window length must be an integer ≥ 2 samples, got {length!r}")
        self.length = length
        self._buf = _Buffer(max_samples=length)
        self._cached: WindowEstimate | None = None

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def full(self) -> bool:
        return len(self._buf) == self.length

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Add one sample."""
        t, e, a = _one_sample(t_s, euler_deg, accel_g)
        self._push_one(t, _euler_rows(*e), a)

    def push_many(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Add samples in time order (only the last ``length`` are kept)."""
        t, e, a = _samples(t_s, euler_deg, accel_g)
        self._push_matrices(t[-self.length :], euler_to_matrix(*e[-self.length :].T), a[-self.length :])

    def _push_matrices(self, t: Array, Rs: Array, a: Array) -> None:
        self._buf.extend(t[-self.length :], Rs[-self.length :], a[-self.length :])
        self._cached = None

    def _push_one(self, t: float, R: Rot9, a: Vec3) -> None:
        self._buf.append(t, R, a)
        self._cached = None

    def clear(self) -> None:
        self._buf.clear()
        self._cached = None

    def estimate(self) -> WindowEstimate:
        """Statistics of the samples now in the window; EstimatorError when it is empty."""
        if not len(self._buf):
            raise EstimatorError("the averaging window is empty: no samples yet")
        if self._cached is None:
            self._cached = _window_from_rows(self._buf.rows())
        return self._cached

    @staticmethod
    def estimate_all(windows: Sequence[AveragingWindow]) -> None:
        """Bring several windows' estimates up to date at once (their ``estimate()`` then answers at once).

        Windows holding the same number of samples (four wheels' full
        windows) are computed in one vectorised pass: the same statistics,
        for a fraction of the per-call cost. Empty windows are left alone.
        """
        stale: dict[int, list[AveragingWindow]] = {}
        for w in windows:
            if w._cached is None and len(w._buf):
                stale.setdefault(len(w._buf), []).append(w)
        for group in stale.values():
            for w, est in zip(group, _windows_from_blocks(np.stack([w._buf.rows() for w in group]))):
                w._cached = est


# ---------------------------------------------------------------------------
# stationarity


class StationarityDetector:
    """Is the sensor still? Spread and trend of the orientation over the last ``window_s`` seconds.

    Still when the samples span at least 90% of ``window_s`` and both the
    spread (RMS angle from the mean) and the trend (straight-line change across
    the window) are within their limits, and, if ``accel_limit_g`` is given,
    the RMS spread of the acceleration vector too. The defaults follow the
    "settled" rule of open-source aligners, under 0.03° with no trend over
    1.5 s, with "no trend" made a number: 0.05°. White noise of σ per Euler
    angle gives a spread of σ·√3, so the spread limit suits sensors up to
    ≈0.015° per sample; a consumer gyro's angle random walk (0.3 °/√h) alone
    draws straight-line trends up to ≈0.037° over 1.5 s (measured on the
    simulator: p50 0.013°, p99.9 0.033°), which a 0.03° trend limit would
    take for motion. Evaluated every
    ``check_interval_s`` of sample time (cheap enough for 4 wheels at 100 Hz);
    between checks the last verdict stands.
    """

    def __init__(
        self,
        window_s: float = 1.5,
        spread_limit_deg: float = 0.03,
        trend_limit_deg: float = 0.05,
        accel_limit_g: float | None = None,
        check_interval_s: float = 0.1,
    ) -> None:
        for name, v in (("window_s", window_s), ("spread_limit_deg", spread_limit_deg),
                        ("trend_limit_deg", trend_limit_deg), ("check_interval_s", check_interval_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise EstimatorError(f"{name} must be a positive number, got {v!r}")
        if accel_limit_g is not None and not (math.isfinite(accel_limit_g) and accel_limit_g > 0):
            raise EstimatorError(f"accel_limit_g must be a positive number or None, got {accel_limit_g!r}")
        self.window_s = float(window_s)
        self.spread_limit_deg = float(spread_limit_deg)
        self.trend_limit_deg = float(trend_limit_deg)
        self.accel_limit_g = accel_limit_g
        self.check_interval_s = float(check_interval_s)
        self._buf = _Buffer(max_age_s=self.window_s)
        self._last_check: float | None = None
        self.stationary = False
        #: time (s) of the check that first found the sensor still in the current still period
        self.since_s: float | None = None
        #: the window statistics of the last check (None before the first)
        self.last: WindowEstimate | None = None

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> bool:
        """Add one sample; returns the current verdict."""
        due = self.push_begin(t_s, euler_deg, accel_g)
        if due is not None:
            StationarityDetector.check_all([due])
        return self.stationary

    def push_begin(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[StationarityDetector, float] | None:
        """``push`` without its check, for a caller streaming several sensors at once: the
        ``(detector, time)`` whose check falls due now, else None; hand them all to ``check_all``."""
        t, e, a = _one_sample(t_s, euler_deg, accel_g)
        return (self, t) if self._append(t, _euler_rows(*e), a) else None

    def push_many(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> bool:
        """Add samples and judge the window at their end (one check, not one per sample)."""
        t, e, a = _samples(t_s, euler_deg, accel_g)
        self._buf.extend(t, euler_to_matrix(*e.T), a)
        self._check(float(t[-1]))
        return self.stationary

    def _append(self, t: float, R: Rot9, a: Vec3) -> bool:
        """The sample into the buffer; True when a check falls due at its time."""
        self._buf.append(t, R, a)
        return self._last_check is None or t - self._last_check >= self.check_interval_s - 1e-9

    def _check(self, now: float) -> None:
        StationarityDetector.check_all([(self, now)])

    @staticmethod
    def check_all(due: Sequence[tuple[StationarityDetector, float]]) -> None:
        """Judge several detectors, each at its own time (``push_begin``'s answers).

        The windows of equal length (four wheels answering the same SYNC) are
        computed in one vectorised pass: the same verdicts, for a fraction of
        the per-call cost.
        """
        groups: dict[int, list[tuple[StationarityDetector, float]]] = {}
        for det, now in due:
            det._last_check = now
            if det._buf.span_s < 0.9 * det.window_s or len(det._buf) < 3:
                det._set(False, now)
            else:
                groups.setdefault(len(det._buf), []).append((det, now))
        for group in groups.values():
            windows = _windows_from_blocks(np.stack([det._buf.rows() for det, _ in group]))
            for (det, now), w in zip(group, windows):
                det._judge(w, now)

    def _judge(self, w: WindowEstimate, now: float) -> None:
        self.last = w
        still = w.spread_deg <= self.spread_limit_deg and w.trend_deg <= self.trend_limit_deg
        if still and self.accel_limit_g is not None:
            still = float(np.sqrt(np.sum(w.accel_std_g**2))) <= self.accel_limit_g
        self._set(still, now)

    def _set(self, still: bool, now: float) -> None:
        if still and not self.stationary:
            self.since_s = now
        if not still:
            self.since_s = None
        self.stationary = still

    def reset(self) -> None:
        self._buf.clear()
        self._last_check = None
        self._set(False, 0.0)
        self.last = None


# ---------------------------------------------------------------------------
# gyro drift


@dataclass(frozen=True)
class DriftPeriod:
    """A straight-line fit of an angle over one still period.

    ``sigma_deg_per_s`` combines the white part (from the fit's residuals) and
    the random walk ARW·√t, whose least-squares slope has variance
    (6/5)·q²/T over T seconds (q in °/√s).
    """

    t_start_s: float
    t_end_s: float
    n: int
    rate_deg_per_s: float
    sigma_deg_per_s: float
    rms_residual_deg: float
    arw_deg_per_rt_h: float

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


def _estimate_arw_deg_per_rt_s(t: Array, residual: Array) -> float:
    """Random-walk strength q (°/√s) from the growth of the increments' variance with lag.

    For white noise σ plus a random walk q, the sample variance of the
    one-sample increments is 2σ² + q²·dt, that of overlapping increments over
    L is 2σ² + q²·L·(1 − L/T') (over a span T' their mean soaks up part of
    the walk, not of the white noise); the difference gives q².
    """
    n = len(t)
    lag = _arw_lag(n)
    if n < 4 * lag:
        return 0.0
    dt = float(np.median(np.diff(t)))
    v1 = float(np.var(np.diff(residual)))
    vl = float(np.var(residual[lag:] - residual[:-lag]))
    return _arw_from_variances(n, lag, dt, v1, vl)


def _arw_lag(n: int) -> int:
    """The lag (samples) ``_estimate_arw_deg_per_rt_s`` compares the one-sample increments with."""
    return max(n // 8, 2)


def _arw_from_variances(n: int, lag: int, dt: float, v1: float, vl: float) -> float:
    """q (°/√s) from the variances of the one-sample (``v1``) and lag-``lag`` (``vl``) increments."""
    L = lag * dt
    q2 = (vl - v1) / (L * (1.0 - lag / (n - lag)) - dt)
    return math.sqrt(q2) if q2 > 0.0 else 0.0


def fit_drift_period(t_s: ArrayLike, angle_deg: ArrayLike, arw_deg_per_rt_h: float | None = None) -> DriftPeriod:
    """Least-squares slope of an angle (degrees, continuous, no ±180° jumps) over one still period.

    ``arw_deg_per_rt_h``: the gyro's angle random walk (datasheet, °/√h). None
    estimates it from the residuals (variance growth of their increments with
    lag): workable over long periods, rough over short ones, so pass the
    datasheet figure when it is known. 0 means "no random walk".
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    h = np.asarray(angle_deg, dtype=float).reshape(-1)
    if len(t) != len(h):
        raise EstimatorError(f"t_s and angle_deg differ in length ({len(t)} vs {len(h)})")
    if len(t) < 3:
        raise EstimatorError(f"a drift period needs at least 3 samples, got {len(t)}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(h))):
        raise EstimatorError("drift samples are not finite")
    tc = t - t.mean()
    sxx = float(tc @ tc)
    if sxx <= 0.0:
        raise EstimatorError("a drift period needs samples at more than one time")
    if arw_deg_per_rt_h is not None and not (math.isfinite(arw_deg_per_rt_h) and arw_deg_per_rt_h >= 0):
        raise EstimatorError(f"arw_deg_per_rt_h must be ≥ 0 or None, got {arw_deg_per_rt_h!r}")
    b = float(tc @ (h - h.mean())) / sxx
    resid = h - h.mean() - b * tc
    s2 = float(resid @ resid) / (len(t) - 2)
    T = float(t[-1] - t[0])
    q = _estimate_arw_deg_per_rt_s(t, resid) if arw_deg_per_rt_h is None else arw_deg_per_rt_h / 60.0
    var = s2 / sxx + _RW_SLOPE_FACTOR * q * q / T
    return DriftPeriod(
        t_start_s=float(t[0]),
        t_end_s=float(t[-1]),
        n=len(t),
        rate_deg_per_s=b,
        sigma_deg_per_s=math.sqrt(var),
        rms_residual_deg=math.sqrt(float(np.mean(resid**2))),
        arw_deg_per_rt_h=q * 60.0,
    )


class _RunningLine:
    """Least-squares line through a growing series, O(1) per point: the open drift period's fit.

    Times are taken relative to the first point (epoch seconds would lose
    digits in the sums). Means and co-moments are updated Welford's way; the
    residual sum of squares by the recursive least-squares identity
    ``RSS += e²/(1 + 1/n + (t − t̄)²/Sxx)`` (e the new point's error under the
    fit so far), a sum of non-negative terms, so a near-exact line does not
    come out as the difference of two large numbers. Together they give what
    ``fit_drift_period`` computes from the whole series.
    """

    __slots__ = ("t0", "t_last", "n", "mt", "mh", "stt", "sth", "shh", "rss")

    def __init__(self) -> None:
        self.t0 = self.t_last = 0.0
        self.n = 0
        self.mt = self.mh = self.stt = self.sth = self.shh = self.rss = 0.0

    def add(self, t_s: float, h: float) -> None:
        if self.n == 0:
            self.t0 = t_s
        self.t_last = t_s
        x = t_s - self.t0
        dx, dy = x - self.mt, h - self.mh
        n0 = self.n
        if n0 >= 2:
            if self.stt > 0.0:
                e = dy - (self.sth / self.stt) * dx
                self.rss += e * e / (1.0 + 1.0 / n0 + dx * dx / self.stt)
            else:  # every earlier point at one time: the line runs through their mean and this point
                self.rss = self.shh
        n = n0 + 1
        self.n = n
        self.mt += dx / n
        self.mh += dy / n
        self.stt += dx * (x - self.mt)
        self.sth += dx * (h - self.mh)
        self.shh += dy * (h - self.mh)

    @property
    def slope(self) -> float:
        return self.sth / self.stt

    @property
    def residual_ss(self) -> float:
        return max(self.rss, 0.0)


#: How many samples of an open still period are kept for its ARW estimate (at most twice this many). Up to
#: ``2 × _ARW_KEEP`` samples every sample is kept and the estimate is exactly ``fit_drift_period``'s; beyond,
#: every other kept sample is dropped whenever the store is full (the stride doubles), so memory and the
#: cost of an estimate stay bounded however long the wheel stands still.
_ARW_KEEP = 16384


class _OpenPeriod:
    """The open still period: its running line, running sums, and a bounded sub-series for the ARW estimate.

    ``arw_q()`` is ``_estimate_arw_deg_per_rt_s`` of the samples and the
    line's residuals without refitting or re-reading the period. The line
    (slope, residual sum of squares) and the one-step increments' variance
    are running sums over every sample: exact and O(1). The lagged
    increments' variance at the lag n/8 (which moves with n) needs the
    samples themselves; the period keeps every ``stride``-th of them, at most
    ``2 × keep``: every sample (``stride`` 1, the exact figure) until the
    store first fills, then a sub-series whose stride doubles each time it
    fills again. Overlapping increments over a lag of thousands of samples
    are nearly identical from one start sample to the next, so dropping all
    but every ``stride``-th start (a lag of about n/8 = ``keep``/8 strides or
    more) changes the estimate by a small fraction of its own scatter;
    ``benchmarks/soak.py`` measures it. The median time step comes from two
    heaps over the kept sub-series' steps (divided by the stride), rebuilt
    when the stride doubles.
    """

    __slots__ = ("t", "h", "n", "stride", "keep", "line", "_shh", "_shu", "_suu", "_lo", "_hi", "_first_h",
                 "_last_t", "_last_h")

    def __init__(self, keep: int = _ARW_KEEP) -> None:
        if keep < 16:
            raise ValueError(f"keep must be at least 16 samples, got {keep!r}")
        self.keep = int(keep)
        self.t = array("d")  # the kept sub-series: every stride-th sample since the period opened
        self.h = array("d")
        self.n = 0  # samples added (all of them)
        self.stride = 1
        self.line = _RunningLine()
        self._shh = self._shu = self._suu = 0.0  # Σ dh², Σ dh·dt, Σ dt² over the one-sample increments
        self._lo: list[float] = []  # the lower half of the kept steps, negated (a max-heap) ...
        self._hi: list[float] = []  # ... and the upper half
        self._first_h = self._last_t = self._last_h = 0.0

    def __len__(self) -> int:
        return self.n

    @property
    def exact(self) -> bool:
        """Every sample is still kept: the ARW estimate equals ``fit_drift_period``'s."""
        return self.stride == 1

    def _push_step(self, du: float) -> None:
        lo, hi = self._lo, self._hi
        if not lo or du <= -lo[0]:
            heapq.heappush(lo, -du)
        else:
            heapq.heappush(hi, du)
        if len(lo) > len(hi) + 1:
            heapq.heappush(hi, -heapq.heappop(lo))
        elif len(hi) > len(lo):
            heapq.heappush(lo, -heapq.heappop(hi))

    def add(self, t_s: float, h: float) -> None:
        if self.n:
            du, dh = t_s - self._last_t, h - self._last_h
            self._shh += dh * dh
            self._shu += dh * du
            self._suu += du * du
        else:
            self._first_h = h
        self._last_t, self._last_h = t_s, h
        self.line.add(t_s, h)
        if self.n % self.stride == 0:
            if self.t:
                self._push_step((t_s - self.t[-1]) / self.stride)
            self.t.append(t_s)
            self.h.append(h)
            if len(self.t) >= 2 * self.keep:
                self._halve()
        self.n += 1

    def _halve(self) -> None:
        """Keep every other sample of the sub-series (the stride doubles); rebuild the step heaps."""
        self.t = self.t[::2]
        self.h = self.h[::2]
        self.stride *= 2
        steps = np.diff(np.frombuffer(self.t)) / self.stride
        steps.sort()
        half = (len(steps) + 1) // 2
        self._lo = [-x for x in steps[:half].tolist()]
        heapq.heapify(self._lo)
        self._hi = steps[half:].tolist()
        heapq.heapify(self._hi)

    def samples(self) -> tuple[Array, Array]:
        """The kept samples (all of them while ``exact``)."""
        return np.frombuffer(self.t), np.frombuffer(self.h)

    def _median_step(self) -> float:
        lo, hi = self._lo, self._hi
        return -lo[0] if len(lo) > len(hi) else (-lo[0] + hi[0]) / 2.0

    def arw_q(self) -> float:
        """q (°/√s): ``_estimate_arw_deg_per_rt_s(t, residuals of the line)``, from the running sums.

        Exact while every sample is kept; from the kept sub-series after that.
        """
        n = self.n
        lag = _arw_lag(n)
        if n < 4 * lag:
            return 0.0
        b = self.line.slope
        m1 = n - 1
        s1 = (self._last_h - self._first_h) - b * (self._last_t - self.line.t0)
        v1 = (self._shh - 2.0 * b * self._shu + b * b * self._suu) / m1 - (s1 / m1) ** 2
        t, h = np.frombuffer(self.t), np.frombuffer(self.h)
        k = max(int(round(lag / self.stride)), 1)  # the lag in kept samples
        if len(t) <= k + 1:
            return 0.0
        dh, du = h[k:] - h[:-k], t[k:] - t[:-k]
        m = len(dh)
        sl = float(dh.sum()) - b * float(du.sum())
        # einsum, not ``@``: a long 1-D ``@`` goes to a multithreaded BLAS, whose threads spin on a loaded machine
        # (measured: 33 ms for a 30,000-sample dot product under load, 18 µs single-threaded)
        dd, dt_, tt = (float(np.einsum("i,i->", x, y)) for x, y in ((dh, dh), (dh, du), (du, du)))
        vl = (dd - 2.0 * b * dt_ + b * b * tt) / m - (sl / m) ** 2
        return _arw_from_variances(n, k * self.stride, self._median_step(), v1, vl)


def _period_from_line(line: _RunningLine, q_deg_per_rt_s: float) -> DriftPeriod:
    """``fit_drift_period``'s result from the running sums (the same formulas, see there)."""
    n, sxx, rss = line.n, line.stt, line.residual_ss
    T = line.t_last - line.t0
    var = rss / (n - 2) / sxx + _RW_SLOPE_FACTOR * q_deg_per_rt_s**2 / T
    return DriftPeriod(
        t_start_s=line.t0,
        t_end_s=line.t_last,
        n=n,
        rate_deg_per_s=line.slope,
        sigma_deg_per_s=math.sqrt(var),
        rms_residual_deg=math.sqrt(rss / n),
        arw_deg_per_rt_h=q_deg_per_rt_s * 60.0,
    )


class DriftEstimator:
    """Gyro drift rate (°/s) of an angle from still periods, combined by inverse-variance weights.

    Feed it either whole still periods (``add_period``) or a stream
    (``push(t, angle, still)``): a period opens when ``still`` turns true and
    closes when it turns false; the last ``trim_s`` seconds before the close
    are dropped (the stationarity verdict lags the start of a motion by up to
    its window), and periods shorter than ``min_duration_s`` are ignored.
    The open period counts in the estimate (without its last ``trim_s``).
    Angles within one period must be continuous (e.g. a heading relative to
    the period's first orientation). The combination assumes one constant
    rate: bias instability makes far-apart periods disagree by more than
    their sigmas.

    ``bias_prior_deg_per_h``: the 1σ spread of the gyro's bias about this
    axis known beforehand (datasheet turn-on bias). It enters as one more
    observation "rate 0 ± prior", which shrinks a fit that is noisier than the
    bias itself towards zero: with a navigation-grade gyro a 20 s fit is ten
    times noisier than the bias it would remove, and correcting by it would
    make toe worse. None: no prior.

    Cost: closed periods are fitted once (``fit_drift_period``); the open one
    is a running line with running sums (``_OpenPeriod``, O(1) per sample)
    that give ``fit_drift_period``'s slope, σ and ARW estimate. Only an ARW
    estimated from the samples (``arw_deg_per_rt_h=None``) reads the open
    period's kept samples again, for three dot products at the lag n/8
    (which moves with n) when an estimate is asked for after new samples;
    the period keeps at most ``2 × _ARW_KEEP`` samples (every one up to
    there, an evenly thinned sub-series beyond), so neither memory nor the
    cost of an estimate grows with the time the wheel stands still. Answers
    are cached until the next change.
    """

    def __init__(
        self,
        arw_deg_per_rt_h: float | None = None,
        min_duration_s: float = 3.0,
        trim_s: float = 1.5,
        bias_prior_deg_per_h: float | None = None,
    ) -> None:
        if arw_deg_per_rt_h is not None and not (math.isfinite(arw_deg_per_rt_h) and arw_deg_per_rt_h >= 0):
            raise EstimatorError(f"arw_deg_per_rt_h must be ≥ 0 or None, got {arw_deg_per_rt_h!r}")
        if bias_prior_deg_per_h is not None and not (
            math.isfinite(bias_prior_deg_per_h) and bias_prior_deg_per_h >= 0
        ):
            raise EstimatorError(f"bias_prior_deg_per_h must be ≥ 0 or None, got {bias_prior_deg_per_h!r}")
        self.bias_prior_deg_per_h = bias_prior_deg_per_h
        if not (math.isfinite(min_duration_s) and min_duration_s > 0):
            raise EstimatorError(f"min_duration_s must be positive, got {min_duration_s!r}")
        if not (math.isfinite(trim_s) and trim_s >= 0):
            raise EstimatorError(f"trim_s must be ≥ 0, got {trim_s!r}")
        self.arw_deg_per_rt_h = arw_deg_per_rt_h
        self.min_duration_s = float(min_duration_s)
        self.trim_s = float(trim_s)
        self.periods: list[DriftPeriod] = []
        self._period = _OpenPeriod()
        self._pending: deque[tuple[float, float]] = deque()
        self._open = False
        self._version = 0  # +1 whenever the open period or the period list changes
        self._cache: dict[str, tuple[tuple[int, int], Any]] = {}

    def add_period(self, t_s: ArrayLike, angle_deg: ArrayLike) -> DriftPeriod | None:
        """Fit one still period; kept (and returned) if it lasts at least ``min_duration_s``."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        if len(t) < 3 or float(t[-1] - t[0]) < self.min_duration_s:
            return None
        p = fit_drift_period(t, angle_deg, self.arw_deg_per_rt_h)
        self.periods.append(p)
        self._version += 1
        return p

    def push(self, t_s: float, angle_deg: float, still: bool) -> None:
        """Stream one sample with the stationarity verdict."""
        if not (math.isfinite(t_s) and math.isfinite(angle_deg)):
            raise EstimatorError("drift sample is not finite")
        if still:
            self._open = True
            pending = self._pending
            pending.append((float(t_s), float(angle_deg)))
            limit = t_s - self.trim_s
            while pending and pending[0][0] < limit:
                tp, hp = pending.popleft()
                self._period.add(tp, hp)
                self._version += 1
        elif self._open:
            self.close()

    def close(self) -> None:
        """End the open period (dropping its last ``trim_s``) and keep it if long enough."""
        period = self._period
        if len(period):
            if period.exact:  # every sample kept: the batch fit, as for a period given whole
                self.add_period(*period.samples())
            else:  # the same figures from the running sums and the kept sub-series
                p = self._open_period()
                if p is not None:
                    self.periods.append(p)
            self._version += 1
        self._period = _OpenPeriod()
        self._pending.clear()
        self._open = False

    def _cached(self, key: str, compute: Callable[[], _T]) -> _T:
        """``compute()``, reused until the open period or the period list changes."""
        stamp = (self._version, len(self.periods))
        hit = self._cache.get(key)
        if hit is not None and hit[0] == stamp:
            return hit[1]  # type: ignore[no-any-return]
        value = compute()
        self._cache[key] = (stamp, value)
        return value

    def _open_period(self) -> DriftPeriod | None:
        period = self._period
        line = period.line
        if line.n < 3 or line.t_last - line.t0 < self.min_duration_s:
            return None
        arw = self.arw_deg_per_rt_h
        return self._cached("open", lambda: _period_from_line(line, period.arw_q() if arw is None else arw / 60.0))

    def _all_periods(self) -> list[DriftPeriod]:
        periods = list(self.periods)
        p = self._open_period()
        if p is not None:
            periods.append(p)
        return periods

    def estimate(self, use_prior: bool = True) -> tuple[float, float]:
        """(rate °/s, 1σ °/s) from all periods (and the bias prior, if set and ``use_prior``).

        (0, NaN) when there is nothing to go on (unknown); (0, prior) with only the prior.
        """
        return self._cached("estimate+prior" if use_prior else "estimate", lambda: self._estimate(use_prior))

    def _estimate(self, use_prior: bool) -> tuple[float, float]:
        periods = self._all_periods()
        rates = [p.rate_deg_per_s for p in periods]
        sig = [p.sigma_deg_per_s for p in periods]
        if use_prior and self.bias_prior_deg_per_h is not None:
            rates.append(0.0)
            sig.append(self.bias_prior_deg_per_h / 3600.0)
        if not rates:
            return 0.0, math.nan
        if any(s == 0.0 for s in sig):  # a noiseless observation (or a zero prior) is exact
            exact = [r for r, s in zip(rates, sig) if s == 0.0]
            return math.fsum(exact) / len(exact), 0.0
        w = [1.0 / (s * s) for s in sig]
        total = math.fsum(w)
        return math.fsum(wi * r for wi, r in zip(w, rates)) / total, 1.0 / math.sqrt(total)

    @property
    def rate_deg_per_s(self) -> float:
        return self.estimate()[0]

    @property
    def sigma_deg_per_s(self) -> float:
        return self.estimate()[1]

    @property
    def arw_estimate_deg_per_rt_h(self) -> float:
        """The ARW used: the given one, else the duration-weighted estimate over the periods (0 if none)."""
        if self.arw_deg_per_rt_h is not None:
            return self.arw_deg_per_rt_h

        def weighted() -> float:
            periods = self._all_periods()
            if not periods:
                return 0.0
            d = [p.duration_s for p in periods]
            return math.sqrt(math.fsum(di * p.arw_deg_per_rt_h**2 for di, p in zip(d, periods)) / math.fsum(d))

        return self._cached("arw", weighted)

    def correction_deg(self, t_s: float, t_ref_s: float) -> float:
        """The drift accumulated from ``t_ref_s`` to ``t_s``: subtract it from the angle."""
        return self.rate_deg_per_s * (t_s - t_ref_s)


# ---------------------------------------------------------------------------
# runout


class RunoutCompensator:
    """Two-point runout: readings at wheel positions 0 and 1 (180° of wheel rotation apart).

    A clamp's wobble adds ``r·cos(α + φ)`` to the heading and ``r·sin(α + φ)``
    to the camber at wheel angle α, which changes sign over 180°: the mean of
    the two readings is the true value, the half-difference ``(v0 − v1)/2`` is
    the runout at position 0 (its negative at position 1). ``compensate``
    removes it from a reading taken at either position.
    """

    def __init__(self) -> None:
        self._readings: dict[int, WheelReading] = {}

    @staticmethod
    def _position(position: int) -> int:
        if position not in (0, 1) or isinstance(position, bool):
            raise EstimatorError(f"runout position must be 0 or 1 (180° apart), got {position!r}")
        return int(position)

    def add(self, position: int, reading: WheelReading) -> None:
        """Store the (uncompensated) reading at wheel position 0 or 1."""
        p = self._position(position)
        if not reading.valid:
            raise EstimatorError(f"the runout reading at position {p} is not valid")
        self._readings[p] = reading

    def clear(self) -> None:
        self._readings.clear()

    @property
    def ready(self) -> bool:
        return len(self._readings) == 2

    def _need(self) -> tuple[WheelReading, WheelReading]:
        if not self.ready:
            missing = [p for p in (0, 1) if p not in self._readings]
            raise EstimatorError(f"runout needs readings at positions 0 and 1; missing {missing}")
        return self._readings[0], self._readings[1]

    @property
    def runout_heading_deg(self) -> float:
        r0, r1 = self._need()
        return (r0.heading_deg - r1.heading_deg) / 2.0

    @property
    def runout_camber_deg(self) -> float:
        r0, r1 = self._need()
        return (r0.camber_deg - r1.camber_deg) / 2.0

    @property
    def true_reading(self) -> WheelReading:
        """The mean of the two readings: the runout-free heading and camber."""
        r0, r1 = self._need()
        return WheelReading(
            (r0.heading_deg + r1.heading_deg) / 2.0,
            (r0.camber_deg + r1.camber_deg) / 2.0,
            0.5 * math.hypot(r0.heading_sigma_deg, r1.heading_sigma_deg),
            0.5 * math.hypot(r0.camber_sigma_deg, r1.camber_sigma_deg),
        )

    def compensate(self, reading: WheelReading, position: int) -> WheelReading:
        """``reading`` (taken at wheel position 0 or 1) with the runout removed.

        The sigma adds the runout's own: (σ0² + σ1²)/4.
        """
        p = self._position(position)
        r0, r1 = self._need()
        sign = 1.0 if p == 0 else -1.0
        s_h = 0.5 * math.hypot(r0.heading_sigma_deg, r1.heading_sigma_deg)
        s_c = 0.5 * math.hypot(r0.camber_sigma_deg, r1.camber_sigma_deg)
        return WheelReading(
            reading.heading_deg - sign * self.runout_heading_deg,
            reading.camber_deg - sign * self.runout_camber_deg,
            math.hypot(reading.heading_sigma_deg, s_h),
            math.hypot(reading.camber_sigma_deg, s_c),
            valid=reading.valid,
        )


# ---------------------------------------------------------------------------
# the wheel


class WheelEstimator:
    """One wheel sensor's samples → ``WheelReading`` (heading, camber, 1σ, validity).

    Procedure: stream samples with ``push`` (or still blocks with
    ``push_block``); ``set_reference()`` while the sensor is still in the
    zeroing fixture; after mounting, ``reading()``; for runout,
    ``capture_runout(0)``, roll the wheel 180°, ``capture_runout(1)`` — from
    then on readings at either position are compensated.

    Heading: ``calibration.heading_deg`` of the window's mean orientation
    against the reference, minus ``drift × (t − t_ref)`` when
    ``drift_correction`` (the drift rate comes from every still period seen:
    in the fixture and on the wheel). Camber: ``calibration.camber_deg`` with
    the vertical from the gyro (``camber_source="gyro"``: ``R_nowᵀ·up_G0``,
    ``up_G0`` the fixture's normal ``R_ref·k`` unless given) or from the mean
    accelerometer vector (``"accel"``: no drift, but its bias tilts it).

    Sigmas (1σ, degrees): heading = √(sem_ref² + sem_now² + (σ_rate·Δt)² +
    q²·Δt) with the errors of the two window means about k (standard error
    plus the quantisation bias for samples of ``resolution_deg`` steps,
    ``WindowEstimate.mean_error_about_deg``; default the bus LSB), the drift
    rate's uncertainty when correcting (else the bias prior's σ·Δt, if given:
    the drift left in) and the angle random walk q (°/√s, given or estimated)
    accumulated since the reference.
    Camber (gyro) = √(sem_ref² + sem_now² + q²·Δt) about the housing x-axis;
    camber (accel) = accelerometer standard error over 1 g, plus
    ``calibration_sigma_deg`` (k's error tilts the accelerometer's vertical in
    S one for one; with the gyro vertical it cancels to first order). NaN when
    unknown (no drift period yet while correcting).

    Valid: reference set, window full, sensor still.
    """

    def __init__(
        self,
        wheel: str,
        frame: SensorFrame,
        *,
        window_samples: int = 200,
        settle_s: float = 1.5,
        spread_limit_deg: float = 0.03,
        trend_limit_deg: float = 0.05,
        check_interval_s: float = 0.1,
        drift_correction: bool = True,
        arw_deg_per_rt_h: float | None = None,
        bias_prior_deg_per_h: float | None = None,
        min_drift_period_s: float = 3.0,
        camber_source: Literal["gyro", "accel"] = "gyro",
        calibration_sigma_deg: float = 0.0,
        resolution_deg: float = EULER_BUS_LSB_DEG,
    ) -> None:
        try:
            self.side = wheel_side(wheel)
        except ValueError as exc:
            raise EstimatorError(str(exc)) from None
        if not isinstance(frame, SensorFrame):
            raise EstimatorError(f"frame must be a calibration.SensorFrame, got {type(frame).__name__}")
        if camber_source not in ("gyro", "accel"):
            raise EstimatorError(f"camber_source must be 'gyro' or 'accel', got {camber_source!r}")
        if not (math.isfinite(calibration_sigma_deg) and calibration_sigma_deg >= 0):
            raise EstimatorError(f"calibration_sigma_deg must be ≥ 0, got {calibration_sigma_deg!r}")
        if not (math.isfinite(resolution_deg) and resolution_deg >= 0):
            raise EstimatorError(f"resolution_deg must be ≥ 0, got {resolution_deg!r}")
        self.resolution_deg = float(resolution_deg)
        self.wheel = wheel
        self.frame = frame
        self.window = AveragingWindow(window_samples)
        self.detector = StationarityDetector(settle_s, spread_limit_deg, trend_limit_deg,
                                             check_interval_s=check_interval_s)
        self.drift = DriftEstimator(
            arw_deg_per_rt_h, min_duration_s=min_drift_period_s, trim_s=settle_s, bias_prior_deg_per_h=bias_prior_deg_per_h
        )
        self.runout = RunoutCompensator()
        self.drift_correction = bool(drift_correction)
        self.camber_source = camber_source
        self.calibration_sigma_deg = float(calibration_sigma_deg)
        self._anchor: Rot9 | None = None  # orientation at the start of the open still period
        self._begun: tuple[float, Rot9] | None = None  # the sample between push_begin and push_end
        self._plane: _HeadingPlane | None = None  # headings against the anchor, with ...
        self._plane_up: Array | None = None  # ... the up_G0 it was made with (None: the anchor's vertical)
        self.R_ref: Array | None = None
        self.t_ref_s: float | None = None
        self.up_G0: Array | None = None
        self._ref_window: WindowEstimate | None = None
        # derived from the reference, made when first needed: (R_ref, up_G0, frame, resolution) they were made
        # from, the heading plane, the reference window's mean errors about k and i
        self._ref_derived: tuple[Array, Array, SensorFrame, float, _HeadingPlane, float, float] | None = None

    # -- samples -----------------------------------------------------------

    def _vertical_for(self, R_anchor: Array) -> Array:
        return self.up_G0 if self.up_G0 is not None else R_anchor @ self.frame.k

    def _vertical3(self, R_anchor: Rot9) -> Vec3:
        """``_vertical_for`` in plain floats."""
        v = self.up_G0 if self.up_G0 is not None else None
        if v is not None:
            return (float(v[0]), float(v[1]), float(v[2]))
        k = self.frame.k
        return _mul(R_anchor, (float(k[0]), float(k[1]), float(k[2])))

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Stream one sample (plain floats: eq. (1) and the heading by the scalar twins)."""
        due = self.push_begin(t_s, euler_deg, accel_g)
        if due is not None:
            StationarityDetector.check_all([due])
        self.push_end()

    def push_begin(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[StationarityDetector, float] | None:
        """First half of ``push``, for a caller streaming several wheels at once.

        The sample goes into the window and the stationarity buffer; returns
        the ``(detector, time)`` whose check falls due now, else None. Hand
        every wheel's to ``StationarityDetector.check_all`` (one vectorised
        pass for all), then call each wheel's ``push_end()``.
        """
        t, e, a = _one_sample(t_s, euler_deg, accel_g)
        R = _euler_rows(*e)
        self.window._push_one(t, R, a)
        due = self.detector._append(t, R, a)
        self._begun = (t, R)
        return (self.detector, t) if due else None

    def push_end(self) -> None:
        """Second half of ``push`` (after the check): the drift estimator takes the sample with the verdict."""
        if self._begun is None:
            raise EstimatorError("push_end() without push_begin()")
        (t, R), self._begun = self._begun, None
        if self.detector.stationary:
            if self._anchor is None:
                self._anchor = R
                self._plane = None
            if self._plane is None or self._plane_up is not self.up_G0:
                self._plane = _HeadingPlane(self.frame, self._anchor, self._vertical3(self._anchor))
                self._plane_up = self.up_G0
            self.drift.push(t, self._plane.heading_deg(R), True)
        else:
            self._anchor = None
            self.drift.push(t, 0.0, False)

    def push_block(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> WindowEstimate:
        """A block the caller asserts is one still period (a capture, a dwell): vectorised.

        The window takes its last samples, the drift estimator the whole block
        as one period (if long enough), and the stationarity verdict is judged
        on its last ``settle_s``. Raises EstimatorError if that part is not
        still (nothing is kept then). Returns the statistics of the block's
        last ``settle_s``.
        """
        t, e, a = _samples(t_s, euler_deg, accel_g)
        Rs = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])
        tail = t >= t[-1] - self.detector.window_s
        w = _window_from_matrices(t[tail], Rs[tail], a[tail])
        if w.spread_deg > self.detector.spread_limit_deg or w.trend_deg > self.detector.trend_limit_deg:
            raise EstimatorError(
                f"block is not still: spread {w.spread_deg:.4f}° and trend {w.trend_deg:.4f}° over its last "
                f"{self.detector.window_s:g} s (limits {self.detector.spread_limit_deg:g}°, "
                f"{self.detector.trend_limit_deg:g}°)"
            )
        self.drift.close()
        self._anchor = None
        self._plane = None
        self.window._push_matrices(t, Rs, a)
        self.detector._buf.extend(t, Rs, a)
        self.detector._set(w.duration_s >= 0.9 * self.detector.window_s, float(t[-1]))
        self.detector.last = w
        if len(t) >= 3 and float(t[-1] - t[0]) >= self.drift.min_duration_s:
            h = heading_deg(self.frame, Rs[0], Rs, self._vertical_for(Rs[0]))
            self.drift.add_period(t, np.atleast_1d(h))
        return w

    @property
    def stationary(self) -> bool:
        return self.detector.stationary

    # -- procedure ---------------------------------------------------------

    def set_reference(self, up_G0: ArrayLike | None = None) -> None:
        """Take the current window as the reference pose (sensor still in the zeroing fixture)."""
        if not self.window.full:
            raise EstimatorError(
                f"{self.wheel}: the averaging window holds {len(self.window)} of {self.window.length} samples"
            )
        if not self.stationary:
            raise EstimatorError(f"{self.wheel}: the sensor is not still; the reference needs a settled sensor")
        w = self.window.estimate()
        self.R_ref = w.R_mean
        self.t_ref_s = w.t_mean_s
        if up_G0 is None:
            self.up_G0 = w.R_mean @ self.frame.k
        else:
            u = np.asarray(up_G0, dtype=float)
            if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
                raise EstimatorError(f"up_G0 must be a finite non-zero 3-vector, got {up_G0!r}")
            self.up_G0 = u / np.linalg.norm(u)
        self._ref_window = w
        self.runout.clear()

    def _reference_derived(self) -> tuple[_HeadingPlane, float, float]:
        """The heading plane of the reference and its window's mean errors about k and i (made once)."""
        assert self.R_ref is not None and self.up_G0 is not None and self._ref_window is not None
        d = self._ref_derived
        if d is None or d[0] is not self.R_ref or d[1] is not self.up_G0 or d[2] is not self.frame \
                or d[3] != self.resolution_deg:
            ref, res = self._ref_window, self.resolution_deg
            up = self.up_G0
            plane = _HeadingPlane(self.frame, _rows(self.R_ref), (float(up[0]), float(up[1]), float(up[2])))
            d = (self.R_ref, self.up_G0, self.frame, res, plane,
                 ref.mean_error_about_deg(self.frame.k, res), ref.mean_error_about_deg(self.frame.i, res))
            self._ref_derived = d
        return d[4], d[5], d[6]

    def _raw_reading(self, drift_correction: bool | None = None, use_prior: bool = True) -> WheelReading:
        correct = self.drift_correction if drift_correction is None else bool(drift_correction)
        if self.R_ref is None or self.t_ref_s is None or self._ref_window is None or self.up_G0 is None:
            return WheelReading.missing()
        w = self.window.estimate()
        dt = w.t_mean_s - self.t_ref_s
        plane, ref_err_k, ref_err_i = self._reference_derived()
        h = plane.heading_deg(_rows(w.R_mean))  # calibration.heading_deg(frame, R_ref, R_mean, up_G0)
        rate, rate_sigma = self.drift.estimate(use_prior)
        q = self.drift.arw_estimate_deg_per_rt_h / 60.0
        k_now, i_now = self.frame.k, self.frame.i
        res = self.resolution_deg
        var_h = ref_err_k**2 + w.mean_error_about_deg(k_now, res) ** 2 + q * q * abs(dt)
        if correct:
            h -= rate * dt
            var_h += (rate_sigma * dt) ** 2  # NaN while nothing is known about the drift
        elif self.drift.bias_prior_deg_per_h is not None:
            var_h += (self.drift.bias_prior_deg_per_h / 3600.0 * dt) ** 2  # the drift left in
        if self.camber_source == "gyro":
            up = self.up_G0.tolist()  # the vertical in G now: R_meanᵀ·up_G0
            R = w.R_mean.tolist()
            up_now = (R[0][0] * up[0] + R[1][0] * up[1] + R[2][0] * up[2],
                      R[0][1] * up[0] + R[1][1] * up[1] + R[2][1] * up[2],
                      R[0][2] * up[0] + R[1][2] * up[1] + R[2][2] * up[2])
            c = _camber_of(self.frame, up_now, self.side)  # calibration.camber_deg(frame, R_meanᵀ·up_G0, side)
            var_c = ref_err_i**2 + w.mean_error_about_deg(i_now, res) ** 2 + q * q * abs(dt)
        else:
            c = float(camber_deg(self.frame, w.accel_mean_g, self.side))  # type: ignore[arg-type]
            g = float(np.linalg.norm(w.accel_mean_g))
            sem_lat = float(np.linalg.norm(w.accel_sem_g * np.abs(self.frame.j)))
            var_c = math.degrees(sem_lat / g) ** 2 + self.calibration_sigma_deg**2
        valid = self.window.full and self.stationary
        h = _wrap(h)
        return WheelReading(h, c, math.sqrt(var_h), math.sqrt(var_c), valid=bool(valid))

    def reading(
        self, position: int = 0, *, drift_correction: bool | None = None, use_prior: bool = True
    ) -> WheelReading:
        """The wheel's reading now, runout-compensated at ``position`` once runout was captured.

        ``drift_correction`` / ``use_prior`` override the estimator's settings
        for this reading (so one estimator can show what the correction buys).
        """
        r = self._raw_reading(drift_correction, use_prior)
        if self.runout.ready and r.valid:
            return self.runout.compensate(r, position)
        return r

    def capture_runout(self, position: int) -> WheelReading:
        """Store the current (uncompensated) reading at wheel position 0 or 1; returns it."""
        r = self._raw_reading()
        if not r.valid:
            raise EstimatorError(f"{self.wheel}: no valid reading to capture for runout (not still or no reference)")
        self.runout.add(position, r)
        return r
