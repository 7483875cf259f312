"""The optimised scalar twins (toecan.geometry_twins) equal the functions they copy, to 1e-12 on random inputs."""

from __future__ import annotations

import numpy as np
import pytest

from toecan.calibration import CalibrationError, camber_deg, heading_deg, sensor_frame
from toecan.geometry import axis_angle, euler_to_matrix, matrix_to_euler, mean_rotation, rotation_about, wrap_deg
from toecan.geometry_twins import (
    HeadingPlane,
    camber_of,
    deviations_deg,
    deviations_of_blocks,
    euler_of,
    euler_rows,
    mean_rotation_of,
    mean_rotations_of,
    rotation_between_deg,
    rotation_step_deg,
    rows_of,
    wrap,
)

# A misaligned gyro (housing axes in G as columns), as in test_estimators.py.
R_GS = euler_to_matrix(0.0, -1.2, 0.8)
FRAME = sensor_frame(R_GS[:, 2])


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    e = np.column_stack([rng.uniform(-180, 180, n), rng.uniform(-89.9, 89.9, n), rng.uniform(-180, 180, n)])
    return euler_to_matrix(*e.T)


def test_scalar_eq1_twin_equals_geometry_on_random_inputs() -> None:
    rng = np.random.default_rng(31)
    e = np.column_stack([rng.uniform(-180, 180, 2000), rng.uniform(-90, 90, 2000), rng.uniform(-180, 180, 2000)])
    e[:4] = [[180.0, 90.0, -180.0], [-180.0, -90.0, 0.0], [0.0, 0.0, 0.0], [1e-9, -1e-9, 359.0]]
    want = euler_to_matrix(*e.T)
    got = np.array([euler_rows(*row) for row in e.tolist()]).reshape(-1, 3, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_scalar_heading_twin_equals_calibration_on_random_inputs() -> None:
    rng = np.random.default_rng(32)
    for _ in range(300):
        frame = sensor_frame(np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, 0.05, 3))
        R_ref, R_now = random_rotations(rng, 2)
        # mostly small turns (a wheel's heading), some of any size, the vertical tilted a little or not given
        if rng.random() < 0.7:
            R_now = R_ref @ rotation_about(frame.k + rng.normal(0, 0.02, 3), rng.normal(0.0, 5.0))
        up = R_ref @ frame.k if rng.random() < 0.5 else R_ref @ frame.k + rng.normal(0.0, 0.03, 3)
        want = heading_deg(frame, R_ref, R_now, up)
        got = HeadingPlane(frame, rows_of(R_ref), tuple(up)).heading_deg(rows_of(R_now))
        assert abs(float(wrap_deg(got - want))) < 1e-12
        assert -180.0 < got <= 180.0
    with pytest.raises(CalibrationError, match="vertical"):  # the same refusal as heading_deg
        HeadingPlane(FRAME, rows_of(np.eye(3)), tuple(FRAME.i))


def reference_deviations_deg(R_mean: np.ndarray, Rs: np.ndarray) -> np.ndarray:
    axis, angle = axis_angle(np.swapaxes(R_mean, -1, -2) @ Rs, degrees=True)
    return axis * np.asarray(angle)[..., None]


@pytest.mark.parametrize("spread_deg", [0.0, 1e-14, 0.01, 30.0, 120.0])
def test_window_deviation_twin_equals_axis_angle(spread_deg: float) -> None:
    rng = np.random.default_rng(33)
    R_mean = random_rotations(rng, 1)[0]
    axes = rng.normal(size=(500, 3))
    Rs = R_mean @ rotation_about(axes, rng.normal(0.0, spread_deg, 500))
    Rs[0] = R_mean  # a sample exactly at the mean
    np.testing.assert_allclose(deviations_deg(R_mean, Rs), reference_deviations_deg(R_mean, Rs), rtol=0, atol=1e-12)


def test_scalar_mean_rotation_camber_and_wrap_twins_equal_the_pure_modules() -> None:
    rng = np.random.default_rng(38)
    for _ in range(200):
        R0 = random_rotations(rng, 1)[0]
        spread = rng.choice([1e-3, 1.0, 60.0])
        Rs = R0 @ rotation_about(rng.normal(size=(20, 3)), rng.normal(0.0, spread, 20))
        np.testing.assert_allclose(mean_rotation_of(Rs.mean(axis=0)), mean_rotation(Rs), rtol=0, atol=1e-12)
        frame = sensor_frame(np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, 0.05, 3))
        up = rng.normal(size=3) + [0.0, 0.0, 3.0]
        for side in ("left", "right"):
            assert camber_of(frame, tuple(up), side) == pytest.approx(camber_deg(frame, up, side), abs=1e-12)
    for h in [-540.0, -180.0, -179.999, 0.0, 179.999, 180.0, 359.0, 1e-17, *rng.uniform(-1000, 1000, 100)]:
        assert wrap(h) == pytest.approx(float(wrap_deg(h)), abs=1e-12)
        assert -180.0 < wrap(h) <= 180.0


def test_scalar_inverse_eq1_twin_equals_geometry() -> None:
    rng = np.random.default_rng(36)
    Rs = np.concatenate([random_rotations(rng, 500), euler_to_matrix([30.0, -70.0], [90.0, -90.0], [10.0, 5.0])])
    for R in Rs:
        np.testing.assert_allclose(euler_of(R), matrix_to_euler(R), rtol=0, atol=1e-12)


def test_rotation_between_twin_equals_the_angle_of_the_relative_rotation() -> None:
    # rotation_between_deg / rotation_step_deg: the angle of A^T B (geometry.axis_angle), from 0 to 180°
    rng = np.random.default_rng(40)
    A = random_rotations(rng, 1000)
    B = np.concatenate([random_rotations(rng, 500), A[500:] @ rotation_about(rng.normal(size=(500, 3)),
                                                                              rng.normal(0.0, 0.5, 500))])
    B[0], B[1] = A[0], A[1] @ rotation_about([0.0, 0.0, 1.0], 180.0)
    _, want = axis_angle(np.swapaxes(A, -1, -2) @ B, degrees=True)
    got = np.array([rotation_between_deg(rows_of(a), rows_of(b)) for a, b in zip(A, B)])
    mid = (want > 10.0) & (want < 170.0)
    assert mid.sum() > 350  # the random half; the small turns are checked to 1e-6 below
    np.testing.assert_allclose(got[mid], want[mid], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)  # acos near 0 or 180° loses digits (≈1e-14/sin θ)
    assert got[0] == pytest.approx(0.0, abs=1e-6) and got[1] == pytest.approx(180.0, abs=1e-6)
    e = np.column_stack([rng.uniform(-180, 180, 200), rng.uniform(-89, 89, 200), rng.uniform(-180, 180, 200)])
    f = e + rng.normal(0.0, 20.0, e.shape)
    for x, y in zip(e.tolist(), f.tolist()):
        _, ang = axis_angle(euler_to_matrix(*x).T @ euler_to_matrix(*y), degrees=True)
        assert rotation_step_deg(x, y) == pytest.approx(float(ang), abs=1e-6)


def test_stacked_mean_rotation_twin_equals_geometry_per_window() -> None:
    rng = np.random.default_rng(41)
    stacks = []
    for _ in range(50):
        R0 = random_rotations(rng, 1)[0]
        stacks.append(R0 @ rotation_about(rng.normal(size=(30, 3)), rng.normal(0.0, rng.choice([1e-3, 1.0, 60.0]), 30)))
    got = mean_rotations_of(np.array([Rs.mean(axis=0) for Rs in stacks]))
    for g, Rs in zip(got, stacks):
        np.testing.assert_allclose(g, mean_rotation(Rs), rtol=0, atol=1e-12)


def test_block_deviation_twin_equals_axis_angle_per_block() -> None:
    # k windows at once, one of them with deviations beyond 90° (where the twin hands over to axis_angle)
    rng = np.random.default_rng(42)
    means = random_rotations(rng, 4)
    spreads = [0.0, 0.01, 5.0, 120.0]
    blocks = np.array([R @ rotation_about(rng.normal(size=(200, 3)), rng.normal(0.0, s, 200)) for R, s in zip(means, spreads)])
    got = deviations_of_blocks(means, blocks.reshape(4, 200, 9))
    for k in range(4):
        np.testing.assert_allclose(got[k], reference_deviations_deg(means[k], blocks[k]), rtol=0, atol=1e-12)
