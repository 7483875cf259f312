"""Caster, SAI and toe-out on turns (toecan.steering): closed-form cases, exact sweeps, honest σ, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toecan.calibration import sensor_frame, sensor_frame_from_side_faces
from toecan.geometry import T_phi, T_psi, T_theta, matrix_to_euler, rotation_about
from toecan.steering import (
    METHODS,
    SteeringError,
    ackermann_outer_deg,
    angles_from_axis,
    axis_from_angles,
    camber_change_axis,
    cross_caster,
    cross_sai,
    direct_axis,
    included_angle,
    january_caster_deg,
    january_sai_deg,
    runway_G0,
    steering_axis,
    thrust_frame,
    toe_out_on_turns,
)

I3 = np.eye(3)  # the zeroing pose: G0 is the gyro in the level fixture
#: a gyro misaligned in its housing by ~1.2°: the housing frame S in G
FRAME = sensor_frame(rotation_about([0.3, -0.5, 1.0], 1.2)[:, 2])


def sweep(wheel: str, caster: float, sai: float, knuckle_deg: list[float], *, toe: float = 0.1,
          camber: float = -0.5, thrust: float = 0.0, locked: bool = True,
          frame=FRAME) -> tuple[np.ndarray, np.ndarray]:
    """Exact poses: the head hangs level at straight ahead, then turns rigidly about the axis (locked)
    or keeps its x-axis level (a free pendulum head). G0 is the gyro in the level fixture (runway x)."""
    side = -1.0 if wheel == "FL" else 1.0
    R_WV = T_psi(-thrust)  # the thrust line's heading is −thrust
    a_W = R_WV @ axis_from_angles(wheel, caster, sai)
    R0 = T_psi(side * toe - thrust) @ T_phi(side * camber)
    R_GS = frame.R_GS
    eulers, ups = [], []
    for d in knuckle_deg:
        R = rotation_about(a_W, d) @ R0
        if not locked:
            R = R @ T_theta(math.degrees(math.atan2(R[2, 0], R[2, 2])))
        eulers.append(matrix_to_euler(R_GS @ R @ R_GS.T))
        ups.append(R_GS @ R.T @ np.array([0.0, 0.0, 1.0]))
    return np.array(eulers), np.array(ups)


def test_axis_of_hand_computed_angles():
    # FL: a ∝ (−tan caster, −tan SAI, 1); caster atan(0.1) = 5.7106°, SAI atan(0.2) = 11.3099°
    a = np.array([-0.1, -0.2, 1.0]) / math.sqrt(1.05)
    c, s = angles_from_axis("FL", a)
    assert c == pytest.approx(5.710593, abs=1e-6) and s == pytest.approx(11.309932, abs=1e-6)
    assert np.allclose(axis_from_angles("FL", c, s), a)
    # FR: the top leans inboard toward +y (left); a downward axis is turned up
    c, s = angles_from_axis("FR", -np.array([-0.1, 0.2, 1.0]))
    assert c == pytest.approx(5.710593, abs=1e-6) and s == pytest.approx(11.309932, abs=1e-6)
    # negative caster: the top leans forward
    assert angles_from_axis("FL", [0.1, 0.0, 1.0])[0] == pytest.approx(-5.710593, abs=1e-6)


def test_january_formula_hand_values():
    assert january_caster_deg(0.5, -0.5, 10.0) == pytest.approx(1.0 / (2 * math.sin(math.radians(10))))  # 2.88
    assert january_caster_deg(0.5, -0.5, 10.0) == pytest.approx(2.879, abs=1e-3)
    assert january_caster_deg(0.5, -0.5, 20.0) == pytest.approx(1.462, abs=1e-3)
    assert january_sai_deg(1.0, -1.0, 30.0) == pytest.approx(2.0)
    with pytest.raises(SteeringError):
        january_caster_deg(1.0, 0.0, 0.0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("wheel", ["FL", "FR"])
def test_exact_sweep_recovers_caster_and_sai(method, wheel):
    e, up = sweep(wheel, 5.9, 12.7, [0.0, 10.0, -10.0, 0.0])
    ax = steering_axis(wheel, e, up, FRAME, I3, method=method)
    assert ax.caster_deg == pytest.approx(5.9, abs=1e-9)
    assert ax.sai_deg == pytest.approx(12.7, abs=1e-9)
    assert ax.method == method and ax.wheel == wheel and ax.n_poses == 4
    assert np.allclose(ax.turn_deg, [0.0, 10.0, -10.0, 0.0], atol=1e-9)
    assert ax.residual_deg < 1e-9
    # the steer angle (the wheel's heading change) is a little smaller than the turn about the tilted axis
    assert 9.5 < ax.swing_left_deg < 10.0 and 9.5 < ax.swing_right_deg < 10.0
    assert ax.inner_swing_deg == (ax.swing_left_deg if wheel == "FL" else ax.swing_right_deg)


@pytest.mark.parametrize("method", METHODS)
def test_caster_is_referenced_to_the_thrust_line(method):
    """With a 0.4° thrust angle the axis is built in the thrust-line frame; the runway frame would mix
    SAI into caster by 0.4°·tan SAI ≈ 0.09°."""
    e, up = sweep("FL", 6.5, 13.5, [0.0, 20.0, -20.0], thrust=0.4, toe=0.0, camber=1.0)
    right = steering_axis("FL", e, up, FRAME, I3, method=method, thrust_deg=0.4)
    assert (right.caster_deg, right.sai_deg) == pytest.approx((6.5, 13.5), abs=1e-9)
    wrong = steering_axis("FL", e, up, FRAME, I3, method=method, thrust_deg=0.0)
    assert abs(wrong.caster_deg - 6.5) > 0.05


def test_the_wrappers_name_their_method():
    e, up = sweep("FR", 4.0, 9.0, [0.0, -12.0, 12.0])
    assert direct_axis("FR", e, up, FRAME, I3).method == "direct"
    assert camber_change_axis("FR", e, up, FRAME, I3).method == "camber_change"


def test_january_approximation_errs_where_the_fit_does_not():
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0], camber=-0.5)
    ax = steering_axis("FL", e, up, FRAME, I3)
    up_S = up @ FRAME.R_GS
    camber = np.degrees(np.arctan2(-up_S[:, 1], up_S[:, 2]))  # left wheel: top outward positive
    rise = np.degrees(np.arcsin(up_S[:, 0]))  # the locked head's x-axis above horizontal
    swing = ax.steer_deg[1]
    c_jan = january_caster_deg(camber[1], camber[2], swing)
    s_jan = january_sai_deg(rise[1], rise[2], swing)
    assert abs(c_jan - 5.9) < 0.05  # the formula's caster is close...
    assert 0.1 < abs(s_jan - 12.7) < 0.4  # ...its SAI is not: the fit is exact (test above)


def test_runway_and_thrust_frame():
    R = rotation_about([0.0, 0.0, 1.0], 30.0)
    assert np.allclose(runway_G0(FRAME, R), R @ FRAME.i)
    V = thrust_frame([0.0, 0.0, 2.0], [1.0, 0.0, 0.3], thrust_deg=1.0)
    assert np.allclose(V.T @ V, np.eye(3))
    # a positive thrust angle points the thrust line to the right (clockwise): heading −1°
    assert math.degrees(math.atan2(V[1, 0], V[0, 0])) == pytest.approx(-1.0)
    assert np.allclose(V[:, 2], [0.0, 0.0, 1.0]) and np.allclose(V[:, 1], np.cross(V[:, 2], V[:, 0]))


@pytest.mark.parametrize("method", METHODS)
def test_free_pendulum_head_is_refused(method):
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0, 0.0], locked=False)
    with pytest.raises(SteeringError, match="not locked"):
        steering_axis("FL", e, up, FRAME, I3, method=method)
    # what it would read: SAI ≈ 0 (the free head hides the rotation about the clamp)
    hidden = steering_axis("FL", e, up, FRAME, I3, method=method, min_sai_deg=None, max_residual_deg=None)
    assert abs(hidden.sai_deg) < 0.5


def test_turn_too_small():
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -3.0])
    with pytest.raises(SteeringError, match="turn too small"):
        steering_axis("FL", e, up, FRAME, I3)


def test_a_moved_pose_is_refused():
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0, 0.0])
    e[3, 1] += 0.3  # the head tipped at the last pose (and gravity says so too)
    up[3] = rotation_about(FRAME.j, 0.3) @ up[3]
    for method in METHODS:
        with pytest.raises(SteeringError, match="pose 3 is"):
            steering_axis("FL", e, up, FRAME, I3, method=method)


def test_bad_input():
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0])
    with pytest.raises(SteeringError, match="front wheels"):
        steering_axis("RL", e, up, FRAME, I3)
    with pytest.raises(SteeringError, match="N ≥ 3"):
        steering_axis("FL", e[:2], up[:2], FRAME, I3)
    with pytest.raises(SteeringError, match="one vertical per pose"):
        steering_axis("FL", e, up[:2], FRAME, I3)
    bad = e.copy()
    bad[1, 0] = np.nan
    with pytest.raises(SteeringError, match="not finite"):
        steering_axis("FL", bad, up, FRAME, I3)
    with pytest.raises(SteeringError, match="method"):
        steering_axis("FL", e, up, FRAME, I3, method="laser")  # type: ignore[arg-type]
    with pytest.raises(SteeringError, match="gyro_scale_ppm"):
        steering_axis("FL", e, up, FRAME, I3, gyro_scale_ppm=-1.0)
    with pytest.raises(SteeringError, match="euler_sem_deg"):
        steering_axis("FL", e, up, FRAME, I3, euler_sem_deg=[0.1, 0.1])


@pytest.mark.parametrize("method", METHODS)
def test_sigma_is_honest_for_pose_noise(method):
    """Noise on every mean Euler angle and accelerometer axis: 95% of the errors within 1.96σ."""
    rng = np.random.default_rng(15)
    e0, up0 = sweep("FR", 5.9, 12.7, [0.0, -10.0, 10.0, 0.0])
    s_e, s_a = 0.004, 0.00007  # deg, g (≈ 0.004° of tilt)
    inside, trials = [], 300
    for _ in range(trials):
        e = e0 + rng.normal(0.0, s_e, e0.shape)
        up = up0 + rng.normal(0.0, s_a, up0.shape)
        ax = steering_axis("FR", e, up, FRAME, I3, method=method, euler_sem_deg=s_e, accel_sem_g=s_a)
        inside.append(abs(ax.caster_deg - 5.9) <= 1.96 * ax.caster_sigma_deg)
        inside.append(abs(ax.sai_deg - 12.7) <= 1.96 * ax.sai_sigma_deg)
    assert 0.90 <= np.mean(inside) <= 0.99


def test_sigma_of_a_gyro_bias_matches_the_error_it_makes():
    """A constant gyro bias during the sweep: the direct method's stated σ per axis of bias is the error
    one such bias makes (within the first-order approximation); camber change hardly feels it."""
    from toecan.geometry import euler_to_matrix
    times = np.array([0.0, 6.0, 12.0, 18.0])
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0, 0.0])
    base = direct_axis("FL", e, up, FRAME, I3)
    stated = direct_axis("FL", e, up, FRAME, I3, pose_times_s=times, gyro_bias_sigma_deg_per_h=10.0)
    sq = np.zeros(2)
    for axis in range(3):
        drift = np.eye(3)[axis]  # 10°/h about one gyro axis
        e_b = np.array([matrix_to_euler(euler_to_matrix(*e[m]) @ rotation_about(drift, 10.0 * t / 3600.0))
                        for m, t in enumerate(times)])
        got = direct_axis("FL", e_b, up, FRAME, I3, max_residual_deg=None)
        sq += np.array([got.caster_deg - base.caster_deg, got.sai_deg - base.sai_deg]) ** 2
    assert stated.caster_sigma_deg == pytest.approx(math.sqrt(sq[0]), rel=0.05)
    assert stated.sai_sigma_deg == pytest.approx(math.sqrt(sq[1]), rel=0.05)
    cc = camber_change_axis("FL", e, up, FRAME, I3, pose_times_s=times, gyro_bias_sigma_deg_per_h=10.0)
    assert cc.caster_sigma_deg < stated.caster_sigma_deg / 10


def test_included_angle_and_cross_values():
    e, up = sweep("FL", 6.0, 13.0, [0.0, 10.0, -10.0])
    fl = steering_axis("FL", e, up, FRAME, I3, euler_sem_deg=0.001, accel_sem_g=1e-5)
    e, up = sweep("FR", 5.5, 12.0, [0.0, -10.0, 10.0])
    fr = steering_axis("FR", e, up, FRAME, I3, euler_sem_deg=0.001, accel_sem_g=1e-5)
    value, sigma = included_angle(fl, -0.5, 0.01)
    assert value == pytest.approx(12.5) and sigma == pytest.approx(math.hypot(fl.sai_sigma_deg, 0.01))
    cc, cc_s = cross_caster(fl, fr)
    assert cc == pytest.approx(0.5) and cc_s == pytest.approx(math.hypot(fl.caster_sigma_deg, fr.caster_sigma_deg))
    cs, _ = cross_sai(fl, fr)
    assert cs == pytest.approx(1.0)
    with pytest.raises(SteeringError):
        cross_caster(fr, fl)


def test_toe_out_on_turns():
    # the specification's pair: inner 20°, outer 18.51° → 1.49° of toe-out
    t = toe_out_on_turns("left", 20.0, 18.51, inner_sigma_deg=0.01, outer_sigma_deg=0.01)
    assert (t.inner_wheel, t.outer_wheel) == ("FL", "FR")
    assert t.outer_at_deg == pytest.approx(18.51) and t.toe_out_deg == pytest.approx(1.49)
    # the sweep stopped at 19.4°: the Ackermann relation carries the outer angle to the inner 20°
    k = 1 / math.tan(math.radians(18.51)) - 1 / math.tan(math.radians(20.0))
    outer = ackermann_outer_deg(19.4, k)
    t = toe_out_on_turns("right", 19.4, outer, inner_sigma_deg=0.01, outer_sigma_deg=0.02)
    assert t.inner_wheel == "FR" and t.outer_at_deg == pytest.approx(18.51, abs=1e-9)
    assert 0.01 < t.toe_out_sigma_deg < 0.04
    with pytest.raises(SteeringError, match="turn too small"):
        toe_out_on_turns("left", 12.0, 11.5, inner_sigma_deg=0.0, outer_sigma_deg=0.0)
    with pytest.raises(SteeringError, match="inner wheel must turn further"):
        toe_out_on_turns("left", 20.0, 21.0, inner_sigma_deg=0.0, outer_sigma_deg=0.0)


def test_the_housing_x_axis_about_k_mixes_sai_into_caster():
    """Estimated with the paper's frame turned 0.5° about k (a gyro yaw misalignment), caster is off by
    ≈ 0.5°·tan SAI; the stated frame_yaw_sigma_deg covers exactly that."""
    e, up = sweep("FL", 5.9, 12.7, [0.0, 10.0, -10.0, 0.0])
    turn = rotation_about(FRAME.k, 0.5)
    off = sensor_frame_from_side_faces(FRAME.k, turn @ FRAME.j, -(turn @ FRAME.j))
    for method in METHODS:
        ax = steering_axis("FL", e, up, off, I3, method=method, frame_yaw_sigma_deg=0.5)
        expected = math.degrees(math.radians(0.5) * math.tan(math.radians(12.7)))
        assert abs(ax.caster_deg - 5.9) == pytest.approx(expected, rel=0.1)
        assert ax.caster_sigma_deg == pytest.approx(abs(ax.caster_deg - 5.9), rel=0.1)


def test_frame_from_side_faces_is_free_of_the_accelerometer_bias():
    bias = np.array([0.003, -0.002, 0.004])
    f = sensor_frame_from_side_faces(FRAME.k, FRAME.j + bias, -FRAME.j + bias)
    assert np.allclose(f.j, FRAME.j) and np.allclose(f.i, FRAME.i) and np.allclose(f.k, FRAME.k)
    from toecan.calibration import CalibrationError
    with pytest.raises(CalibrationError, match="side faces"):
        sensor_frame_from_side_faces(FRAME.k, FRAME.k, -FRAME.k)
