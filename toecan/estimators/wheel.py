"""One wheel sensor's samples → ``alignment.WheelReading``: the window, stationarity, drift and runout tied
to ``calibration.heading_deg`` / ``camber_deg``.

Pure math, no CAN.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.alignment import WheelReading, side as wheel_side
from toecan.calibration import (
    GravityReference,
    SensorFrame,
    camber_deg,
    gravity_camber_deg,
    heading_deg,
    quantisation_bias_deg,
)
from toecan.geometry import euler_to_matrix
from toecan.geometry_twins import HeadingPlane, Rot9, Vec3, camber_of, euler_rows, mat_vec, rows_of, wrap
from toecan.protocol import ACCEL_G_PER_LSB, EULER_DEG_PER_LSB

from .drift import DriftEstimator
from .fullres import FullResWindow, refine
from .runout import RunoutCompensator
from .samples import EstimatorError, check_samples, one_sample
from .stationarity import StationarityDetector
from .window import AveragingWindow, WindowEstimate, window_from_matrices

__all__ = ["WheelEstimator"]

Array = NDArray[np.float64]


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
    ``up_G0`` the fixture's normal ``R_ref·k`` unless given), from the mean
    accelerometer vector (``"accel"``: no drift, but its bias tilts it), or
    from gravity (``"gravity"``: the accelerometer averaged over the open still
    period against ``gravity_reference``, the platform's view of the housing
    normal, ``calibration.gravity_camber_deg``: free of the bias and, to first
    order, of k's error; fused by inverse variance with the gyro's camber when
    a bias prior makes the gyro's σ whole; the gyro's alone without a
    reference). ``accel_noise_g`` / ``euler_noise_deg``: the datasheet noise
    per sample for the quantisation bias of the means (else the window's spread).
    ``accel_matrix_sigma_ppm`` (3×3, ppm): the accelerometer matrix error left uncalibrated (the 1σ
    of the node's intrinsic calibration 0x2211, or the datasheet's scale/cross-axis figures without
    one), in the gravity camber's σ.

    Full resolution: ``set_reference``, ``reading`` and ``capture_runout`` take the node's own mean of
    the window's samples (``FullResWindow``, object 0x2220) in place of the mean of their PDO counts;
    the σ then carries that mean's steps instead of the PDO's.

    Sigmas (1σ, degrees): heading = √(sem_ref² + sem_now² + (σ_rate·Δt)² +
    q²·Δt) with the errors of the two window means about k (standard error
    plus the quantisation bias for samples of ``resolution_deg`` steps,
    ``WindowEstimate.mean_error_about_deg``; default the bus LSB), the drift
    rate's uncertainty when correcting (else the bias prior's σ·Δt, if given:
    the drift left in) and the angle random walk q (°/√s, given or estimated)
    accumulated since the reference.
    Camber (gyro) = √(sem_ref² + sem_now² + q²·Δt + (prior·Δt)²) about the
    housing x-axis (the roll drift is not corrected: the turn-on bias prior, if
    given, integrates into it); camber (gravity) as ``gravity_camber_deg``;
    camber (accel) = accelerometer standard error over 1 g, plus
    ``calibration_sigma_deg`` (k's error tilts the accelerometer's vertical in
    S one for one; with the gyro vertical it cancels to first order). NaN when
    unknown (no drift period yet while correcting).

    Valid: reference set, window full, sensor still.

    Live adjustment (``begin_adjust`` … ``end_adjust``: a technician turns
    this wheel's tie rod while watching its reading). A slow turn, below the
    stationarity limits (0.2°/min moves the heading 0.005° in 1.5 s), looks
    exactly like a still sensor whose gyro drifts; fitted as drift it would
    be subtracted again, and the reading would not move (or, after the turn,
    be off by the fitted rate × the time since the reference). So while
    adjusting, the drift rate is frozen at its estimate from the still
    periods before (the fixture, the wheel at rest): no sample of the turn
    enters the drift estimator, the open still period is closed at
    ``begin_adjust`` and a new one opens at ``end_adjust``. The frozen rate's
    σ·Δt and the random walk q²·Δt keep growing with the time since the
    reference, as ever. The reading stays valid while the wheel turns (a
    faster turn than the stationarity limits allow), as long as its window
    is whole and its trend within ``adjust_trend_limit_deg``: it is the
    window's mean, the wheel's heading at the window's mean time, so it
    follows the turn ``window_s / 2`` late.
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
        camber_source: Literal["gyro", "accel", "gravity"] = "gyro",
        calibration_sigma_deg: float = 0.0,
        resolution_deg: float = EULER_DEG_PER_LSB,
        gravity_reference: GravityReference | None = None,
        accel_noise_g: float | None = None,
        euler_noise_deg: float | None = None,
        accel_resolution_g: float = ACCEL_G_PER_LSB,
        accel_matrix_sigma_ppm: ArrayLike | None = None,
        adjust_trend_limit_deg: float = 0.5,
    ) -> None:
        try:
            self.side = wheel_side(wheel)
        except ValueError as exc:
            raise EstimatorError(str(exc)) from None
        if not isinstance(frame, SensorFrame):
            raise EstimatorError(f"frame must be a calibration.SensorFrame, got {type(frame).__name__}")
        if camber_source not in ("gyro", "accel", "gravity"):
            raise EstimatorError(f"camber_source must be 'gyro', 'accel' or 'gravity', got {camber_source!r}")
        if gravity_reference is not None and not isinstance(gravity_reference, GravityReference):
            raise EstimatorError(f"gravity_reference must be a calibration.GravityReference, "
                                 f"got {type(gravity_reference).__name__}")
        for name, v in (("accel_noise_g", accel_noise_g), ("accel_resolution_g", accel_resolution_g),
                        ("euler_noise_deg", euler_noise_deg)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise EstimatorError(f"{name} must be ≥ 0, got {v!r}")
        if not (math.isfinite(calibration_sigma_deg) and calibration_sigma_deg >= 0):
            raise EstimatorError(f"calibration_sigma_deg must be ≥ 0, got {calibration_sigma_deg!r}")
        if not (math.isfinite(resolution_deg) and resolution_deg >= 0):
            raise EstimatorError(f"resolution_deg must be ≥ 0, got {resolution_deg!r}")
        if not (math.isfinite(adjust_trend_limit_deg) and adjust_trend_limit_deg > 0):
            raise EstimatorError(f"adjust_trend_limit_deg must be positive, got {adjust_trend_limit_deg!r}")
        self.resolution_deg = float(resolution_deg)
        self.adjust_trend_limit_deg = float(adjust_trend_limit_deg)
        #: a live adjustment is under way (``begin_adjust``): drift frozen, readings follow the turn
        self.adjusting = False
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
        self.gravity_reference = gravity_reference
        self.accel_noise_g = accel_noise_g
        self.accel_resolution_g = float(accel_resolution_g)
        self.euler_noise_deg = euler_noise_deg
        ams = None
        if accel_matrix_sigma_ppm is not None:
            ams = np.broadcast_to(np.asarray(accel_matrix_sigma_ppm, dtype=float), (3, 3)).copy()
            if not (np.isfinite(ams).all() and (ams >= 0).all()):
                raise EstimatorError(f"accel_matrix_sigma_ppm must be ≥ 0, got {accel_matrix_sigma_ppm!r}")
        self.accel_matrix_sigma_ppm: Array | None = ams
        self._ref_res = self.resolution_deg  # the steps of the reference window's mean
        # the accelerometer over the open still period (gravity does not drift: the longer the better):
        # n, Σa, Σa² per axis, reset when the sensor moves
        self._still_acc: list[float] = [0.0] * 7
        self._last_a: Vec3 = (0.0, 0.0, 0.0)
        self._anchor: Rot9 | None = None  # orientation at the start of the open still period
        self._plane: HeadingPlane | None = None  # headings against the anchor, with ...
        self._plane_up: Array | None = None  # ... the up_G0 it was made with (None: the anchor's vertical)
        self.R_ref: Array | None = None
        self.t_ref_s: float | None = None
        self.up_G0: Array | None = None
        self._ref_window: WindowEstimate | None = None
        # derived from the reference, made when first needed: (R_ref, up_G0, frame, resolution) they were made
        # from, the heading plane, the reference window's mean errors about k and i
        self._ref_derived: tuple[Array, Array, SensorFrame, float, HeadingPlane, float, float] | None = None

    # -- samples -----------------------------------------------------------

    def _vertical_for(self, R_anchor: Array) -> Array:
        return self.up_G0 if self.up_G0 is not None else R_anchor @ self.frame.k

    def _vertical3(self, R_anchor: Rot9) -> Vec3:
        """``_vertical_for`` in plain floats."""
        v = self.up_G0 if self.up_G0 is not None else None
        if v is not None:
            return (float(v[0]), float(v[1]), float(v[2]))
        k = self.frame.k
        return mat_vec(R_anchor, (float(k[0]), float(k[1]), float(k[2])))

    def push(self, t_s: float, euler_deg: ArrayLike, accel_g: ArrayLike) -> None:
        """Stream one sample (plain floats: eq. (1) and the heading by the scalar twins)."""
        t, e, a = one_sample(t_s, euler_deg, accel_g)
        R = euler_rows(*e)
        if self.push_rows(t, R, a):
            self.detector.check(t)
        self.push_drift(t, R)

    def push_rows(self, t: float, R: Rot9, a: Vec3) -> bool:
        """First half of ``push`` (a checked sample, its eq. (1) matrix as ``euler_rows``): into the window
        and the stationarity buffer. True when the detector's check falls due; after the check (``push``
        runs it, ``WheelBank`` runs the wheels' due checks in one pass) call ``push_drift``."""
        self.window.push_rows(t, R, a)
        self._last_a = a
        return self.detector.push_rows(t, R, a)

    def push_drift(self, t: float, R: Rot9) -> None:
        """Second half of ``push``, after the check: the drift estimator takes the sample with the verdict
        (none while adjusting: a turn is no still period, however slow)."""
        if self.detector.stationary and not self.adjusting:
            acc, (ax, ay, az) = self._still_acc, self._last_a
            acc[0] += 1.0
            acc[1] += ax
            acc[2] += ay
            acc[3] += az
            acc[4] += ax * ax
            acc[5] += ay * ay
            acc[6] += az * az
            if self._anchor is None:
                self._anchor = R
                self._plane = None
            if self._plane is None or self._plane_up is not self.up_G0:
                self._plane = HeadingPlane(self.frame, self._anchor, self._vertical3(self._anchor))
                self._plane_up = self.up_G0
            self.drift.push(t, self._plane.heading_deg(R), True)
        else:
            self._anchor = None
            self._still_acc = [0.0] * 7
            self.drift.push(t, 0.0, False)

    def push_block(self, t_s: ArrayLike, euler_deg: ArrayLike, accel_g: ArrayLike) -> WindowEstimate:
        """A block the caller asserts is one still period (a capture, a dwell): vectorised.

        The window takes its last samples, the drift estimator the whole block
        as one period (if long enough), and the stationarity verdict is judged
        on its last ``settle_s``. Raises EstimatorError if that part is not
        still (nothing is kept then). Returns the statistics of the block's
        last ``settle_s``.
        """
        t, e, a = check_samples(t_s, euler_deg, accel_g)
        Rs = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])
        tail = t >= t[-1] - self.detector.window_s
        w = window_from_matrices(t[tail], Rs[tail], a[tail])
        if w.spread_deg > self.detector.spread_limit_deg or w.trend_deg > self.detector.trend_limit_deg:
            raise EstimatorError(
                f"block is not still: spread {w.spread_deg:.4f}° and trend {w.trend_deg:.4f}° over its last "
                f"{self.detector.window_s:g} s (limits {self.detector.spread_limit_deg:g}°, "
                f"{self.detector.trend_limit_deg:g}°)"
            )
        self.drift.close()
        self._anchor = None
        self._plane = None
        self._still_acc = [float(len(a)), *map(float, a.sum(axis=0)), *map(float, (a * a).sum(axis=0))]
        self.window.push_matrices(t, Rs, a)
        self.detector.push_judged(t, Rs, a, w)
        if len(t) >= 3 and float(t[-1] - t[0]) >= self.drift.min_duration_s:
            h = heading_deg(self.frame, Rs[0], Rs, self._vertical_for(Rs[0]))
            self.drift.add_period(t, np.atleast_1d(h))
        return w

    @property
    def stationary(self) -> bool:
        return self.detector.stationary

    # -- live adjustment ------------------------------------------------------

    def begin_adjust(self) -> None:
        """A live adjustment of this wheel begins: the drift rate is frozen (see the class docstring)."""
        self.adjusting = True
        self.drift.close()  # the still period before the turn ends here (its last ``trim_s`` dropped)
        self._anchor = None
        self._still_acc = [0.0] * 7

    def end_adjust(self) -> None:
        """The adjustment is over (the wheel at rest again): still periods feed the drift estimator again."""
        self.adjusting = False

    @property
    def follows(self) -> bool:
        """While adjusting: the window may be read although the wheel turns (whole, judged, and its trend
        within ``adjust_trend_limit_deg``; ``last`` is the current window's only when the last check judged
        one). False when not adjusting."""
        if not self.adjusting:
            return False
        d = self.detector
        w = d.last
        return d.judged and d.judgeable and w is not None and w.trend_deg <= self.adjust_trend_limit_deg and (
            w.spread_deg <= self.adjust_trend_limit_deg)

    # -- procedure ---------------------------------------------------------

    def set_reference(self, up_G0: ArrayLike | None = None, fine: FullResWindow | None = None) -> None:
        """Take the current window as the reference pose (sensor still in the zeroing fixture); ``fine``:
        the node's full-resolution mean of the same samples, used in place of theirs."""
        if not self.window.full:
            raise EstimatorError(
                f"{self.wheel}: the averaging window holds {len(self.window)} of {self.window.length} samples"
            )
        if not self.stationary:
            raise EstimatorError(f"{self.wheel}: the sensor is not still; the reference needs a settled sensor")
        w = self.window.estimate()
        if fine is not None:
            w = refine(w, fine)
        self._ref_res = self.resolution_deg if fine is None else fine.euler_lsb_deg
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

    def _reference_derived(self) -> tuple[HeadingPlane, float, float]:
        """The heading plane of the reference and its window's mean errors about k and i (made once)."""
        assert self.R_ref is not None and self.up_G0 is not None and self._ref_window is not None
        d = self._ref_derived
        if d is None or d[0] is not self.R_ref or d[1] is not self.up_G0 or d[2] is not self.frame \
                or d[3] != self._ref_res:
            ref, res = self._ref_window, self._ref_res
            up = self.up_G0
            plane = HeadingPlane(self.frame, rows_of(self.R_ref), (float(up[0]), float(up[1]), float(up[2])))
            d = (self.R_ref, self.up_G0, self.frame, res, plane,
                 ref.mean_error_about_deg(self.frame.k, res, self.euler_noise_deg), ref.mean_error_about_deg(self.frame.i, res, self.euler_noise_deg))
            self._ref_derived = d
        return d[4], d[5], d[6]

    def instant_heading_deg(self, rows: Rot9) -> float:
        """The heading of one orientation (eq. 1 rows) against the reference, deg; NaN without a reference.

        No averaging and no drift correction: a live steer angle while the wheel moves (the caster sweep's
        "stop, you are there"), never a reading.
        """
        if self.R_ref is None or self.up_G0 is None or self._ref_window is None:
            return math.nan
        plane, _, _ = self._reference_derived()
        return float(plane.heading_deg(rows))

    def _raw_reading(self, drift_correction: bool | None = None, use_prior: bool = True,
                     fine: FullResWindow | None = None) -> WheelReading:
        correct = self.drift_correction if drift_correction is None else bool(drift_correction)
        if self.R_ref is None or self.t_ref_s is None or self._ref_window is None or self.up_G0 is None:
            return WheelReading.missing()
        w_pdo = self.window.estimate()
        w = w_pdo if fine is None else refine(w_pdo, fine)
        dt = w.t_mean_s - self.t_ref_s
        plane, ref_err_k, ref_err_i = self._reference_derived()
        h = plane.heading_deg(rows_of(w.R_mean))  # calibration.heading_deg(frame, R_ref, R_mean, up_G0)
        rate, rate_sigma = self.drift.estimate(use_prior)
        q = self.drift.arw_estimate_deg_per_rt_h / 60.0
        k_now, i_now = self.frame.k, self.frame.i
        res = self.resolution_deg if fine is None else fine.euler_lsb_deg
        var_h = ref_err_k**2 + w.mean_error_about_deg(k_now, res, self.euler_noise_deg) ** 2 + q * q * abs(dt)
        if correct:
            h -= rate * dt
            var_h += (rate_sigma * dt) ** 2  # NaN while nothing is known about the drift
        elif self.drift.bias_prior_deg_per_h is not None:
            var_h += (self.drift.bias_prior_deg_per_h / 3600.0 * dt) ** 2  # the drift left in
        common_c = math.nan
        if self.camber_source in ("gyro", "gravity"):
            up = self.up_G0.tolist()  # the vertical in G now: R_meanᵀ·up_G0
            R = w.R_mean.tolist()
            up_now = (R[0][0] * up[0] + R[1][0] * up[1] + R[2][0] * up[2],
                      R[0][1] * up[0] + R[1][1] * up[1] + R[2][1] * up[2],
                      R[0][2] * up[0] + R[1][2] * up[1] + R[2][2] * up[2])
            c = camber_of(self.frame, up_now, self.side)  # calibration.camber_deg(frame, R_meanᵀ·up_G0, side)
            var_c = ref_err_i**2 + w.mean_error_about_deg(i_now, res, self.euler_noise_deg) ** 2 + q * q * abs(dt)
            prior = self.drift.bias_prior_deg_per_h
            if prior is not None:  # the roll drift is not corrected: the turn-on bias about x integrates
                var_c += (prior / 3600.0 * dt) ** 2
            if self.camber_source == "gravity" and self.gravity_reference is not None:
                c_a, s_a, s_ref = self._gravity_camber(w_pdo, fine)
                if prior is None or s_a <= 0.0:  # the gyro's σ leaves its drift out (or gravity is exact)
                    c, var_c, common_c = c_a, s_a * s_a, s_ref
                elif var_c <= 0.0:  # an exact gyro (no noise figure at all): nothing to add
                    common_c = 0.0
                else:  # inverse-variance fusion: independent errors (gyro drift, accelerometer noise)
                    w_a, w_g = 1.0 / (s_a * s_a), 1.0 / var_c
                    c = (w_a * c_a + w_g * c) / (w_a + w_g)
                    # shared by every reading: the gravity reference, and (taken whole) the gyro's part,
                    # whose reference window and drift carry into each later reading
                    common_c = math.hypot(w_a * s_ref, w_g * math.sqrt(var_c)) / (w_a + w_g)
                    var_c = 1.0 / (w_a + w_g)
        else:
            c = float(camber_deg(self.frame, w.accel_mean_g, self.side))  # type: ignore[arg-type]
            g = float(np.linalg.norm(w.accel_mean_g))
            sem_lat = float(np.linalg.norm(w.accel_sem_g * np.abs(self.frame.j)))
            var_c = math.degrees(sem_lat / g) ** 2 + self.calibration_sigma_deg**2
        valid = self.window.full and (self.stationary or self.follows)
        h = wrap(h)
        return WheelReading(h, c, math.sqrt(var_h), math.sqrt(var_c), valid=bool(valid), camber_common_sigma_deg=common_c)

    def _gravity_camber(self, w: WindowEstimate, fine: FullResWindow | None = None) -> tuple[float, float, float]:
        """Camber from gravity over the open still period (the window if shorter): value, 1σ, and the
        part of that σ every reading shares (the platform's gravity reference). With ``fine`` (the
        node's full-resolution mean of the window ``w``'s samples) the still period's mean is moved by
        the difference between the two means of the window: the PDO's rounding error, which is the
        same for every sample of a still period (the truth does not move), is what it removes. The two
        means are of the same samples (``fine.pdo_accel_mean_g``) where known: the current window's PDO
        mean in its place would add that window's noise to the still period's mean at every reading, and
        the live camber would wander by the noise of one window while its σ is that of the period."""
        ref = self.gravity_reference
        assert ref is not None
        n, sx, sy, sz, sxx, syy, szz = self._still_acc
        if n >= max(w.n, 2):
            mean = np.array([sx, sy, sz]) / n
            var = np.maximum(np.array([sxx, syy, szz]) / n - mean * mean, 0.0) * n / (n - 1.0)
            std = np.sqrt(var)
        else:
            n, mean, std = float(w.n), w.accel_mean_g, w.accel_std_g
        sem = std / math.sqrt(n)
        lsb = self.accel_resolution_g
        if fine is not None:
            pdo = w.accel_mean_g if fine.pdo_accel_mean_g is None else fine.pdo_accel_mean_g
            mean = mean + (fine.accel_mean_g - pdo)
            lsb = fine.accel_lsb_g
        if self.accel_noise_g is not None:
            floor = quantisation_bias_deg(self.accel_noise_g, lsb)
        else:
            floor = quantisation_bias_deg(float(np.sqrt(np.mean(std * std))), lsb)
        ams = None if self.accel_matrix_sigma_ppm is None else self.accel_matrix_sigma_ppm * 1e-6
        c, s = gravity_camber_deg(self.frame, ref, mean, self.side, sem, floor,  # type: ignore[arg-type]
                                  accel_matrix_sigma=ams)
        j = self.frame.j
        s_ref = math.degrees(math.sqrt(float(j @ ref.cov_c_g2 @ j)) / float(np.linalg.norm(mean - ref.bias_g)))
        return c, s, min(s_ref, s)

    def reading(
        self, position: int = 0, *, drift_correction: bool | None = None, use_prior: bool = True,
        fine: FullResWindow | None = None,
    ) -> WheelReading:
        """The wheel's reading now, runout-compensated at ``position`` once runout was captured.

        ``drift_correction`` / ``use_prior`` override the estimator's settings
        for this reading (so one estimator can show what the correction buys);
        ``fine``: the node's full-resolution mean of the window's samples.

        The runout is removed whether or not the window is valid now: the clamp's runout belongs to
        the wheel's position, not to the window's state. (It used to be removed only from valid
        windows, so a reading taken the moment a window could not say "still" — a stall, a gap —
        carried the uncompensated numbers, off by the runout, and a caller that used them, the caster
        sweep's poses, saw a still rear wheel step by its runout.) ``valid`` still says whether the
        numbers may be used.
        """
        r = self._raw_reading(drift_correction, use_prior, fine)
        if self.runout.ready and math.isfinite(r.heading_deg) and math.isfinite(r.camber_deg):
            return self.runout.compensate(r, position)
        return r

    def capture_runout(self, position: int, fine: FullResWindow | None = None) -> WheelReading:
        """Store the current (uncompensated) reading at wheel position 0 or 1 (with ``fine``: at the
        node's full resolution); returns it."""
        r = self._raw_reading(fine=fine)
        if not r.valid:
            raise EstimatorError(f"{self.wheel}: no valid reading to capture for runout (not still or no reference)")
        self.runout.add(position, r)
        return r
