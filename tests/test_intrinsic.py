"""The intrinsic IMU calibration (toecan.intrinsic) against known matrices.

Two kinds of data: an exact physics generator here (the gyro integrates
(I + M)·dθ + b·dt sample by sample, the accelerometer reports
(I + M_a)·f + b_a), on which the fit must be exact; and the simulator's faces
procedure per grade, on which each parameter must lie within 3σ of the truth
(in the fit's gauge, ``gauge_truth``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from toecan.geometry import euler_to_matrix, matrix_to_euler
from toecan.intrinsic import (
    IntrinsicCalibrationError,
    OrientationCorrector,
    calibrate_recording,
    faces_procedure,
    fit_intrinsic,
    gauge_truth,
    still_pose,
)
from toecan.sim import ACCEL_LSB_G, EULER_LSB_DEG, GRADES, SimulatedSensor
from toecan.sim.motion import matrix_to_rotvec, rotvec_to_matrix
from toecan.sim.technician import record_still_poses

RATE = 100.0
UP = np.array([0.0, 0.0, 1.0])


def physics_recording(M, M_a, b_a, b_g_deg_per_h, *, poses: int = 18, seed: int = 0, rate: float = RATE):
    """Still poses joined by fixed-axis rotations, the gyro integrated exactly: (t, euler, accel, windows, R_true)."""
    rng = np.random.default_rng(seed)
    R_true = [np.eye(3)]
    for _ in range(poses - 1):
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        R_true.append(R_true[-1] @ rotvec_to_matrix(n * math.radians(rng.uniform(40, 100)) * rng.choice([-1, 1])))
    F, Fa = np.eye(3) + M, np.eye(3) + M_a
    bg = np.asarray(b_g_deg_per_h, float) * math.radians(1.0) / 3600.0
    R_m = np.eye(3)
    ts, Rs, acc, truth, windows = [], [], [], [], []
    t = 0.0
    for k, Rt in enumerate(R_true):
        start = len(ts)
        for _ in range(int(2 * rate)):
            t += 1 / rate
            R_m = R_m @ rotvec_to_matrix(bg / rate)
            ts.append(t), Rs.append(R_m.copy()), acc.append(Fa @ Rt.T @ UP + b_a), truth.append(Rt)
        windows.append((start, len(ts)))
        if k + 1 < len(R_true):
            v = matrix_to_rotvec(Rt.T @ R_true[k + 1])
            steps = int(2 * rate)
            for i in range(steps):
                t += 1 / rate
                R_m = R_m @ rotvec_to_matrix(F @ (v / steps) + bg / rate)
                Ri = Rt @ rotvec_to_matrix(v * (i + 1) / steps)
                ts.append(t), Rs.append(R_m.copy()), acc.append(Fa @ Ri.T @ UP + b_a), truth.append(Ri)
    return np.array(ts), matrix_to_euler(np.array(Rs)), np.array(acc), windows, np.array(truth)


def unit_errors(seed: int, scale: float = 1e-2):
    rng = np.random.default_rng(seed)
    return scale * rng.standard_normal((3, 3)), scale * rng.standard_normal((3, 3)), 2 * scale * rng.standard_normal(3)


# ------------------------------------------------------------------ exact data


@pytest.mark.parametrize("seed", [1, 2])
def test_noiseless_physics_data_recovers_every_parameter(seed: int) -> None:
    M, M_a, b_a = unit_errors(seed)
    b_g = [10.0, -5.0, 3.0]
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, b_g, seed=seed)
    cal = calibrate_recording(t, e, a, windows, path_stride=1)
    C_g, C_a, _ = gauge_truth(M, M_a)
    assert np.abs(cal.gyro_matrix - C_g).max() < 1e-9
    assert np.abs(cal.accel_matrix - C_a).max() < 1e-9
    assert np.abs(cal.accel_bias_g - b_a).max() < 1e-9
    assert np.abs(cal.gyro_bias_deg_per_h - b_g).max() < 1e-5  # °/h: 1e-5 °/h ≈ 5e-11 rad/s
    np.testing.assert_allclose(cal.gyro_matrix, cal.gyro_matrix.T, atol=0)  # the gauge
    # the gyro's M in this gauge is the symmetric part the data can see
    np.testing.assert_allclose(cal.scale_factor_matrix, np.linalg.inv(C_g) - np.eye(3), atol=1e-12)


def test_gauge_truth_is_a_polar_decomposition() -> None:
    M, M_a, _ = unit_errors(3)
    C_g, C_a, U = gauge_truth(M, M_a)
    np.testing.assert_allclose(U.T @ U, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(C_g, C_g.T, atol=1e-15)
    np.testing.assert_allclose(C_g @ (np.eye(3) + M), U, atol=1e-12)  # corrected increments = U·dθ
    np.testing.assert_allclose(C_a @ (np.eye(3) + M_a), U, atol=1e-12)


def test_orientation_corrector_turns_the_measured_stream_into_the_true_one_in_the_calibrated_frame() -> None:
    M, M_a, b_a = unit_errors(4)
    t, e, a, windows, R_true = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], poses=6, seed=4)
    C_g, C_a, U = gauge_truth(M, M_a)
    corr = OrientationCorrector(C_g)
    # in two chunks: the corrector carries its state across blocks
    out = np.concatenate([corr.push_euler(e[:333]), corr.push_euler(e[333:])])
    R_c = euler_to_matrix(out[:, 0], out[:, 1], out[:, 2])
    expected = U @ R_true @ U.T  # the true motion written in G' = U·G
    assert np.abs(R_c - expected).max() < 1e-9
    raw = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])
    assert np.abs(raw - expected).max() > 1e-3  # and without the correction it is not


def test_apply_accel_gives_unit_gravity_in_the_calibrated_frame() -> None:
    M, M_a, b_a = unit_errors(5)
    t, e, a, windows, R_true = physics_recording(M, M_a, b_a, [1.0, 2.0, 3.0], seed=5)
    cal = calibrate_recording(t, e, a, windows, path_stride=1)
    _, _, U = gauge_truth(M, M_a)
    a_cal = cal.apply_accel(a)
    np.testing.assert_allclose(a_cal, np.einsum("ij,njk,k->ni", U, np.swapaxes(R_true, 1, 2), UP), atol=1e-9)


# ------------------------------------------------------------------ simulated grades


def simulated_fit(grade: str, seed: int, quantize: bool):
    """The faces procedure on a simulated unit. ``quantize=False``: the node's own samples, before the PDOs'
    INTEGER16 (which round the accelerometer to 0.49 mg, coarser than a navigation unit's noise)."""
    g = GRADES[grade]
    sensor = SimulatedSensor(grade, seed=seed, quantize=quantize)
    steps, closures = faces_procedure()
    rec = record_still_poses(sensor, steps)
    b = rec.block
    lsb = {"accel_lsb_g": ACCEL_LSB_G, "euler_lsb_deg": EULER_LSB_DEG} if quantize else {}
    cal = calibrate_recording(b.t_s, b.euler_deg, b.accel_g, rec.windows, closures=closures,
                              arw_deg_per_rt_h=g.arw_deg_per_rt_h, **lsb)
    return sensor, cal


@pytest.mark.parametrize(("grade", "quantize"), [("consumer", False), ("industrial", False), ("navigation", False),
                                                 ("industrial", True), ("navigation", True)])
@pytest.mark.parametrize("seed", [11, 12])
def test_simulated_faces_procedure_recovers_the_unit_within_its_sigma(grade: str, quantize: bool, seed: int) -> None:
    sensor, cal = simulated_fit(grade, seed, quantize)
    C_g, C_a, _ = gauge_truth(sensor.scale_factor_matrix, sensor.accel_matrix)
    iu = np.triu_indices(3)
    z_g = ((cal.gyro_matrix - C_g) / cal.gyro_matrix_sigma)[iu]
    z_a = (cal.accel_matrix - C_a) / cal.accel_matrix_sigma
    z_b = (cal.accel_bias_g - sensor.accel_bias_g) / cal.accel_bias_sigma_g
    z = np.concatenate([z_g, z_a.reshape(-1), z_b])
    # 18 parameters at once: the largest of 18 honest |z| passes 3.5 in 0.8% of runs (3.0: in 5%)
    assert np.abs(z).max() < 3.5, z
    assert np.sqrt(np.mean(z**2)) < 2.0, z
    # and where the unit's errors stand well above the fit's σ, the fit did learn them
    for est, true, sig, none in ((cal.gyro_matrix, C_g, cal.gyro_matrix_sigma, np.eye(3)),
                                 (cal.accel_matrix, C_a, cal.accel_matrix_sigma, np.eye(3)),
                                 (cal.accel_bias_g, sensor.accel_bias_g, cal.accel_bias_sigma_g, np.zeros(3))):
        if np.abs(true - none).max() > 10.0 * sig.max():
            assert np.abs(est - true).max() < 0.3 * np.abs(true - none).max()


def test_a_noiseless_simulated_unit_is_recovered_exactly() -> None:
    """The simulator's gyro integrates (I + M)·dθ exactly, so the fit finds a consumer unit's 1 % errors to ~1e-9."""
    g = GRADES["consumer"].replace(euler_noise_deg=0.0, arw_deg_per_rt_h=0.0, turn_on_bias_deg_per_h=0.0,
                                   bias_instability_deg_per_h=0.0, accel_noise_g=0.0)
    sensor = SimulatedSensor(g, seed=1, quantize=False)
    steps, closures = faces_procedure()
    rec = record_still_poses(sensor, steps)
    b = rec.block
    cal = calibrate_recording(b.t_s, b.euler_deg, b.accel_g, rec.windows, closures=closures)
    C_g, C_a, _ = gauge_truth(sensor.scale_factor_matrix, sensor.accel_matrix)
    assert np.abs(np.eye(3) - C_g).max() > 1e-3  # a unit with something to find
    assert np.abs(cal.gyro_matrix - C_g).max() < 1e-8
    assert np.abs(cal.accel_matrix - C_a).max() < 1e-8
    assert np.abs(cal.accel_bias_g - sensor.accel_bias_g).max() < 1e-9


def test_the_result_carries_sigma_date_and_residuals() -> None:
    M, M_a, b_a = unit_errors(6)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], seed=6)
    cal = calibrate_recording(t, e, a, windows, date="2026-12-16")
    assert cal.date == "2026-12-16" and cal.poses == len(windows)
    assert cal.parameters().shape == (21,) and cal.sigmas().shape == (21,)
    assert np.all(np.isfinite(cal.sigmas()))
    np.testing.assert_allclose(cal.gyro_matrix_sigma, cal.gyro_matrix_sigma.T)


def test_the_result_round_trips_through_json_and_bad_files_are_clear_errors() -> None:
    import json

    from toecan.intrinsic import IntrinsicCalibration

    M, M_a, b_a = unit_errors(10)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [1.0, 0.0, 0.0], seed=10)
    cal = calibrate_recording(t, e, a, windows, date="2026-12-16")
    back = IntrinsicCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    for name in ("accel_matrix", "accel_bias_g", "gyro_matrix", "gyro_bias_deg_per_h", "covariance",
                 "accel_matrix_sigma", "gyro_matrix_sigma", "accel_bias_sigma_g"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name))
    assert back.date == cal.date and back.poses == cal.poses
    d = cal.to_dict()
    with pytest.raises(IntrinsicCalibrationError, match="version 1"):
        IntrinsicCalibration.from_dict([])
    with pytest.raises(IntrinsicCalibrationError, match="gyro_matrix must be finite"):
        IntrinsicCalibration.from_dict({**d, "gyro_matrix": [[1.0, 0.0], [0.0, 1.0]]})
    with pytest.raises(IntrinsicCalibrationError, match="symmetric"):
        IntrinsicCalibration.from_dict({**d, "gyro_matrix": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]})
    with pytest.raises(IntrinsicCalibrationError, match="numeric accel_bias_g"):
        IntrinsicCalibration.from_dict({k: v for k, v in d.items() if k != "accel_bias_g"})


# ------------------------------------------------------------------ bad input


def test_too_few_poses_is_a_clear_error() -> None:
    M, M_a, b_a = unit_errors(7)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], poses=8, seed=7)
    with pytest.raises(IntrinsicCalibrationError, match="at least 9 still poses, got 8"):
        calibrate_recording(t, e, a, windows)


def test_a_window_that_moves_is_a_clear_error_naming_the_pose() -> None:
    M, M_a, b_a = unit_errors(8)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], seed=8)
    s, f = windows[3]
    windows[3] = (s, f + 50)  # reaches into the motion to pose 4
    with pytest.raises(IntrinsicCalibrationError, match="pose 3: the sensor was moving"):
        calibrate_recording(t, e, a, windows)


def test_poses_all_on_one_face_are_a_clear_error() -> None:
    sensor = SimulatedSensor("industrial", seed=3)
    rec = record_still_poses(sensor, [("turn", 40.0)] * 12)
    b = rec.block
    with pytest.raises(IntrinsicCalibrationError, match="do not span all three axes"):
        calibrate_recording(b.t_s, b.euler_deg, b.accel_g, rec.windows)


def test_inconsistent_inputs_are_clear_errors() -> None:
    M, M_a, b_a = unit_errors(9)
    t, e, a, windows, _ = physics_recording(M, M_a, b_a, [0.0, 0.0, 0.0], seed=9)
    with pytest.raises(IntrinsicCalibrationError, match="differ in length"):
        calibrate_recording(t[:-1], e, a, windows)
    with pytest.raises(IntrinsicCalibrationError, match="window 1"):
        calibrate_recording(t, e, a, [windows[1], windows[0]] + windows[2:])
    with pytest.raises(IntrinsicCalibrationError, match="closure"):
        calibrate_recording(t, e, a, windows, closures=[(3, 3)])
    with pytest.raises(IntrinsicCalibrationError, match="path_stride"):
        calibrate_recording(t, e, a, windows, path_stride=0)
    poses = [still_pose(t[s:f], e[s:f], a[s:f], index=k) for k, (s, f) in enumerate(windows)]
    with pytest.raises(IntrinsicCalibrationError, match="paths between"):
        fit_intrinsic(poses, paths=[])
    bad = list(poses)
    bad[2] = still_pose(t[:10], e[:10], a[:10] * 2.0, index=2)
    with pytest.raises(IntrinsicCalibrationError, match="pose 2: \\|a\\| = 2.0"):
        fit_intrinsic(bad)
    with pytest.raises(IntrinsicCalibrationError, match="finite"):
        still_pose(t[:10], e[:10], np.full((10, 3), np.nan))
