"""Is the sensor still? Spread and trend of the orientation over a time window.

Pure math, no CAN.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from toecan.geometry import euler_to_matrix
from toecan.geometry_twins import Rot9, Vec3, euler_rows

from .samples import EstimatorError, check_samples, one_sample
from .window import Array, SampleBuffer, WindowEstimate, window_from_rows

__all__ = ["StationarityDetector"]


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
        self._buf = SampleBuffer(max_age_s=self.window_s)
        self._last_check: float | None = None
        self.stationary = False
        #: whether the current verdict judged a window (False: the last check found too few samples or too
        #: short a span to judge, e.g. after a stall of the samples: "not still" then means stillness unknown,
        #: not motion, however many samples have come since; the next check judges them)
        self.judged = False
        #: time (s) of the check that first found the sensor still in the current still period
        self.since_s: float | None = None
        #: the window statistics of the last check (None before the first)
        self.last: WindowEstimate | None = None

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> bool:
        """Add one sample; returns the current verdict."""
        t, e, a = one_sample(t_s, euler_deg, accel_g)
        if self.push_rows(t, euler_rows(*e), a):
            self.check(t)
        return self.stationary

    def push_many(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> bool:
        """Add samples and judge the window at their end (one check, not one per sample)."""
        t, e, a = check_samples(t_s, euler_deg, accel_g)
        self._buf.extend(t, euler_to_matrix(*e.T), a)
        self.check(float(t[-1]))
        return self.stationary

    def push_rows(self, t: float, R: Rot9, a: Vec3) -> bool:
        """Add one checked sample with its eq. (1) matrix as ``euler_rows``, without judging: True when
        a check falls due at its time (``push`` then checks; ``WheelBank`` checks four wheels at once)."""
        self._buf.append(t, R, a)
        return self._last_check is None or t - self._last_check >= self.check_interval_s - 1e-9

    def push_judged(self, t: Array, Rs: Array, a: Array, w: WindowEstimate) -> None:
        """Add checked samples (matrices made) that the caller judged still, ``w`` the statistics of
        their last ``window_s``: the verdict is still once they span the window (a capture, a dwell)."""
        self._buf.extend(t, Rs, a)
        self.judged = w.duration_s >= 0.9 * self.window_s
        self._set(self.judged, float(t[-1]))
        self.last = w

    @property
    def judgeable(self) -> bool:
        """The buffered samples span enough of ``window_s`` (and are enough) to judge; a check otherwise
        says "not still" without computing the window."""
        return self._buf.span_s >= 0.9 * self.window_s and len(self._buf) >= 3

    @property
    def sample_count(self) -> int:
        """How many samples the window holds now (``rows()``' length)."""
        return len(self._buf)

    def rows(self) -> Array:
        """The buffered samples as rows (``window.ROW`` columns; a view, valid until the next sample)."""
        return self._buf.rows()

    def check(self, now: float, stats: WindowEstimate | None = None) -> None:
        """Judge the window at time ``now``. ``stats``: the statistics of ``rows()`` when the caller computed
        them already (``WheelBank``, one vectorised pass for the wheels of a SYNC); else computed here."""
        self._last_check = now
        self.judged = self.judgeable
        if not self.judged:
            self._set(False, now)
            return
        if stats is None:
            stats = window_from_rows(self._buf.rows())
        elif stats.n != len(self._buf):
            raise EstimatorError(f"the statistics are of {stats.n} samples, the detector holds {len(self._buf)}")
        self._judge(stats, now)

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
        self.judged = False
        self.last = None

