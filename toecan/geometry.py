"""The paper's geometry: Euler sets and rotation matrices (Young & Hsu, eq. 1).

An Euler set is (yaw ψ, pitch θ, roll φ). Eq. (1) says a vector fixed in the
gyro frame G has the coordinates ``[x]_G0 = Tψ·Tθ·Tφ·[x]_G`` in the frame G0
the gyro had at power-on (or at the last ZERO). So ``euler_to_matrix`` returns
the matrix whose columns are G's axes written in G0.

Everything here is vectorised: an Euler array of shape (..., 3) gives matrices
of shape (..., 3, 3) and back. Angles are degrees unless ``degrees=False``.
The one exception is ``relative_euler_deg``: one Euler set in plain floats,
for code that handles a sample at a time at the IMU rate. No CAN, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "T_psi",
    "T_theta",
    "T_phi",
    "euler_to_matrix",
    "matrix_to_euler",
    "relative_euler_deg",
    "wrap_deg",
    "circular_mean_deg",
    "mean_rotation",
    "mean_euler",
    "rotation_about",
    "axis_angle",
    "angle_between_deg",
    "unit",
    "skew",
    "so3_exp",
    "so3_log",
    "right_jacobian",
    "tangent_basis",
]

Array = NDArray[np.float64]


def _rad(a: ArrayLike, degrees: bool) -> Array:
    a = np.asarray(a, dtype=float)
    return np.deg2rad(a) if degrees else a


def T_psi(yaw: ArrayLike, degrees: bool = True) -> Array:
    """Tψ of eq. (1): rotation by yaw about z."""
    p = _rad(yaw, degrees)
    c, s = np.cos(p), np.sin(p)
    z, o = np.zeros_like(p), np.ones_like(p)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def T_theta(pitch: ArrayLike, degrees: bool = True) -> Array:
    """Tθ of eq. (1): rotation by pitch about y."""
    t = _rad(pitch, degrees)
    c, s = np.cos(t), np.sin(t)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def T_phi(roll: ArrayLike, degrees: bool = True) -> Array:
    """Tφ of eq. (1): rotation by roll about x."""
    f = _rad(roll, degrees)
    c, s = np.cos(f), np.sin(f)
    z, o = np.zeros_like(f), np.ones_like(f)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def euler_to_matrix(yaw: ArrayLike, pitch: ArrayLike, roll: ArrayLike, degrees: bool = True) -> Array:
    """Eq. (1): ``Tψ·Tθ·Tφ``, mapping G coordinates to G0 coordinates.

    Arguments broadcast against each other; the result has shape (..., 3, 3).
    """
    yaw, pitch, roll = np.broadcast_arrays(
        np.asarray(yaw, dtype=float), np.asarray(pitch, dtype=float), np.asarray(roll, dtype=float)
    )
    return T_psi(yaw, degrees) @ T_theta(pitch, degrees) @ T_phi(roll, degrees)


def matrix_to_euler(R: ArrayLike, degrees: bool = True) -> Array:
    """Inverse of eq. (1): the Euler set (yaw, pitch, roll) of R, shape (..., 3).

    Yaw and roll are in (-180°, 180°], pitch in [-90°, 90°]. At gimbal lock
    (pitch = ±90°) yaw and roll are not separable; roll is then reported as 0.
    """
    R = np.asarray(R, dtype=float)
    r00, r10, r20 = R[..., 0, 0], R[..., 1, 0], R[..., 2, 0]
    r21, r22 = R[..., 2, 1], R[..., 2, 2]
    cos_pitch = np.hypot(r00, r10)
    pitch = np.arctan2(-r20, cos_pitch)
    locked = cos_pitch < 1e-12
    yaw = np.where(locked, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(r10, r00))
    roll = np.where(locked, 0.0, np.arctan2(r21, r22))
    out = np.stack([yaw, pitch, roll], axis=-1)
    return np.rad2deg(out) if degrees else out


def relative_euler_deg(G0: Array | None, yaw: float, pitch: float, roll: float) -> tuple[float, float, float]:
    """``matrix_to_euler(G0.T @ euler_to_matrix(yaw, pitch, roll))`` of one Euler set (deg), in plain floats.

    Eq. (1) both ways for a single sample: numpy's cost per call (a few µs
    each, a dozen calls) is what a node handling one sample per SYNC pays,
    while the arithmetic is 40 multiplications. ``G0`` None: the set itself.
    """
    if G0 is None:
        return yaw, pitch, roll
    p, t, f = math.radians(yaw), math.radians(pitch), math.radians(roll)
    cp, sp, ct, st, cf, sf = math.cos(p), math.sin(p), math.cos(t), math.sin(t), math.cos(f), math.sin(f)
    # the columns of R = Tψ·Tθ·Tφ that matrix_to_euler reads
    r0 = (cp * ct, sp * ct, -st)
    r1 = (cp * st * sf - sp * cf, sp * st * sf + cp * cf, ct * sf)
    r2 = (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = G0.tolist()  # rows of G0: the columns of G0ᵀ
    m00 = g00 * r0[0] + g10 * r0[1] + g20 * r0[2]
    m10 = g01 * r0[0] + g11 * r0[1] + g21 * r0[2]
    m20 = g02 * r0[0] + g12 * r0[1] + g22 * r0[2]
    cos_pitch = math.hypot(m00, m10)
    pitch_out = math.degrees(math.atan2(-m20, cos_pitch))
    if cos_pitch < 1e-12:  # gimbal lock: as matrix_to_euler, roll 0
        m01 = g00 * r1[0] + g10 * r1[1] + g20 * r1[2]
        m11 = g01 * r1[0] + g11 * r1[1] + g21 * r1[2]
        return math.degrees(math.atan2(-m01, m11)), pitch_out, 0.0
    m21 = g02 * r1[0] + g12 * r1[1] + g22 * r1[2]
    m22 = g02 * r2[0] + g12 * r2[1] + g22 * r2[2]
    return math.degrees(math.atan2(m10, m00)), pitch_out, math.degrees(math.atan2(m21, m22))


def wrap_deg(angle: ArrayLike) -> Array:
    """Wrap degrees into (-180, 180]."""
    a = np.asarray(angle, dtype=float)
    w = np.mod(a + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def circular_mean_deg(angles: ArrayLike, axis: int = 0) -> Array:
    """Circular mean of angles in degrees, correct across the ±180° seam."""
    a = np.deg2rad(np.asarray(angles, dtype=float))
    return np.rad2deg(np.arctan2(np.sin(a).mean(axis=axis), np.cos(a).mean(axis=axis)))


def mean_rotation(Rs: ArrayLike) -> Array:
    """Chordal L2 mean of rotation matrices (N, 3, 3): the rotation nearest their average.

    Unlike averaging Euler angles one by one this is exact for any orientation,
    including yaw near ±180° and pitch near ±90°.
    """
    M = np.asarray(Rs, dtype=float).reshape(-1, 3, 3).mean(axis=0)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def mean_euler(eulers_deg: ArrayLike) -> Array:
    """Mean orientation of Euler sets (N, 3) in degrees, returned as an Euler set.

    This is the "circular mean of Euler sets" of the protocol: the samples are
    averaged as rotations, so sets straddling yaw = ±180° average correctly.
    """
    e = np.asarray(eulers_deg, dtype=float).reshape(-1, 3)
    return matrix_to_euler(mean_rotation(euler_to_matrix(e[:, 0], e[:, 1], e[:, 2])))


def unit(v: ArrayLike) -> Array:
    """v / ‖v‖ along the last axis."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_about(axis: ArrayLike, angle: ArrayLike, degrees: bool = True) -> Array:
    """Rodrigues: the rotation by ``angle`` about the unit vector ``axis`` (right-hand rule)."""
    k = unit(axis)
    a = _rad(angle, degrees)
    a = np.asarray(a)[..., None, None]
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack(
        [np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1), np.stack([-ky, kx, zero], -1)], -2
    )
    eye = np.eye(3)
    return eye + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def axis_angle(R: ArrayLike, degrees: bool = True) -> tuple[Array, Array]:
    """Axis (unit, (..., 3)) and angle in [0, 180°] of rotation matrices (..., 3, 3).

    Accurate near 0° and near 180°: the axis comes from the antisymmetric part
    when the angle is well inside (0, 180°) and from the symmetric part otherwise.
    """
    R = np.asarray(R, dtype=float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)  # sin(angle)
    c = 0.5 * (tr - 1.0)  # cos(angle)
    angle = np.arctan2(s, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis_skew = v / (2.0 * s[..., None])
    # Near 180° use the symmetric part: (R + Rᵀ)/2 − cos·I = (1 − cos)·a·aᵀ; its largest
    # column is the axis up to sign, and the sign comes from the (small) skew part.
    B = (R + np.swapaxes(R, -1, -2)) / 2.0 - c[..., None, None] * np.eye(3)
    diag = np.stack([B[..., 0, 0], B[..., 1, 1], B[..., 2, 2]], -1)
    col = np.argmax(diag, axis=-1)
    axis_sym = np.take_along_axis(B, col[..., None, None].repeat(3, -2), -1)[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        axis_sym = unit(axis_sym)
    sign = np.sign(np.sum(axis_sym * v, axis=-1))
    axis_sym = axis_sym * np.where(sign == 0, 1.0, sign)[..., None]
    use_sym = (c < -0.5) | ~np.isfinite(axis_skew).all(axis=-1)
    axis = np.where(use_sym[..., None], axis_sym, axis_skew)
    tiny = s < 1e-15
    axis = np.where((tiny & (c > 0))[..., None], np.array([0.0, 0.0, 1.0]), axis)
    return axis, (np.rad2deg(angle) if degrees else angle)


def angle_between_deg(u: ArrayLike, v: ArrayLike) -> Array:
    """Angle between vectors in degrees, accurate for tiny angles (atan2 form)."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.sum(u * v, axis=-1)
    return np.rad2deg(np.arctan2(cross, dot))


# -- SO(3) tools of the axis fits (calibration.estimate_z_axis, steering.steering_axis) -------------------


def skew(v: Array) -> Array:
    """[v]×: the matrix of the cross product v × ·."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(w: NDArray[np.floating]) -> Array:
    """Rotation matrix of the rotation vector w (radians)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-300:
        return np.eye(3)
    return rotation_about(w / angle, angle, degrees=False)


def so3_log(R: Array) -> Array:
    """Rotation vectors (radians) of rotation matrices (..., 3, 3)."""
    axis, angle = axis_angle(R, degrees=False)
    return axis * np.asarray(angle)[..., None]


def right_jacobian(theta: Array) -> Array:
    """J_r of SO(3): Exp(θ + δ) ≈ Exp(θ)·Exp(J_r(θ)·δ)."""
    t = float(np.linalg.norm(theta))
    K = skew(theta)
    if t < 1e-6:
        return np.eye(3) - 0.5 * K + (K @ K) / 6.0
    return np.eye(3) - (1.0 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * (K @ K)


def tangent_basis(k: Array) -> Array:
    """Two unit vectors that span the plane ⊥ the unit vector k (rows), b2 = k × b1."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(k[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = helper - (helper @ k) * k
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(k, b1)])
