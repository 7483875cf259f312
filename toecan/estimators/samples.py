"""Samples in: the checks every estimator applies, and the error they raise.

A sample is ``(t_s, euler_deg, accel_g)``: time in seconds, the Euler set
(yaw, pitch, roll, degrees, G relative to G0, eq. 1) and the acceleration in
G (g). ``check_samples`` takes a block (vectorised), ``one_sample`` one
sample as plain floats (the streaming path), with the same checks and
messages.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.errors import ToecanError
from toecan.geometry_twins import Vec3

__all__ = ["EstimatorError", "check_samples", "one_sample"]

Array = NDArray[np.float64]


class EstimatorError(ToecanError, ValueError):
    """Bad samples or a request the estimator's state cannot answer; the message says why."""


def check_samples(t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[Array, Array, Array]:
    """A block of samples as arrays t (n,), euler (n, 3), accel (n, 3); EstimatorError says what is wrong."""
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


def one_sample(t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> tuple[float, Vec3, Vec3]:
    """One sample as plain floats, with ``check_samples``' checks and messages (its fast path for numbers)."""
    if isinstance(t_s, _SCALAR) and isinstance(euler_deg, Sequence | np.ndarray) \
            and isinstance(accel_g, Sequence | np.ndarray) and len(euler_deg) == 3 and len(accel_g) == 3:
        # a str passes the Sequence check but no element passes the scalar check below
        y, p, r = euler_deg  # type: ignore[str-unpack]
        ax, ay, az = accel_g  # type: ignore[str-unpack]
        if all(isinstance(v, _SCALAR) for v in (y, p, r, ax, ay, az)):
            t = float(t_s)
            e = (float(y), float(p), float(r))
            a = (float(ax), float(ay), float(az))
            for name, vs in (("t_s", (t,)), ("euler_deg", e), ("accel_g", a)):
                if not all(math.isfinite(v) for v in vs):
                    raise EstimatorError(f"sample {name} is not finite (NaN or infinite)")
            return t, e, a
    # numpy's ArrayLike cannot say "a list of array-likes", which check_samples takes
    t_arr, e_arr, a_arr = check_samples([t_s], [euler_deg], [accel_g])  # type: ignore[arg-type]  # raises the specific error
    e0, a0 = e_arr[0].tolist(), a_arr[0].tolist()
    return float(t_arr[0]), (e0[0], e0[1], e0[2]), (a0[0], a0[1], a0[2])
