"""The averaging window: the last N samples → mean orientation, mean acceleration, spread, standard error.

A window's statistics (``WindowEstimate``) come from its samples stored as
rows (t, eq. (1) matrix row-major, acceleration): ``estimate_blocks`` computes
them for k windows of equal length in one vectorised pass, which is what
``WheelBank`` uses for four wheels answering the same SYNC. Deviations of
samples from a mean orientation are rotation vectors in the gyro body frame
G, in degrees. Pure math, no CAN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.geometry import euler_to_matrix
from toecan.geometry_twins import Rot9, Vec3, deviations_of_blocks, euler_of, euler_rows, mean_rotations_of

from .samples import EstimatorError, check_samples, one_sample

__all__ = [
    "ROW",
    "WindowEstimate",
    "window_estimate",
    "window_from_matrices",
    "window_from_rows",
    "estimate_blocks",
    "SampleBuffer",
    "AveragingWindow",
]

Array = NDArray[np.float64]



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
        return np.sqrt(np.maximum(np.diag(self.cov_deg2), 0.0))  # rounding can leave −1e-20 for constant samples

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

    def mean_error_about_deg(self, axis_G: ArrayLike, resolution_deg: float = 0.0,
                             noise_deg: float | None = None) -> float:
        """1σ error of the mean about an axis: the standard error plus the quantisation bias.

        Samples quantised to a step Δ average to the truth only when their noise
        σ dithers the steps; the mean's bias is a periodic function of where the
        truth falls between steps, with harmonics of amplitude
        ``Δ/(πm)·exp(−2π²m²σ²/Δ²)``; their RMS over that position is used
        (Δ/√12 at σ = 0). Negligible for σ ≳ Δ (0.01° noise on the 0.0055°
        bus LSB: e^−65), but ≈0.0012° for a 0.001° sensor, which averaging
        cannot remove. The sample σ itself includes the quantisation noise.
        ``noise_deg``: the sensor's own noise per sample where known (datasheet),
        used instead of the window's spread: the spread is small where the truth
        sits on a step and large where it sits between two, the opposite of the
        bias, so a per-window figure is right on average but covers badly.
        """
        sem = self.sem_about_deg(axis_G)
        if resolution_deg <= 0.0:
            return sem
        sigma = self.std_about_deg(axis_G) if noise_deg is None else noise_deg
        r = (sigma / resolution_deg) ** 2
        total = 0.0
        for m in range(1, 40):  # harmonics m = 1..39; once a term underflows to 0 so do the rest
            term = math.exp(-4.0 * math.pi**2 * m * m * r)
            if term == 0.0:
                break
            total += term / (2.0 * math.pi**2 * m * m)
        return math.sqrt(sem**2 + total * resolution_deg**2)


#: a sample as a row: t, eq. (1) matrix row-major (9), acceleration (3)
ROW = 13


def window_from_matrices(t: Array, Rs: Array, a: Array) -> WindowEstimate:
    """The window statistics of checked samples with their eq. (1) matrices (n, 3, 3) already made."""
    rows = np.empty((len(t), ROW))
    rows[:, 0] = t
    rows[:, 1:10] = np.reshape(Rs, (-1, 9))
    rows[:, 10:13] = a
    return window_from_rows(rows)


def window_from_rows(rows: Array) -> WindowEstimate:
    """The window statistics of samples given as rows (``ROW`` columns)."""
    return estimate_blocks(rows[None])[0]


def estimate_blocks(blocks: Array) -> list[WindowEstimate]:
    """The statistics of k windows of n samples each, given as rows: ``blocks`` (k, n, ``ROW``).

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
    R_means = mean_rotations_of(R9.mean(axis=1).reshape(k, 3, 3))  # chordal means (geometry.mean_rotation)
    Z = np.empty((k, n, 8))
    Z[:, :, 0:3] = deviations_of_blocks(R_means, R9)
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
            euler_mean_deg=euler_of(R_means[b]),
            accel_mean_g=np.array([a0[j] + sa[j] / n for j in range(3)]),
            accel_std_g=np.array(a_std),
            spread_deg=spread,
            trend_deg=trend,
            cov_deg2=cov,
        ))
    return out


def window_estimate(t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> WindowEstimate:
    """Statistics of a block of samples (vectorised; what ``AveragingWindow.estimate`` computes)."""
    t, e, a = check_samples(t_s, euler_deg, accel_g)
    return window_from_matrices(t, euler_to_matrix(e[:, 0], e[:, 1], e[:, 2]), a)


class SampleBuffer:
    """The most recent samples, bounded by count and/or age (seconds), as rows of one array.

    A row is (t, eq. (1) matrix row-major, acceleration): a streamed sample
    writes one row, and statistics read one contiguous block. Dropped rows
    are skipped by an index and compacted away when the array is full.
    """

    _COLS = ROW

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
        self._buf = SampleBuffer(max_samples=length)
        self._cached: WindowEstimate | None = None

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def full(self) -> bool:
        return len(self._buf) == self.length

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Add one sample."""
        t, e, a = one_sample(t_s, euler_deg, accel_g)
        self.push_rows(t, euler_rows(*e), a)

    def push_many(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Add samples in time order (only the last ``length`` are kept)."""
        t, e, a = check_samples(t_s, euler_deg, accel_g)
        self.push_matrices(t[-self.length :], euler_to_matrix(*e[-self.length :].T), a[-self.length :])

    def push_matrices(self, t: Array, Rs: Array, a: Array) -> None:
        """Add checked samples in time order with their eq. (1) matrices (n, 3, 3) already made."""
        self._buf.extend(t[-self.length :], Rs[-self.length :], a[-self.length :])
        self._cached = None

    def push_rows(self, t: float, R: Rot9, a: Vec3) -> None:
        """Add one checked sample with its eq. (1) matrix as ``euler_rows`` (the streaming path)."""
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
            self._cached = window_from_rows(self._buf.rows())
        return self._cached

    @property
    def stale(self) -> bool:
        """``estimate()`` would compute: samples came since the last answer."""
        return self._cached is None and len(self._buf) > 0

    def rows(self) -> Array:
        """The samples as rows (``ROW`` columns; a view, valid until the next sample)."""
        return self._buf.rows()

    def set_estimate(self, estimate: WindowEstimate) -> None:
        """Keep ``estimate`` (the statistics of ``rows()``, computed in a batch over several windows by
        ``estimate_blocks``) as ``estimate()``'s answer until the next sample."""
        if estimate.n != len(self._buf):
            raise EstimatorError(f"the estimate is of {estimate.n} samples, the window holds {len(self._buf)}")
        self._cached = estimate
