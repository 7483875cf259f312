"""Full-resolution windows: the node's own mean of its last N samples, finer than the PDO's counts.

The Euler PDO carries INTEGER16 counts (180/32768 ≈ 0.0055° per bit) and the
accelerometer PDO 16/32768 g. A sensor whose noise is below one count (a
navigation-grade gyro: 0.001°) leaves the mean of its PDO samples biased by
up to half a count, which no averaging removes. The node averages its samples
before they are rounded and offers the mean at 1e-5° / 1e-6 g (object 0x2220,
read by SDO after a LATCH). ``FullResWindow`` is that mean; ``refine`` puts it
in place of the mean of a ``WindowEstimate`` made from the PDO samples of the
same window, keeping that window's spread and trend (what the stationarity
check and the standard errors need). Pure math, no CAN.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.geometry import euler_to_matrix
from toecan.protocol import FULLRES_DEG_PER_LSB, FULLRES_G_PER_LSB

from .samples import EstimatorError
from .window import WindowEstimate

__all__ = ["FullResWindow", "refine", "full_res_window"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FullResWindow:
    """The node's mean of its last ``n`` samples: Euler set (deg, eq. 1, as the Euler PDO) and
    acceleration (g, in G, as the accelerometer PDO), each rounded to its own step (the 0x2220 LSBs)."""

    euler_mean_deg: Array
    accel_mean_g: Array
    n: int
    euler_lsb_deg: float = FULLRES_DEG_PER_LSB
    accel_lsb_g: float = FULLRES_G_PER_LSB
    t_mean_s: float | None = None  # the window's mean time on the master's clock (None: the PDO window's)
    #: the mean of the master's PDO accelerometer samples of the same window (g; None: not known, the
    #: reading's own PDO window stands in): what the node's mean corrects, the PDO's rounding
    pdo_accel_mean_g: Array | None = None

    def __post_init__(self) -> None:
        e = np.asarray(self.euler_mean_deg, dtype=float).reshape(-1)
        a = np.asarray(self.accel_mean_g, dtype=float).reshape(-1)
        if e.shape != (3,) or a.shape != (3,) or not (np.isfinite(e).all() and np.isfinite(a).all()):
            raise EstimatorError("a full-resolution window needs finite 3-vectors (Euler set, acceleration)")
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise EstimatorError(f"a full-resolution window averages ≥ 1 sample, got n={self.n!r}")
        for name in ("euler_lsb_deg", "accel_lsb_g"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise EstimatorError(f"{name} must be ≥ 0, got {v!r}")
        object.__setattr__(self, "euler_mean_deg", e)
        object.__setattr__(self, "accel_mean_g", a)
        if self.pdo_accel_mean_g is not None:
            p = np.asarray(self.pdo_accel_mean_g, dtype=float).reshape(-1)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise EstimatorError("a full-resolution window's PDO accelerometer mean must be a finite 3-vector")
            object.__setattr__(self, "pdo_accel_mean_g", p)


def full_res_window(euler_deg: ArrayLike, accel_g: ArrayLike, euler_lsb_deg: float = FULLRES_DEG_PER_LSB,
                    accel_lsb_g: float = FULLRES_G_PER_LSB) -> FullResWindow:
    """What a node computes for 0x2220 from its unrounded samples (n, 3): the chordal mean orientation's
    Euler set (the same mean the master's window takes) and the mean acceleration, rounded to the LSBs."""
    from .window import window_estimate

    e = np.asarray(euler_deg, dtype=float).reshape(-1, 3)
    a = np.asarray(accel_g, dtype=float).reshape(-1, 3)
    w = window_estimate(np.arange(len(e), dtype=float), e, a)

    def rnd(x: Array, lsb: float) -> Array:
        return np.rint(x / lsb) * lsb if lsb > 0 else x

    return FullResWindow(rnd(w.euler_mean_deg, euler_lsb_deg), rnd(w.accel_mean_g, accel_lsb_g), len(e),
                         euler_lsb_deg, accel_lsb_g)


def refine(window: WindowEstimate, fine: FullResWindow) -> WindowEstimate:
    """``window`` (statistics of the PDO samples) with its mean orientation and acceleration replaced by
    the node's full-resolution means of the same samples; spread, trend, covariance and time kept."""
    e = fine.euler_mean_deg
    R = euler_to_matrix(float(e[0]), float(e[1]), float(e[2]))
    t = window.t_mean_s if fine.t_mean_s is None else float(fine.t_mean_s)
    return dataclasses.replace(window, R_mean=np.asarray(R, dtype=float), euler_mean_deg=e.copy(),
                               accel_mean_g=fine.accel_mean_g.copy(), t_mean_s=t)
