"""Theorem 1, estimate_z_axis, the sensor frame, heading and camber.

Synthetic poses are built by hand from geometry.py: a housing S lying on a
platform, turned about the platform normal, carrying a gyro G misaligned by a
known R_GS; the Euler sets are those of G relative to G0 (the gyro at ZERO).
"""

from __future__ import annotations

import numpy as np
import pytest

from toecan.calibration import (
    MIN_TURN_DEG,
    CalibrationError,
    SensorFrame,
    camber_deg,
    check_plausible,
    estimate_z_axis,
    heading_deg,
    sensor_frame,
    theorem1_z_axis,
)
from toecan.geometry import angle_between_deg, euler_to_matrix, matrix_to_euler, rotation_about, wrap_deg

E_X, E_Y, E_Z = np.eye(3)

# Housing axes in G as columns (v_G = R_GS·v_S): a few degrees of assembly misalignment.
R_GS = euler_to_matrix(1.5, -2.0, 2.5)
K_TRUE = R_GS[:, 2]


def make_poses(
    turns_deg: list[float],
    zero_turn_deg: float = 0.0,
    R_gs: np.ndarray = R_GS,
    platform: tuple[float, float, float] = (0.0, 0.0, 0.0),
    tilt: dict[int, tuple[tuple[float, float, float], float]] | None = None,
) -> np.ndarray:
    """Euler sets (N, 3) of the gyro after turning the housing by ``turns_deg`` about the platform normal.

    ``zero_turn_deg``: the housing turn at which the gyro was zeroed (G0).
    ``platform``: Euler set of the platform in the world (it need not be level).
    ``tilt``: {pose index: (world axis, degrees)} tilts that pose off the platform.
    """
    W_P = euler_to_matrix(*platform)

    def W_G(turn: float, index: int | None = None) -> np.ndarray:
        W_S = W_P @ rotation_about(E_Z, turn)
        if tilt and index in tilt:
            axis, angle = tilt[index]
            W_S = rotation_about(axis, angle) @ W_S
        return W_S @ R_gs.T

    G0 = W_G(zero_turn_deg)
    return np.array([matrix_to_euler(G0.T @ W_G(t, n)) for n, t in enumerate(turns_deg)])


# --------------------------------------------------------------------- Theorem 1


def test_theorem1_identity_misalignment_gives_ez_by_hand() -> None:
    # ΔV1 = (cos30 − 1, sin30, 0), ΔV2 = (cos30 − 1, −sin30, 0): the cross product is
    # (0, 0, 2·sin30·(1 − cos30)) = (0, 0, 0.1340), so k = e_z.
    c, s = np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))
    cross_z = (c - 1) * (-s) - s * (c - 1)
    assert cross_z == pytest.approx(0.1339746, abs=1e-7)
    np.testing.assert_allclose(theorem1_z_axis([30, 0, 0], [-30, 0, 0]), E_Z, atol=1e-15)


def test_theorem1_recovers_misaligned_axis_noiselessly() -> None:
    p = make_poses([0.0, 30.0, -30.0])
    np.testing.assert_allclose(p[0], 0.0, atol=1e-12)  # the zero pose is G0 itself
    k = theorem1_z_axis(p[1], p[2])
    np.testing.assert_allclose(k, K_TRUE, atol=1e-9)
    # Unequal turns on a tilted platform: still exact (only flatness matters).
    p = make_poses([0.0, 47.0, -12.0], platform=(10.0, 1.0, -2.0))
    np.testing.assert_allclose(theorem1_z_axis(p[1], p[2]), K_TRUE, atol=1e-9)


@pytest.mark.parametrize(
    ("e1", "e2", "fragment"),
    [
        ([-30, 0, 0], [-40, 0, 0], "counter-clockwise"),
        ([30, 0, 0], [40, 0, 0], "clockwise"),
        ([0, 0, 0], [-30, 0, 0], "counter-clockwise"),
        ([5, 0, 0], [-30, 0, 0], "turn too small: the rotation G0 to pose 1 is 5.000°"),
        ([30, 0, 0], [-9.9, 0, 0], "turn too small: the rotation G0 to pose 2 is 9.900°"),
        ([178, 0, 0], [-178, 0, 0], "turn too small: the rotation pose 1 to pose 2 is 4.000°"),
        ([np.nan, 0, 0], [-30, 0, 0], "not finite"),
        ([30, 0, 0], [-30, np.inf, 0], "not finite"),
        ([30, 0], [-30, 0, 0], "shape"),
        ("abc", [-30, 0, 0], "Euler set"),
    ],
)
def test_theorem1_refuses(e1: object, e2: object, fragment: str) -> None:
    with pytest.raises(CalibrationError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        theorem1_z_axis(e1, e2)  # type: ignore[arg-type]


def test_theorem1_refuses_gyro_x_out_of_plane() -> None:
    # A gyro whose x-axis is 60° out of the platform plane (mounted on its side): ΔV is half the chord.
    R_side = rotation_about(E_Y, -60.0)  # housing axes in G: housing z = (−sin60°, 0, cos60°)
    np.testing.assert_allclose(R_side[:, 2], [-np.sin(np.pi / 3), 0.0, 0.5], atol=1e-15)
    p = make_poses([0.0, 30.0, -30.0], R_gs=R_side)
    assert p[1, 0] > 0 > p[2, 0]
    with pytest.raises(CalibrationError, match="60.0° out of the platform plane"):
        theorem1_z_axis(p[1], p[2])


def test_min_turn_is_ten_degrees() -> None:
    assert MIN_TURN_DEG == 10.0  # the documented limit; the messages above quote it


# ---------------------------------------------------------------- estimate_z_axis


def test_estimate_noiseless_nonzero_reference_mixed_turns() -> None:
    # Zeroed at −13°, reference at +20°, then turns of mixed size and sign (one across ±180°).
    p = make_poses([20.0, 110.0, -75.0, 200.0, 5.0], zero_turn_deg=-13.0, platform=(0.0, 0.4, -0.3))
    assert np.linalg.norm(p[0]) > 1.0
    est = estimate_z_axis(p)
    np.testing.assert_allclose(est.k, K_TRUE, atol=1e-9)
    np.testing.assert_allclose(est.k_eig, K_TRUE, atol=1e-9)
    # Compared on the circle: a turn of 180° may come out as −180° (+ rounding), the same angle.
    np.testing.assert_allclose(wrap_deg(est.turn_angles_deg - np.array([0.0, 90.0, -95.0, 180.0, -15.0])), 0.0, atol=1e-9)
    assert np.all((est.turn_angles_deg > -180.0) & (est.turn_angles_deg <= 180.0))
    assert est.n_poses == 5 and est.dof == 6
    assert est.residual_deg < 1e-9
    assert np.all(est.pose_residuals_deg < 1e-9)
    assert est.sigma_estimated and est.sigma_pose_deg < 1e-9
    assert est.k[2] > 0.0
    assert np.linalg.norm(est.k) == pytest.approx(1.0)
    np.testing.assert_allclose(est.tangent_basis @ est.k, 0.0, atol=1e-12)
    check_plausible(est)  # a clean calibration passes


def test_estimate_sign_convention_points_along_gyro_z() -> None:
    # Clockwise-only turns: the closed form's sign would come from the turn direction; ours does not.
    p = make_poses([0.0, -40.0, -100.0])
    est = estimate_z_axis(p)
    np.testing.assert_allclose(est.k, K_TRUE, atol=1e-9)
    np.testing.assert_allclose(est.turn_angles_deg, [0.0, -40.0, -100.0], atol=1e-9)


def test_estimate_given_sigma_scales_uncertainty_by_hand() -> None:
    # Three poses 0/+90/−90: the uncertainty is linear in the stated pose noise.
    p = make_poses([0.0, 90.0, -90.0])
    a = estimate_z_axis(p, sigma_deg=0.001)
    b = estimate_z_axis(p, sigma_deg=0.002)
    assert not a.sigma_estimated and a.sigma_pose_deg == 0.001
    assert b.sigma_deg == pytest.approx(2.0 * a.sigma_deg, rel=1e-12)
    # Order of magnitude: an axis from ~π/2-rad turns with 0.001° pose noise is known to ~0.001°.
    assert 0.0003 < a.sigma_deg < 0.002


@pytest.mark.parametrize(
    ("poses", "kwargs", "fragment"),
    [
        ([[0, 0, 0], [90, 0, 0]], {}, "too few poses: 2 given"),
        ([[0, 0, 0], [90, 0, 0], [np.nan, 0, 0]], {}, "pose 2 is not finite"),
        ([[0, 0, 0, 0], [90, 0, 0, 0], [1, 2, 3, 4]], {}, "shape"),
        ([[0, 0, 0], [4, 0, 0], [-4, 0, 0], [2, 0, 0]], {}, "largest rotation between any two poses is 8.000°"),
        ([[0, 0, 0], [90, 0, 0], [-90, 0, 0]], {"sigma_deg": 0.0}, "sigma_deg must be a positive"),
        ([[0, 0, 0], [90, 0, 0], [-90, 0, 0]], {"sigma_deg": float("nan")}, "sigma_deg must be a positive"),
        ("nope", {}, "poses must be"),
    ],
)
def test_estimate_refuses(poses: object, kwargs: dict[str, float], fragment: str) -> None:
    with pytest.raises(CalibrationError, match=fragment):
        estimate_z_axis(poses, **kwargs)  # type: ignore[arg-type]


def test_estimate_refuses_gyro_on_its_side() -> None:
    R_side = rotation_about(E_Y, -60.0)  # housing z is 60° from the gyro z
    p = make_poses([0.0, 90.0, 180.0], R_gs=R_side)
    with pytest.raises(CalibrationError, match=r"60\.0° from the gyro z-axis"):
        estimate_z_axis(p)


def test_check_plausible_names_the_tilted_pose() -> None:
    rng = np.random.default_rng(11)
    sigma = 0.01 / np.sqrt(200)
    p = make_poses([0.0, 90.0, 180.0, 270.0, 0.0], zero_turn_deg=-7.0, tilt={2: (E_X, 0.3)})
    est = estimate_z_axis(p + rng.normal(0.0, sigma, p.shape), sigma_deg=sigma)
    assert int(np.argmax(est.pose_residuals_deg)) == 2
    assert est.residual_deg > 50 * sigma
    with pytest.raises(CalibrationError, match=r"pose 2 \(0x2112\) is 0\.1\d\d° off the common axis"):
        check_plausible(est)
    # The same poses without the tilt pass.
    clean = make_poses([0.0, 90.0, 180.0, 270.0, 0.0], zero_turn_deg=-7.0)
    est = estimate_z_axis(clean + rng.normal(0.0, sigma, clean.shape), sigma_deg=sigma)
    assert est.residual_deg < 5 * sigma
    check_plausible(est)


def test_check_plausible_turn_span_and_sigma_limits() -> None:
    est = estimate_z_axis(make_poses([0.0, 12.0, -8.0]), sigma_deg=0.001)
    with pytest.raises(CalibrationError, match=r"span only 20\.000° about the z-axis \(minimum 30°\)"):
        check_plausible(est, min_turn_deg=30.0)
    check_plausible(est, min_turn_deg=15.0)
    with pytest.raises(CalibrationError, match="uncertainty .* exceeds 0.0001°"):
        check_plausible(est, max_sigma_deg=0.0001)


def test_estimate_uncertainty_is_honest_seeded() -> None:
    """300 seeded trials of the recommended procedure: the stated covariance matches the errors."""
    rng = np.random.default_rng(20240601)
    sigma = 0.01 / np.sqrt(200)  # 0.01° per sample averaged over 200 samples
    p = make_poses([0.0, 90.0, 180.0, 270.0, 0.0], zero_turn_deg=3.0, platform=(0.0, 0.2, 0.1))
    trials = 300
    chi2 = np.empty(trials)
    within = np.empty(trials, dtype=bool)
    var_ratio = np.empty(trials)
    for n in range(trials):
        noisy = p + rng.normal(0.0, sigma, p.shape)
        est = estimate_z_axis(noisy, sigma_deg=sigma)
        err = np.rad2deg(est.tangent_basis @ K_TRUE)  # k error along the two tangential axes
        chi2[n] = err @ np.linalg.solve(est.cov_tangent_deg2, err)
        within[n] = angle_between_deg(est.k, K_TRUE) < 2.45 * est.sigma_deg
        var_ratio[n] = (estimate_z_axis(noisy).sigma_pose_deg / sigma) ** 2
    # χ²(2): mean 2 (sd of the mean 2/√300 = 0.115); 95% under 5.991 (binomial sd 0.0126).
    assert 1.65 < chi2.mean() < 2.35
    assert 0.91 < np.mean(chi2 < 5.991) < 0.99
    assert 0.91 < within.mean() < 0.99
    # Estimated noise: σ̂² = RSS/(2N − 4) is unbiased; its ratio has sd √(2/6)/√300 = 0.033 on the mean.
    assert 0.88 < var_ratio.mean() < 1.12


# --------------------------------------------------------------------- the frame


def test_sensor_frame_orthonormal_right_handed() -> None:
    f = sensor_frame(K_TRUE * 3.0)  # any length
    assert isinstance(f, SensorFrame)
    np.testing.assert_allclose(f.R_GS.T @ f.R_GS, np.eye(3), atol=1e-15)
    assert np.linalg.det(f.R_GS) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(f.i, f.j), f.k, atol=1e-15)
    # i_S is the gyro x-axis projected on the platform: in the plane of e_x and k, on e_x's side.
    assert abs(np.dot(np.cross(E_X, f.k), f.i)) < 1e-15 and f.i[0] > 0
    # With no misalignment the frame is the gyro's.
    np.testing.assert_allclose(sensor_frame(E_Z).R_GS, np.eye(3), atol=1e-15)


@pytest.mark.parametrize(("k", "fragment"), [(E_X, "along the gyro x-axis"), ([0, 0, 0], "zero vector"),
                                             ([np.nan, 0, 1], "not finite"), ([[0, 0, 1]], "one 3-vector")])
def test_sensor_frame_refuses(k: object, fragment: str) -> None:
    with pytest.raises(CalibrationError, match=fragment):
        sensor_frame(k)  # type: ignore[arg-type]


# ----------------------------------------------------------------- heading, camber


# The true housing frame, straight from R_GS (the calibration cannot see the housing x-axis'
# yaw within the platform, so sensor_frame(K_TRUE) differs from it by a turn about k).
TRUE_FRAME = SensorFrame(k=R_GS[:, 2], i=R_GS[:, 0], j=R_GS[:, 1])


def _gyro_in_world(W_S: np.ndarray) -> np.ndarray:
    return W_S @ R_GS.T


def test_heading_two_degrees_ccw_is_plus_two() -> None:
    frame = TRUE_FRAME
    G0 = _gyro_in_world(rotation_about(E_Z, -5.0))  # zeroed elsewhere in the fixture
    R_ref = G0.T @ _gyro_in_world(np.eye(3))
    R_now = G0.T @ _gyro_in_world(rotation_about(E_Z, 2.0))
    assert heading_deg(frame, R_ref, R_now) == pytest.approx(2.0, abs=1e-12)
    # Camber and pitch of the housing do not change the heading of its x-axis.
    tilted = rotation_about(E_Z, 2.0) @ rotation_about(E_Y, 3.0) @ rotation_about(E_X, -1.0)
    assert heading_deg(frame, R_ref, G0.T @ _gyro_in_world(tilted)) == pytest.approx(2.0, abs=1e-12)
    # Clockwise is negative; vectorised over R_now.
    many = np.stack([G0.T @ _gyro_in_world(rotation_about(E_Z, a)) for a in (-3.0, 0.0, 179.0)])
    np.testing.assert_allclose(heading_deg(frame, R_ref, many), [-3.0, 0.0, 179.0], atol=1e-12)
    # The calibrated frame (x = gyro x projected, off the housing's by a turn about k) reads the
    # same heading for turns about the vertical: that offset cancels against the reference.
    assert heading_deg(sensor_frame(K_TRUE), R_ref, R_now) == pytest.approx(2.0, abs=1e-12)


def test_heading_uses_given_vertical() -> None:
    # Fixture tilted by 1° about x, the housing turned 10° about the true vertical: with the true
    # vertical given the heading is exact; the default vertical (the fixture normal) is off.
    frame = TRUE_FRAME
    tilt = rotation_about(E_X, 1.0)
    G0 = _gyro_in_world(tilt)
    R_ref = np.eye(3)
    R_now = G0.T @ _gyro_in_world(rotation_about(E_Z, 10.0) @ tilt)
    up_G0 = G0.T @ E_Z
    assert heading_deg(frame, R_ref, R_now, up_G0=up_G0) == pytest.approx(10.0, abs=1e-12)
    # Against the fixture normal instead, the turn about the true vertical reads differently.
    assert abs(heading_deg(frame, R_ref, R_now) - 10.0) > 1e-5


def test_heading_refuses_bad_input() -> None:
    frame = sensor_frame(E_Z)
    with pytest.raises(CalibrationError, match="3×3"):
        heading_deg(frame, np.eye(3), np.eye(2))
    with pytest.raises(CalibrationError, match="vertical"):
        heading_deg(frame, np.eye(3), np.eye(3), up_G0=E_X)
    with pytest.raises(CalibrationError, match="not finite"):
        heading_deg(frame, np.full((3, 3), np.nan), np.eye(3))


def test_camber_by_hand_each_side() -> None:
    c = np.deg2rad(1.5)
    identity = sensor_frame(E_Z)
    # Left wheel, top out (+y) by 1.5°: up_S = (0, −sin c, cos c).
    assert camber_deg(identity, [0.0, -np.sin(c), np.cos(c)], "left") == pytest.approx(1.5, abs=1e-12)
    # Right wheel, top out (−y) by 1.5°: up_S = (0, sin c, cos c).
    assert camber_deg(identity, [0.0, np.sin(c), np.cos(c)], "right") == pytest.approx(1.5, abs=1e-12)
    # The same vertical on the other side is negative camber; a still accelerometer's 1 g scale is irrelevant.
    assert camber_deg(identity, [0.0, 2 * np.sin(c), 2 * np.cos(c)], "left") == pytest.approx(-1.5, abs=1e-12)


def test_camber_through_misaligned_frame() -> None:
    frame = TRUE_FRAME
    for side, W_S, expected in (
        ("left", rotation_about(E_X, -0.8), 0.8),   # left top out: Rx(−c)
        ("right", rotation_about(E_X, 0.8), 0.8),   # right top out: Rx(+c)
        ("right", rotation_about(E_X, -0.5), -0.5),  # right top in
    ):
        W_G = _gyro_in_world(rotation_about(E_Y, 2.0) @ W_S)  # a pendulum not quite level in pitch
        up_G = W_G.T @ E_Z
        assert camber_deg(frame, up_G, side) == pytest.approx(expected, abs=1e-9)  # type: ignore[arg-type]
    ups = np.stack([_gyro_in_world(rotation_about(E_X, -a)).T @ E_Z for a in (0.0, 1.0, -2.0)])
    np.testing.assert_allclose(camber_deg(frame, ups, "left"), [0.0, 1.0, -2.0], atol=1e-9)


def test_camber_refuses_bad_input() -> None:
    with pytest.raises(CalibrationError, match="side must be 'left' or 'right'"):
        camber_deg(sensor_frame(E_Z), E_Z, "front")  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match="zero vector"):
        camber_deg(sensor_frame(E_Z), [0, 0, 0], "left")
    with pytest.raises(CalibrationError, match="up_G must be a 3-vector"):
        camber_deg(sensor_frame(E_Z), [0, 1], "left")


# --------------------------------------------------------------------- honest σ (issue 10)


def test_estimated_sigma_covers_95_percent_with_few_residuals() -> None:
    """σ from the residuals (6 dof at five poses): 2.45σ must still hold ~95%, not the F(2, 6) law's 87.5%."""
    rng = np.random.default_rng(7)
    sigma = 0.01 / np.sqrt(200)
    p = make_poses([0.0, 90.0, 180.0, 270.0, 0.0], zero_turn_deg=3.0)
    within = []
    for _ in range(600):
        est = estimate_z_axis(p + rng.normal(0.0, sigma, p.shape))
        within.append(angle_between_deg(est.k, K_TRUE) < 2.45 * est.sigma_deg)
    # 95% expected; binomial sd at 600 trials 0.009 (the uncorrected σ gives 0.875)
    assert 0.925 < np.mean(within) < 0.975
    assert estimate_z_axis(p + rng.normal(0.0, sigma, p.shape)).coverage_factor == pytest.approx(1.310, abs=1e-3)
    assert estimate_z_axis(p, sigma_deg=sigma).coverage_factor == 1.0


def _gyro_poses(M: np.ndarray, turns_deg: list[float]) -> np.ndarray:
    """Euler sets a gyro with scale-factor/cross-axis matrix M reports after CCW turns about K_TRUE (in G).

    Integrates the small error E = ∫ R_G0G·M·k dψ along the path (0.1° steps), as the simulator does.
    """
    out = []
    E = np.zeros(3)
    psi_prev = 0.0
    for target in turns_deg:
        for psi in np.arange(psi_prev, target, 0.1):
            E += rotation_about(K_TRUE, psi + 0.05) @ (M @ K_TRUE) * np.deg2rad(0.1)
        psi_prev = target
        R = rotation_about(E / np.linalg.norm(E), np.linalg.norm(E), degrees=False) if E.any() else np.eye(3)
        out.append(matrix_to_euler(R @ rotation_about(K_TRUE, target)))
    return np.array(out)


def test_gyro_matrix_term_predicts_the_axis_error() -> None:
    """The fit sees the apparent axis: its error from M matches the propagated sensitivity, and σ carries it."""
    M = 1e-6 * np.array([[800.0, -250.0, 300.0], [120.0, -600.0, -280.0], [90.0, 310.0, 500.0]])
    p = _gyro_poses(M, [0.0, 90.0, 180.0, 270.0, 360.0])
    est = estimate_z_axis(p, sigma_deg=1e-5, gyro_scale_ppm=700.0, gyro_cross_axis_ppm=290.0)
    err = np.rad2deg(est.tangent_basis @ K_TRUE)  # (minus) k's error on the tangent axes
    assert np.linalg.norm(err) > 0.005  # M tilts the fitted axis by far more than the noise
    from toecan.calibration import _gyro_matrix_sensitivity, _jacobian  # the first-order model itself

    psi = np.deg2rad(est.turn_angles_deg)
    G = _gyro_matrix_sensitivity(est.k, psi, est.tangent_basis, _jacobian(est.k, psi, est.tangent_basis))
    predicted = np.rad2deg(G @ (M @ K_TRUE))
    assert np.allclose(-err, predicted, atol=0.1 * np.linalg.norm(err)), (err, predicted)
    assert est.sigma_gyro_deg > 0.005 and est.sigma_deg >= est.sigma_gyro_deg
    assert estimate_z_axis(p, sigma_deg=1e-5).sigma_gyro_deg == 0.0


def test_quantisation_bias_by_hand() -> None:
    from toecan.calibration import quantisation_bias_deg

    lsb = 180.0 / 32768.0
    assert quantisation_bias_deg(0.0, lsb) == pytest.approx(lsb / np.sqrt(12.0), rel=0.01)
    assert quantisation_bias_deg(0.01, lsb) < 1e-12  # 0.01° noise dithers the 0.0055° steps
    assert 0.0005 < quantisation_bias_deg(0.001, lsb) < 0.0015
    assert quantisation_bias_deg(0.001, 0.0) == 0.0
    with pytest.raises(CalibrationError, match="pose_floor_deg"):
        estimate_z_axis(make_poses([0.0, 90.0, 180.0]), pose_floor_deg=-1.0)


# --------------------------------------------------------------------- camber from gravity (issue 10)


def _platform_accels(poses: np.ndarray, up_G0: np.ndarray, bias_G: np.ndarray) -> np.ndarray:
    """What a still accelerometer with bias reads at each pose: R_iᵀ·up_G0 + b (in G)."""
    Rs = euler_to_matrix(poses[:, 0], poses[:, 1], poses[:, 2])
    return np.einsum("nji,j->ni", Rs, up_G0) + bias_G


def test_gravity_reference_tells_tilt_bias_and_cancels_the_z_axis_error() -> None:
    from toecan.calibration import fit_gravity_reference, gravity_camber_deg

    turns = [0.0, 90.0, 180.0, 270.0, 0.0]
    tilt_axis = np.array([0.6, 0.8, 0.0])
    platform = rotation_about(tilt_axis, 0.5)  # a platform 0.5° out of level
    W_P_G = [platform @ rotation_about(E_Z, t) @ R_GS.T for t in turns]  # gyro axes in the world
    G0 = W_P_G[0]
    poses = np.array([matrix_to_euler(G0.T @ R) for R in W_P_G])
    up_G0 = G0.T @ E_Z
    bias = np.array([0.012, -0.008, 0.015])  # g, a consumer-size bias, along k too
    ref = fit_gravity_reference(poses, _platform_accels(poses, up_G0, bias), K_TRUE)
    assert ref.tilt_deg == pytest.approx(0.5, abs=1e-6)
    # a z-axis 0.3° off the truth (what a gyro cross-axis error does to the fit)
    k_hat = rotation_about(np.cross(K_TRUE, E_X), 0.3) @ K_TRUE
    frame = sensor_frame(k_hat)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        for camber in (-1.5, 0.0, 0.8):
            # on the wheel: the housing rolled by the camber about its x axis, gravity read with the same bias
            up_S = np.array([0.0, sign * np.sin(np.radians(camber)), np.cos(np.radians(camber))])
            a = R_GS @ up_S + bias
            c, sigma = gravity_camber_deg(frame, ref, a, side)
            assert c == pytest.approx(camber, abs=1e-3)  # second order (bias × camber, k error × camber)
            naive = camber_deg(frame, a, side)  # the raw accelerometer: bias and k error in full
            assert abs(naive - camber) > 0.2
            assert sigma == pytest.approx(0.0, abs=1e-6)  # noiseless poses, no floor given


def test_gravity_camber_sigma_covers_its_errors_seeded() -> None:
    from toecan.calibration import fit_gravity_reference, gravity_camber_deg

    rng = np.random.default_rng(11)
    poses = make_poses([0.0, 90.0, 180.0, 270.0, 0.0])
    Rs = euler_to_matrix(poses[:, 0], poses[:, 1], poses[:, 2])
    up_G0 = Rs[0] @ K_TRUE
    frame = sensor_frame(K_TRUE)
    noise = 0.0005 / np.sqrt(200)  # 0.5 mg per sample, 200 samples per mean
    within = []
    for _ in range(400):
        bias = rng.normal(0.0, 0.001, 3)
        acc = _platform_accels(poses, up_G0, bias) + rng.normal(0.0, noise, (5, 3))
        ref = fit_gravity_reference(poses, acc, K_TRUE)
        a = R_GS @ np.array([0.0, -np.sin(np.radians(1.0)), np.cos(np.radians(1.0))]) + bias + rng.normal(0, noise, 3)
        c, s = gravity_camber_deg(frame, ref, a, "left", accel_sem_g=noise)
        within.append(abs(c - 1.0) < 1.96 * s)
    assert 0.92 < np.mean(within) < 0.99


def test_gravity_reference_refuses_bad_input() -> None:
    from toecan.calibration import fit_gravity_reference

    poses = make_poses([0.0, 90.0, 180.0])
    with pytest.raises(CalibrationError, match="accel_g"):
        fit_gravity_reference(poses, np.zeros((2, 3)), K_TRUE)
    with pytest.raises(CalibrationError, match="turn enough"):
        fit_gravity_reference(make_poses([0.0, 0.0, 0.0]), np.tile(K_TRUE, (3, 1)), K_TRUE)
