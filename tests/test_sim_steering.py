"""The simulator's steering (issue 15): knuckle kinematics, the head free or locked, Ackermann, the
estimator of toecan.steering against it, the vehicle file's steering keys and the 0x5F06/0x5F07 objects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toecan.calibration import SensorFrame
from toecan.estimators import window_estimate
from toecan.geometry import euler_to_matrix, rotation_about
from toecan.sim import SimStateError, SimulatedSensor, Vehicle, VehicleFileError
from toecan.sim.knuckle import (
    front_steer_deg,
    knuckle_angle_deg,
    pendulum_angle_deg,
    rotate_about_steering_axis,
    steering_axis_W,
    wheel_heading_deg,
)
from toecan.sim.motion import WheelPlace, place_from_dict
from toecan.steering import METHODS, SteeringError, axis_from_angles, steering_axis

FL = dict(caster_deg=5.9, sai_deg=12.7, toe_out_on_turns_deg=1.49, scrub_offset_m=0.012)


def test_steering_axis_in_the_world_follows_the_vehicle_yaw():
    a = steering_axis_W("FL", 5.9, 12.7, vehicle_yaw_deg=0.0)
    assert np.allclose(a, axis_from_angles("FL", 5.9, 12.7))
    # FL's top leans rearward (−x) and inboard (−y); FR's inboard is +y
    assert a[0] < 0 and a[1] < 0 and steering_axis_W("FR", 5.9, 12.7)[1] > 0
    assert np.allclose(steering_axis_W("FL", 5.9, 12.7, 90.0), rotation_about([0, 0, 1], 90.0) @ a)


def test_knuckle_turn_gives_the_commanded_heading_change():
    place = WheelPlace("FL", 0.1, -0.6, **FL)
    R0 = place.wheel_pose()
    for steer in (-20.0, -10.0, 0.0, 10.0, 20.0):
        d = float(knuckle_angle_deg(place.axis_W, R0, steer))
        h = wheel_heading_deg(rotation_about(place.axis_W, d) @ R0) - wheel_heading_deg(R0)
        assert float(h) == pytest.approx(steer, abs=1e-9)
        assert abs(d) >= abs(steer)  # the axis is tilted: the knuckle turns a little further
    # and the array form agrees
    assert np.allclose(knuckle_angle_deg(place.axis_W, R0, np.array([10.0, -10.0])),
                       [knuckle_angle_deg(place.axis_W, R0, 10.0), knuckle_angle_deg(place.axis_W, R0, -10.0)])


def test_free_head_stays_level_locked_head_turns_with_the_knuckle():
    place = WheelPlace("FR", 0.05, -0.45, runout_deg=0.15, runout_phase_deg=40.0, **FL)
    R_hang = place.poses(0.0)
    d = 10.5
    free = rotate_about_steering_axis(R_hang, place.axis_W, d, None)
    locked = rotate_about_steering_axis(R_hang, place.axis_W, d, 0.0)
    assert abs(free[2, 0]) < 1e-12  # x level: the pendulum hides the turn about the clamp
    assert np.allclose(locked, rotation_about(place.axis_W, d) @ R_hang)  # all of the knuckle's rotation
    assert abs(math.degrees(math.asin(locked[2, 0]))) > 1.5  # SAI tilts the locked head's x-axis
    # the two differ by a turn about the clamp axis (housing y) only
    rel = free.T @ locked
    assert np.allclose(rel[:, 1], [0, 1, 0]) and float(pendulum_angle_deg(locked)) == pytest.approx(
        -math.degrees(math.atan2(rel[0, 2], rel[0, 0])), abs=1e-9)


def test_ackermann_relation_gives_toe_out_on_turns():
    toot = 1.49
    assert front_steer_deg("FR", "FL", 20.0, toot) == pytest.approx(20.0 - toot)  # left turn: FR is outer
    assert front_steer_deg("FL", "FR", -20.0, toot) == pytest.approx(-(20.0 - toot))  # right turn: FL outer
    inner = front_steer_deg("FL", "FR", 18.51, toot)  # FR outer at 18.51 → FL inner at 20
    assert inner == pytest.approx(20.0, abs=1e-3)
    assert front_steer_deg("FL", "FL", 7.0, toot) == 7.0 and front_steer_deg("FR", "FL", 0.0, toot) == 0.0
    with pytest.raises(ValueError):
        front_steer_deg("RL", "FL", 10.0, toot)


def _sweep(sensor: SimulatedSensor, steers: list[float], named: str = "FL") -> tuple[np.ndarray, np.ndarray]:
    eulers, ups = [], []
    for s in steers:
        sensor.steer(named, s, duration_s=2.0)
        sensor.advance(2.5)
        b = sensor.read(50)
        w = window_estimate(b.t_s, b.euler_deg, b.accel_g)
        eulers.append(w.euler_mean_deg)
        ups.append(w.accel_mean_g)
    return np.array(eulers), np.array(ups)


def _mounted(wheel: str, locked: bool, seed: int = 4) -> tuple[SimulatedSensor, np.ndarray, SensorFrame]:
    s = SimulatedSensor("ideal", seed=seed, quantize=False)
    s.place_in_fixture(duration_s=1.0)
    s.advance(1.5)
    b = s.read(20)
    R_ref = euler_to_matrix(*window_estimate(b.t_s, b.euler_deg, b.accel_g).euler_mean_deg)
    s.mount(wheel, 0.1, -0.5, 0.15, 0.3, **FL)
    s.advance(4.0)
    if locked:
        s.lock_head()
        s.advance(1.5)
    R = s.R_SG  # rows: the true housing axes in G
    return s, R_ref, SensorFrame(k=R[2], i=R[0], j=R[1])


@pytest.mark.parametrize("wheel", ["FL", "FR"])
def test_estimator_matches_the_simulated_locked_sweep(wheel):
    """Error-free IMU, runout, vehicle yaw: both methods give the simulator's axis exactly."""
    s, R_ref, frame = _mounted(wheel, locked=True)
    assert s.wheel_truth is not None and s.wheel_truth.head_locked
    e, up = _sweep(s, [0.0, 10.0, -10.0, 0.0])
    truth = s.wheel_truth
    assert truth.steer_deg == 0.0 and truth.caster_deg == 5.9
    for method in METHODS:
        ax = steering_axis(wheel, e, up, frame, R_ref, method=method)
        # the vehicle stands yawed 0.3° and has no rear toe here: the runway frame is the body turned by 0.3°
        assert (ax.caster_deg, ax.sai_deg) == pytest.approx(
            _against_runway(wheel, 5.9, 12.7, 0.3), abs=1e-7), method


def _against_runway(wheel: str, caster: float, sai: float, yaw: float) -> tuple[float, float]:
    from toecan.steering import angles_from_axis

    return angles_from_axis(wheel, steering_axis_W(wheel, caster, sai, yaw))


def test_the_other_front_wheel_follows_and_the_sweep_gives_toe_out_on_turns():
    s, _, _ = _mounted("FR", locked=False)
    s.steer("FL", 20.0, duration_s=2.0)
    s.advance(2.5)
    assert s.wheel_truth is not None and s.wheel_truth.steer_deg == pytest.approx(18.51)
    s.steer("FL", 0.0, duration_s=2.0)
    s.advance(2.5)
    assert s.wheel_truth.steer_deg == 0.0 and s.wheel_truth.knuckle_deg == 0.0


def test_a_free_head_sweep_is_refused_by_the_estimator():
    s, R_ref, frame = _mounted("FL", locked=False)
    e, up = _sweep(s, [0.0, 10.0, -10.0, 0.0])
    for method in METHODS:
        with pytest.raises(SteeringError, match="not locked"):
            steering_axis("FL", e, up, frame, R_ref, method=method)


def test_lock_and_unlock_at_a_steered_position():
    s, _, _ = _mounted("FL", locked=False)
    s.steer("FL", 10.0, duration_s=1.0)
    s.advance(1.5)
    hanging = s.R_WS.copy()
    s.lock_head(duration_s=0.5)
    s.advance(1.0)
    assert np.allclose(s.R_WS, hanging)  # locking does not move the head
    s.steer("FL", 0.0, duration_s=1.0)
    s.advance(1.5)
    assert abs(s.R_WS[2, 0]) > 0.01  # locked away from straight ahead: back at centre it is tilted
    s.unlock_head(duration_s=0.5)
    s.advance(1.0)
    assert abs(s.R_WS[2, 0]) < 1e-12 and s.wheel_truth is not None and not s.wheel_truth.head_locked


def test_steering_needs_a_front_wheel():
    s = SimulatedSensor("ideal", seed=1)
    with pytest.raises(SimStateError):
        s.steer("FL", 10.0)  # on the platform
    s.mount("RL", 0.1, -1.0)
    s.advance(4.0)
    with pytest.raises(SimStateError):
        s.steer("FL", 10.0)
    with pytest.raises(ValueError):
        s.steer("RL", 10.0)
    s.lock_head()  # a rear head can be locked (it does not steer)


def test_steered_place_round_trips_through_json():
    p = WheelPlace("FL", 0.1, -0.5, steer_deg=12.0, head_lock_deg=0.7, **FL)
    q = place_from_dict(p.to_dict())
    assert q == p and np.allclose(q.pose(), p.pose())
    assert place_from_dict({**p.to_dict(), "head_lock_deg": None}).head_lock_deg is None
    with pytest.raises(ValueError):
        place_from_dict({**p.to_dict(), "caster_deg": float("nan")})


def test_vehicle_file_steering_keys():
    v = Vehicle.demo()
    assert v.caster_deg["FL"] == pytest.approx(5.9) and 12.0 <= v.sai_deg["FL"] <= 13.0
    kw = v.mount_kwargs("FL")
    assert kw["caster_deg"] == v.caster_deg["FL"] and kw["toe_out_on_turns_deg"] == v.toe_out_on_turns_deg
    assert "caster_deg" not in v.mount_kwargs("RL")
    assert Vehicle.from_json(v.to_dict()) == v
    base = {"toe_deg": dict(v.toe_deg), "camber_deg": dict(v.camber_deg)}
    plain = Vehicle.from_json(base)  # files without the keys get a generic car's steering
    assert plain.caster_deg == {"FL": 5.0, "FR": 5.0} and plain.toe_out_on_turns_deg == 1.5
    with pytest.raises(VehicleFileError, match="caster_deg lacks wheel"):
        Vehicle.from_json({**base, "caster_deg": {"FL": 5.0}})
    with pytest.raises(VehicleFileError, match="unknown wheel"):
        Vehicle.from_json({**base, "sai_deg": {"FL": 12.0, "FR": 12.0, "RL": 1.0}})
    with pytest.raises(VehicleFileError, match="outside the plausible range"):
        Vehicle.from_json({**base, "sai_deg": {"FL": 40.0, "FR": 12.0}})
    with pytest.raises(VehicleFileError, match="toe_out_on_turns_deg"):
        Vehicle.from_json({**base, "toe_out_on_turns_deg": "1.5"})


def test_truth_against_the_thrust_line():
    """A body-referenced axis seen from a thrust line turned by the thrust angle: what toecan reports,
    and exactly what the estimator returns when given that thrust angle."""
    from toecan.sim.knuckle import against_thrust_line

    v = Vehicle.demo()
    assert v.thrust_angle_deg == pytest.approx(0.02)
    c, s = v.steering_truth("FL")
    assert (c, s) == against_thrust_line("FL", 5.9, 12.8, 0.02)
    # the thrust line points right of the body: FL's inboard (rightward) lean counts against its caster
    assert c == pytest.approx(5.9 - 0.02 * math.tan(math.radians(12.8)), abs=1e-4)
    assert against_thrust_line("FR", 5.9, 12.8, 0.0) == pytest.approx((5.9, 12.8))
    sen, R_ref, frame = _mounted("FL", locked=True)
    e, up = _sweep(sen, [0.0, 12.0, -12.0])
    ax = steering_axis("FL", e, up, frame, R_ref, thrust_deg=0.25)
    # the body stands 0.3° left of the runway, the thrust line 0.25° right of it: 0.55° right of the body
    assert (ax.caster_deg, ax.sai_deg) == pytest.approx(against_thrust_line("FL", 5.9, 12.7, 0.55), abs=1e-7)
    with pytest.raises(ValueError):
        v.steering_truth("RL")
