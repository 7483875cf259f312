"""The simulator's faces action (World.tip) and its accelerometer matrix M_a."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from toecan.geometry import euler_to_matrix
from toecan.sim import GRADES, SimStateError, SimulatedSensor
from toecan.sim.motion import PlatformPlace, matrix_to_rotvec, place_from_dict, rotvec_to_matrix
from toecan.sim.technician import record_still_poses


def ideal(**kw) -> SimulatedSensor:
    kw.setdefault("seed", 7)
    return SimulatedSensor(GRADES["ideal"], quantize=False, **kw)


def R_of(euler) -> np.ndarray:
    return euler_to_matrix(euler[0], euler[1], euler[2])


def test_tip_onto_the_top_turns_gravity_upside_down_in_the_housing() -> None:
    s = ideal(misalignment_deg=0.0)
    s.tip((180.0, 0.0, 0.0), duration_s=1.0)
    s.advance(1.5)
    b = s.read(5)
    np.testing.assert_allclose(b.accel_g, np.tile([0.0, 0.0, -1.0], (5, 1)), atol=1e-12)
    assert s.placement == "platform" and s.stationary
    assert s.place.support_rotvec_deg == (180.0, 0.0, 0.0)


def test_tip_is_one_rotation_about_a_fixed_housing_axis_and_keeps_the_heading() -> None:
    s = ideal()
    s.turn(30.0, duration_s=0.5)
    s.advance(1.0)
    before = s.read(1)
    s.tip((0.0, 45.0, 0.0), duration_s=2.0)
    moving = s.read(200)
    s.advance(0.5)
    after = s.read(1)
    R0 = R_of(before.euler_deg[0])
    rel = [R0.T @ R_of(e) for e in moving.euler_deg]
    # every intermediate relative rotation is about the same gyro axis: the housing's y in G
    axis = s.R_SG.T @ [0.0, 1.0, 0.0]
    for R in rel[20:-20]:
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        assert abs(abs(np.dot(w / np.linalg.norm(w), axis)) - 1.0) < 1e-9
    np.testing.assert_allclose(R0.T @ R_of(after.euler_deg[0]),
                               s.R_SG.T @ rotvec_to_matrix([0.0, math.radians(45.0), 0.0]) @ s.R_SG, atol=1e-9)
    assert s.heading_deg == pytest.approx(30.0, abs=1e-9)  # the housing x still points where it did
    assert not moving.stationary_truth[50:150].any()


def test_tip_needs_the_platform_and_a_rotation_vector() -> None:
    s = ideal()
    with pytest.raises(ValueError, match="at most 180"):
        s.tip((200.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="three numbers"):
        s.tip(5.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        s.tip((math.nan, 0.0, 0.0))
    s.place_in_fixture(duration_s=0.0)
    with pytest.raises(SimStateError, match="tip\\(\\) needs the sensor on the platform"):
        s.tip((90.0, 0.0, 0.0))
    s.mount("FL", 0.0, 0.0, duration_s=0.0)
    with pytest.raises(SimStateError, match="on wheel FL"):
        s.tip((90.0, 0.0, 0.0))


def test_tip_is_logged(caplog: pytest.LogCaptureFixture) -> None:
    s = ideal(name="RR")
    with caplog.at_level("INFO", logger="toecan.sim"):
        s.tip((90.0, 0.0, 0.0))
    assert "RR: tip" in caplog.text


def test_support_and_accel_matrix_survive_the_world_state() -> None:
    s = SimulatedSensor("consumer", seed=5)
    s.tip((0.0, -90.0, 0.0), duration_s=0.0)
    state = json.loads(json.dumps(s.world_state()))
    r = SimulatedSensor.from_world_state(state, seed=6)
    assert r.place == s.place
    np.testing.assert_array_equal(r.accel_matrix, s.accel_matrix)
    # a world file from before the accelerometer matrix and the supports: M_a drawn from the grade, on the base
    del state["accel_matrix"], state["place"]["support_rotvec_deg"]
    old = SimulatedSensor.from_world_state(state, seed=6)
    assert old.place.support_rotvec_deg == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(old.accel_matrix, SimulatedSensor("consumer", seed=6).accel_matrix)
    with pytest.raises(ValueError, match="support_rotvec_deg must have 3"):
        place_from_dict({**PlatformPlace().to_dict(), "support_rotvec_deg": [1.0]})


def test_accel_matrix_comes_from_the_grade_and_acts_on_the_specific_force() -> None:
    a = SimulatedSensor("consumer", seed=9)
    d = np.diag(a.accel_matrix)
    assert 1e-4 < np.abs(d).max() < 0.05  # 1 % per axis, 1σ
    M_a = np.array([[0.01, 0.002, 0.0], [0.0, -0.02, 0.0], [0.003, 0.0, 0.005]])
    s = SimulatedSensor(GRADES["ideal"], seed=9, quantize=False, accel_matrix=M_a, misalignment_deg=0.0)
    s.tip((90.0, 0.0, 0.0), duration_s=0.0)
    s.advance(0.1)
    f = rotvec_to_matrix([math.radians(90.0), 0.0, 0.0]).T @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(s.read(3).accel_g, np.tile((np.eye(3) + M_a) @ f, (3, 1)), atol=1e-12)
    assert np.array_equal(SimulatedSensor("ideal", seed=9).accel_matrix, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="accel_matrix"):
        SimulatedSensor("ideal", accel_matrix=np.eye(2))


def test_the_accelerometer_matrix_shifts_no_other_random_draw() -> None:
    """M_a is drawn after everything else: a grade without it gives the same unit and noise as before."""
    g = GRADES["industrial"]
    a = SimulatedSensor(g, seed=21)
    b = SimulatedSensor(g.replace(accel_scale_ppm=0.0, accel_cross_axis_ppm=0.0), seed=21)
    assert np.array_equal(a.R_SG, b.R_SG) and np.array_equal(a.scale_factor_matrix, b.scale_factor_matrix)
    assert np.array_equal(a.accel_bias_g, b.accel_bias_g)
    assert np.array_equal(a.read(50).euler_deg, b.read(50).euler_deg)


def test_record_still_poses_windows_are_still_and_every_sample_is_kept() -> None:
    s = ideal()
    rec = record_still_poses(s, [("turn", 90.0), ("tip", (90.0, 0.0, 0.0)), ("tip", (0.0, 0.0, 0.0))], dwell_s=1.0)
    assert len(rec.windows) == 4
    assert np.all(np.diff(rec.block.t_s) > 0) and len(rec.block) == rec.windows[-1][1]
    for start, stop in rec.windows:
        assert stop - start == 100 and rec.block.stationary_truth[start:stop].all()
    assert not rec.block.stationary_truth[rec.windows[0][1]:rec.windows[1][0]].all()
    with pytest.raises(ValueError, match="unknown step"):
        record_still_poses(s, [("jump", 1.0)])


def test_the_scale_factor_error_is_exact_through_any_sequence_of_motions() -> None:
    """The gyro integrates (I + M)·dθ: every fixed-axis motion reports Exp((I + M)·φn), however much error the
    earlier motions left (a first-order error model is off by ~|E|·|M|, 1e-4 rad here, after a few turns)."""
    rng = np.random.default_rng(3)
    M = 1e-2 * rng.standard_normal((3, 3))
    s = SimulatedSensor(GRADES["ideal"], seed=3, quantize=False, scale_factor_matrix=M)
    s.advance(0.5)
    F = np.eye(3) + M
    moves = [("turn", 90.0, [0.0, 0.0, 1.0]), ("tip", (90.0, 0.0, 0.0), [1.0, 0.0, 0.0]),
             ("turn", -135.0, None), ("tip", (90.0, 0.0, 60.0), None), ("turn", 90.0, None)]
    for kind, arg, _ in moves:
        R0 = R_of(s.read(1).euler_deg[0])
        true0 = s.R_WS @ s.R_SG
        if kind == "turn":
            s.turn(arg, duration_s=1.0)
        else:
            s.tip(arg, duration_s=1.0)
        s.advance(1.2)
        R1 = R_of(s.read(1).euler_deg[0])
        true_rel = true0.T @ (s.R_WS @ s.R_SG)  # the true relative rotation, in G: about one fixed axis
        phi_n = matrix_to_rotvec(true_rel)
        np.testing.assert_allclose(R0.T @ R1, rotvec_to_matrix(F @ phi_n), atol=1e-9)

