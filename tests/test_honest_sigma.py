"""Issue 10: camber from gravity in the wheel estimator, and σ that say what they cover (runout, quantisation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toecan.alignment import WheelReading
from toecan.calibration import estimate_z_axis, fit_gravity_reference, sensor_frame
from toecan.estimators import EstimatorError, RunoutCompensator, WheelEstimator, window_estimate
from toecan.estimators.runout import _sigma
from toecan.master import ConfigError, MasterConfig
from toecan.protocol import EULER_DEG_PER_LSB
from toecan.sim import GRADES, SimulatedSensor


def _calibrated(grade, seed: int, quantize: bool = True):
    """A sensor calibrated by the recommended 5 poses: (sensor, frame, gravity reference)."""
    sen = SimulatedSensor(grade, seed=seed, quantize=quantize)
    sen.advance(0.5)
    poses, accels = [], []
    for k in range(5):
        if k:
            sen.turn(90.0, duration_s=1.0)
            sen.advance(1.5)
        b = sen.read(200)
        w = window_estimate(b.t_s, b.euler_deg, b.accel_g)
        poses.append(w.euler_mean_deg)
        accels.append(w.accel_mean_g)
    est = estimate_z_axis(np.array(poses))
    return sen, sensor_frame(est.k), fit_gravity_reference(np.array(poses), np.array(accels), est.k)


def _on_wheel(sen: SimulatedSensor, est: WheelEstimator, camber: float, wheel_s: float = 10.0) -> None:
    sen.place_in_fixture(duration_s=2.0)
    sen.advance(2.5)
    b = sen.read(1000)
    est.push_block(b.t_s, b.euler_deg, b.accel_g)
    est.set_reference()
    sen.mount("FL", 0.1, camber, duration_s=3.0)
    sen.advance(5.0)
    b = sen.read(int(wheel_s * 100))
    est.push_block(b.t_s, b.euler_deg, b.accel_g)


def test_gravity_camber_removes_the_accelerometer_bias_the_raw_vector_keeps() -> None:
    grade = GRADES["ideal"].replace(accel_bias_g=0.01)  # 10 mg of bias and nothing else
    for source, limit in (("gravity", 2e-4), ("accel", None)):
        sen, frame, ref = _calibrated(grade, seed=4, quantize=False)  # the bias alone, no bus steps
        est = WheelEstimator("FL", frame, camber_source=source, gravity_reference=ref, drift_correction=False)
        _on_wheel(sen, est, camber=-1.2)
        err = est.reading().camber_deg - (-1.2)
        if limit is not None:
            assert abs(err) < limit
        else:
            assert abs(err) > 0.1  # the raw accelerometer vector: the bias tilts it by ~0.5°


def test_gravity_camber_falls_back_to_the_gyro_without_a_reference() -> None:
    sen, frame, _ = _calibrated("ideal", seed=2)
    est = WheelEstimator("FL", frame, camber_source="gravity", gravity_reference=None)
    gyro = WheelEstimator("FL", frame, camber_source="gyro")
    sen2, _, _ = _calibrated("ideal", seed=2)
    _on_wheel(sen, est, camber=0.4)
    _on_wheel(sen2, gyro, camber=0.4)
    assert est.reading().camber_deg == pytest.approx(gyro.reading().camber_deg, abs=1e-12)
    assert math.isnan(est.reading().camber_common_sigma_deg)


def test_gravity_camber_averages_the_whole_still_period() -> None:
    """Gravity does not drift: a longer still period on the wheel gives a smaller σ (the window alone would not)."""
    sigmas = []
    for wheel_s in (2.5, 20.0):
        sen, frame, ref = _calibrated("consumer", seed=8)
        est = WheelEstimator("FL", frame, camber_source="gravity", gravity_reference=ref,
                             bias_prior_deg_per_h=None, accel_noise_g=GRADES["consumer"].accel_noise_g)
        _on_wheel(sen, est, camber=-0.5, wheel_s=wheel_s)
        r = est.reading()
        assert 0.0 < r.camber_common_sigma_deg <= r.camber_sigma_deg
        sigmas.append(r.camber_sigma_deg)
    assert sigmas[1] < 0.8 * sigmas[0]


def test_gyro_camber_sigma_carries_the_turn_on_bias_over_the_transfer() -> None:
    sen, frame, _ = _calibrated("ideal", seed=3)
    est = WheelEstimator("FL", frame, camber_source="gyro", bias_prior_deg_per_h=36.0)  # 0.01 °/s
    _on_wheel(sen, est, camber=0.2)
    dt = est.window.estimate().t_mean_s - est.t_ref_s
    assert dt > 10.0
    assert est.reading().camber_sigma_deg >= 0.01 * dt * 0.999


def test_new_options_are_checked() -> None:
    _, frame, _ = _calibrated("ideal", seed=1)
    with pytest.raises(EstimatorError, match="camber_source"):
        WheelEstimator("FL", frame, camber_source="laser")  # type: ignore[arg-type]
    with pytest.raises(EstimatorError, match="gravity_reference"):
        WheelEstimator("FL", frame, gravity_reference="level")  # type: ignore[arg-type]
    with pytest.raises(EstimatorError, match="accel_noise_g"):
        WheelEstimator("FL", frame, accel_noise_g=-1.0)
    for name in ("gyro_scale_ppm", "gyro_cross_axis_ppm", "accel_noise_g", "euler_noise_deg"):
        with pytest.raises(ConfigError, match=name):
            MasterConfig(**{name: -1.0})
    with pytest.raises(ConfigError, match="camber_source"):
        MasterConfig(camber_source="laser")  # type: ignore[arg-type]
    assert MasterConfig().camber_source == "gravity"


# ----------------------------------------------------------------------------- runout σ


def test_runout_sigma_nested_errors_by_monte_carlo() -> None:
    """Gyro-like errors: the later capture carries the earlier one's error plus an increment."""
    rng = np.random.default_rng(3)
    e0 = rng.normal(0.0, 1.0, 200_000)
    e1 = e0 + rng.normal(0.0, math.sqrt(3.0), e0.size)  # σ1 = 2
    er = e1 + rng.normal(0.0, 1.0, e0.size)  # a later reading at position 1: σ = √5
    assert _sigma(1.0, 2.0, math.nan, 1, None) == pytest.approx(np.std((e0 + e1) / 2), rel=0.01)
    assert _sigma(1.0, 2.0, math.nan, 1, math.sqrt(5.0)) == pytest.approx(np.std(er - (e1 - e0) / 2), rel=0.01)
    assert _sigma(1.0, 2.0, math.nan, 0, math.sqrt(5.0)) == pytest.approx(np.std(er - (e0 - e1) / 2), rel=0.01)


def test_runout_sigma_common_errors_by_monte_carlo() -> None:
    """Gravity-like errors: a shared reference error plus each reading's own noise."""
    rng = np.random.default_rng(5)
    c = rng.normal(0.0, 1.0, 200_000)
    e0, e1, er = (c + rng.normal(0.0, 2.0, c.size) for _ in range(3))
    s = math.sqrt(5.0)
    assert _sigma(s, s, 1.0, 0, None) == pytest.approx(np.std((e0 + e1) / 2), rel=0.01)
    assert _sigma(s, s, 1.0, 1, s) == pytest.approx(np.std(er - (e1 - e0) / 2), rel=0.01)


def test_compensated_reading_states_the_mean_of_the_captures() -> None:
    rc = RunoutCompensator()
    r0 = WheelReading(1.0, -0.5, 0.01, 0.02, camber_common_sigma_deg=0.01)
    r1 = WheelReading(1.2, -0.3, 0.02, 0.02, camber_common_sigma_deg=0.01)
    rc.add(0, r0)
    rc.add(1, r1)
    out = rc.compensate(r1, 1)  # the capture itself: the mean of the two
    assert out.heading_deg == pytest.approx(1.1) and out.camber_deg == pytest.approx(-0.4)
    assert out.heading_sigma_deg == pytest.approx(math.sqrt(0.01**2 + (0.02**2 - 0.01**2) / 4))
    assert out.camber_sigma_deg == pytest.approx(math.sqrt(0.01**2 + 2 * (0.02**2 - 0.01**2) / 4))
    assert out.camber_common_sigma_deg == pytest.approx(0.01)


# ----------------------------------------------------------------------------- quantisation


def test_quantisation_bias_uses_the_known_noise_when_given() -> None:
    lsb = EULER_DEG_PER_LSB
    t = np.arange(200) / 100.0
    e = np.zeros((200, 3))
    e[:100, 0] = lsb  # samples flipping between two steps: spread ≈ Δ/2, yet an undithered sensor
    w = window_estimate(t, e, np.tile([0.0, 0.0, 1.0], (200, 1)))
    z = np.array([0.0, 0.0, 1.0])
    plain = w.sem_about_deg(z)
    assert w.mean_error_about_deg(z, lsb, noise_deg=0.01) == pytest.approx(plain, rel=1e-6)  # dithered: no bias
    assert w.mean_error_about_deg(z, lsb, noise_deg=0.0) > plain + 0.001  # Δ/√12 of bias on top
    # from the window's spread alone the flipping looks like dithering: no bias is stated
    assert w.mean_error_about_deg(z, lsb) == pytest.approx(plain, rel=1e-3)


def test_gravity_camber_of_an_error_free_accelerometer_is_exact_and_fuses_without_dividing_by_zero() -> None:
    sen, frame, ref = _calibrated("ideal", seed=6, quantize=False)  # no noise, no bus steps: gravity σ = 0
    est = WheelEstimator("FL", frame, camber_source="gravity", gravity_reference=ref, bias_prior_deg_per_h=3.0,
                         accel_resolution_g=0.0, resolution_deg=0.0)
    _on_wheel(sen, est, camber=0.7)
    r = est.reading()
    assert r.camber_sigma_deg < 1e-9 and r.camber_deg == pytest.approx(0.7, abs=1e-6)


def test_window_std_of_constant_samples_is_zero_not_nan() -> None:
    """Rounding left a −3e-44 variance for constant samples, and its square root NaN (the error budget's
    noise-free rows then had a NaN quantisation floor)."""
    w = window_estimate(np.arange(200) / 100.0, np.tile([10.0, 1.0, -2.0], (200, 1)), np.tile([0.0, 0.0, 1.0], (200, 1)))
    assert np.all(np.isfinite(w.std_deg)) and np.all(w.std_deg == 0.0)
