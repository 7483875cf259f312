"""The IMU simulator: truth, technician actions, error statistics, sampling API, vehicle file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from toecan.geometry import axis_angle, euler_to_matrix, rotation_about
from toecan.sim import (
    ACCEL_LSB_G,
    EARTH_RATE_DEG_PER_H,
    EULER_LSB_DEG,
    GRADES,
    ImuGrade,
    SampleBlock,
    SimStateError,
    SimulatedSensor,
    Vehicle,
    VehicleFileError,
    quantize_euler_deg,
)
from toecan.sim.motion import matrix_to_rotvec

IDEAL = GRADES["ideal"]


def ideal(**kw) -> SimulatedSensor:
    """An error-free sensor with exact (unquantised) output."""
    kw.setdefault("seed", 7)
    return SimulatedSensor(IDEAL, quantize=False, **kw)


def last_R(block: SampleBlock) -> np.ndarray:
    e = block.euler_deg[-1]
    return euler_to_matrix(e[0], e[1], e[2])


# ------------------------------------------------------------------ determinism


def test_same_seed_same_samples_and_different_seed_different() -> None:
    def run(seed: int) -> SampleBlock:
        s = SimulatedSensor("consumer", seed=seed)
        a = s.read(50)
        s.turn(30.0, duration_s=0.5, wobble_deg=0.2)
        s.advance(2.0)
        return SampleBlock.concat([a, s.read(80)])

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a.euler_deg, b.euler_deg)
    np.testing.assert_array_equal(a.accel_g, b.accel_g)
    assert np.abs(a.euler_deg - c.euler_deg).max() > 0.01


def test_rng_argument_is_deterministic_too() -> None:
    a = SimulatedSensor("consumer", rng=np.random.default_rng(5)).read(20)
    b = SimulatedSensor("consumer", rng=np.random.default_rng(5)).read(20)
    np.testing.assert_array_equal(a.euler_deg, b.euler_deg)
    with pytest.raises(ValueError, match="seed or rng"):
        SimulatedSensor("consumer", seed=1, rng=np.random.default_rng(1))


def test_chunking_does_not_change_samples() -> None:
    """A node reading at irregular wall-clock pace sees the same samples as one big read."""
    whole = SimulatedSensor("consumer", seed=3).read(300)
    s = SimulatedSensor("consumer", seed=3)
    parts = [s.read(7), s.read_until(1.234), s.read_until(1.234), s.read(1), s.read_until(3.0)]
    joined = SampleBlock.concat(parts)
    np.testing.assert_array_equal(joined.t_s, whole.t_s)
    np.testing.assert_array_equal(joined.euler_deg, whole.euler_deg)
    np.testing.assert_array_equal(joined.accel_g, whole.accel_g)


# ------------------------------------------------------------------ sampling API


def test_sample_grid_and_time() -> None:
    s = ideal()
    b = s.read(3)
    np.testing.assert_allclose(b.t_s, [0.01, 0.02, 0.03])
    assert s.time_s == pytest.approx(0.03)
    b = s.read_until(0.075)
    np.testing.assert_allclose(b.t_s, [0.04, 0.05, 0.06, 0.07])
    assert s.time_s == 0.075
    assert len(s.read_until(0.079)) == 0
    s.advance(1.0)  # samples in (0.075, 1.075] are skipped
    b = s.read(2)
    np.testing.assert_allclose(b.t_s, [1.08, 1.09])
    assert len(b) == 2 and b[1].t_s == pytest.approx(1.09)
    assert len(b[0:1]) == 1 and len(list(b)) == 2


def test_bad_sampling_arguments_are_refused() -> None:
    s = ideal()
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="non-negative integer"):
            s.read(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=">= 0"):
        s.advance(-0.1)
    with pytest.raises(ValueError, match="finite"):
        s.read_until(float("nan"))
    with pytest.raises(ValueError, match="unknown IMU grade"):
        SimulatedSensor("military")


# ------------------------------------------------------------------ geometry truth


def test_turn_about_platform_normal_has_axis_k_true() -> None:
    """Every relative rotation on the level platform is a rotation about k (Theorem 1's premise)."""
    s = ideal()
    k = s.k_true
    np.testing.assert_allclose(k, s.R_SG.T @ np.array([0.0, 0.0, 1.0]))
    assert np.degrees(np.arccos(k[2])) > 0.1  # the misalignment is real
    R0 = last_R(s.read(5))
    np.testing.assert_allclose(R0, np.eye(3), atol=1e-12)
    for psi in (30.0, -45.0):
        s.place_on_platform(duration_s=0.0)
        s.turn(psi, duration_s=0.8)
        R1 = last_R(s.read(120))
        axis, angle = axis_angle(R0.T @ R1)
        sign = np.sign(psi)
        np.testing.assert_allclose(sign * axis, k, atol=1e-9)
        assert angle == pytest.approx(abs(psi), abs=1e-9)


def test_turn_on_a_tilted_platform_is_about_its_normal() -> None:
    s = ideal()
    s.place_on_platform(tilt_deg=2.0, tilt_azimuth_deg=30.0, duration_s=1.0)
    s.advance(1.0)  # actions take their time: power on once the sensor lies on the platform
    s.power_on()
    R0 = last_R(s.read(1))
    s.turn(25.0)
    R1 = last_R(s.read(150))
    axis_G, angle = axis_angle(R0.T @ R1)
    n_W = rotation_about([-math.sin(math.radians(30)), math.cos(math.radians(30)), 0.0], 2.0) @ [0, 0, 1]
    # the gyro axes at power-on, in W, carry the axis back to the world: it must be the platform normal
    np.testing.assert_allclose(s.R_WG0 @ axis_G, n_W, atol=1e-9)
    assert angle == pytest.approx(25.0, abs=1e-9)


def test_still_accelerometer_reads_plus_one_g_up_in_gyro_frame() -> None:
    s = ideal()
    s.place_on_platform(heading_deg=20.0, tilt_deg=3.0, tilt_azimuth_deg=-60.0, duration_s=0.5)
    s.advance(1.0)
    b = s.read(10)
    R_WG = s.R_WS @ s.R_SG
    np.testing.assert_allclose(b.accel_g, np.tile(R_WG.T @ [0.0, 0.0, 1.0], (10, 1)), atol=1e-12)
    assert np.linalg.norm(b.accel_g[0]) == pytest.approx(1.0, abs=1e-12)


def test_noisy_still_accelerometer_averages_to_gravity_plus_bias() -> None:
    s = SimulatedSensor("consumer", seed=21, quantize=False)
    n = 4000
    b = s.read(n)
    # the accelerometer's own scale-factor/cross-axis matrix M_a (fixed at manufacture) acts on the specific force
    expected = (np.eye(3) + s.accel_matrix) @ (s.R_WS @ s.R_SG).T @ [0.0, 0.0, 1.0] + s.accel_bias_g
    se = GRADES["consumer"].accel_noise_g / math.sqrt(n)
    np.testing.assert_allclose(b.accel_g.mean(axis=0), expected, atol=5 * se)


def test_motion_accelerations_appear_only_while_moving() -> None:
    s = ideal()
    s.read(10)
    s.mount("FL", 0.1, -0.5, duration_s=2.0)
    b = s.read(300)
    moving = ~b.stationary_truth
    assert 150 < moving.sum() < 205
    dev = np.abs(np.linalg.norm(b.accel_g, axis=1) - 1.0)
    assert dev[moving].max() > 0.01
    assert dev[~moving].max() < 1e-12


# ------------------------------------------------------------------ quantisation


def test_quantisation_step_is_180_over_32768() -> None:
    assert EULER_LSB_DEG == 180.0 / 32768.0
    s = SimulatedSensor("paper", seed=4)
    s.turn(33.3)
    b = s.read(400)
    counts = b.euler_deg / EULER_LSB_DEG
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-9)
    # the noise spreads readings over several neighbouring counts: steps of exactly one LSB appear
    steps = np.diff(np.unique(b.euler_deg[-100:, 0]))
    assert steps.min() == pytest.approx(EULER_LSB_DEG, rel=1e-9)
    acc = b.accel_g / ACCEL_LSB_G
    np.testing.assert_allclose(acc, np.rint(acc), atol=1e-9)


def test_quantise_wraps_plus_180_to_minus_180() -> None:
    # 179.999° is nearer count 32768 (= +180°) than 32767, and +180° is the same angle as −180°
    q = quantize_euler_deg([180.0, 179.999, 179.997, -180.0, 0.0027, 0.0028])
    np.testing.assert_allclose(q, [-180.0, -180.0, 32767 * EULER_LSB_DEG, -180.0, 0.0, EULER_LSB_DEG])


# ------------------------------------------------------------------ gyro error statistics


def test_arw_spread_after_advance_matches_arw_sqrt_t() -> None:
    """σ_yaw(t) = ARW·√t; 400 seeds give the spread to ±3.5 % (1σ), tolerance 15 %."""
    grade = IDEAL.replace(name="arw", arw_deg_per_rt_h=0.3)
    t = 60.0
    yaws = []
    for seed in range(400):
        s = SimulatedSensor(grade, seed=seed, quantize=False)
        s.advance(t)
        yaws.append(s.read(1).euler_deg[0, 0])
    expected = 0.3 * math.sqrt(t / 3600.0)  # 0.0387°
    assert np.std(yaws, ddof=1) == pytest.approx(expected, rel=0.15)
    assert abs(np.mean(yaws)) < 4 * expected / math.sqrt(400)


def test_arw_spread_when_reading_every_sample_matches_too() -> None:
    """Sample-by-sample propagation has the same law as advance (150 seeds: ±5.8 %, tolerance 23 %)."""
    grade = IDEAL.replace(name="arw", arw_deg_per_rt_h=0.3)
    yaws = [SimulatedSensor(grade, seed=1000 + i, quantize=False).read(2000).euler_deg[-1, 0] for i in range(150)]
    assert np.std(yaws, ddof=1) == pytest.approx(0.3 * math.sqrt(20.0 / 3600.0), rel=0.23)


def test_bias_random_walk_spread_matches_closed_form() -> None:
    """Integrated bias random walk: σ_yaw(t) = σ_rw·√(t³/3), σ_rw = BI/√τ (400 seeds, tolerance 15 %)."""
    grade = IDEAL.replace(name="rw", bias_instability_deg_per_h=4.6, bias_tau_s=500.0)
    t = 300.0
    yaws = []
    for seed in range(400):
        s = SimulatedSensor(grade, seed=seed, quantize=False)
        s.advance(t / 2)
        s.advance(t / 2)
        yaws.append(s.read(1).euler_deg[0, 0])
    sigma_rw = 4.6 / 3600.0 / math.sqrt(500.0)  # °/s per √s
    expected = sigma_rw * math.sqrt((t + 0.01) ** 3 / 3.0)
    assert np.std(yaws, ddof=1) == pytest.approx(expected, rel=0.15)


def test_turn_on_bias_gives_linear_drift_of_its_slope() -> None:
    grade = IDEAL.replace(name="bias", turn_on_bias_deg_per_h=20.0)
    s = SimulatedSensor(grade, seed=5, R_SG=np.eye(3), quantize=False)
    b = s.read(1000)
    bias = s.gyro_bias_deg_per_h
    assert np.abs(bias).max() > 1.0
    # still, so G0 = G: the reported rotation is exactly Exp(b·t), a drift about the bias axis at its rate
    rotvec_deg = np.rad2deg(matrix_to_rotvec(euler_to_matrix(*b.euler_deg.T)))
    np.testing.assert_allclose(rotvec_deg, np.outer(b.t_s, bias) / 3600.0, rtol=1e-9, atol=1e-12)
    slope, intercept = np.polyfit(b.t_s, b.euler_deg[:, 0], 1)
    assert slope * 3600.0 == pytest.approx(bias[2], rel=1e-3)  # yaw ≈ E_z to first order
    assert intercept == pytest.approx(0.0, abs=1e-6)
    s.power_on()  # a new turn-on bias, drift restarts from zero
    assert not np.allclose(s.gyro_bias_deg_per_h, bias)
    assert abs(s.read(1).euler_deg[0, 0]) < 1e-4


def test_advance_and_read_agree_through_a_motion() -> None:
    """Deterministic drift (bias only) through a turn: advance reaches the same error state as reading."""
    grade = IDEAL.replace(name="bias", turn_on_bias_deg_per_h=50.0)
    a, b = (SimulatedSensor(grade, seed=9, quantize=False) for _ in range(2))
    for s in (a, b):
        s.read(10)
        s.turn(60.0, duration_s=1.5)
    a.advance(3.0)
    b.read(300)
    np.testing.assert_allclose(a.error_rotvec_deg, b.error_rotvec_deg, atol=1e-12)
    np.testing.assert_allclose(a.read(1).euler_deg, b.read(1).euler_deg, atol=1e-12)


def test_scale_factor_scales_the_reported_turn() -> None:
    for duration in (1.0, 0.0):  # a smooth turn and an instantaneous one
        M = np.diag([0.0, 0.0, 2e-3])
        s = SimulatedSensor(IDEAL, seed=1, R_SG=np.eye(3), scale_factor_matrix=M, quantize=False)
        s.turn(90.0, duration_s=duration)
        yaw = s.read(150).euler_deg[-1, 0]
        assert yaw == pytest.approx(90.0 * 1.002, abs=1e-6)


def test_earth_rotation_drifts_yaw_at_15_04_sin_latitude() -> None:
    s = SimulatedSensor(IDEAL, seed=1, R_SG=np.eye(3), quantize=False, latitude_deg=50.0)
    s.advance(600.0)
    yaw = s.read(1).euler_deg[0, 0]
    assert EARTH_RATE_DEG_PER_H == pytest.approx(15.041, abs=1e-3)
    assert yaw == pytest.approx(15.041067 * math.sin(math.radians(50.0)) * (600.01 / 3600.0), rel=1e-5)


# ------------------------------------------------------------------ technician actions


@pytest.mark.parametrize(
    "wheel, toe, camber, heading, roll",
    [("FL", 0.1, -0.5, -0.1, 0.5), ("RL", 0.1, 0.8, -0.1, -0.8), ("FR", 0.1, -0.5, 0.1, -0.5), ("RR", -0.2, 0.3, -0.2, 0.3)],
)
def test_mount_heading_and_camber_signs(wheel: str, toe: float, camber: float, heading: float, roll: float) -> None:
    s = ideal(R_SG=np.eye(3))
    s.place_in_fixture(duration_s=0.0)
    s.power_on()
    s.mount(wheel, toe, camber)
    e = s.read(400).euler_deg[-1]
    assert s.heading_deg == pytest.approx(heading, abs=1e-12)
    np.testing.assert_allclose(e, [heading, 0.0, roll], atol=1e-9)
    # camber positive = wheel top outward: the housing z-axis leans to the outside of the car
    outward = 1.0 if wheel in ("FL", "RL") else -1.0
    assert np.sign(s.R_WS[1, 2] * outward) == np.sign(camber)
    wt = s.wheel_truth
    assert wt is not None and wt.wheel == wheel and wt.toe_deg == toe and wt.camber_deg == camber


def test_vehicle_yaw_adds_to_every_heading() -> None:
    s = ideal(R_SG=np.eye(3))
    s.mount("FR", 0.1, 0.0, vehicle_yaw_deg=0.5, duration_s=0.0)
    assert s.heading_deg == pytest.approx(0.6, abs=1e-12)


def test_runout_readings_180_apart_average_to_truth() -> None:
    s = ideal(R_SG=np.eye(3))
    s.place_in_fixture(duration_s=0.0)
    s.power_on()
    s.mount("RL", 0.12, -1.1, runout_deg=0.3, runout_phase_deg=40.0, duration_s=1.0)
    e0 = s.read(150).euler_deg[-1]
    s.roll_wheel(180.0, duration_s=2.0)
    e1 = s.read(250).euler_deg[-1]
    assert e0[0] == pytest.approx(-0.12 + 0.3 * math.cos(math.radians(40.0)), abs=1e-9)
    assert e0[2] == pytest.approx(1.1 - 0.3 * math.sin(math.radians(40.0)), abs=1e-9)
    mean = (e0 + e1) / 2
    np.testing.assert_allclose(mean, [-0.12, 0.0, 1.1], atol=1e-9)
    half = (e0 - e1) / 2
    assert math.hypot(half[0], half[2]) == pytest.approx(0.3, abs=1e-9)
    assert s.wheel_truth is not None and s.wheel_truth.alpha_deg == 180.0


def test_runout_phase_is_seeded() -> None:
    phases = []
    for seed in (1, 1, 2):
        s = ideal(seed=seed)
        s.mount("FL", 0.0, 0.0, runout_deg=0.2)
        phases.append(s.wheel_truth.runout_phase_deg)  # type: ignore[union-attr]
    assert phases[0] == phases[1] != phases[2]


def test_wobble_tilts_the_sensor_after_a_turn() -> None:
    s = ideal()
    s.turn(20.0, wobble_deg=0.5)
    s.advance(1.0)
    tilt = math.degrees(math.acos(s.R_WS[2, 2]))
    assert tilt == pytest.approx(0.5, abs=1e-9)
    s.turn(-20.0)  # laid flat again
    s.advance(1.0)
    assert s.R_WS[2, 2] == pytest.approx(1.0, abs=1e-15)


def test_bump_is_not_still_for_its_duration_and_leaves_an_offset() -> None:
    s = SimulatedSensor("consumer", seed=2)
    s.read(10)
    h0 = s.heading_deg
    s.bump(magnitude_deg=0.2, duration_s=0.3)
    b = s.read(60)
    moving = ~b.stationary_truth
    inside = (b.t_s > 0.1 + 1e-9) & (b.t_s < 0.4 - 1e-9)
    np.testing.assert_array_equal(moving, inside)
    assert moving.sum() == 29
    assert abs(s.heading_deg - h0) == pytest.approx(0.2, abs=1e-12)
    assert s.stationary


def test_bump_on_a_wheel_knocks_the_head_by_its_magnitude() -> None:
    s = ideal()
    s.mount("FR", 0.1, -0.4, duration_s=0.0)
    R_before = s.R_WS
    s.bump(magnitude_deg=0.15, duration_s=0.0)
    _, angle = axis_angle(R_before.T @ s.R_WS)
    assert angle == pytest.approx(0.15, abs=1e-9)


def test_actions_in_the_wrong_place_are_refused() -> None:
    s = ideal()
    with pytest.raises(SimStateError, match="on a wheel"):
        s.roll_wheel()
    s.mount("FL", 0.0, 0.0)
    with pytest.raises(SimStateError, match="on the platform"):
        s.turn(30.0)
    with pytest.raises(ValueError, match="unknown wheel"):
        s.mount("XX", 0.0, 0.0)
    with pytest.raises(ValueError, match="toe_deg"):
        s.mount("FL", 20.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        s.turn(float("inf"))


def test_actions_queue_one_after_another() -> None:
    s = ideal(R_SG=np.eye(3))
    s.turn(10.0, duration_s=1.0)
    s.turn(10.0, duration_s=1.0)  # the technician finishes the first turn first
    assert s.busy_until_s == pytest.approx(2.0)
    b = s.read(250)
    assert (~b.stationary_truth).sum() == 2 * 99  # strictly inside each motion; t = 1.0 s is the shared rest point
    assert s.true_euler_deg()[0] == pytest.approx(20.0, abs=1e-9)


def test_fault_flags_and_freezes_samples() -> None:
    s = SimulatedSensor("consumer", seed=8)
    good = s.read(20)
    s.set_fault(True)
    bad = s.read(30)
    assert bad.fault.all() and not good.fault.any()
    np.testing.assert_array_equal(bad.euler_deg, np.tile(good.euler_deg[-1], (30, 1)))
    np.testing.assert_array_equal(bad.accel_g, np.tile(good.accel_g[-1], (30, 1)))
    assert np.isfinite(bad.euler_deg).all()
    s.set_fault(False)
    after = s.read(30)
    assert not after.fault.any()
    assert len(np.unique(after.euler_deg[:, 2])) > 1


def test_power_on_makes_g0_the_gyro_frame_now_and_keeps_the_pose() -> None:
    s = ideal()
    s.turn(40.0)
    s.read(150)
    R_WS = s.R_WS
    s.power_on()
    np.testing.assert_allclose(s.R_WS, R_WS)
    np.testing.assert_allclose(s.read(3).euler_deg, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.R_WG0, R_WS @ s.R_SG, atol=1e-15)


# ------------------------------------------------------------------ world state


def test_world_state_round_trip_through_json() -> None:
    s = SimulatedSensor("consumer", seed=31, name="RR")
    s.mount("RR", 0.08, -0.95, runout_deg=0.12, duration_s=3.0)
    s.read(50)  # mid-motion: the snapshot completes the motion
    s.roll_wheel(90.0, duration_s=0.0)
    s.bump(0.05, duration_s=0.0)
    s.set_fault(True)
    state = json.loads(json.dumps(s.world_state()))
    r = SimulatedSensor.from_world_state(state, seed=99)
    np.testing.assert_array_equal(r.R_SG, s.R_SG)
    np.testing.assert_array_equal(r.scale_factor_matrix, s.scale_factor_matrix)
    assert r.place == s.place and r.name == "RR" and r.grade == s.grade and r.faulted
    s.advance(5.0)
    np.testing.assert_allclose(r.R_WS, s.R_WS, atol=1e-15)
    assert r.wheel_truth == s.wheel_truth
    # the electronics restarted: G0 is the gyro frame where the sensor now rests
    np.testing.assert_allclose(r.R_WG0, s.R_WS @ s.R_SG, atol=1e-15)


def test_world_state_errors_are_clear() -> None:
    s = ideal()
    state = s.world_state()
    with pytest.raises(ValueError, match="version"):
        SimulatedSensor.from_world_state({**state, "version": 7})
    with pytest.raises(ValueError, match="lacks place"):
        SimulatedSensor.from_world_state({k: v for k, v in state.items() if k != "place"})
    with pytest.raises(ValueError, match="rotation"):
        SimulatedSensor.from_world_state({**state, "R_SG": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]})
    with pytest.raises(ValueError, match="pass grade="):
        SimulatedSensor.from_world_state({**state, "grade": "custom"})
    with pytest.raises(ValueError, match="place kind"):
        SimulatedSensor.from_world_state({**state, "place": {"kind": "roof"}})


# ------------------------------------------------------------------ grades


def test_grades_are_documented_and_ordered() -> None:
    for name in ("ideal", "paper", "consumer", "industrial", "navigation"):
        g = GRADES[name]
        assert g.name == name and len(g.source) > 40 and g.rate_hz == 100.0
    c, i, n = GRADES["consumer"], GRADES["industrial"], GRADES["navigation"]
    assert c.arw_deg_per_rt_h > i.arw_deg_per_rt_h > n.arw_deg_per_rt_h
    assert c.bias_instability_deg_per_h > i.bias_instability_deg_per_h > n.bias_instability_deg_per_h
    assert c.arw_deg_per_rt_h == 0.30 and c.bias_instability_deg_per_h == 4.6  # MPU-6000 (AirSim's IMU parameters)
    assert GRADES["paper"].euler_noise_deg == 0.01 and GRADES["paper"].arw_deg_per_rt_h == 0.0
    with pytest.raises(ValueError, match="arw_deg_per_rt_h"):
        ImuGrade("bad", 0, -1, 0, 0, 0, 0, 0, 0, 0)


def test_paper_grade_noise_is_white_with_its_sigma() -> None:
    s = SimulatedSensor("paper", seed=17, quantize=False)
    e = s.read(5000).euler_deg
    # still, so the truth is zero: the spread of each angle is the grade's 0.01°, ±1 % (1σ), tolerance 5 %
    np.testing.assert_allclose(e.std(axis=0, ddof=1), 0.01, rtol=0.05)
    lag1 = np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]
    assert abs(lag1) < 4 / math.sqrt(5000)


def test_misalignment_is_random_with_the_grade_sigma() -> None:
    angles = []
    for seed in range(200):
        _, angle = axis_angle(SimulatedSensor("consumer", seed=seed).R_SG)
        angles.append(float(angle))
    # |rotation vector| of three N(0, σ²) components: E[angle²] = 3σ²  (200 seeds: ±7 % on the mean square)
    assert np.mean(np.square(angles)) == pytest.approx(3 * 1.5**2, rel=0.3)


# ------------------------------------------------------------------ vehicle


def test_demo_vehicle_is_realistic_and_round_trips() -> None:
    v = Vehicle.demo()
    assert v.toe_deg == {"FL": 0.05, "FR": 0.07, "RL": 0.12, "RR": 0.08}
    assert all(-1.5 < c < 0 for c in v.camber_deg.values())
    assert v.imu_grade in GRADES
    assert Vehicle.from_json(v.to_dict()) == v
    assert Vehicle.from_json(json.loads(json.dumps(v.to_dict()))) == v


def test_vehicle_from_file_and_mount(tmp_path) -> None:
    path = tmp_path / "car.json"
    path.write_text(json.dumps({"toe_deg": dict(FL=0.1, FR=0.2, RL=0.0, RR=0.0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0)}))
    v = Vehicle.from_json(path)
    assert v.name == "car" and v.runout_deg["RL"] == 0.0 and v.imu_grade is None
    s = ideal(R_SG=np.eye(3))
    v.mount(s, "FR", duration_s=0.0)
    assert s.heading_deg == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"camber_deg": {}}, "missing required key 'toe_deg'"),
        ({"toe_deg": dict(FL=0, FR=0, RL=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0)}, "lacks wheel"),
        ({"toe_deg": dict(FL=0, FR=0, RL=0, RR=0, XX=1), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0)}, "unknown wheel"),
        ({"toe_deg": dict(FL="a", FR=0, RL=0, RR=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0)}, "finite number"),
        ({"toe_deg": dict(FL=12, FR=0, RL=0, RR=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0)}, "plausible"),
        ({"toe_deg": dict(FL=0, FR=0, RL=0, RR=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0), "toe": 1}, "unknown key"),
        ({"toe_deg": dict(FL=0, FR=0, RL=0, RR=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0), "imu_grade": "x"}, "imu_grade"),
        ({"toe_deg": dict(FL=0, FR=0, RL=0, RR=0), "camber_deg": dict(FL=0, FR=0, RL=0, RR=0), "runout_deg": dict(FL=-1, FR=0, RL=0, RR=0)}, "runout_deg.FL"),
    ],
)
def test_vehicle_file_errors(data: dict, message: str) -> None:
    with pytest.raises(VehicleFileError, match=message):
        Vehicle.from_json(data)


def test_vehicle_file_not_found_or_not_json(tmp_path) -> None:
    with pytest.raises(VehicleFileError, match="not found"):
        Vehicle.from_json(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{toe")
    with pytest.raises(VehicleFileError, match="not valid JSON"):
        Vehicle.from_json(bad)


def test_placement_and_true_axes() -> None:
    s = ideal()
    assert s.placement == "platform"
    s.place_in_fixture(duration_s=1.0)
    s.read(50)
    assert s.placement == "hand" and not s.stationary
    s.read(60)
    assert s.placement == "fixture" and s.stationary
    s.mount("RR", 0.0, 0.0, duration_s=0.0)
    assert s.placement == "wheel"
    np.testing.assert_allclose(s.i_true, s.R_SG.T @ [1.0, 0.0, 0.0])
    k = s.k_true
    assert s.misalignment_angle_deg == pytest.approx(math.degrees(math.acos(k[2])), abs=1e-9)


def test_rest_fast_path_equals_the_general_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The shortcut for a resting housing must not change a single sample."""

    def run() -> SampleBlock:
        s = SimulatedSensor("consumer", seed=41, latitude_deg=48.0)
        s.turn(30.0, duration_s=0.5)
        a = s.read(100)
        s.advance(3.0)
        return SampleBlock.concat([a, s.read(100)])

    fast = run()
    monkeypatch.setattr(SimulatedSensor, "_rest_pose", lambda self, t_a, t_b: None)
    general = run()
    np.testing.assert_allclose(fast.euler_deg, general.euler_deg, atol=1e-9)
    np.testing.assert_allclose(fast.accel_g, general.accel_g, atol=1e-12)
    np.testing.assert_array_equal(fast.stationary_truth, general.stationary_truth)


def test_every_action_is_logged(caplog: pytest.LogCaptureFixture) -> None:
    s = ideal(name="FL")
    with caplog.at_level("INFO", logger="toecan.sim"):
        s.turn(10.0)
        s.place_in_fixture()
        s.mount("FL", 0.05, -0.6)
        s.roll_wheel()
        s.bump()
        s.set_fault(True)
        s.power_on()
    text = caplog.text
    for word in ("turn", "place_in_fixture", "mount", "roll_wheel", "bump", "IMU fault on", "power on"):
        assert f"FL: {word}" in text
