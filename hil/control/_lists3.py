"""3-vector and 3x3-matrix algebra on Python lists, for the 125 Hz tick.

numpy's fixed cost per call (1-5 µs on the shared machine) is far more than the arithmetic of a 3x3 product
(27 multiplications), so the tick's small rigid-body algebra runs on nested lists of floats. Matrices are
row lists [[r00, r01, r02], [r10, ...], ...]; the results equal numpy's to rounding (tested).
`rig.vec3` is the same algebra on flat tuples for the rig's per-tick paths; the SO(3) exp map and the rpy
rotation are implemented there once and adapted here. `log_so3` is not `rig.vec3.log3`: log3 matches
hil.frames.rotation_vector (acos of the trace, which loses digits near a half turn), log_so3 takes atan2 and
pin.log3 beyond pi/2 (tested to 1e-14 against scipy up to pi - 1e-6).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from rig import vec3

Mat3 = list[list[float]]
Vec3 = list[float]


def mul(A: Mat3, B: Mat3) -> Mat3:
    """A B."""
    (a, b, c), (d, e, f), (g, h, i) = A
    (p, q, r), (s, t, u), (v, w, x) = B
    return [
        [a * p + b * s + c * v, a * q + b * t + c * w, a * r + b * u + c * x],
        [d * p + e * s + f * v, d * q + e * t + f * w, d * r + e * u + f * x],
        [g * p + h * s + i * v, g * q + h * t + i * w, g * r + h * u + i * x],
    ]


def tmul(A: Mat3, B: Mat3) -> Mat3:
    """A^T B."""
    (a, b, c), (d, e, f), (g, h, i) = A
    (p, q, r), (s, t, u), (v, w, x) = B
    return [
        [a * p + d * s + g * v, a * q + d * t + g * w, a * r + d * u + g * x],
        [b * p + e * s + h * v, b * q + e * t + h * w, b * r + e * u + h * x],
        [c * p + f * s + i * v, c * q + f * t + i * w, c * r + f * u + i * x],
    ]


def mul_t(A: Mat3, B: Mat3) -> Mat3:
    """A B^T."""
    (a, b, c), (d, e, f), (g, h, i) = A
    (p, q, r), (s, t, u), (v, w, x) = B
    return [
        [a * p + b * q + c * r, a * s + b * t + c * u, a * v + b * w + c * x],
        [d * p + e * q + f * r, d * s + e * t + f * u, d * v + e * w + f * x],
        [g * p + h * q + i * r, g * s + h * t + i * u, g * v + h * w + i * x],
    ]


def rotate(R: Mat3, x: Vec3) -> Vec3:
    """R x."""
    (a, b, c), (d, e, f), (g, h, i) = R
    x0, x1, x2 = x
    return [a * x0 + b * x1 + c * x2, d * x0 + e * x1 + f * x2, g * x0 + h * x1 + i * x2]


def rotate_t(R: Mat3, x: Vec3) -> Vec3:
    """R^T x."""
    (a, b, c), (d, e, f), (g, h, i) = R
    x0, x1, x2 = x
    return [a * x0 + d * x1 + g * x2, b * x0 + e * x1 + h * x2, c * x0 + f * x1 + i * x2]


def rpy_rows(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes, as Pose.from_rpy): `rig.vec3.rpy_rows`, its one
    implementation, as rows."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = vec3.rpy_rows(roll, pitch, yaw)
    return [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]


def exp_so3(w: Vec3) -> Mat3:
    """The rotation of the rotation vector w (Rodrigues): `rig.vec3.exp3`, its one implementation, as rows
    (the conversion from its flat 9-tuple costs ~0.2 µs, once per tick)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = vec3.exp3(w)
    return [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]


def log_so3(R: Mat3) -> Vec3:
    """The rotation vector of R (SO(3) log map, as pin.log3). Angles up to pi/2 on Python floats, from the
    antisymmetric part, w = t / (2 sin t) vee(R - R^T), t = atan2(|vee| / 2, (tr R - 1) / 2), well conditioned
    there; beyond pi/2 pin.log3 (its branch near pi takes the axis from the symmetric part)."""
    (a, b, c), (d, e, f), (g, h, i) = R
    vx, vy, vz = h - f, c - g, d - b  # 2 sin(t) times the axis
    cos_t = 0.5 * (a + e + i - 1.0)
    if cos_t < 0.0:
        return pin.log3(np.array(R)).tolist()
    two_sin_t = math.sqrt(vx * vx + vy * vy + vz * vz)
    t = math.atan2(0.5 * two_sin_t, cos_t)
    # t / (2 sin t), its series 1/2 + t^2/12 below 1e-4 (next term 7 t^4 / 720 < 1e-18)
    k = 0.5 + t * t / 12.0 if t < 1e-4 else t / two_sin_t
    return [k * vx, k * vy, k * vz]
