"""A front wheel's knuckle: steering about the steering axis, the head on it, Ackermann (issue 15).

Public, so that every simulated motion of a wheel about its steering axis (the steering sweep, a tie-rod
adjustment of toe) shares one model:

- ``steering_axis_W(wheel, caster_deg, sai_deg, vehicle_yaw_deg)``: the axis in the world frame W
  (x along the runway, y left, z up), the conventions of ``toecan.steering`` in the vehicle's frame
  (the vehicle standing yawed by ``vehicle_yaw_deg`` on the runway);
- ``rotate_about_steering_axis(R_WS, axis_W, knuckle_deg, head_lock_deg)``: a mounted head's pose after
  the knuckle turned by ``knuckle_deg`` about the axis (right-handed, + = to the left), the head either
  free about the clamp axis (``head_lock_deg`` None: the pendulum keeps the housing x-axis level, hiding
  the part of the knuckle's rotation about the clamp) or locked to the clamp at the pendulum angle
  ``head_lock_deg`` (it shows all of the knuckle's rotation);
- ``knuckle_angle_deg(axis_W, R_wheel_W, steer_deg)``: the knuckle turn that changes the wheel's heading
  by ``steer_deg`` (a little more than the steer angle: the axis is tilted);
- ``pendulum_angle_deg(R_WS)``: the angle about the clamp axis (housing y) that levels the housing x-axis;
- ``front_steer_deg(wheel, named_wheel, named_steer_deg, toe_out_on_turns_deg)``: the Ackermann relation
  ``cot(outer) − cot(inner) = K``, K such that the outer wheel is at ``20° − toe_out_on_turns`` when
  the inner one is at 20° (a steering linkage, not the ideal Ackermann: specifications quote the pair);
- ``against_thrust_line(wheel, caster_deg, sai_deg, thrust_deg)``: a body-referenced caster and SAI as
  toecan reports them, against the thrust line (``Vehicle.steering_truth`` gives the vehicle's);
- ``head_offset_W(...)``: where the head sits from the axis, for the accelerometer's motion term (scrub
  offset at the ground, the axis's inclination up to the hub, the clamp's reach outboard).

Degrees on the API. Pure numpy, no CAN.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toecan.geometry import T_psi, T_theta, rotation_about
from toecan.steering import TOOT_REFERENCE_DEG, angles_from_axis, axis_from_angles

__all__ = [
    "HEAD_OUTBOARD_M",
    "HUB_HEIGHT_M",
    "steering_axis_W",
    "rotate_about_steering_axis",
    "pendulum_angle_deg",
    "wheel_heading_deg",
    "knuckle_angle_deg",
    "front_steer_deg",
    "head_offset_W",
    "against_thrust_line",
]

Array = NDArray[np.float64]

#: How far outboard of the wheel centre the head sits on its clamp (m): only the motion's jolt.
HEAD_OUTBOARD_M = 0.10
#: The wheel centre's height above the ground (m): the rolling radius of ``toecan.sim.motion``.
HUB_HEIGHT_M = 0.315


def steering_axis_W(wheel: str, caster_deg: float, sai_deg: float, vehicle_yaw_deg: float = 0.0) -> Array:
    """The unit steering axis in W: ``Rz(vehicle yaw)·axis_from_angles`` (caster, SAI against the body)."""
    return T_psi(vehicle_yaw_deg) @ axis_from_angles(wheel, caster_deg, sai_deg)


def against_thrust_line(wheel: str, caster_deg: float, sai_deg: float, thrust_deg: float) -> tuple[float, float]:
    """(caster, SAI) of a body-referenced axis in the thrust-line frame (the thrust line's heading is
    ``−thrust_deg`` from the body's centreline, so the axis turns by ``+thrust_deg``)."""
    return angles_from_axis(wheel, T_psi(thrust_deg) @ axis_from_angles(wheel, caster_deg, sai_deg))


def pendulum_angle_deg(R_WS: ArrayLike) -> Array:
    """The turn β about the housing y-axis (the clamp axis) that makes ``R_WS·Ry(β)`` have a level x-axis.

    ``tan β = R_zx / R_zz``: the pendulum hangs its weight below the clamp, so gravity turns the head
    about the clamp until its x-axis is horizontal.
    """
    R = np.asarray(R_WS, dtype=float)
    return np.degrees(np.arctan2(R[..., 2, 0], R[..., 2, 2]))


def rotate_about_steering_axis(R_WS: ArrayLike, axis_W: ArrayLike, knuckle_deg: ArrayLike,
                               head_lock_deg: float | None = None) -> Array:
    """The head's pose after the knuckle turned by ``knuckle_deg`` about ``axis_W`` (arrays broadcast).

    ``R_WS`` is the head hanging free (x level) with the knuckle straight ahead; ``head_lock_deg``:
    None for a free pendulum head (re-levelled about the clamp axis after the turn), else the pendulum
    angle the head was locked at (0 when locked at straight ahead): ``Rot(a, δ)·R_WS·Ry(β_lock)``.
    """
    R = rotation_about(np.asarray(axis_W, dtype=float), knuckle_deg) @ np.asarray(R_WS, dtype=float)
    beta = pendulum_angle_deg(R) if head_lock_deg is None else np.asarray(head_lock_deg, dtype=float)
    return R @ T_theta(beta)


def wheel_heading_deg(R_W: ArrayLike) -> Array:
    """Heading (CCW from W x) of the horizontal direction perpendicular to the body's y-axis (the wheel's)."""
    R = np.asarray(R_W, dtype=float)
    return np.degrees(np.arctan2(-R[..., 0, 1], R[..., 1, 1]))


def knuckle_angle_deg(axis_W: ArrayLike, R_wheel_W: ArrayLike, steer_deg: ArrayLike) -> Array:
    """The knuckle turn δ (degrees) that changes the heading of the wheel ``R_wheel_W`` by ``steer_deg``.

    Newton on ``wheel_heading(Rot(a, δ)·R_wheel) − wheel_heading(R_wheel) = steer``; arrays of steer
    angles give arrays of δ. Within ±60° of steer the map is monotonic.
    """
    a = np.asarray(axis_W, dtype=float)
    R0 = np.asarray(R_wheel_W, dtype=float)
    target = np.asarray(steer_deg, dtype=float)
    h0 = float(wheel_heading_deg(R0))

    def steer_of(d: Array) -> Array:
        h = wheel_heading_deg(rotation_about(a, d) @ R0)
        return (h - h0 + 180.0) % 360.0 - 180.0

    d = target / max(float(a[2]), 0.5)
    for _ in range(8):
        err = steer_of(d) - target
        if float(np.max(np.abs(err))) < 1e-12:
            break
        slope = (steer_of(d + 1e-4) - steer_of(d - 1e-4)) / 2e-4
        d = d - err / slope
    return d


def _ackermann_k(toe_out_on_turns_deg: float) -> float:
    inner = math.radians(TOOT_REFERENCE_DEG)
    outer = math.radians(TOOT_REFERENCE_DEG - toe_out_on_turns_deg)
    return 1.0 / math.tan(outer) - 1.0 / math.tan(inner)


def front_steer_deg(wheel: str, named_wheel: str, named_steer_deg: float, toe_out_on_turns_deg: float) -> float:
    """``wheel``'s steer angle (left positive) when ``named_wheel`` is at ``named_steer_deg`` (Ackermann).

    Turning left, FL is the inner wheel and turns further: ``cot(outer) − cot(inner) = K``.
    """
    for w in (wheel, named_wheel):
        if w not in ("FL", "FR"):
            raise ValueError(f"only the front wheels FL, FR steer, got {w!r}")
    s = float(named_steer_deg)
    if wheel == named_wheel or s == 0.0:
        return s
    k = _ackermann_k(toe_out_on_turns_deg)
    named_inner = (s > 0.0) == (named_wheel == "FL")
    cot_named = 1.0 / math.tan(math.radians(abs(s)))
    cot_other = cot_named + k if named_inner else cot_named - k
    if cot_other <= 0.0:
        raise ValueError(f"steer angle {s:g}° of {named_wheel} is beyond the linkage's range")
    return math.copysign(math.degrees(math.atan(1.0 / cot_other)), s)


def head_offset_W(wheel: str, R_wheel_W: ArrayLike, sai_deg: float, scrub_offset_m: float) -> Array:
    """The head's position from the steering axis at hub height (m, in W), straight ahead.

    The axis meets the ground ``scrub_offset_m`` inboard of the contact patch and leans inboard by SAI,
    so at the hub it is ``scrub + HUB_HEIGHT·tan SAI`` inboard of the wheel centre; the head sits
    ``HEAD_OUTBOARD_M`` further out along the clamp axis.
    """
    y = np.asarray(R_wheel_W, dtype=float)[:, 1]
    outboard = y if wheel in ("FL", "RL") else -y
    reach = scrub_offset_m + HUB_HEIGHT_M * math.tan(math.radians(sai_deg)) + HEAD_OUTBOARD_M
    return outboard * reach
