"""6-6 Stewart platform geometry, inverse and forward kinematics, leg-rate Jacobian, workspace.

Frames: ``base`` is fixed to the ground (z up, the z axis through the centre of the base anchor circle);
``platform`` moves with the top plate, its origin at the centre of the platform anchor circle. A pose is the
platform in the base frame, x_base = R x_platform + p (hil.frames.Pose).

Leg i joins base anchor B_i (base frame) to platform anchor P_i (platform frame); its length is
l_i = || p + R P_i - B_i ||. Row i of the anchor arrays is leg i: the pairing is in the row order.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from operator import le

import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3
from rig.native import FK_CONVERGED, FK_NOT_CONVERGED, StewartKinematics

Vec = NDArray[np.float64]

#: cond(J) above this at the home pose means the anchors are paired into a singular (or nearly singular)
#: platform; the default geometry has 12.4.
MAX_HOME_CONDITION = 1e4

#: Slack on every limit so that a pose clipped exactly to a limit survives the rpy round trip.
WORKSPACE_TOLERANCE = 1e-9

POSE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")

_EYE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def rpy_to_matrix(rpy: Vec) -> Vec:
    """R = Rz(yaw) Ry(pitch) Rx(roll): the convention of hil.frames.Pose.from_rpy, written out because scipy's
    Rotation costs tens of microseconds per call and the platform converts poses every 33 Hz cycle."""
    roll, pitch, yaw = (float(v) for v in rpy)
    return np.array(rpy_to_rows(roll, pitch, yaw)).reshape(3, 3)


rpy_to_rows = vec3.rpy_rows
""":func:`rpy_to_matrix` on floats: R as a row-major 9-tuple (`rig.vec3.rpy_rows`)."""


def matrix_to_rpy(R: Vec) -> Vec:
    """[roll, pitch, yaw] of R (inverse of :func:`rpy_to_matrix`, as hil.frames.Pose.rpy; pitch in
    [-pi/2, pi/2])."""
    return np.array(rows_to_rpy(vec3.mat(np.asarray(R, dtype=float))))


def rows_to_rpy(R: Sequence[float]) -> vec3.V3:
    """:func:`matrix_to_rpy` of a row-major 9-tuple (rig.vec3)."""
    cos_pitch = math.hypot(R[0], R[3])
    pitch = math.atan2(-R[6], cos_pitch)  # well conditioned near +-pi/2, unlike arcsin
    if cos_pitch > 1e-12:
        return (math.atan2(R[7], R[8]), pitch, math.atan2(R[3], R[0]))
    # gimbal lock: yaw and roll share one axis; put it all in yaw as scipy does
    return (0.0, pitch, math.atan2(-R[1], R[4]))


def rotation_from_rotvec(theta: Vec) -> Vec:
    """exp([theta]x) by Rodrigues' formula (rig.vec3.exp3)."""
    return np.array(vec3.exp3(tuple(float(v) for v in theta))).reshape(3, 3)


def _circle_points(radius: float, angles_rad: Vec) -> Vec:
    return np.column_stack([radius * np.cos(angles_rad), radius * np.sin(angles_rad), np.zeros(6)])


def symmetric_anchor_angles(base_half_angle: float, platform_half_angle: float) -> tuple[Vec, Vec]:
    """Anchor angles (rad) of the classic symmetric 6-6 layout, paired into legs.

    Base anchors sit in three pairs at 120 k +- base_half_angle; platform anchors in three pairs at
    60 + 120 k +- platform_half_angle (the platform triangle is turned 60 deg). Each base anchor is joined to
    the nearer platform anchor of the neighbouring platform pair, so the legs zig-zag around the circle:
    base -10 deg -> platform -50 deg, base 10 deg -> platform 50 deg, base 110 -> 70, 130 -> 170, ...
    """
    k = np.repeat(np.arange(3), 2)  # 0 0 1 1 2 2
    sign = np.tile([-1.0, 1.0], 3)  # -, + within a pair
    base = np.radians(120.0) * k + sign * base_half_angle
    platform = np.radians(120.0) * k + sign * (np.radians(60.0) - platform_half_angle)
    return base, platform


@dataclass(frozen=True)
class StewartGeometry:
    """A 6-6 Stewart platform: anchors, home pose, leg stroke and pose limits (SI units, radians).

    ``pose_min``/``pose_max`` bound the displacement from home [x, y, z, roll, pitch, yaw] (roll-pitch-yaw as
    in hil.frames.Pose.rpy); the leg stroke [leg_min, leg_max] is the true workspace, the box a coarse one.
    """

    base_anchors: Vec
    platform_anchors: Vec
    home_height: float
    leg_min: float
    leg_max: float
    leg_rate_max: float = 0.25
    pose_min: Vec = field(default_factory=lambda: np.array([-0.05, -0.05, -0.05, *np.radians([-8, -8, -10])]))
    pose_max: Vec = field(default_factory=lambda: np.array([0.05, 0.05, 0.05, *np.radians([8, 8, 10])]))

    def __post_init__(self) -> None:
        for name in ("base_anchors", "platform_anchors"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (6, 3) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be a finite (6, 3) array, got shape {value.shape}")
            object.__setattr__(self, name, value)
        for name in ("pose_min", "pose_max"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (6,) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be a finite 6-vector [x, y, z, roll, pitch, yaw]")
            object.__setattr__(self, name, value)
        # The anchors and limits as Python floats, for the per-cycle kinematics (rig.vec3's reason).
        rows = tuple(
            (tuple(P.tolist()), tuple(B.tolist()))
            for P, B in zip(self.platform_anchors, self.base_anchors, strict=True)
        )
        object.__setattr__(self, "_anchor_rows", rows)
        object.__setattr__(
            self, "_legs_cache", {}
        )  # _POSE_KEY of (p, R) -> its leg lengths (LEGS_CACHE_SIZE)
        object.__setattr__(
            self, "_pose_limits", (tuple(self.pose_min.tolist()), tuple(self.pose_max.tolist()))
        )
        # ... and widened by the workspace tolerance (the limits a value may reach before it is clipped)
        lows, highs = self._pose_limits  # type: ignore[attr-defined]
        outer = (
            tuple(lo - WORKSPACE_TOLERANCE for lo in lows),
            tuple(hi + WORKSPACE_TOLERANCE for hi in highs),
        )
        object.__setattr__(self, "_outer_pose_limits", outer)
        if not np.all(self.pose_min <= 0.0) or not np.all(self.pose_max >= 0.0):
            raise ValueError("pose_min must be <= 0 and pose_max >= 0 on every axis (home is inside)")
        for name in ("home_height", "leg_min", "leg_max", "leg_rate_max"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        # (in Python: validating a geometry builds no compiled core; the core's legs are the same bits)
        home_legs = np.array([length for _, _, length in _legs(self, (0.0, 0.0, self.home_height), _EYE)])
        if not (self.leg_min < home_legs.min() and home_legs.max() < self.leg_max):
            raise ValueError(
                f"leg_min/leg_max [{self.leg_min}, {self.leg_max}] must contain the home leg lengths "
                f"{np.round(home_legs, 4).tolist()}"
            )
        cond = float(np.linalg.cond(leg_jacobian(self, self.home_pose())))
        if not cond < MAX_HOME_CONDITION:
            raise ValueError(
                f"platform_anchors: the anchor pairing gives a singular home pose (cond(J) = {cond:.3g})"
            )

    @classmethod
    def symmetric(
        cls,
        base_radius: float = 0.25,
        platform_radius: float = 0.15,
        base_half_angle: float = np.radians(10.0),
        platform_half_angle: float = np.radians(10.0),
        home_height: float = 0.30,
        leg_min: float = 0.25,
        leg_max: float = 0.45,
        **limits: Vec | float,
    ) -> StewartGeometry:
        """The symmetric 6-6 layout of :func:`symmetric_anchor_angles` on two circles.

        The defaults are a small motion platform: base radius 0.25 m, platform radius 0.15 m, anchor pairs
        +-10 deg, home height 0.30 m -> every leg 0.3429 m at home, cond(J) = 12.4 (J in m and rad).
        """
        for name, value in (("base_radius", base_radius), ("platform_radius", platform_radius)):
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        base_angles, platform_angles = symmetric_anchor_angles(base_half_angle, platform_half_angle)
        return cls(
            base_anchors=_circle_points(base_radius, base_angles),
            platform_anchors=_circle_points(platform_radius, platform_angles),
            home_height=home_height,
            leg_min=leg_min,
            leg_max=leg_max,
            **limits,  # type: ignore[arg-type]
        )

    def scaled(self, factor: float) -> StewartGeometry:
        """The same platform with every length (anchors, home height, stroke, translation limits) scaled."""
        if not np.isfinite(factor) or factor <= 0.0:
            raise ValueError(f"factor must be a positive finite number, got {factor!r}")
        length_axes = np.array([factor] * 3 + [1.0] * 3)
        return StewartGeometry(
            base_anchors=self.base_anchors * factor,
            platform_anchors=self.platform_anchors * factor,
            home_height=self.home_height * factor,
            leg_min=self.leg_min * factor,
            leg_max=self.leg_max * factor,
            leg_rate_max=self.leg_rate_max * factor,
            pose_min=self.pose_min * length_axes,
            pose_max=self.pose_max * length_axes,
        )

    def native_kinematics(self) -> StewartKinematics:
        """This platform's kinematics in the compiled core (made, and the core built, at the first call)."""
        kinematics = self.__dict__.get("_native")
        if kinematics is None:
            kinematics = StewartKinematics(self.platform_anchors, self.base_anchors)
            object.__setattr__(self, "_native", kinematics)
        return kinematics

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_native", None)  # ctypes buffers: made again where the copy is used
        return state

    def home_pose(self) -> Pose:
        """The platform level, centred, ``home_height`` above the base."""
        return Pose(np.array([0.0, 0.0, self.home_height]), np.eye(3))

    def home_leg_lengths(self) -> Vec:
        """The six leg lengths at the home pose (inverse kinematics)."""
        return inverse_kinematics(self, self.home_pose())


def inverse_kinematics(geometry: StewartGeometry, pose: Pose) -> Vec:
    """Leg lengths l_i = || p + R P_i - B_i || (6,) of the platform at ``pose`` (platform in base)."""
    return np.array(leg_lengths_floats(geometry, vec3.vec(pose.position), vec3.mat(pose.rotation)))


def leg_lengths_floats(geometry: StewartGeometry, p: Sequence[float], R: Sequence[float]) -> list[float]:
    """:func:`inverse_kinematics` of a pose as floats (position 3-tuple, row-major rotation 9-tuple).

    Computed in the compiled core (rig.native.StewartKinematics.lengths: :func:`_compute_legs`' operations,
    the same bits). A pose seen in the last few calls (bit for bit: 0.0 and -0.0 differ) is looked up, not
    recomputed: the same floats."""
    key = _POSE_KEY.pack(*p, *R)
    cache = geometry._legs_cache  # type: ignore[attr-defined]
    lengths = cache.get(key)
    if lengths is None:
        lengths = tuple(geometry.native_kinematics().lengths(p, R))
        if len(cache) >= LEGS_CACHE_SIZE:
            try:
                del cache[next(iter(cache))]  # the oldest (dicts keep insertion order)
            except (KeyError, RuntimeError, StopIteration):
                pass  # another thread evicted it first
        cache[key] = lengths
    return list(lengths)


#: Poses whose leg lengths a geometry keeps (:func:`leg_lengths_floats`): one 33 Hz cycle evaluates the cued
#: pose twice (the cueing's leg check, the driver's workspace check and commanded legs).
LEGS_CACHE_SIZE = 8

_Legs = tuple[tuple[vec3.V3, vec3.V3, float], ...]


_POSE_KEY = struct.Struct("12d")  # a pose's 12 floats as bytes: the cache key, equal only for the same bits


def _legs(geometry: StewartGeometry, p: Sequence[float], R: Sequence[float]) -> _Legs:
    """Per leg: the platform anchor's arm R P_i, the leg vector p + R P_i - B_i and its length."""
    return _compute_legs(geometry._anchor_rows, p, R)  # type: ignore[attr-defined]


def _compute_legs(anchor_rows: tuple, p: Sequence[float], R: Sequence[float]) -> _Legs:
    px, py, pz = p
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
    out = []
    for (ax, ay, az), (bx, by, bz) in anchor_rows:
        u, v, w = r0 * ax + r1 * ay + r2 * az, r3 * ax + r4 * ay + r5 * az, r6 * ax + r7 * ay + r8 * az
        lx, ly, lz = px + u - bx, py + v - by, pz + w - bz
        out.append(((u, v, w), (lx, ly, lz), math.sqrt(lx * lx + ly * ly + lz * lz)))
    return tuple(out)


def _jacobian(legs: _Legs) -> Vec:
    """The 6x6 leg-rate Jacobian of :func:`_legs`: rows [n_i^T, ((R P_i) x n_i)^T] (the cross product
    written out with vec3.cross's arithmetic), made from one flat list (numpy's cheapest construction)."""
    flat: list[float] = []
    for (a0, a1, a2), (l0, l1, l2), length in legs:
        n0, n1, n2 = l0 / length, l1 / length, l2 / length
        flat += (n0, n1, n2, a1 * n2 - a2 * n1, a2 * n0 - a0 * n2, a0 * n1 - a1 * n0)
    return np.array(flat).reshape(6, 6)


def leg_jacobian(geometry: StewartGeometry, pose: Pose) -> Vec:
    """The 6x6 leg-rate Jacobian: l_dot = J [v; w], rows [n_i^T, ((R P_i) x n_i)^T].

    v is the velocity of the platform origin and w the platform's angular velocity, both in base axes;
    n_i is the unit vector of leg i from base to platform anchor. (d/dt l_i = n_i . (v + w x R P_i).)
    """
    return _jacobian(_legs(geometry, vec3.vec(pose.position), vec3.mat(pose.rotation)))


def displace(pose: Pose, twist_step: Vec) -> Pose:
    """The pose moved by a small step [dp; dtheta] in base axes: p + dp, exp([dtheta]x) R."""
    return Pose(pose.position + twist_step[:3], rotation_from_rotvec(twist_step[3:]) @ pose.rotation)


#: The forward kinematics' default iteration limit (Newton steps).
FK_MAX_ITERATIONS = 30


class ForwardKinematicsError(RuntimeError):
    """Newton's method on the IK did not converge (lengths unreachable, or a start too far away)."""


def forward_kinematics(
    geometry: StewartGeometry,
    leg_lengths: Vec,
    initial: Pose | None = None,
    tol: float = 1e-12,
    max_iterations: int = 30,
) -> Pose:
    """The platform pose with the given leg lengths: Newton's method on the IK with the leg-rate Jacobian.

    Starts from ``initial`` (default: home; in a control loop pass the previous pose: it converges in 2-3
    iterations). Each step solves J dx = l - IK(pose) and moves the pose by dx (:func:`displace`).
    Raises ForwardKinematicsError if || l - IK || does not drop below ``tol`` (m) in ``max_iterations``.
    """
    lengths = np.asarray(leg_lengths, dtype=float)
    if lengths.shape != (6,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0.0):
        raise ValueError(f"leg_lengths must be 6 positive finite lengths, got {lengths!r}")
    start = geometry.home_pose() if initial is None else initial
    p, R = forward_kinematics_floats(
        geometry, lengths.tolist(), vec3.vec(start.position), vec3.mat(start.rotation), tol, max_iterations
    )
    return vec3.pose(p, R)


def forward_kinematics_floats(
    geometry: StewartGeometry,
    lengths: Sequence[float],
    p: vec3.V3,
    R: vec3.M3,
    tol: float = 1e-12,
    max_iterations: int = FK_MAX_ITERATIONS,
) -> tuple[vec3.V3, vec3.M3]:
    """:func:`forward_kinematics` on floats (the 33 Hz cycle's): from the pose (p, R), the pose (p, R) with
    the given leg lengths (validated by the caller). Raises ForwardKinematicsError as it does.

    The iterations run in the compiled core (rig.native.StewartKinematics, stewart_core.c: the legs and the
    Jacobian as :func:`_legs` and :func:`_jacobian` compute them, the step by Gaussian elimination with
    partial pivoting); a singular Jacobian on the way (an exactly zero pivot) takes numpy's least-squares
    step here, and the iterations go on in the core."""
    kinematics = geometry.native_kinematics()
    remaining = max_iterations
    while True:
        status, taken, worst, pose = kinematics.forward_kinematics(list(lengths), p, R, tol, remaining)
        p, R = (pose[0], pose[1], pose[2]), tuple(pose[3:12])  # type: ignore[assignment]
        if status == FK_CONVERGED:
            return p, R
        remaining -= taken
        if status == FK_NOT_CONVERGED or remaining <= 0:
            break
        legs = _legs(geometry, p, R)  # FK_SINGULAR at (p, R): the least-squares step
        residual = [target - length for target, (_, _, length) in zip(lengths, legs, strict=True)]
        step = np.linalg.lstsq(_jacobian(legs), np.array(residual), rcond=None)[0].tolist()
        p = (p[0] + step[0], p[1] + step[1], p[2] + step[2])
        R = vec3.mm(vec3.exp3(step[3:]), R)
        remaining -= 1
    worst = max(
        abs(t - length) for t, length in zip(lengths, leg_lengths_floats(geometry, p, R), strict=True)
    )
    if worst < tol:
        return p, R
    raise ForwardKinematicsError(
        f"forward kinematics did not converge in {max_iterations} iterations (residual {worst:.3g} m)"
    )


def pose_displacement(geometry: StewartGeometry, pose: Pose) -> Vec:
    """[x, y, z, roll, pitch, yaw] of ``pose`` relative to home (home has no rotation)."""
    x, y, z = pose.position.tolist()
    return np.array([x, y, z - geometry.home_height, *rows_to_rpy(vec3.mat(pose.rotation))])


def pose_from_displacement(geometry: StewartGeometry, displacement: Vec) -> Pose:
    """Inverse of :func:`pose_displacement`."""
    return vec3.pose(*pose_floats_from_displacement(geometry, [float(v) for v in displacement]))


def pose_floats_from_displacement(
    geometry: StewartGeometry, displacement: Sequence[float]
) -> tuple[vec3.V3, vec3.M3]:
    """:func:`pose_from_displacement` on floats: (position 3-tuple, row-major rotation 9-tuple)."""
    x, y, z, roll, pitch, yaw = displacement
    return (x, y, geometry.home_height + z), rpy_to_rows(roll, pitch, yaw)


@dataclass(frozen=True)
class WorkspaceViolation:
    """One limit a pose violates: ``name`` is a pose axis ("x" .. "yaw") or a leg ("leg3")."""

    name: str
    value: float
    lower: float
    upper: float


def workspace_violations(
    geometry: StewartGeometry, pose: Pose, tolerance: float = WORKSPACE_TOLERANCE
) -> list[WorkspaceViolation]:
    """Every pose-limit and leg-stroke limit ``pose`` violates by more than ``tolerance`` (m or rad)."""
    return workspace_violations_floats(geometry, vec3.vec(pose.position), vec3.mat(pose.rotation), tolerance)


def workspace_violations_floats(
    geometry: StewartGeometry, p: Sequence[float], R: Sequence[float], tolerance: float = WORKSPACE_TOLERANCE
) -> list[WorkspaceViolation]:
    """:func:`workspace_violations` of a pose as floats (position 3-tuple, row-major rotation 9-tuple)."""
    values = (p[0], p[1], p[2], *rows_to_rpy(R))
    return workspace_violations_of(geometry, values, leg_lengths_floats(geometry, p, R), tolerance)


def workspace_violations_of(
    geometry: StewartGeometry,
    pose_values: Sequence[float],
    legs: Sequence[float],
    tolerance: float = WORKSPACE_TOLERANCE,
) -> list[WorkspaceViolation]:
    """:func:`workspace_violations` of a pose given by [x, y, z, roll, pitch, yaw] in the base frame (z from
    the base; :func:`rows_to_rpy` of R) and its leg lengths (:func:`leg_lengths_floats`): for a caller that
    has both already (the CAN driver: the setpoint frames carry those values)."""
    out: list[WorkspaceViolation] = []
    x, y, z, roll, pitch, yaw = pose_values
    d = (x, y, z - geometry.home_height, roll, pitch, yaw)
    shortest, longest = geometry.leg_min - tolerance, geometry.leg_max + tolerance
    if tolerance == WORKSPACE_TOLERANCE:
        # the common case, nothing violated, checked at once: the pose limits as the geometry widened them
        # (the same lo - tolerance), the legs by their min and max
        lows, highs = geometry._outer_pose_limits  # type: ignore[attr-defined]
        if (
            all(map(le, lows, d))
            and all(map(le, d, highs))
            and math.isfinite(sum(legs))  # (min and max skip no NaN then)
            and shortest <= min(legs)
            and max(legs) <= longest
        ):
            return out
    lows, highs = geometry._pose_limits  # type: ignore[attr-defined]
    for axis, value, lo, hi in zip(POSE_AXES, d, lows, highs, strict=True):
        if not lo - tolerance <= value <= hi + tolerance:
            out.append(WorkspaceViolation(axis, float(value), float(lo), float(hi)))
    for i, length in enumerate(legs):
        if not shortest <= length <= longest:
            out.append(WorkspaceViolation(f"leg{i + 1}", float(length), geometry.leg_min, geometry.leg_max))
    return out


def in_workspace(geometry: StewartGeometry, pose: Pose, tolerance: float = WORKSPACE_TOLERANCE) -> bool:
    """True if ``pose`` is within the pose limits and every leg within its stroke."""
    return not workspace_violations(geometry, pose, tolerance)


DEFAULT_GEOMETRY = StewartGeometry.symmetric()
"""The documented default: the small motion platform of :meth:`StewartGeometry.symmetric` (docs/rig.md)."""
