"""Optimised scalar twins of ``toecan.geometry`` and ``toecan.calibration`` for the per-sample path.

``toecan.geometry`` and ``toecan.calibration`` stay the single definition of
eq. (1), the chordal mean, the axis-angle deviation, the heading and the
camber. The master streams four wheels at 100 Hz on one thread, where numpy's
per-call overhead for one 3×3 matrix costs more than the arithmetic: these
twins compute the same things with plain floats (or, for a window's
deviations, with one product over a whole stack). ``tests/test_geometry_twins.py``
holds each one equal to the function it copies, to 1e-12 on random inputs.

Each twin's docstring names the function it copies. Pure math, no CAN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .calibration import CalibrationError, SensorFrame
from .geometry import axis_angle

__all__ = [
    "Rot9",
    "Vec3",
    "euler_rows",
    "rotation_step_deg",
    "rotation_between_deg",
    "rows_of",
    "mat_vec",
    "HeadingPlane",
    "euler_of",
    "mean_rotation_of",
    "mean_rotations_of",
    "wrap",
    "camber_of",
    "deviations_of_blocks",
    "deviations_deg",
]

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Rot9 = tuple[float, float, float, float, float, float, float, float, float]


def euler_rows(yaw_deg: float, pitch_deg: float, roll_deg: float) -> Rot9:
    """Eq. (1) ``Tψ·Tθ·Tφ`` row-major as 9 floats: an optimised twin of ``geometry.euler_to_matrix``."""
    p, t, f = math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg)
    cp, sp, ct, st, cf, sf = math.cos(p), math.sin(p), math.cos(t), math.sin(t), math.cos(f), math.sin(f)
    return (
        cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * st * cf,
        sp * ct, cp * cf + sp * st * sf, -cp * sf + sp * st * cf,
        -st, ct * sf, ct * cf,
    )


def rotation_step_deg(euler_a_deg: Sequence[float], euler_b_deg: Sequence[float]) -> float:
    """The rotation angle (deg, 0..180) between two Euler sets of eq. (1): how far the sensor turned.

    Taken on the rotations, not per angle, so the ±180° seam and the
    yaw/roll coupling near pitch ±90° do not look like motion.
    """
    return rotation_between_deg(euler_rows(*euler_a_deg), euler_rows(*euler_b_deg))


def rotation_between_deg(a: Rot9, b: Rot9) -> float:
    """``rotation_step_deg`` of two rotations given as ``euler_rows`` (row-major 9-tuples)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    trace = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 + a4 * b4 + a5 * b5 + a6 * b6 + a7 * b7 + a8 * b8  # tr(AᵀB)
    return math.degrees(math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0))))


def rows_of(R: Array) -> Rot9:
    """A 3×3 matrix as a row-major 9-tuple (the form the twins take)."""
    return tuple(np.asarray(R, dtype=float).reshape(9).tolist())


def mat_vec(R: Rot9, v: Vec3) -> Vec3:
    """``R @ v`` for a row-major 9-tuple and a 3-tuple."""
    x, y, z = v
    return (R[0] * x + R[1] * y + R[2] * z, R[3] * x + R[4] * y + R[5] * z, R[6] * x + R[7] * y + R[8] * z)


class HeadingPlane:
    """Headings against one reference orientation and vertical: an optimised twin of ``calibration.heading_deg``.

    ``heading_deg(frame, R_ref, R_now, up_G0)`` projects the housing x-axis of
    both orientations on the plane normal to the vertical and takes the signed
    angle between them; everything that depends only on the reference and the
    vertical is computed here once, so a heading costs one 3×3 product with a
    vector and two dot products in plain floats. Same checks and error.
    """

    __slots__ = ("_i", "_up", "_a", "_w")

    def __init__(self, frame: SensorFrame, R_ref: Rot9, up_G0: Vec3) -> None:
        n = math.sqrt(up_G0[0] ** 2 + up_G0[1] ** 2 + up_G0[2] ** 2)
        up = (up_G0[0] / n, up_G0[1] / n, up_G0[2] / n)
        self._i: Vec3 = (float(frame.i[0]), float(frame.i[1]), float(frame.i[2]))
        self._up = up
        a = self._horizontal(mat_vec(R_ref, self._i))
        if math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2) < 1e-6:
            raise CalibrationError("the housing x-axis is vertical: no heading is defined")
        self._a = a
        self._w: Vec3 = (up[1] * a[2] - up[2] * a[1], up[2] * a[0] - up[0] * a[2], up[0] * a[1] - up[1] * a[0])

    def _horizontal(self, v: Vec3) -> Vec3:
        u = self._up
        d = v[0] * u[0] + v[1] * u[1] + v[2] * u[2]
        return (v[0] - d * u[0], v[1] - d * u[1], v[2] - d * u[2])

    def heading_deg(self, R_now: Rot9) -> float:
        b = self._horizontal(mat_vec(R_now, self._i))
        if math.sqrt(b[0] ** 2 + b[1] ** 2 + b[2] ** 2) < 1e-6:
            raise CalibrationError("the housing x-axis is vertical: no heading is defined")
        a, w = self._a, self._w
        # (a × b)·up = (up × a)·b
        h = math.degrees(math.atan2(w[0] * b[0] + w[1] * b[1] + w[2] * b[2], a[0] * b[0] + a[1] * b[1] + a[2] * b[2]))
        return 180.0 if h == -180.0 else h


def euler_of(R: Array) -> Array:
    """Inverse of eq. (1) for one matrix: an optimised twin of ``geometry.matrix_to_euler``."""
    (r00, r01, _), (r10, r11, _), (r20, r21, r22) = R.tolist()
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch < 1e-12:  # gimbal lock: roll reported as 0
        return np.array([math.degrees(math.atan2(-r01, r11)), math.degrees(pitch), 0.0])
    return np.array([math.degrees(math.atan2(r10, r00)), math.degrees(pitch), math.degrees(math.atan2(r21, r22))])


def mean_rotation_of(M: Array) -> Array:
    """The rotation nearest the mean matrix M (3, 3): an optimised twin of ``geometry.mean_rotation``."""
    return mean_rotations_of(M[None])[0]


def mean_rotations_of(M: Array) -> Array:
    """``mean_rotation_of`` for a stack (k, 3, 3): the same SVD projection as ``geometry.mean_rotation``,
    in one LAPACK call for the stack, the determinants' signs from plain floats."""
    U, _, Vt = np.linalg.svd(M)
    for n, (u, vt) in enumerate(zip(U.tolist(), Vt.tolist())):
        if _det3(u) * _det3(vt) < 0.0:
            U[n, :, 2] = -U[n, :, 2]
    return np.matmul(U, Vt)


def _det3(m: list[list[float]]) -> float:
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def wrap(angle_deg: float) -> float:
    """``geometry.wrap_deg`` for one float: into (−180, 180]."""
    w = (angle_deg + 180.0) % 360.0 - 180.0
    return 180.0 if w == -180.0 else w


def camber_of(frame: SensorFrame, up_G: Vec3, side: str) -> float:
    """``calibration.camber_deg`` for one vertical in plain floats (an optimised twin, verified by tests)."""
    j, k = frame.j.tolist(), frame.k.tolist()
    y = j[0] * up_G[0] + j[1] * up_G[1] + j[2] * up_G[2]
    z = k[0] * up_G[0] + k[1] * up_G[1] + k[2] * up_G[2]
    return math.degrees(math.atan2(-y if side == "left" else y, z))


def _skew_trace_weights(R_means: Array) -> Array:
    """(k, 9, 4) W with ``vec(R)·W`` = the antisymmetric part (Q21 − Q12, Q02 − Q20, Q10 − Q01) and the
    trace of ``Q = R_meanᵀ·R``, for each of k means (k, 3, 3) and R flattened row-major: what axis_angle
    reads from Q, in one product."""
    out = []
    for m in R_means.tolist():
        W = [[0.0] * 4 for _ in range(9)]
        for l in range(3):
            W[3 * l + 1][0], W[3 * l + 2][0] = m[l][2], -m[l][1]
            W[3 * l + 2][1], W[3 * l + 0][1] = m[l][0], -m[l][2]
            W[3 * l + 0][2], W[3 * l + 1][2] = m[l][1], -m[l][0]
            for j in range(3):
                W[3 * l + j][3] = m[l][j]
        out.append(W)
    return np.array(out)


def deviations_of_blocks(R_means: Array, R9: Array) -> Array:
    """Rotation vectors (k, n, 3), degrees, of ``R_meanᵀ·R_i`` for k means (k, 3, 3) and their blocks of
    matrices flattened row-major (k, n, 9).

    ``geometry.axis_angle`` of each relative rotation times its angle. A
    window's deviations are small, where axis_angle takes the axis from the
    antisymmetric part; that branch alone is evaluated here (an optimised
    twin, verified by tests), from one product with ``_skew_trace_weights``,
    for every block whose deviations are all under 90°, and axis_angle
    itself for the others.
    """
    P = np.matmul(R9, _skew_trace_weights(R_means))
    c = 0.5 * (P[..., 3] - 1.0)  # cos(angle)
    v = P[..., :3]
    s = 0.5 * np.sqrt(np.einsum("kni,kni->kn", v, v))  # sin(angle)
    angle = np.degrees(np.arctan2(s, c))
    tiny = s < 1e-15  # axis_angle's convention there: about z
    out = v * np.divide(angle, 2.0 * s, out=np.zeros_like(s), where=~tiny)[..., None]
    if bool(tiny.any()):
        out[tiny, 2] = angle[tiny]
    small = np.all(c > 0.0, axis=1)
    if not bool(small.all()):
        for b in np.flatnonzero(~small).tolist():
            axis, ang = axis_angle(np.matmul(R_means[b].T, R9[b].reshape(-1, 3, 3)), degrees=True)
            out[b] = axis * np.asarray(ang)[..., None]
    return out


def deviations_deg(R_mean: Array, Rs: Array) -> Array:
    """Rotation vectors (n, 3), degrees, body frame, of each sample relative to the mean."""
    return deviations_of_blocks(R_mean[None], np.reshape(Rs, (1, -1, 9)))[0]

