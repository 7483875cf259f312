"""Eq. (1) and the rotation helpers, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from toecan.geometry import (
    T_phi,
    T_psi,
    T_theta,
    angle_between_deg,
    axis_angle,
    circular_mean_deg,
    euler_to_matrix,
    matrix_to_euler,
    mean_euler,
    mean_rotation,
    rotation_about,
    wrap_deg,
)


def test_elementary_matrices_match_the_paper() -> None:
    c, s = np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))
    np.testing.assert_allclose(T_psi(30), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(T_theta(30), [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-15)
    np.testing.assert_allclose(T_phi(30), [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-15)


def test_yaw_90_maps_gyro_x_to_g0_y() -> None:
    # Eq. (1): after a 90° counter-clockwise yaw the gyro x-axis points along G0's y.
    np.testing.assert_allclose(euler_to_matrix(90, 0, 0) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_pitch_then_roll_order_is_z_y_x() -> None:
    # Tψ·Tθ·Tφ applied to the gyro z-axis: roll 90° first sends z to -y, pitch leaves y, yaw 90° sends -y to +x.
    np.testing.assert_allclose(euler_to_matrix(90, 0, 90) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    # Pitch 90° sends x to -z (x-axis nose down is positive pitch in this convention).
    np.testing.assert_allclose(euler_to_matrix(0, 90, 0) @ [1, 0, 0], [0, 0, -1], atol=1e-15)


def test_radians_option() -> None:
    np.testing.assert_allclose(euler_to_matrix(np.pi / 2, 0, 0, degrees=False), euler_to_matrix(90, 0, 0))
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(10, 20, 30), degrees=False),
                               np.deg2rad([10, 20, 30]))


def test_round_trip_vectorised() -> None:
    rng = np.random.default_rng(7)
    e = np.column_stack([rng.uniform(-180, 180, 500), rng.uniform(-89.9, 89.9, 500), rng.uniform(-180, 180, 500)])
    R = euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])
    assert R.shape == (500, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    back = matrix_to_euler(R)
    assert back.shape == (500, 3)
    np.testing.assert_allclose(wrap_deg(back - e), 0.0, atol=1e-9)


def test_gimbal_lock_reports_zero_roll_and_same_matrix() -> None:
    R = euler_to_matrix(40, 90, 25)
    e = matrix_to_euler(R)
    assert e[1] == pytest.approx(90)
    assert e[2] == 0.0
    np.testing.assert_allclose(euler_to_matrix(*e), R, atol=1e-12)


def test_wrap_and_circular_mean_across_the_seam() -> None:
    np.testing.assert_allclose(wrap_deg([190, -190, 180, -180, 540]), [-170, 170, 180, 180, 180])
    assert circular_mean_deg([179.0, -179.0]) == pytest.approx(180.0) or \
        circular_mean_deg([179.0, -179.0]) == pytest.approx(-180.0)
    assert circular_mean_deg([10.0, 20.0]) == pytest.approx(15.0)


def test_mean_euler_near_180_yaw() -> None:
    m = mean_euler([[179.9, 1.0, 2.0], [-179.9, 1.0, 2.0]])
    assert abs(wrap_deg(m[0] - 180.0)) < 1e-9
    np.testing.assert_allclose(m[1:], [1.0, 2.0], atol=1e-3)


def test_mean_rotation_of_symmetric_spread_is_centre() -> None:
    centre = euler_to_matrix(30, 5, -3)
    Rs = [centre @ rotation_about([0, 0, 1], d) for d in (-1.0, 1.0)]
    np.testing.assert_allclose(mean_rotation(Rs), centre, atol=1e-12)


@pytest.mark.parametrize("angle", [1e-7, 0.01, 45.0, 120.0, 179.0, 179.9999, 180.0])
def test_axis_angle_recovers_rodrigues(angle: float) -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    a, g = axis_angle(rotation_about(axis, angle))
    assert g == pytest.approx(angle, abs=1e-9)
    if angle < 180.0:
        assert angle_between_deg(a, axis) < 1e-6
    else:  # at exactly 180° the axis is only defined up to sign
        assert min(angle_between_deg(a, axis), angle_between_deg(-a, axis)) < 1e-6


def test_rotation_about_is_right_handed() -> None:
    np.testing.assert_allclose(rotation_about([0, 0, 1], 90) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_about([0, 0, 1], 37), euler_to_matrix(37, 0, 0), atol=1e-15)


def test_angle_between_small() -> None:
    u = np.array([1.0, 0.0, 0.0])
    v = np.array([np.cos(np.deg2rad(1e-6)), np.sin(np.deg2rad(1e-6)), 0.0])
    assert angle_between_deg(u, v) == pytest.approx(1e-6, rel=1e-6)


def test_the_so3_tools_of_the_axis_fits_agree_with_each_other() -> None:
    from toecan.geometry import right_jacobian, skew, so3_exp, so3_log, tangent_basis

    rng = np.random.default_rng(7)
    for _ in range(20):
        w = rng.normal(size=3) * 0.8
        R = so3_exp(w)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.allclose(so3_log(R), w, atol=1e-9)
        v = rng.normal(size=3)
        assert np.allclose(skew(w) @ v, np.cross(w, v))
        d = rng.normal(size=3) * 1e-6  # Exp(w + d) ≈ Exp(w)·Exp(J_r(w)·d) to first order
        assert np.allclose(so3_exp(w + d), R @ so3_exp(right_jacobian(w) @ d), atol=1e-11)
        k = w / np.linalg.norm(w)
        B = tangent_basis(k)
        assert np.allclose(B @ B.T, np.eye(2), atol=1e-12) and np.allclose(B @ k, 0.0, atol=1e-12)
        assert np.allclose(np.cross(k, B[0]), B[1])
