"""The IMU's error model: what a gyro/accelerometer with a fusion filter reports for a true motion.

The gyro G sits in the housing with a fixed misalignment ``R_SG`` (gyro axes
in housing coordinates), so ``R_WG = R_WS · R_SG``; the housing's motion
``R_WS(t)`` is the world's (``toecan.sim.world``). At power-on the gyro frame
becomes G0, and the true output is ``R_G0G = R_WG0ᵀ · R_WG``, whose Euler set
(eq. 1 of ``toecan.geometry``) is what a perfect IMU would report.

Errors. The reported orientation is ``Exp(E) · R_sf · R_G0G``.

R_sf is the gyro's scale-factor/cross-axis error, exact: the gyro measures
``(I + M)·dθ`` for each true body-frame increment dθ, and integrating those
gives ``R_sf · R_G0G`` (R_sf = I without M). It is precomputed along each
motion path in W as the error rotation ``W(u) = R_WG(0)·P(u)·R_WG(u)ᵀ``
(P the product of the measured increments), so it is exact for any timing
and for any order of motions; so for a turn by φ about a fixed axis n the
reported relative rotation is ``Exp((I + M)·φn)``.

E, a small rotation vector in G0 coordinates (first order in E), integrates
the rest, per time interval h:

- gyro bias ``(b0 + b_rw)·h`` (turn-on bias b0, redrawn at power-on, plus a
  bias random walk of strength BI/√τ), rotated from G into G0;
- angle random walk ``ARW·√h·N(0, 1)``, in G rotated into G0;
- optionally the vertical component of earth rotation,
  ``15.04 °/h · sin(latitude)`` about W up. Only the vertical part: a fusion
  filter's accelerometer tilt loop suppresses the horizontal part's effect on
  pitch and roll, and the vertical part is what yaw (and so toe against a
  fixed reference) sees; it is common to all four sensors and cancels in
  total toe.

Bias and ARW increments are sampled exactly (jointly Gaussian end-of-interval
bias and its integral) for any h, so propagating is exact in distribution
while the sensor is still and matches sample-by-sample reading; during motion
the gyro-frame terms use the pose at the start of each interval (first order).
Then white noise is added to each Euler angle and the result is quantised to
the protocol's INTEGER16 180/32768 °. The accelerometer reports the specific
force in G in g, ``R_WGᵀ·(up + a/g)`` (+1 g up when still), through its
scale-factor/cross-axis matrix ``I + M_a`` (fixed at manufacture), plus
turn-on bias and white noise, quantised to 16/32768 g and clipped to the INTEGER16 range.
Not modelled: accelerometer bias drift, lever-arm accelerations, vibration
after a motion, the fusion filter's dynamics.

Faults. While an IMU fault is on, samples are flagged ``fault`` and their
values are frozen at the last good sample (what a sensor with a stalled
fusion core or a hung I²C bus keeps in its registers); values stay finite so
they can always be encoded on the bus, and consumers must honour the flag.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from toecan.geometry import matrix_to_euler, wrap_deg
from toecan.sim.grades import ImuGrade
from toecan.sim.motion import MotionSegment, matrix_to_rotvec, rotvec_to_matrix
from toecan.sim.samples import quantize_accel_g, quantize_euler_deg

__all__ = ["EARTH_RATE_DEG_PER_H", "ImuModel"]

Array = NDArray[np.float64]
log = logging.getLogger("toecan.sim")

# Sidereal rotation rate of the earth, 7.292115e-5 rad/s.
EARTH_RATE_DEG_PER_H = math.degrees(7.292115e-5) * 3600.0

_UP = np.array([0.0, 0.0, 1.0])
_DEG_PER_H = math.radians(1.0) / 3600.0  # 1 °/h in rad/s
_SF_STEP_DEG = 0.5  # max path step of the scale-factor table


_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])  # flat (row-major) positions of the skew part of a 3×3 matrix
_SKEW_OF = np.array([2, 1, 2, 0, 1, 0])  # the rotation-vector component at each of them
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def _exp_rotvec(v: Array) -> Array:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3), radians: Rodrigues in a few array operations.

    ``cos θ·I + (sin θ/θ)·[v]× + ((1 − cos θ)/θ²)·v·vᵀ``; the same rotation as ``motion.rotvec_to_matrix``
    (to rounding), which costs ten times as much per call: this runs for every sample the sensor reports.
    """
    th2 = np.einsum("ni,ni->n", v, v)
    th = np.sqrt(th2)
    tiny = th < 1e-6
    if tiny.any():  # series: no 0/0 and no cancellation in 1 − cos θ
        safe = np.where(tiny, 1.0, th)
        a = np.where(tiny, 1.0 - th2 / 6.0, np.sin(safe) / safe)
        b = np.where(tiny, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
        c = np.where(tiny, 1.0 - th2 / 2.0, np.cos(safe))
    else:
        c = np.cos(th)
        a = np.sin(th) / th
        b = (1.0 - c) / th2
    R = (b[:, None] * v)[:, :, None] * v[:, None, :]
    flat = R.reshape(-1, 9)
    flat[:, ::4] += c[:, None]
    flat[:, _SKEW_AT] += (a[:, None] * v)[:, _SKEW_OF] * _SKEW_SIGN
    return R


def _running_product(Rs: Array) -> Array:
    """``Rs[0] @ … @ Rs[k]`` for every k (a parallel prefix scan: log₂ n vectorised steps)."""
    out = np.array(Rs, dtype=float, copy=True)
    step = 1
    while step < out.shape[0]:
        out[step:] = out[:-step] @ out[step:]
        step *= 2
    return out


def _euler_of(R: Array) -> Array:
    """``geometry.matrix_to_euler`` (degrees) with fewer temporaries; the same numbers, gimbal lock included."""
    r00, r10 = R[:, 0, 0], R[:, 1, 0]
    cos_pitch = np.hypot(r00, r10)
    if (cos_pitch < 1e-12).any():
        return matrix_to_euler(R)
    out = np.empty((R.shape[0], 3))
    np.arctan2(r10, r00, out=out[:, 0])
    np.arctan2(-R[:, 2, 0], cos_pitch, out=out[:, 1])
    np.arctan2(R[:, 2, 1], R[:, 2, 2], out=out[:, 2])
    return np.rad2deg(out, out=out)


class ImuModel:
    """One unit's IMU: its fixed properties (R_SG, M), its electronic state since power-on, and its noise.

    The random streams are the caller's (``power``: turn-on biases; ``gyro``:
    bias walk and ARW; ``output``: Euler noise; ``accel``: accelerometer
    noise), so the world's seeded choices never shift them.
    """

    def __init__(
        self,
        grade: ImuGrade,
        *,
        rate_hz: float,
        R_SG: Array,
        M: Array,
        M_a: Array,
        quantize: bool,
        latitude_deg: float | None,
        rng_power: np.random.Generator,
        rng_gyro: np.random.Generator,
        rng_output: np.random.Generator,
        rng_accel: np.random.Generator,
        name: str,
    ) -> None:
        self.grade = grade
        self.rate_hz = rate_hz
        self.R_SG = R_SG
        self.M = M
        self.has_sf = bool(np.any(M))
        self.M_a = M_a
        self._F_a = np.eye(3) + M_a if np.any(M_a) else None
        self.quantize = quantize
        self.latitude_deg = latitude_deg
        self.name = name
        self._rng_power = rng_power
        self._rng_gyro = rng_gyro
        self._rng_output = rng_output
        self._rng_accel = rng_accel
        self.faults: list[list[float]] = []
        self.last_good: tuple[Array, Array] | None = None
        self._earth_G0 = np.zeros(3)
        self._rest_cache: tuple[Array, ...] | None = None
        # the electronic state, set by power_on
        self.R_WG0 = np.eye(3)
        self.b0 = np.zeros(3)
        self.accel_bias = np.zeros(3)
        self.b_rw = np.zeros(3)
        self.E = np.zeros(3)
        self.t_state = 0.0
        self.Om0 = np.eye(3)  # the cumulative world-frame error rotation Ω at power-on
        self.Om_state = np.eye(3)  # ... and at the state time

    # ------------------------------------------------------------------ state

    @property
    def faulted(self) -> bool:
        return bool(self.faults) and self.faults[-1][1] == math.inf

    @property
    def gyro_bias_deg_per_h(self) -> Array:
        """True gyro bias (turn-on + random walk) at the error state's time, in G, °/h."""
        return (self.b0 + self.b_rw) / _DEG_PER_H

    @property
    def error_rotvec(self) -> Array:
        """The whole error rotation ``Exp(E)·R_sf`` at the state time, as a rotation vector in G0 (rad)."""
        R = _exp_rotvec(self.E[None, :])[0] @ self._R_sf(self.Om_state)
        return matrix_to_rotvec(R)

    def _R_sf(self, Om: Array) -> Array:
        """R_sf of a cumulative Ω (n, 3, 3) or (3, 3): the error since power-on, in G0."""
        return self.R_WG0.T @ self.Om0.T @ Om @ self.R_WG0

    def power_on(self, t_s: float, R_WS: Array, Om_now: Array) -> None:
        """G0 becomes the gyro frame at ``R_WS``; biases are redrawn, accumulated drift restarts at ``t_s``."""
        self.R_WG0 = R_WS @ self.R_SG
        g = self.grade
        self.b0 = self._rng_power.standard_normal(3) * g.turn_on_bias_deg_per_h * _DEG_PER_H
        self.accel_bias = self._rng_power.standard_normal(3) * g.accel_bias_g
        self.b_rw = np.zeros(3)
        self.E = np.zeros(3)
        self.t_state = t_s
        self.Om0 = Om_now
        self.Om_state = Om_now
        self.last_good = None
        if self.latitude_deg is not None:
            w_up = EARTH_RATE_DEG_PER_H * math.sin(math.radians(self.latitude_deg)) * _DEG_PER_H
            self._earth_G0 = self.R_WG0.T @ (w_up * _UP)
        log.info("%s: power on at t=%.3f s (%s grade)", self.name, t_s, g.name)

    def set_fault(self, on: bool, t_s: float) -> None:
        """Switch an IMU fault on or off at ``t_s``."""
        if on and not self.faulted:
            self.faults.append([t_s, math.inf])
        elif not on and self.faulted:
            self.faults[-1][1] = t_s
        log.info("%s: IMU fault %s at t=%.3f s", self.name, "on" if on else "off", t_s)

    def sampling_state(self) -> dict[str, Any]:
        """What propagating and sampling change (not the fixed properties, not power-on's draws)."""
        return {
            "last_good": self.last_good, "t_state": self.t_state, "E": self.E, "b_rw": self.b_rw,
            "Om_state": self.Om_state,
            "rng": tuple(r.bit_generator.state for r in (self._rng_gyro, self._rng_output, self._rng_accel)),
        }

    def restore_sampling_state(self, state: dict[str, Any]) -> None:
        self.last_good = state["last_good"]
        self.t_state, self.E, self.b_rw, self.Om_state = state["t_state"], state["E"], state["b_rw"], state["Om_state"]
        for r, st in zip((self._rng_gyro, self._rng_output, self._rng_accel), state["rng"]):
            r.bit_generator.state = st

    # ------------------------------------------------------- scale factor

    def annotate(self, seg: MotionSegment, prev: MotionSegment) -> None:
        """Give a new motion its start Ω (where the previous ends) and, for a non-zero M, its error table."""
        seg.sf_start = self._om_end(prev)
        if self.has_sf:
            self._fill_sf(seg)

    @staticmethod
    def _om_end(seg: MotionSegment) -> Array:
        if seg.sf_table is None:
            return seg.sf_start
        return seg.sf_start @ rotvec_to_matrix(seg.sf_table[-1])

    def _fill_sf(self, seg: MotionSegment) -> None:
        """The world-frame error rotation W(u) along the path (as rotation vectors), fine enough to interpolate.

        Each step of the path is a true body increment dθ; the gyro measures (I + M)·dθ. The product P of
        the measured increments against the true rotation gives W = R_WG(0)·P·R_WG(u)ᵀ (I when M = 0).
        """
        n = max(65, int(math.ceil(seg.duration_s * self.rate_hz)) + 1)
        for _ in range(2):
            u = np.linspace(0.0, 1.0, n)
            R_WG = seg.path(u) @ self.R_SG
            dtheta = matrix_to_rotvec(np.swapaxes(R_WG[:-1], -1, -2) @ R_WG[1:])  # in G
            step = np.rad2deg(np.linalg.norm(dtheta, axis=-1))
            if step.max() <= _SF_STEP_DEG:
                break
            n = min(200_001, int(math.ceil(step.sum() / _SF_STEP_DEG * 1.2)) + 2)
        P = _running_product(_exp_rotvec(dtheta @ (np.eye(3) + self.M).T))
        W = R_WG[0] @ P @ np.swapaxes(R_WG[1:], -1, -2)
        seg.sf_u = u
        seg.sf_table = np.concatenate([np.zeros((1, 3)), matrix_to_rotvec(W)])

    def sf_at(self, groups: list[tuple[MotionSegment, NDArray[np.bool_]]], times: Array) -> Array:
        """The cumulative error rotation Ω (n, 3, 3) at ``times``, from the motions that govern them (``groups``)."""
        out = np.empty(times.shape + (3, 3))
        for seg, mask in groups:
            if seg.sf_table is None or seg.sf_u is None:
                out[mask] = seg.sf_start
                continue
            u = seg.u_of(times[mask])
            w = np.stack([np.interp(u, seg.sf_u, seg.sf_table[:, i]) for i in range(3)], axis=-1)
            out[mask] = seg.sf_start @ _exp_rotvec(w)
        return out

    # ------------------------------------------------------- propagation

    def propagate(
        self, times: Array, R_rest: Array | None, R_WS_all: Array | None, Om: Array | None
    ) -> tuple[Array, Array, Array, bool]:
        """Carry the error state to each of ``times`` (increasing, after the state time).

        Either ``R_rest`` (the housing rests throughout) or ``R_WS_all``, the
        housing pose at the state time and at each of ``times``; ``Om`` the
        cumulative scale-factor error rotation at ``times`` (None at rest or
        without M). Returns the true R_WG, the gyro's ``R_sf·R_G0G``, the
        error E at each time, and whether the housing rested throughout (then
        the first two are single 3×3 matrices).
        """
        n = times.shape[0]
        all_t = np.concatenate([[self.t_state], times])
        h = np.maximum(np.diff(all_t), 0.0)
        rest = R_rest is not None
        if R_rest is not None:
            R_WG_all, R_G0G_all = self._rest_frames(R_rest)
            R_G0G_start = R_G0G_all
        else:
            assert R_WS_all is not None
            R_WG_all = R_WS_all @ self.R_SG
            R_G0G_all = self.R_WG0.T @ R_WG_all
            R_G0G_start = R_G0G_all[:-1]  # the pose at each interval's start (exact for jumps and rest)
        g = self.grade
        arw = math.radians(g.arw_deg_per_rt_h) / 60.0  # rad/√s
        s_rw = g.bias_random_walk_deg_per_h_per_rt_s * _DEG_PER_H  # rad/s per √s
        dtheta = (self.b0[None, :] + self.b_rw[None, :]) * h[:, None]
        if arw > 0.0 or s_rw > 0.0:
            z = self._rng_gyro.standard_normal((n, 9))
            sq = np.sqrt(h)[:, None]
            if s_rw > 0.0:
                dW = sq * z[:, 0:3]
                integral = 0.5 * h[:, None] * dW + np.sqrt(h**3 / 12.0)[:, None] * z[:, 3:6]
                walk_start = np.cumsum(dW, axis=0) - dW
                dtheta += s_rw * (walk_start * h[:, None] + integral)
                self.b_rw = self.b_rw + s_rw * dW.sum(axis=0)
            if arw > 0.0:
                dtheta += arw * sq * z[:, 6:9]
        inc = dtheta @ R_G0G_start.T if rest else np.einsum("nij,nj->ni", R_G0G_start, dtheta)
        if self.latitude_deg is not None:
            inc += h[:, None] * self._earth_G0
        E = self.E + np.cumsum(inc, axis=0)
        self.E = E[-1]
        self.t_state = float(times[-1])
        if rest:
            meas = R_G0G_all if not self.has_sf else self._rest_cache[5]  # type: ignore[index]
            return R_WG_all, meas, E, True
        R_G0G = R_G0G_all[1:]
        if Om is not None:
            R_G0G = self._R_sf(Om) @ R_G0G
            self.Om_state = Om[-1]
        elif self.has_sf:
            R_G0G = self._R_sf(self.Om_state) @ R_G0G
        return R_WG_all[1:], R_G0G, E, False

    def _rest_frames(self, R_rest: Array) -> tuple[Array, Array]:
        """R_WG and R_G0G of a resting housing; cached, as every sample of a long rest needs the same two."""
        cache = self._rest_cache
        if cache is not None and cache[0] is R_rest and cache[1] is self.R_WG0 and cache[6] is self.Om_state:
            return cache[2], cache[3]
        R_WG = R_rest @ self.R_SG
        R_G0G = self.R_WG0.T @ R_WG
        f_G = R_WG.T @ _UP
        meas = self._R_sf(self.Om_state) @ R_G0G if self.has_sf else R_G0G
        self._rest_cache = (R_rest, self.R_WG0, R_WG, R_G0G, f_G if self._F_a is None else self._F_a @ f_G, meas,
                            self.Om_state)
        return R_WG, R_G0G

    # ------------------------------------------------------------ output

    def report(
        self, times: Array, frames: tuple[Array, Array, Array, bool], accel_motion_W: Array | None
    ) -> tuple[Array, Array, NDArray[np.bool_]]:
        """Euler sets, accelerations and fault flags at ``times``, from ``propagate``'s ``frames``.

        ``accel_motion_W`` is the housing's linear acceleration in W (g) at
        ``times``; None when it rests throughout.
        """
        n = times.shape[0]
        R_WG, R_meas, E, rest = frames
        g = self.grade
        euler = _euler_of(_exp_rotvec(E) @ R_meas)
        if g.euler_noise_deg > 0.0:
            euler += g.euler_noise_deg * self._rng_output.standard_normal((n, 3))
            euler[:, ::2] = wrap_deg(euler[:, ::2])  # yaw and roll
            np.clip(euler[:, 1], -90.0, 90.0, out=euler[:, 1])
        if rest:
            assert self._rest_cache is not None
            accel = np.broadcast_to(self._rest_cache[4] + self.accel_bias, (n, 3))
        else:
            assert accel_motion_W is not None
            f_W = _UP + accel_motion_W
            accel = np.einsum("nji,nj->ni", R_WG, f_W)
            if self._F_a is not None:
                accel = accel @ self._F_a.T
            accel = accel + self.accel_bias
        if g.accel_noise_g > 0.0:
            accel = accel + g.accel_noise_g * self._rng_accel.standard_normal((n, 3))
        if self.quantize:
            euler = quantize_euler_deg(euler)
            accel = quantize_accel_g(accel)
        fault = np.zeros(n, dtype=bool)
        for start, end in self.faults:
            if end > times[0] and start <= times[-1]:
                fault |= (times >= start) & (times < end)
        if self.faults and fault.any():
            euler, accel = self._freeze(euler, accel, fault)
        elif n:
            self.last_good = (euler[-1].copy(), accel[-1].copy())
        return euler, np.array(accel), fault

    def _freeze(self, euler: Array, accel: Array, fault: NDArray[np.bool_]) -> tuple[Array, Array]:
        """Replace faulty samples by the last good one (before this block if need be)."""
        n = fault.shape[0]
        good_idx = np.maximum.accumulate(np.where(~fault, np.arange(n), -1))
        prev = self.last_good if self.last_good is not None else (euler[0].copy(), accel[0].copy())
        e_ext = np.concatenate([prev[0][None, :], euler])
        a_ext = np.concatenate([prev[1][None, :], accel])
        src = good_idx + 1  # index into the extended arrays; 0 = the carried last good sample
        euler, accel = e_ext[src], a_ext[src]
        self.last_good = (euler[-1].copy(), accel[-1].copy())
        return euler, accel
