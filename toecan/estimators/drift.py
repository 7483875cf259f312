"""Gyro drift: the slope (°/s) of an angle while the sensor is still, with its uncertainty.

A still period is fitted once when it closes (``fit_drift_period``); the open
one is a running line with running sums (``_OpenPeriod``, O(1) per sample)
that give the same slope, σ and ARW estimate. ``DriftEstimator`` combines
the periods by inverse-variance weights. Pure math, no CAN.
"""

from __future__ import annotations

import heapq
import math
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .samples import EstimatorError

__all__ = ["DriftPeriod", "fit_drift_period", "DriftEstimator"]

Array = NDArray[np.float64]
_T = TypeVar("_T")

#: Variance factor of a least-squares slope over a random walk: Var(b̂) = (6/5)·q²/T
#: for a Wiener process of strength q (°/√s) observed over T seconds.
_RW_SLOPE_FACTOR = 6.0 / 5.0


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
            return hit[1]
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
