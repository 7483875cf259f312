"""estimate_z_axis with the drift between poses (issue 10): a gyro-bias nuisance and the ARW's GLS.

The poses are integrated here sample by sample (10 ms), independently of the estimator's closed-form
drift maps: a housing turned about k on the platform, its gyro error e(t) = Σ R(t)·(b + ARW noise)·dt
in G0, each pose the mean of its capture window (first order: Exp(ē)·A·Rot(k, ψ)).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from toecan.calibration import CalibrationError, estimate_z_axis
from toecan.estimators import window_estimate
from toecan.geometry import angle_between_deg, euler_to_matrix, matrix_to_euler, rotation_about
from toecan.sim import GRADES, SimulatedSensor

K_TRUE = euler_to_matrix(1.5, -2.0, 2.5)[:, 2]
A_REF = euler_to_matrix(20.0, 0.7, -0.4)  # the reference pose in G0
BACK_AND_FORTH = (90.0, -180.0, 270.0, -180.0)  # headings 0, 90, −90, 180, 0
DT = 0.01


def _exp(w: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(w))
    return np.eye(3) if a == 0.0 else rotation_about(w / a, a, degrees=False)


def simulate(turns: tuple[float, ...], bias_deg_per_h: np.ndarray | None = None, arw_deg_per_rt_h: float = 0.0,
             pose_s: float = 2.0, gap_s: float = 1.5, turn_s: float | None = None,
             rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Euler sets (N, 3) and capture windows (N, 2) s of a z-axis procedure with a drifting gyro.

    ``turn_s``: the turn's duration at the start of each gap (default: the whole gap, constant rate).
    """
    heads = np.concatenate([[0.0], np.cumsum(turns)])
    n = len(heads)
    t = np.arange(0.0, n * pose_s + (n - 1) * gap_s, DT)
    period = pose_s + gap_s
    i = np.minimum((t // period).astype(int), n - 1)
    u = t - i * period - pose_s  # time into the gap after pose i (< 0: capturing)
    ts = gap_s if turn_s is None else turn_s
    frac = np.clip(u / ts, 0.0, 1.0)
    psi = np.deg2rad(heads[i] + frac * (heads[np.minimum(i + 1, n - 1)] - heads[i]))
    R = A_REF @ rotation_about(K_TRUE, psi, degrees=False)
    rate = np.zeros((len(t), 3))
    if bias_deg_per_h is not None:
        rate += np.deg2rad(np.asarray(bias_deg_per_h) / 3600.0)
    if arw_deg_per_rt_h > 0.0:
        assert rng is not None
        rate += rng.standard_normal((len(t), 3)) * np.deg2rad(arw_deg_per_rt_h / 60.0) / np.sqrt(DT)
    e = np.cumsum(np.einsum("nij,nj->ni", R, rate) * DT, axis=0)
    eulers, windows = [], []
    for m in range(n):
        inside = (i == m) & (u < 0.0)
        windows.append((t[inside][0], t[inside][-1]))
        R_pose = _exp(e[inside].mean(axis=0)) @ A_REF @ rotation_about(K_TRUE, np.deg2rad(heads[m]), degrees=False)
        eulers.append([float(x) for x in matrix_to_euler(R_pose)])
    return np.array(eulers), np.array(windows)


def test_a_constant_drift_is_removed_exactly() -> None:
    # 3 °/h of bias across the axis (ADIS16495 class after start-up: ~3 °/h): Theorem 1's model reads it
    # as a tilt of k; the drift model removes it (what is left is the 10 ms integration's discretisation).
    bias = np.array([3.0, -2.0, 1.0])
    poses, windows = simulate(BACK_AND_FORTH, bias)
    old = estimate_z_axis(poses)
    new = estimate_z_axis(poses, pose_windows_s=windows, planned_turns_deg=BACK_AND_FORTH)
    assert angle_between_deg(old.k, K_TRUE) > 2e-4
    assert angle_between_deg(new.k, K_TRUE) < 0.01 * angle_between_deg(old.k, K_TRUE)
    assert new.dof == 4 and new.residual_deg < 1e-5 < old.residual_deg
    b_perp = bias - (bias @ K_TRUE) * K_TRUE
    assert new.gyro_drift_deg_per_h is not None
    assert np.allclose(new.gyro_drift_deg_per_h, b_perp, atol=0.1)


def test_the_planned_turn_tells_plus_270_from_minus_90() -> None:
    # the +270° turn taken the short way (−90°) integrates the bias over another path
    poses, windows = simulate(BACK_AND_FORTH, np.array([3.0, -2.0, 1.0]))
    shortest = estimate_z_axis(poses, pose_windows_s=windows)
    assert angle_between_deg(shortest.k, K_TRUE) > 1e-5


def test_the_turns_timing_within_the_gap_is_modelled() -> None:
    # the turn takes 1 s of the 1.5 s between captures: told so, the drift model is exact again;
    # assuming the whole gap, it leaves an error of the drift's order
    bias = np.array([3.0, -2.0, 1.0])
    poses, windows = simulate(BACK_AND_FORTH, bias, turn_s=1.0)
    kw: dict[str, Any] = {"pose_windows_s": windows, "planned_turns_deg": BACK_AND_FORTH}
    turns = np.stack([windows[:-1, 1] + DT / 2, windows[:-1, 1] + DT / 2 + 1.0], axis=1)
    told = angle_between_deg(estimate_z_axis(poses, turn_windows_s=turns, **kw).k, K_TRUE)
    whole_gap = angle_between_deg(estimate_z_axis(poses, **kw).k, K_TRUE)
    assert told < 5e-6 < 1e-4 < whole_gap


def test_turns_all_one_way_cannot_tell_drift_from_tilt() -> None:
    # time ∝ angle: the drift of a steady CCW procedure is exactly a tilt of the axis
    poses, windows = simulate((90.0,) * 4, np.array([3.0, -2.0, 1.0]))
    with pytest.raises(CalibrationError, match="back and forth"):
        estimate_z_axis(poses, pose_windows_s=windows, planned_turns_deg=(90.0,) * 4)
    est = estimate_z_axis(poses, pose_windows_s=windows, gyro_drift=False)  # the old model, with windows
    assert est.gyro_drift_deg_per_h is None and est.dof == 6


def test_drift_and_arw_sigma_covers_95_percent_seeded() -> None:
    # industrial grade: ARW 0.09 °/√h, 3 °/h bias, 0.003° Euler noise over 200 samples per pose; σ known
    # (the walk's covariance) and σ's scale estimated from the 4 residual degrees of freedom
    rng = np.random.default_rng(20261222)
    white = 0.003 / np.sqrt(200)
    inside: dict[bool, list[bool]] = {True: [], False: []}
    sigmas = []
    for _ in range(150):
        poses, windows = simulate(BACK_AND_FORTH, rng.normal(0.0, 3.1, 3), 0.09, rng=rng)
        poses = poses + rng.normal(0.0, white, poses.shape)
        for known in (True, False):
            est = estimate_z_axis(poses, sigma_deg=white if known else None, pose_windows_s=windows,
                                  arw_deg_per_rt_h=0.09, planned_turns_deg=BACK_AND_FORTH)
            inside[known].append(bool(angle_between_deg(est.k, K_TRUE) <= 2.4477 * est.sigma_deg))
            if known:
                sigmas.append(est.sigma_deg)
    assert 0.90 <= np.mean(inside[True]) <= 0.99
    assert 0.90 <= np.mean(inside[False]) <= 0.99
    assert np.std(sigmas) < 0.05 * np.mean(sigmas)  # known: the walk's σ, not the residuals' guess


def test_gls_beats_independent_poses_under_arw_seeded() -> None:
    rng = np.random.default_rng(7)
    old, new = [], []
    for _ in range(120):
        poses, windows = simulate(BACK_AND_FORTH, None, 0.09, rng=rng)
        old.append(angle_between_deg(estimate_z_axis(poses).k, K_TRUE))
        new.append(angle_between_deg(estimate_z_axis(poses, pose_windows_s=windows, arw_deg_per_rt_h=0.09,
                                                     gyro_drift=False).k, K_TRUE))
    assert np.percentile(new, 95) < 0.9 * np.percentile(old, 95)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"pose_windows_s": [[0, 1]] * 5}, "starts before pose 0"),
        ({"pose_windows_s": [[0, 1], [3, 2], [4, 5], [6, 7], [8, 9]]}, "ends before it starts"),
        ({"pose_windows_s": [[0, 1]] * 4}, "shape (5, 2)"),
        ({"pose_windows_s": [[0, np.nan], [2, 3], [4, 5], [6, 7], [8, 9]]}, "not finite"),
        ({"arw_deg_per_rt_h": 0.09}, "needs pose_windows_s"),
        ({"arw_deg_per_rt_h": -1.0}, "arw_deg_per_rt_h"),
        ({"pose_windows_s": [[2 * i, 2 * i + 1] for i in range(5)], "planned_turns_deg": [90.0]}, "4 finite turns"),
        ({"turn_windows_s": [[1, 2]] * 4}, "needs pose_windows_s"),
        ({"pose_windows_s": [[2 * i, 2 * i + 1] for i in range(5)], "turn_windows_s": [[0.5, 2]] * 4},
         "each turn must start after"),
    ],
)
def test_drift_inputs_refused(kwargs: dict, fragment: str) -> None:
    poses, _ = simulate(BACK_AND_FORTH)
    with pytest.raises(CalibrationError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        estimate_z_axis(poses, **kwargs)


def test_the_drift_model_needs_four_poses() -> None:
    poses, windows = simulate((90.0, -180.0))
    with pytest.raises(CalibrationError, match="at least 4"):
        estimate_z_axis(poses, pose_windows_s=windows)


@pytest.mark.parametrize("turns", [(90.0,) * 4, BACK_AND_FORTH, (30.0, -75.0, 215.0, -160.0, -110.0)])
def test_a_gyro_matrix_error_is_a_tilt_of_the_axis_whatever_the_path(turns: tuple[float, ...]) -> None:
    # What the intrinsic fit leaves of M, no platform procedure can see: on the simulator (its gyro
    # integrates (I + M)·ω sample by sample, nothing else wrong) every path finds the apparent axis
    # (I + M)·k with no residual, the drift model too.
    M = np.array([[0.0, 2e-4, -3e-4], [1e-4, 0.0, 4e-4], [-2e-4, 1e-4, 5e-4]])
    sen = SimulatedSensor(GRADES["ideal"], seed=3, scale_factor_matrix=M, quantize=False)
    poses, windows = [], []
    sen.advance(0.5)
    for m in range(len(turns) + 1):
        if m:
            sen.turn(turns[m - 1], duration_s=1.0)
            sen.read(150)
        b = sen.read(100)
        windows.append((b.t_s[0], b.t_s[-1]))
        poses.append(window_estimate(b.t_s, b.euler_deg, b.accel_g).euler_mean_deg)
    apparent = (np.eye(3) + M) @ sen.k_true
    est = estimate_z_axis(np.array(poses), pose_windows_s=np.array(windows), planned_turns_deg=turns,
                          gyro_drift=len(set(np.sign(turns))) > 1)
    assert angle_between_deg(est.k, apparent) < 2e-5 and est.residual_deg < 2e-5
    assert angle_between_deg(est.k, sen.k_true) > 0.02
