"""The per-wheel estimators against hand-made sample streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toecan.alignment import WheelReading
from toecan.calibration import SensorFrame, camber_deg, heading_deg, sensor_frame
from toecan.estimators import (
    AveragingWindow,
    DriftEstimator,
    EstimatorError,
    RunoutCompensator,
    StationarityDetector,
    WheelBank,
    WheelEstimator,
    fit_drift_period,
    window_estimate,
)
from toecan.estimators.drift import _OpenPeriod, _RunningLine
from toecan.geometry import axis_angle, euler_to_matrix, matrix_to_euler, mean_rotation, rotation_about, wrap_deg
from toecan.protocol import EULER_DEG_PER_LSB

E_X, E_Y, E_Z = np.eye(3)
RATE_HZ = 100.0
G_DOWN = np.array([0.0, 0.0, 1.0])  # a still accelerometer reads +1 g upward


def still(t0: float, seconds: float, euler: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple:
    n = int(round(seconds * RATE_HZ))
    t = t0 + np.arange(n) / RATE_HZ
    return t, np.tile(euler, (n, 1)).astype(float), np.tile(G_DOWN, (n, 1))


# --------------------------------------------------------------------- averaging


def test_window_statistics_by_hand() -> None:
    # Yaw alternating ±0.01° about (30, 0, 0): at zero pitch/roll a yaw deviation is a turn about body z.
    n = 100
    t = np.arange(n) / RATE_HZ
    yaw = 30.0 + 0.01 * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    e = np.column_stack([yaw, np.zeros(n), np.zeros(n)])
    a = np.column_stack([np.zeros(n), np.zeros(n), 1.0 + 0.001 * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)])
    w = window_estimate(t, e, a)
    np.testing.assert_allclose(w.euler_mean_deg, [30.0, 0.0, 0.0], atol=1e-12)
    assert w.n == 100 and w.duration_s == pytest.approx(0.99)
    assert w.t_mean_s == pytest.approx(0.495)
    assert w.spread_deg == pytest.approx(0.01, rel=1e-6)  # every sample is 0.01° from the mean
    # Sample std with n − 1: 0.01·√(100/99); standard error = that / √100.
    np.testing.assert_allclose(w.std_deg, [0.0, 0.0, 0.01 * math.sqrt(100 / 99)], rtol=1e-6, atol=1e-12)
    assert w.sem_deg[2] == pytest.approx(0.001 * math.sqrt(100 / 99), rel=1e-6)
    assert w.sem_about_deg(E_Z) == pytest.approx(w.sem_deg[2])
    assert w.sem_about_deg(E_X) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(w.accel_mean_g, [0.0, 0.0, 1.0], atol=1e-15)
    assert w.trend_deg < 1e-3  # alternating: no line through it


def test_window_trend_of_a_ramp() -> None:
    # Yaw ramp 0.02°/s over 0.99 s: the fitted line changes by 0.0198° across the window.
    t = np.arange(100) / RATE_HZ
    e = np.column_stack([0.02 * t, np.zeros(100), np.zeros(100)])
    w = window_estimate(t, e, np.tile(G_DOWN, (100, 1)))
    assert w.trend_deg == pytest.approx(0.0198, rel=1e-4)
    # Uniform ramp of length 0.0198°: RMS about the middle is 0.0198·√((n²−1)/12)/(n−1).
    assert w.spread_deg == pytest.approx(0.0002 * math.sqrt((100**2 - 1) / 12), rel=1e-4)


def test_window_mean_across_the_yaw_seam() -> None:
    t, e, a = still(0.0, 0.5, (179.99, 1.0, 2.0))
    e[1::2, 0] = -179.99
    w = window_estimate(t, e, a)
    assert abs(abs(w.euler_mean_deg[0]) - 180.0) < 1e-6
    assert w.spread_deg == pytest.approx(0.01, rel=1e-3)


def test_averaging_window_keeps_the_last_samples() -> None:
    win = AveragingWindow(4)
    assert not win.full
    for k in range(10):
        win.push(k * 0.01, [float(k), 0.0, 0.0], [0.0, 0.0, 1.0 + k])
    assert len(win) == 4 and win.full
    w = win.estimate()
    assert w.euler_mean_deg[0] == pytest.approx(7.5, abs=1e-3)  # yaw 6, 7, 8, 9
    assert w.accel_mean_g[2] == pytest.approx(8.5)
    win.push_many(*still(1.0, 0.1, (5.0, 0.0, 0.0)))
    assert win.estimate().euler_mean_deg[0] == pytest.approx(5.0)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        ((0.0, [np.nan, 0, 0], [0, 0, 1]), "euler_deg is not finite"),
        ((0.0, [0, 0, 0], [0, 0, np.inf]), "accel_g is not finite"),
        ((0.0, [0, 0], [0, 0, 1]), "same n"),
        (("x", [0, 0, 0], [0, 0, 1]), "must be numbers"),
    ],
)
def test_bad_samples_are_refused(args: tuple, fragment: str) -> None:
    with pytest.raises(EstimatorError, match=fragment):
        AveragingWindow(3).push(*args)


def test_window_refuses_time_going_back_empty_and_bad_length() -> None:
    win = AveragingWindow(3)
    with pytest.raises(EstimatorError, match="empty"):
        win.estimate()
    win.push(1.0, [0, 0, 0], [0, 0, 1])
    with pytest.raises(EstimatorError, match="before the previous sample"):
        win.push(0.5, [0, 0, 0], [0, 0, 1])
    with pytest.raises(EstimatorError, match="go backwards"):
        window_estimate([0.0, 0.2, 0.1], np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(EstimatorError, match="integer ≥ 2"):
        AveragingWindow(1)


# ------------------------------------------------------------------ stationarity


def test_stationarity_flips_on_a_bump_and_settles_again() -> None:
    rng = np.random.default_rng(4)
    det = StationarityDetector()  # 0.03° over 1.5 s
    verdicts = []
    n = 600
    t = np.arange(n) / RATE_HZ
    yaw = rng.normal(0.0, 0.005, n)
    yaw[300:] += 0.2  # a bump at t = 3 s: the sensor was knocked by 0.2°
    for k in range(n):
        verdicts.append(det.push(t[k], [yaw[k], rng.normal(0, 0.005), rng.normal(0, 0.005)], G_DOWN))
    v = np.array(verdicts)
    assert not v[:130].any()  # the window is not yet 90% of 1.5 s
    assert v[150:300].all()  # settled from 1.5 s on
    first_still = int(np.argmax(v))
    assert 134 <= first_still <= 150
    assert not v[310:450].any()  # seen at the next check (every 0.1 s); stays in the window for 1.5 s
    assert v[460:].all()  # settled again once the bump left the window
    assert det.since_s is not None and 4.5 <= det.since_s <= 4.65


def test_stationarity_catches_a_slow_creep_by_its_trend() -> None:
    # 0.05°/s creep: 0.075° across 1.5 s (trend limit 0.05°), but only 0.022° RMS spread.
    det = StationarityDetector()
    t = np.arange(300) / RATE_HZ
    e = np.column_stack([0.05 * t, np.zeros(300), np.zeros(300)])
    assert not det.push_many(t, e, np.tile(G_DOWN, (300, 1)))
    assert det.last is not None
    assert det.last.spread_deg < 0.03 and det.last.trend_deg > 0.05


def test_stationarity_says_whether_its_verdict_judged_a_window() -> None:
    # "not still" after a gap in the samples (too short a span to judge) is stillness unknown, and stays so
    # until a check judges the window, although the samples since may already span it
    det = StationarityDetector(window_s=0.5)
    t, e, a = still(0.0, 1.0)
    assert det.push_many(t, e, a) and det.judged
    det.push(3.0, e[0], a[0])  # 2 s of nothing: the window holds one sample
    assert not det.stationary and not det.judged
    for k in range(1, 49):  # up to 3.48 s: judgeable since 3.45 s, the last check at 3.4 s did not judge
        det.push(3.0 + k / RATE_HZ, e[k], a[k])
    assert det.judgeable and not det.judged and not det.stationary
    det.push(3.5, e[49], a[49])  # the next check judges: still, and judged
    assert det.stationary and det.judged
    det.reset()
    assert not det.judged


def test_stationarity_accel_limit_and_bad_settings() -> None:
    det = StationarityDetector(accel_limit_g=0.01)
    t, e, a = still(0.0, 2.0)
    a[::2, 0] += 0.05  # vibration seen by the accelerometer only
    assert not det.push_many(t, e, a)
    assert StationarityDetector().push_many(t, e, a)
    with pytest.raises(EstimatorError, match="window_s must be a positive number"):
        StationarityDetector(window_s=0)
    with pytest.raises(EstimatorError, match="accel_limit_g"):
        StationarityDetector(accel_limit_g=-1.0)


# -------------------------------------------------------------------------- drift


def test_drift_noiseless_line_is_exact() -> None:
    t = np.arange(500) / RATE_HZ
    p = fit_drift_period(t, 1.0 + 0.004 * t, arw_deg_per_rt_h=0.0)
    assert p.rate_deg_per_s == pytest.approx(0.004, rel=1e-12)
    assert p.sigma_deg_per_s == pytest.approx(0.0, abs=1e-12)
    assert p.duration_s == pytest.approx(4.99)


def test_drift_uncertainty_formula_by_hand() -> None:
    # Pure random walk (no white noise, no residual): σ_b² = (6/5)·q²/T; 0.3 °/√h = 0.005 °/√s over 20 s.
    t = np.array([0.0, 10.0, 20.0])
    p = fit_drift_period(t, [0.0, 1.0, 2.0], arw_deg_per_rt_h=0.3)
    assert p.sigma_deg_per_s == pytest.approx(math.sqrt(1.2 * 0.005**2 / 20.0), rel=1e-12)
    # White residuals only: σ_b² = s²/Sxx with s² = RSS/(n − 2); points (0,0), (1,1), (2,0): b = 0, RSS = 2/3.
    p = fit_drift_period([0.0, 1.0, 2.0], [0.0, 1.0, 0.0], arw_deg_per_rt_h=0.0)
    assert p.rate_deg_per_s == pytest.approx(0.0, abs=1e-15)
    assert p.sigma_deg_per_s == pytest.approx(math.sqrt((2 / 3) / 1 / 2), rel=1e-12)


def test_linear_yaw_drift_is_recovered_within_its_uncertainty_seeded() -> None:
    """200 seeded 20 s periods: 0.003 °/s drift + ARW 0.3 °/√h + 0.01° white noise."""
    rng = np.random.default_rng(99)
    t = np.arange(2000) / RATE_HZ
    q = 0.3 / 60.0
    z = []
    for _ in range(200):
        h = 0.003 * t + np.cumsum(rng.normal(0.0, q / math.sqrt(RATE_HZ), t.size)) + rng.normal(0, 0.01, t.size)
        p = fit_drift_period(t, h, arw_deg_per_rt_h=0.3)
        z.append((p.rate_deg_per_s - 0.003) / p.sigma_deg_per_s)
    z = np.array(z)
    assert abs(z.mean()) < 0.25  # unbiased (sd of the mean 1/√200 = 0.07)
    assert 0.85 < z.std() < 1.15  # the stated sigma matches the scatter
    assert np.mean(np.abs(z) < 1.96) > 0.9


def test_arw_estimated_from_a_long_period() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(12000) / RATE_HZ  # 2 minutes
    h = 0.002 * t + np.cumsum(rng.normal(0.0, 0.005 / math.sqrt(RATE_HZ), t.size)) + rng.normal(0, 0.003, t.size)
    p = fit_drift_period(t, h)  # ARW unknown
    assert p.arw_deg_per_rt_h == pytest.approx(0.3, rel=0.35)


def test_drift_periods_combine_by_inverse_variance() -> None:
    est = DriftEstimator(arw_deg_per_rt_h=0.0)
    assert est.estimate()[0] == 0.0 and math.isnan(est.estimate()[1])
    t = np.arange(0.0, 5.0, 1.0)
    # Residual pattern orthogonal to 1 and t − t̄ (so it leaves the slope alone): RSS = 10·0.01²,
    # σ_b = √(RSS/(n−2)/Sxx) with Sxx = 10.
    pattern = np.array([1.0, -2.0, 0.0, 2.0, -1.0]) * 0.01
    b1 = est.add_period(t, 0.001 * t + pattern)
    b2 = est.add_period(t + 100, 0.003 * t + 2 * pattern)
    assert b1 is not None and b2 is not None
    s1 = math.sqrt(1e-3 / 3 / 10)
    assert b1.sigma_deg_per_s == pytest.approx(s1, rel=1e-9)
    assert b2.sigma_deg_per_s == pytest.approx(2 * s1, rel=1e-9)
    rate, sigma = est.estimate()
    # weights 1 : 1/4 → (0.001 + 0.003/4) / (5/4) = 0.0014; σ = s1/√(5/4).
    assert rate == pytest.approx(0.0014, rel=1e-9)
    assert sigma == pytest.approx(s1 / math.sqrt(1.25), rel=1e-9)
    assert est.correction_deg(110.0, 10.0) == pytest.approx(0.14, rel=1e-9)
    assert est.add_period([0.0, 1.0, 2.0], [0, 0, 0]) is None  # shorter than min_duration_s (3 s)


def test_drift_stream_segments_and_trims() -> None:
    est = DriftEstimator(arw_deg_per_rt_h=0.0, min_duration_s=3.0, trim_s=1.5)
    t = np.arange(0.0, 30.0, 0.01)
    still_flag = (t < 10.0) | ((t >= 12.0) & (t < 14.0)) | (t >= 20.0)
    angle = np.where(t < 10.0, 0.002 * t, 0.0) + np.where(t >= 20.0, 5.0 + 0.002 * t, 0.0)
    angle[(t >= 9.0) & (t < 10.0)] += 1.0  # the motion starting before the verdict flips
    for tk, hk, sk in zip(t, angle, still_flag):
        est.push(float(tk), float(hk), bool(sk))
    assert len(est.periods) == 1  # 0–10 s kept; 12–14 s too short; 20–30 s still open
    p = est.periods[0]
    assert p.t_end_s < 8.5 + 1e-9  # the last 1.5 s (with the jolt) trimmed
    assert p.rate_deg_per_s == pytest.approx(0.002, rel=1e-9)
    assert est.rate_deg_per_s == pytest.approx(0.002, rel=1e-9)  # the open period agrees
    est.close()
    assert len(est.periods) == 2


def test_drift_refuses_bad_input() -> None:
    with pytest.raises(EstimatorError, match="at least 3 samples"):
        fit_drift_period([0, 1], [0, 1])
    with pytest.raises(EstimatorError, match="differ in length"):
        fit_drift_period([0, 1, 2], [0, 1])
    with pytest.raises(EstimatorError, match="more than one time"):
        fit_drift_period([1, 1, 1], [0, 1, 2])
    with pytest.raises(EstimatorError, match="not finite"):
        fit_drift_period([0, 1, 2], [0, np.nan, 2])
    with pytest.raises(EstimatorError, match="arw_deg_per_rt_h"):
        DriftEstimator(arw_deg_per_rt_h=-1)


# ------------------------------------------------------------------------- runout


def test_runout_of_a_known_sinusoid_is_removed_exactly() -> None:
    true_h, true_c, r, phase = 0.12, -0.4, 0.25, 35.0

    def at(alpha: float) -> WheelReading:
        a = math.radians(alpha + phase)
        return WheelReading(true_h + r * math.cos(a), true_c + r * math.sin(a), 0.002, 0.004)

    comp = RunoutCompensator()
    assert not comp.ready
    comp.add(0, at(0.0))
    comp.add(1, at(180.0))
    assert comp.ready
    assert comp.runout_heading_deg == pytest.approx(r * math.cos(math.radians(phase)), abs=1e-15)
    assert comp.runout_camber_deg == pytest.approx(r * math.sin(math.radians(phase)), abs=1e-15)
    assert comp.true_reading.heading_deg == pytest.approx(true_h, abs=1e-15)
    assert comp.true_reading.camber_deg == pytest.approx(true_c, abs=1e-15)
    for position, alpha in ((0, 0.0), (1, 180.0)):
        fixed = comp.compensate(at(alpha), position)
        assert fixed.heading_deg == pytest.approx(true_h, abs=1e-15)
        assert fixed.camber_deg == pytest.approx(true_c, abs=1e-15)
        # the capture itself is the mean of the two; their errors nest (a gyro's drift carries into the later
        # one): σ² = σ_lo² + (σ_hi² − σ_lo²)/4 = 0.002² (issue 10: it was (σ0² + σ1²)/4 on top, 1.5×)
        assert fixed.heading_sigma_deg == pytest.approx(0.002, rel=1e-12)


def test_runout_refuses_bad_use() -> None:
    comp = RunoutCompensator()
    with pytest.raises(EstimatorError, match="missing \\[0, 1\\]"):
        comp.runout_heading_deg
    with pytest.raises(EstimatorError, match="position must be 0 or 1"):
        comp.add(2, WheelReading(0.0, 0.0))
    with pytest.raises(EstimatorError, match="not valid"):
        comp.add(0, WheelReading.missing())


# -------------------------------------------------------------------------- wheel

# A misaligned gyro (housing axes in G as columns); the calibrated frame is exact here.
R_GS = euler_to_matrix(0.0, -1.2, 0.8)
FRAME = sensor_frame(R_GS[:, 2])


def wheel_stream(W_S: np.ndarray, t: np.ndarray, G0_W: np.ndarray, yaw_drift: float) -> tuple:
    """Euler samples of a gyro in housing pose W_S, G0 = G0_W (gyro axes in W at ZERO), yaw drift °/s."""
    R = G0_W.T @ W_S @ FRAME.R_GS.T
    e = np.tile(matrix_to_euler(R), (len(t), 1))
    e[:, 0] += yaw_drift * t
    up_G = (W_S @ FRAME.R_GS.T).T @ E_Z
    return t, e, np.tile(up_G, (len(t), 1))


@pytest.mark.parametrize("wheel", ["FL", "FR"])
def test_wheel_estimator_removes_drift_and_reads_toe_and_camber(wheel: str) -> None:
    drift = 0.002  # °/s of yaw
    toe, camber = 0.15, 0.7
    s = -1.0 if wheel == "FL" else 1.0  # heading = ∓toe, housing roll = ∓camber (README conventions)
    fixture = np.eye(3)
    on_wheel = rotation_about(E_Z, s * toe) @ rotation_about(E_X, s * camber)
    G0_W = fixture @ FRAME.R_GS.T  # zeroed in the fixture
    est = WheelEstimator(wheel, FRAME, arw_deg_per_rt_h=0.0)
    t1 = np.arange(0.0, 10.0, 0.01)
    for sample in zip(*wheel_stream(fixture, t1, G0_W, drift)):
        est.push(*sample)
    assert est.stationary
    est.set_reference()
    # The transfer: 5 s of motion the detector must not take for stillness.
    t2 = np.arange(10.0, 15.0, 0.01)
    for tk in t2:
        W = rotation_about(E_Z, 40.0 * math.sin(math.pi * (tk - 10.0) / 5.0))
        est.push(*(x[0] for x in wheel_stream(W, np.array([tk]), G0_W, drift)))
    assert not est.stationary
    t3 = np.arange(15.0, 40.0, 0.01)
    for sample in zip(*wheel_stream(on_wheel, t3, G0_W, drift)):
        est.push(*sample)
    r = est.reading()
    assert r.valid
    assert r.heading_deg == pytest.approx(s * toe, abs=1e-6)
    # The yaw drift turns about G0's z, 1.4° off the vertical (the misalignment), so it also tilts
    # the gyro's vertical by drift·Δt·sin 1.4° ≈ 0.0015°: camber is exact only to that.
    assert r.camber_deg == pytest.approx(camber, abs=0.002)
    # Without the correction the heading is off by the drift since the reference (~30 s · 0.002 °/s).
    raw = WheelEstimator(wheel, FRAME, arw_deg_per_rt_h=0.0, drift_correction=False)
    raw.push_block(*wheel_stream(fixture, t1, G0_W, drift))
    raw.set_reference()
    raw.push_block(*wheel_stream(on_wheel, t3, G0_W, drift))
    err = raw.reading().heading_deg - s * toe
    assert err == pytest.approx(drift * (t3[-200:].mean() - t1[-200:].mean()), rel=0.001)


def test_wheel_estimator_runout_and_sigma_with_noise() -> None:
    rng = np.random.default_rng(8)
    G0_W = FRAME.R_GS.T
    est = WheelEstimator("RR", FRAME, arw_deg_per_rt_h=0.0, drift_correction=False)
    t = np.arange(0.0, 5.0, 0.01)
    noise = 0.01

    def noisy(W_S: np.ndarray, t0: float) -> tuple:
        tt, e, a = wheel_stream(W_S, t + t0, G0_W, 0.0)
        return tt, e + rng.normal(0.0, noise, e.shape), a

    est.push_block(*noisy(np.eye(3), 0.0))
    est.set_reference()
    # Right wheel, toe 0.1°, camber −0.3°, clamp runout 0.2° at phase 60°: heading + r·cos, camber + r·sin.
    r, ph = 0.2, math.radians(60.0)

    def wheel_pose(alpha: float) -> np.ndarray:
        a = math.radians(alpha) + ph
        return rotation_about(E_Z, 0.1 + r * math.cos(a)) @ rotation_about(E_X, -0.3 + r * math.sin(a))

    est.push_block(*noisy(wheel_pose(0.0), 20.0))
    r0 = est.capture_runout(0)
    # Each 200-sample window mean has 0.01°/√200 = 0.00071° per axis; a reading differences two.
    sigma_raw = math.sqrt(2.0) * noise / math.sqrt(200)
    assert r0.heading_sigma_deg == pytest.approx(sigma_raw, rel=0.15)
    assert abs(r0.heading_deg - (0.1 + r * math.cos(ph))) < 4 * sigma_raw
    assert not est.runout.ready and est.reading().heading_deg == r0.heading_deg  # nothing to compensate yet
    est.push_block(*noisy(wheel_pose(180.0), 40.0))
    est.capture_runout(1)
    assert est.runout.runout_heading_deg == pytest.approx(r * math.cos(ph), abs=4 * sigma_raw)
    assert est.runout.runout_camber_deg == pytest.approx(r * math.sin(ph), abs=4 * sigma_raw)
    reading = est.reading(position=1)
    # Compensated, the capture itself: the mean of the two captures. They share the reference window's error
    # (σ_raw²/2) and have their own (σ_raw²/2 each), so the truth is 0.75·σ_raw²; the nested model stated for
    # gyro errors (σ_lo² + (σ_hi² − σ_lo²)/4 ≈ σ_raw²) is the cautious side of it (issue 10: it was 1.5·σ_raw²).
    assert reading.heading_sigma_deg == pytest.approx(sigma_raw, rel=0.15)
    assert reading.camber_sigma_deg == pytest.approx(sigma_raw, rel=0.15)
    assert abs(reading.heading_deg - 0.1) < 4 * reading.heading_sigma_deg
    assert abs(reading.camber_deg + 0.3) < 4 * reading.camber_sigma_deg
    # Back at position 0 (same pose as the first capture): also compensated.
    est.push_block(*noisy(wheel_pose(0.0), 60.0))
    assert abs(est.reading(position=0).heading_deg - 0.1) < 4 * reading.heading_sigma_deg


def test_a_reading_in_transition_keeps_the_runout_removed() -> None:
    # The runout belongs to the wheel's position, not to the window's state: a window that cannot say
    # "still" for a moment (here a rattle that leaves its mean where it was) makes the reading invalid,
    # and its numbers stay compensated. They used to be the raw ones, off by the runout (0.17° of camber
    # here), which the caster sweep's pose of a still rear wheel took as a step of the wheel.
    G0_W = FRAME.R_GS.T
    est = WheelEstimator("RR", FRAME, arw_deg_per_rt_h=0.0, drift_correction=False)
    t = np.arange(0.0, 5.0, 0.01)
    est.push_block(*wheel_stream(np.eye(3), t, G0_W, 0.0))
    est.set_reference()
    r, ph = 0.2, math.radians(60.0)

    def wheel_pose(alpha: float) -> np.ndarray:
        a = math.radians(alpha) + ph
        return rotation_about(E_Z, 0.1 + r * math.cos(a)) @ rotation_about(E_X, -0.3 + r * math.sin(a))

    est.push_block(*wheel_stream(wheel_pose(0.0), t + 20.0, G0_W, 0.0))
    est.capture_runout(0)
    tt, e, a = wheel_stream(wheel_pose(180.0), t + 40.0, G0_W, 0.0)
    est.push_block(tt, e, a)
    est.capture_runout(1)
    still_reading = est.reading(position=1)
    assert still_reading.valid and abs(still_reading.camber_deg + 0.3) < 1e-3
    for k in range(20):  # ±0.2° of yaw, alternating: the window's mean stays, its spread does not
        est.push(45.0 + 0.01 * k, e[-1] + np.array([0.2 if k % 2 else -0.2, 0.0, 0.0]), a[-1])
    moving = est.reading(position=1)
    assert not est.stationary and not moving.valid
    assert moving.camber_deg == pytest.approx(still_reading.camber_deg, abs=1e-3)
    assert moving.heading_deg == pytest.approx(still_reading.heading_deg, abs=5e-3)


def test_wheel_estimator_validity_and_refusals() -> None:
    est = WheelEstimator("RL", FRAME)
    assert not est.reading().valid  # nothing yet
    with pytest.raises(EstimatorError, match="holds 0 of 200"):
        est.set_reference()
    t, e, a = still(0.0, 3.0)
    e[-50:, 0] += np.linspace(0, 1.0, 50)  # moving at the end
    with pytest.raises(EstimatorError, match="block is not still"):
        est.push_block(t, e, a)
    est.push_block(*still(0.0, 3.0))
    est.set_reference()
    r = est.reading()
    assert r.valid and r.heading_deg == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(r.heading_sigma_deg)  # correcting drift, but no period ≥ 3 s yet (2.99 s): unknown
    with pytest.raises(EstimatorError, match="unknown wheel"):
        WheelEstimator("XX", FRAME)
    with pytest.raises(EstimatorError, match="camber_source"):
        WheelEstimator("FL", FRAME, camber_source="laser")  # type: ignore[arg-type]
    with pytest.raises(EstimatorError, match="SensorFrame"):
        WheelEstimator("FL", np.eye(3))  # type: ignore[arg-type]
    assert isinstance(FRAME, SensorFrame)


def test_mean_error_includes_the_quantisation_bias() -> None:
    lsb = 180.0 / 32768.0
    t = np.arange(100) / RATE_HZ
    # Constant samples (σ = 0): the mean is off by where the truth sits in its step, RMS Δ/√12.
    w = window_estimate(t, np.zeros((100, 3)), np.tile(G_DOWN, (100, 1)))
    assert w.mean_error_about_deg(E_Z) == 0.0
    assert w.mean_error_about_deg(E_Z, lsb) == pytest.approx(lsb / math.sqrt(12.0), rel=0.01)
    # Seeded: quantised Gaussian samples, σ = 0.2 LSB, truth uniform within a step.
    rng = np.random.default_rng(12)
    errors, stated = [], []
    for _ in range(400):
        truth = rng.uniform(0.0, lsb)
        yaw = np.rint((truth + rng.normal(0.0, 0.2 * lsb, 100)) / lsb) * lsb
        w = window_estimate(t, np.column_stack([yaw, np.zeros(100), np.zeros(100)]), np.tile(G_DOWN, (100, 1)))
        errors.append(w.euler_mean_deg[0] - truth)
        stated.append(w.mean_error_about_deg(E_Z, lsb))
    rms = math.sqrt(np.mean(np.square(errors)))
    assert rms == pytest.approx(math.sqrt(np.mean(np.square(stated))), rel=0.15)
    assert rms > 3 * 0.2 * lsb / math.sqrt(100)  # far above the naive standard error σ/√n
    # Well-dithered samples (σ = 2 LSB): nothing but the standard error.
    yaw = np.rint(rng.normal(0.0, 2 * lsb, 100) / lsb) * lsb
    w = window_estimate(t, np.column_stack([yaw, np.zeros(100), np.zeros(100)]), np.tile(G_DOWN, (100, 1)))
    assert w.mean_error_about_deg(E_Z, lsb) == pytest.approx(w.sem_about_deg(E_Z), rel=1e-9)


def test_bias_prior_shrinks_a_noisy_fit_by_hand() -> None:
    # One noiseless-ARW period with σ_b from its residuals, prior σ_p = σ_b: the rate halves, σ falls by √2.
    t = np.arange(0.0, 5.0, 1.0)
    pattern = np.array([1.0, -2.0, 0.0, 2.0, -1.0]) * 0.01
    sigma_b = math.sqrt(1e-3 / 3 / 10)
    est = DriftEstimator(arw_deg_per_rt_h=0.0, bias_prior_deg_per_h=sigma_b * 3600.0)
    assert est.estimate() == (0.0, pytest.approx(sigma_b))  # only the prior: rate 0 ± prior
    est.add_period(t, 0.004 * t + pattern)
    rate, sigma = est.estimate()
    assert rate == pytest.approx(0.002, rel=1e-9)
    assert sigma == pytest.approx(sigma_b / math.sqrt(2.0), rel=1e-9)
    assert est.estimate(use_prior=False) == (pytest.approx(0.004), pytest.approx(sigma_b))
    with pytest.raises(EstimatorError, match="bias_prior_deg_per_h"):
        DriftEstimator(bias_prior_deg_per_h=float("nan"))


def test_wheel_estimator_camber_from_the_accelerometer() -> None:
    # Left wheel, camber 1.2° (top out), read from the accelerometer; the gyro is left level to show
    # that the accelerometer path does not use it. σ = accelerometer standard error / 1 g ⊕ calibration σ.
    rng = np.random.default_rng(21)
    est = WheelEstimator("FL", FRAME, camber_source="accel", calibration_sigma_deg=0.01, drift_correction=False)
    t = np.arange(0.0, 3.0, 0.01)
    e = np.zeros((t.size, 3))
    est.push_block(t, e, np.tile(FRAME.R_GS @ E_Z, (t.size, 1)))
    est.set_reference()
    up_S = np.array([0.0, -math.sin(math.radians(1.2)), math.cos(math.radians(1.2))])  # left: Rx(c)·e_z
    noise_g = 0.002
    accel = np.tile(FRAME.R_GS @ up_S, (t.size, 1)) + rng.normal(0.0, noise_g, (t.size, 3))
    est.push_block(t + 10.0, e, accel)
    r = est.reading()
    sem_deg = math.degrees(noise_g / math.sqrt(200))
    assert abs(r.camber_deg - 1.2) < 4 * sem_deg
    assert r.camber_sigma_deg == pytest.approx(math.hypot(sem_deg, 0.01), rel=0.05)
    # The same estimator's gyro-free heading is 0; overriding the correction changes nothing here.
    assert r.heading_deg == pytest.approx(0.0, abs=1e-9)
    assert est.reading(drift_correction=True).heading_deg == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------- the fast path against the pure math and a slow reference
#
# The streaming path computes eq. (1), the heading, the window deviations and the open drift fit with
# optimised twins and running sums; here they are held to toecan.geometry / toecan.calibration /
# fit_drift_period, and the whole WheelEstimator to a reference that recomputes everything from all
# samples the obvious way, on seeded streams.


# (the scalar twins of toecan.geometry / toecan.calibration are held equal to them in test_geometry_twins.py)


def reference_deviations_deg(R_mean: np.ndarray, Rs: np.ndarray) -> np.ndarray:
    axis, angle = axis_angle(np.swapaxes(R_mean, -1, -2) @ Rs, degrees=True)
    return axis * np.asarray(angle)[..., None]


@pytest.mark.parametrize("kind", ["still", "constant", "sweep", "tumble", "short"])
def test_window_statistics_equal_the_reference_spelled_out(kind: str) -> None:
    rng = np.random.default_rng(37)
    n = {"short": 2}.get(kind, 150)
    t = 1.7e9 + np.cumsum(rng.uniform(0.0095, 0.0105, n))
    e = np.tile([170.0, 3.0, -2.0], (n, 1))
    if kind == "still":
        e = e + rng.normal(0.0, 0.003, e.shape)
    elif kind == "sweep":  # a transfer: 40° of yaw across the window
        e[:, 0] += np.linspace(-20.0, 20.0, n) + rng.normal(0.0, 0.003, n)
    elif kind == "tumble":  # deviations beyond 90°: axis_angle's own branch
        e = np.column_stack([np.linspace(-170, 170, n), rng.uniform(-80, 80, n), rng.uniform(-170, 170, n)])
    a = np.tile([0.01, -0.02, 0.999], (n, 1)) + (0.0 if kind == "constant" else rng.normal(0.0, 5e-4, (n, 3)))
    got = window_estimate(t, e, a)
    want = reference_window(t, euler_to_matrix(*e.T), a)
    assert got.n == want["n"] and got.t_mean_s == want["t_mean_s"]
    for name in ("R_mean", "euler_mean_deg", "accel_mean_g", "accel_std_g", "cov_deg2"):
        np.testing.assert_allclose(getattr(got, name), want[name], rtol=1e-9, atol=1e-12, err_msg=name)
    assert got.spread_deg == pytest.approx(want["spread_deg"], rel=1e-9, abs=1e-12)
    assert got.trend_deg == pytest.approx(want["trend_deg"], rel=1e-9, abs=1e-12)


def test_running_line_equals_fit_drift_period_seeded() -> None:
    rng = np.random.default_rng(34)
    for arw in (None, 0.0, 0.3):
        for n in (3, 4, 50, 3000):
            t = 1.7e9 + np.cumsum(rng.uniform(0.009, 0.011, n))  # epoch seconds, jittered 100 Hz
            h = 0.2 + 0.003 * (t - t[0]) + np.cumsum(rng.normal(0, 0.0005, n)) + rng.normal(0, 0.003, n)
            line = _RunningLine()
            for tk, hk in zip(t.tolist(), h.tolist()):
                line.add(tk, hk)
            ref = fit_drift_period(t, h, arw)
            est = DriftEstimator(arw, min_duration_s=1e-6, trim_s=0.0)
            for tk, hk in zip(t.tolist(), h.tolist()):
                est.push(tk, hk, True)
            est.push(float(t[-1]) + 1.0, 0.0, True)  # the trim moves the last sample into the open period
            got = est._open_period()
            assert got is not None and got.n == n and got.t_start_s == ref.t_start_s and got.t_end_s == ref.t_end_s
            assert got.rate_deg_per_s == pytest.approx(ref.rate_deg_per_s, rel=1e-9, abs=1e-15)
            assert got.sigma_deg_per_s == pytest.approx(ref.sigma_deg_per_s, rel=1e-9)
            assert got.rms_residual_deg == pytest.approx(ref.rms_residual_deg, rel=1e-9)
            assert got.arw_deg_per_rt_h == pytest.approx(ref.arw_deg_per_rt_h, rel=1e-9, abs=1e-12)
    exact = _RunningLine()
    for k in range(100):
        tk = 1.7e9 + k * 0.01
        exact.add(tk, 1.0 + 0.004 * (tk - 1.7e9))
    assert exact.slope == pytest.approx(0.004, rel=1e-9) and exact.residual_ss < 1e-20  # no cancellation


def _random_walk_period(rng: np.random.Generator, n: int, q_deg_per_rt_s: float) -> tuple[np.ndarray, np.ndarray]:
    t = 1.7e9 + np.cumsum(rng.uniform(0.009, 0.011, n))  # epoch seconds, jittered 100 Hz
    h = 0.001 * (t - t[0]) + np.cumsum(rng.normal(0, q_deg_per_rt_s * 0.1, n)) + rng.normal(0, 0.003, n)
    return t, h


def test_a_long_open_period_keeps_bounded_memory_and_its_arw_estimate_stays_close_to_the_exact_one() -> None:
    """Issue 13/14: the open period kept every sample and its ARW estimate read them all per reading.

    Now it keeps at most 2·keep samples (a thinned sub-series beyond that); the line stays exact, and the
    ARW estimate stays within a few per cent of the all-samples figure (whose own scatter is tens of %).
    """
    rng = np.random.default_rng(41)
    keep, n = 1024, 40000
    for _ in range(3):
        t, h = _random_walk_period(rng, n, 0.05 / 60.0)
        p = _OpenPeriod(keep)
        for tk, hk in zip(t.tolist(), h.tolist()):
            p.add(tk, hk)
            assert len(p.t) < 2 * keep  # bounded at every step, not only at the end
        assert len(p) == n and p.stride > 1 and not p.exact
        ref = fit_drift_period(t, h)
        assert p.line.slope == pytest.approx(ref.rate_deg_per_s, rel=1e-9)
        assert p.arw_q() * 60.0 == pytest.approx(ref.arw_deg_per_rt_h, rel=0.05)
        np.testing.assert_array_equal(p.samples()[0], t[::p.stride][:len(p.t)])  # an even sub-series


def test_a_thinned_period_closes_with_the_line_of_all_its_samples() -> None:
    rng = np.random.default_rng(42)
    t, h = _random_walk_period(rng, 30000, 0.05 / 60.0)
    est = DriftEstimator(None, min_duration_s=1.0, trim_s=0.0)
    est._period = _OpenPeriod(512)  # a small store, so that 30,000 samples are thinned several times
    for tk, hk in zip(t.tolist(), h.tolist()):
        est.push(tk, hk, True)
    est.push(float(t[-1]) + 1.0, 0.0, True)  # the trim moves the last sample into the open period
    est.push(float(t[-1]) + 2.0, 0.0, False)  # motion: the period closes
    (p,) = est.periods
    ref = fit_drift_period(t, h)
    assert p.n == len(t) and p.t_start_s == ref.t_start_s and p.t_end_s == ref.t_end_s
    assert p.rate_deg_per_s == pytest.approx(ref.rate_deg_per_s, rel=1e-9)
    assert p.rms_residual_deg == pytest.approx(ref.rms_residual_deg, rel=1e-9)
    assert p.arw_deg_per_rt_h == pytest.approx(ref.arw_deg_per_rt_h, rel=0.1)
    assert p.sigma_deg_per_s == pytest.approx(ref.sigma_deg_per_s, rel=0.1)


def test_the_open_period_refuses_a_store_too_small() -> None:
    with pytest.raises(ValueError, match="keep"):
        _OpenPeriod(4)


def reference_window(t: np.ndarray, Rs: np.ndarray, a: np.ndarray) -> dict:
    """A window's statistics spelled out with toecan.geometry, as the estimators first computed them."""
    R_mean = mean_rotation(Rs)
    d = reference_deviations_deg(R_mean, Rs)
    centred = d - d.mean(axis=0)
    n, duration = len(t), float(t[-1] - t[0])
    trend = 0.0
    if n >= 3 and duration > 0.0:
        tc = t - t.mean()
        trend = float(np.linalg.norm((tc @ centred) / float(tc @ tc)) * duration)
    return dict(
        n=n, t_mean_s=float(t.mean()), R_mean=R_mean, euler_mean_deg=matrix_to_euler(R_mean),
        accel_mean_g=a.mean(axis=0), accel_std_g=a.std(axis=0, ddof=1),
        spread_deg=float(np.sqrt(np.mean(np.sum(centred**2, axis=1)))), trend_deg=trend,
        cov_deg2=(centred.T @ centred) / (n - 1) if n > 1 else np.zeros((3, 3)),
    )


def reference_mean_error(w: dict, axis: np.ndarray, res: float) -> float:
    u = axis / np.linalg.norm(axis)
    std = math.sqrt(max(float(u @ w["cov_deg2"] @ u), 0.0))
    m = np.arange(1, 40)
    bias2 = float(np.sum(np.exp(-4.0 * math.pi**2 * m**2 * (std / res) ** 2) / (2.0 * math.pi**2 * m**2))) * res**2
    return math.sqrt((std / math.sqrt(w["n"])) ** 2 + bias2)


class ReferenceWheel:
    """The wheel estimator the slow, obvious way: every statistic recomputed from all samples kept.

    Stationarity checked every check interval over the samples of the last ``settle_s``; the drift
    periods refitted with fit_drift_period from lists; headings by calibration.heading_deg per sample.
    """

    def __init__(self, wheel: str, frame: SensorFrame, *, window: int, settle_s: float, arw: float | None,
                 prior: float | None, min_period_s: float, camber_source: str, correct: bool) -> None:
        self.side = "left" if wheel in ("FL", "RL") else "right"
        self.frame, self.N, self.settle_s, self.arw, self.prior = frame, window, settle_s, arw, prior
        self.min_period_s, self.camber_source, self.correct = min_period_s, camber_source, correct
        self.t: list[float] = []
        self.R: list[np.ndarray] = []
        self.a: list[np.ndarray] = []
        self.still, self.last_check = False, None
        self.periods: list = []
        self.open_t: list[float] = []
        self.open_h: list[float] = []
        self.pending: list[tuple[float, float]] = []
        self.open = False
        self.anchor = None
        self.R_ref = self.t_ref = self.up = self.ref = None

    def _arrays(self, sel: slice | np.ndarray) -> tuple:
        return np.array(self.t)[sel], np.array(self.R)[sel], np.array(self.a)[sel]

    def window(self) -> dict:
        return reference_window(*self._arrays(slice(-self.N, None)))

    def push(self, t: float, e: np.ndarray, a: np.ndarray) -> None:
        R = euler_to_matrix(*e)
        self.t.append(t), self.R.append(R), self.a.append(np.asarray(a, float))
        if self.last_check is None or t - self.last_check >= 0.1 - 1e-9:
            self.last_check = t
            tt = np.array(self.t)
            sel = tt >= t - self.settle_s - 1e-9
            if tt[sel][-1] - tt[sel][0] < 0.9 * self.settle_s or sel.sum() < 3:
                self.still = False
            else:
                w = reference_window(*self._arrays(sel))
                self.still = w["spread_deg"] <= 0.03 and w["trend_deg"] <= 0.05
        if self.still:
            if self.anchor is None:
                self.anchor = R
            up = self.up if self.up is not None else self.anchor @ self.frame.k
            self._drift_push(t, float(heading_deg(self.frame, self.anchor, R, up)), True)
        else:
            self.anchor = None
            self._drift_push(t, 0.0, False)

    def _drift_push(self, t: float, h: float, still: bool) -> None:
        if still:
            self.open = True
            self.pending.append((t, h))
            while self.pending and self.pending[0][0] < t - self.settle_s:
                tp, hp = self.pending.pop(0)
                self.open_t.append(tp), self.open_h.append(hp)
        elif self.open:
            if len(self.open_t) >= 3 and self.open_t[-1] - self.open_t[0] >= self.min_period_s:
                self.periods.append(fit_drift_period(self.open_t, self.open_h, self.arw))
            self.open_t, self.open_h, self.pending, self.open = [], [], [], False

    def all_periods(self) -> list:
        p = list(self.periods)
        if len(self.open_t) >= 3 and self.open_t[-1] - self.open_t[0] >= self.min_period_s:
            p.append(fit_drift_period(self.open_t, self.open_h, self.arw))
        return p

    def drift(self) -> tuple[float, float]:
        rates = [p.rate_deg_per_s for p in self.all_periods()]
        sig = [p.sigma_deg_per_s for p in self.all_periods()]
        if self.prior is not None:
            rates.append(0.0), sig.append(self.prior / 3600.0)
        if not rates:
            return 0.0, math.nan
        r, s = np.array(rates), np.array(sig)
        w = 1.0 / s**2
        return float(w @ r / w.sum()), float(1.0 / math.sqrt(w.sum()))

    def arw_used(self) -> float:
        if self.arw is not None:
            return self.arw
        periods = self.all_periods()
        if not periods:
            return 0.0
        d = np.array([p.duration_s for p in periods])
        return float(math.sqrt(d @ np.array([p.arw_deg_per_rt_h**2 for p in periods]) / d.sum()))

    def set_reference(self, up: np.ndarray | None = None) -> None:
        w = self.window()
        up = w["R_mean"] @ self.frame.k if up is None else up / np.linalg.norm(up)
        self.R_ref, self.t_ref, self.up, self.ref = w["R_mean"], w["t_mean_s"], up, w

    def reading(self) -> WheelReading:
        w, ref, res, f = self.window(), self.ref, EULER_DEG_PER_LSB, self.frame
        dt = w["t_mean_s"] - self.t_ref
        h = float(heading_deg(f, self.R_ref, w["R_mean"], self.up))
        rate, rate_sigma = self.drift()
        q = self.arw_used() / 60.0
        var_h = reference_mean_error(ref, f.k, res) ** 2 + reference_mean_error(w, f.k, res) ** 2 + q * q * abs(dt)
        if self.correct:
            h -= rate * dt
            var_h += (rate_sigma * dt) ** 2
        elif self.prior is not None:
            var_h += (self.prior / 3600.0 * dt) ** 2
        if self.camber_source == "gyro":
            c = float(camber_deg(f, w["R_mean"].T @ self.up, self.side))
            var_c = reference_mean_error(ref, f.i, res) ** 2 + reference_mean_error(w, f.i, res) ** 2 + q * q * abs(dt)
            if self.prior is not None:  # the roll drift is not corrected (issue 10)
                var_c += (self.prior / 3600.0 * dt) ** 2
        else:
            c = float(camber_deg(f, w["accel_mean_g"], self.side))
            sem_lat = float(np.linalg.norm(w["accel_std_g"] / math.sqrt(w["n"]) * np.abs(f.j)))
            var_c = math.degrees(sem_lat / float(np.linalg.norm(w["accel_mean_g"]))) ** 2
        valid = len(self.t) >= self.N and self.still
        return WheelReading(float(wrap_deg(h)), c, math.sqrt(var_h), math.sqrt(var_c), valid=bool(valid))


def seeded_stream(rng: np.random.Generator, quantise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Fixture (still, drifting), a transfer, the wheel, a knock, still again; epoch-second times, 100 Hz jittered.

    Returns t, euler, accel and the index where the reference is taken.
    """
    n = 3600
    t = 1.7e9 + np.cumsum(rng.uniform(0.0095, 0.0105, n))
    s = t - t[0]
    G0_W = FRAME.R_GS.T
    yaw = 0.003 * s + np.cumsum(rng.normal(0.0, 0.3 / 60.0 * math.sqrt(0.01), n))  # drift and ARW
    W = np.repeat(np.eye(3)[None], n, axis=0)
    moving = (s >= 8.0) & (s < 11.0)
    W[moving] = rotation_about(E_Z, 40.0 * np.sin(math.pi * (s[moving] - 8.0) / 3.0))
    W[s >= 11.0] = rotation_about(E_Z, 0.12) @ rotation_about(E_X, -0.6)
    knock = s >= 25.0
    W[knock] = W[knock] @ rotation_about(E_Y, 0.2)
    R = G0_W @ W @ FRAME.R_GS.T
    e = matrix_to_euler(R)
    e[:, 0] += yaw
    e += rng.normal(0.0, 0.003, e.shape)
    if quantise:
        e = np.rint(e / EULER_DEG_PER_LSB) * EULER_DEG_PER_LSB
    up_G = np.einsum("nji,j->ni", W @ FRAME.R_GS.T, E_Z)
    a = up_G + rng.normal(0.0, 0.0005, up_G.shape)
    return t, e, a, int(np.argmax(s >= 5.0))


@pytest.mark.parametrize(
    ("arw", "prior", "camber_source", "correct", "quantise", "up_tilt_deg"),
    [(None, None, "gyro", True, True, None), (0.3, 10.0, "gyro", True, False, 2.0),
     (None, 3.0, "accel", False, True, None)],
)
def test_streaming_wheel_estimator_equals_the_slow_reference(arw: float | None, prior: float | None,
        camber_source: str, correct: bool, quantise: bool, up_tilt_deg: float | None) -> None:
    rng = np.random.default_rng(35)
    t, e, a, at_ref = seeded_stream(rng, quantise)
    kw = dict(window=150, settle_s=1.5, arw=arw, prior=prior, min_period_s=3.0, camber_source=camber_source,
              correct=correct)
    ref = ReferenceWheel("FL", FRAME, **kw)  # type: ignore[arg-type]
    est = WheelEstimator("FL", FRAME, window_samples=150, settle_s=1.5, arw_deg_per_rt_h=arw,
                         bias_prior_deg_per_h=prior, camber_source=camber_source, drift_correction=correct)  # type: ignore[arg-type]
    compared = set()
    for k in range(len(t)):
        ref.push(float(t[k]), e[k], a[k])
        est.push(float(t[k]), tuple(e[k].tolist()), tuple(a[k].tolist()))  # as the master's samples come
        assert est.stationary == ref.still, k
        if k == at_ref:  # (a given vertical, as re-anchoring gives, changes the open period's headings)
            assert est.stationary
            up = None if up_tilt_deg is None else rotation_about(E_X, up_tilt_deg) @ ref.window()["R_mean"] @ FRAME.k
            ref.set_reference(up)
            est.set_reference(up)
        if k > at_ref and k % 23 == 0:
            want, got = ref.reading(), est.reading()
            assert got.valid == want.valid, k
            assert got.heading_deg == pytest.approx(want.heading_deg, abs=1e-10), k
            assert got.camber_deg == pytest.approx(want.camber_deg, abs=1e-10), k
            assert got.heading_sigma_deg == pytest.approx(want.heading_sigma_deg, rel=1e-9, nan_ok=True), k
            assert got.camber_sigma_deg == pytest.approx(want.camber_sigma_deg, rel=1e-9), k
            assert est.drift.estimate() == pytest.approx(ref.drift(), rel=1e-9, abs=1e-15, nan_ok=True), k
            assert est.drift.arw_estimate_deg_per_rt_h == pytest.approx(ref.arw_used(), rel=1e-9), k
            compared.add((got.valid, len(ref.periods), bool(ref.open_t)))
    # the stream went through what it is meant to: closed and open drift periods, valid and invalid readings
    assert (True, 1, True) in compared and (False, 1, False) in compared and (True, 2, True) in compared


def test_wheels_streamed_together_equal_each_streamed_alone() -> None:
    # The master pushes the four wheels of a SYNC through a WheelBank, which runs their due stationarity checks
    # in one batch and computes the windows together before a reading: the same answers as wheel by wheel.
    rng = np.random.default_rng(39)
    streams = [seeded_stream(rng, quantise=True) for _ in range(4)]
    for k in (1, 2):  # three wheels on the same SYNC times (equal window lengths), one on times of its own
        streams[k] = (streams[0][0], *streams[k][1:])
    wheels = ("FL", "FR", "RL", "RR")
    alone = [WheelEstimator(w, FRAME, window_samples=150, settle_s=1.5) for w in wheels]
    together = [WheelEstimator(w, FRAME, window_samples=150, settle_s=1.5) for w in wheels]
    bank = WheelBank(wheels)
    for w, est in zip(wheels, together):
        bank.install(w, est)
    batches = 0
    for k in range(len(streams[0][0])):
        for est, (t, e, a, _) in zip(alone, streams):
            est.push(float(t[k]), tuple(e[k].tolist()), tuple(a[k].tolist()))
        judged = [est.detector.last for est in together]
        refused = bank.push({w: (float(t[k]), tuple(e[k].tolist()), tuple(a[k].tolist()))
                             for w, (t, e, a, _) in zip(wheels, streams)})
        assert refused == {}
        batches += sum(est.detector.last is not j for est, j in zip(together, judged)) > 1
        for i, (*_, at_ref) in enumerate(streams):
            if k == at_ref:
                alone[i].set_reference()
                together[i].set_reference()
        assert [e.stationary for e in together] == [e.stationary for e in alone], k
        if k % 31 == 0:
            bank.refresh()
            for x, y in zip(together, alone):
                got, want = x.reading(), y.reading()
                assert got.valid == want.valid
                assert got.heading_deg == pytest.approx(want.heading_deg, abs=1e-12, nan_ok=True)
                assert got.camber_deg == pytest.approx(want.camber_deg, abs=1e-12, nan_ok=True)
                assert got.heading_sigma_deg == pytest.approx(want.heading_sigma_deg, rel=1e-9, nan_ok=True)
                wx, wy = x.window.estimate(), y.window.estimate()
                assert wx.spread_deg == pytest.approx(wy.spread_deg, rel=1e-9, abs=1e-15)
                np.testing.assert_allclose(wx.cov_deg2, wy.cov_deg2, rtol=1e-9, atol=1e-15)
    assert batches > 100  # checks did fall due together
    # a sample the estimators refuse costs its wheel that sample only: the others are taken
    n = [len(est.window) for est in together]
    t_next = float(streams[0][0][-1]) + 1.0
    refused = bank.push({"FL": (t_next, (math.nan, 0.0, 0.0), (0.0, 0.0, 1.0)),
                         "FR": (t_next, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))})
    assert set(refused) == {"FL"} and "not finite" in str(refused["FL"])
    assert len(together[0].window) == n[0] and together[1].window.rows()[-1, 0] == t_next


def test_the_estimators_and_their_twins_import_no_can_library() -> None:
    # Pure math, free of CAN: the estimators take one constant from toecan.protocol (the bus LSB), not its codecs.
    import subprocess
    import sys

    code = ("import sys, toecan.estimators, toecan.geometry_twins; "
            "print(sorted(m for m in ('can', 'canopen', 'cantools', 'toecan.master', 'toecan.node') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
