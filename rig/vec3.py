"""3-vectors and 3x3 matrices as tuples of Python floats, for the per-tick paths (33 Hz to 1 kHz).

A numpy operation on a 3-vector costs ~1-4 us of call overhead (on the shared development machine), the
same arithmetic on Python floats ~0.05-0.5 us; the world's sub-step does some hundred of them, the 125 Hz
arm controller's tick some tens. The one module of this algebra, for rig (the world, the Stewart platform,
the camera) and hil (hil.control's tick, hil.system's components). Vectors are 3-tuples, matrices 9-tuples
in row-major order (R[3 i + j] = R_ij); any sequence of floats in that layout is accepted. numpy arrays are
made at the boundary (`mat`, `vec`, `pose`, `pose_floats`: Pinocchio's calls, the public Pose-based API),
never inside.

One SO(3) log map, `rotation_vector` (atan2 of the antisymmetric and the trace parts; beyond a quarter
turn the axis from the symmetric part), which the compiled core mirrors operation for operation
(rig/native/world_core.c `so3_log`), so that the Python and C paths agree to the bit (the grasp spring of
rig.objects, the platform's set-point ramp).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hil import frames  # the module, not Pose: hil.frames imports this module too

V3 = tuple[float, float, float]
M3 = tuple[float, float, float, float, float, float, float, float, float]


def mat(R: np.ndarray) -> M3:
    """A 3x3 numpy matrix as a row-major 9-tuple."""
    return tuple(R.ravel().tolist())  # type: ignore[return-value]


def vec(v: np.ndarray) -> V3:
    """A numpy 3-vector as a 3-tuple."""
    return tuple(v.tolist())  # type: ignore[return-value]


def pose(p: Sequence[float], R: Sequence[float]) -> frames.Pose:
    """A Pose from a 3-tuple and a row-major 9-tuple."""
    return frames.Pose(np.array(p), np.array(R).reshape(3, 3))


def pose_floats(pose: frames.Pose) -> tuple[V3, M3]:
    """A Pose's position and rotation as a 3-tuple and a row-major 9-tuple (the inverse of `pose`)."""
    return vec(pose.position), mat(pose.rotation)


def mv(R: Sequence[float], v: Sequence[float]) -> V3:
    """R @ v."""
    x, y, z = v
    return (
        R[0] * x + R[1] * y + R[2] * z,
        R[3] * x + R[4] * y + R[5] * z,
        R[6] * x + R[7] * y + R[8] * z,
    )


def mtv(R: Sequence[float], v: Sequence[float]) -> V3:
    """R^T @ v."""
    x, y, z = v
    return (
        R[0] * x + R[3] * y + R[6] * z,
        R[1] * x + R[4] * y + R[7] * z,
        R[2] * x + R[5] * y + R[8] * z,
    )


def mm(A: Sequence[float], B: Sequence[float]) -> M3:
    """A @ B."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    )


def mtm(A: Sequence[float], B: Sequence[float]) -> M3:
    """A^T @ B."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a3 * b3 + a6 * b6,
        a0 * b1 + a3 * b4 + a6 * b7,
        a0 * b2 + a3 * b5 + a6 * b8,
        a1 * b0 + a4 * b3 + a7 * b6,
        a1 * b1 + a4 * b4 + a7 * b7,
        a1 * b2 + a4 * b5 + a7 * b8,
        a2 * b0 + a5 * b3 + a8 * b6,
        a2 * b1 + a5 * b4 + a8 * b7,
        a2 * b2 + a5 * b5 + a8 * b8,
    )


def mmt(A: Sequence[float], B: Sequence[float]) -> M3:
    """A @ B^T."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a1 * b1 + a2 * b2,
        a0 * b3 + a1 * b4 + a2 * b5,
        a0 * b6 + a1 * b7 + a2 * b8,
        a3 * b0 + a4 * b1 + a5 * b2,
        a3 * b3 + a4 * b4 + a5 * b5,
        a3 * b6 + a4 * b7 + a5 * b8,
        a6 * b0 + a7 * b1 + a8 * b2,
        a6 * b3 + a7 * b4 + a8 * b5,
        a6 * b6 + a7 * b7 + a8 * b8,
    )


def cross(a: Sequence[float], b: Sequence[float]) -> V3:
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Sequence[float], b: Sequence[float]) -> float:
    """a . b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def add(a: Sequence[float], b: Sequence[float]) -> V3:
    """a + b."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Sequence[float], b: Sequence[float]) -> V3:
    """a - b."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(s: float, a: Sequence[float]) -> V3:
    """s a."""
    return (s * a[0], s * a[1], s * a[2])


def rpy_rows(roll: float, pitch: float, yaw: float) -> M3:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes, the convention of hil.frames.Pose.from_rpy), row-major."""
    cr, cp, cy = math.cos(roll), math.cos(pitch), math.cos(yaw)
    sr, sp, sy = math.sin(roll), math.sin(pitch), math.sin(yaw)
    return (
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )


def rotation_vector(R: Sequence[float]) -> V3:
    """The rotation vector of R (the SO(3) log map, as pin.log3), accurate to rounding at every angle.

    With v = vee(R - R^T) = 2 sin(t) n and c = (tr R - 1) / 2 = cos(t), the angle is t = atan2(|v| / 2, c):
    both arguments carry absolute errors of rounding only, so t does too (acos(c) loses digits near 0 and
    pi, ~eps / sin(t)). Up to a quarter turn (c >= 0) w = t / (2 sin t) v. Beyond it v shrinks towards the
    half turn, so the axis is taken from the symmetric part, (R + R^T) / 2 = c I + (1 - c) n n^T with
    1 - c >= 1: n_k from the largest diagonal element, the others from row k, the sign from v_k.
    """
    a, b, c, d, e, f, g, h, i = R
    vx, vy, vz = h - f, c - g, d - b  # 2 sin(t) times the axis
    cos_t = 0.5 * (a + e + i - 1.0)
    two_sin_t = math.sqrt(vx * vx + vy * vy + vz * vz)
    t = math.atan2(0.5 * two_sin_t, cos_t)
    if cos_t >= 0.0:
        # t / (2 sin t), its series 1/2 + t^2/12 below 1e-4 (next term 7 t^4 / 720 < 1e-18)
        k = 0.5 + t * t / 12.0 if t < 1e-4 else t / two_sin_t
        return (k * vx, k * vy, k * vz)
    one_minus_cos = 1.0 - cos_t
    k = 0 if a >= e and a >= i else (1 if e >= i else 2)  # n_k^2 = (R_kk - c) / (1 - c) >= 1/3: the largest
    n_k = math.copysign(math.sqrt((R[4 * k] - cos_t) / one_minus_cos), (vx, vy, vz)[k])
    s = t / (2.0 * one_minus_cos * n_k)  # t n_j from (R_kj + R_jk) / 2 = (1 - c) n_k n_j
    w = [s * (R[3 * k + j] + R[3 * j + k]) for j in range(3)]
    w[k] = t * n_k
    return (w[0], w[1], w[2])


def exp3(w: Sequence[float]) -> M3:
    """The rotation exp([w]x) (Rodrigues' formula), as Pinocchio's exp3."""
    x, y, z = w
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:  # second-order Taylor series: the exact formula loses precision near 0
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return (
        1.0 - b * (y * y + z * z),
        -a * z + b * x * y,
        a * y + b * x * z,
        a * z + b * x * y,
        1.0 - b * (x * x + z * z),
        -a * x + b * y * z,
        -a * y + b * x * z,
        a * x + b * y * z,
        1.0 - b * (x * x + y * y),
    )
