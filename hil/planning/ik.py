"""Closed-form inverse kinematics and the geometric Jacobian of a UR arm, batched over many targets.

The analytic solution is the standard one for the Universal Robots family (K. P. Hawkins, "Analytic inverse
kinematics for the Universal Robots UR-5/UR-10 arms", Georgia Tech, 2013): joint 1 from the wrist-2 centre,
joint 5 from the tool position, joint 6 from the tool orientation, joints 2-3 from a planar two-link problem
and joint 4 from the remaining rotation. Three binary choices give eight branches:

- shoulder ``s``: the sign in theta1 = psi + s * phi + pi/2 (which side of the base the shoulder swings),
- elbow ``e``: the sign of theta3 (elbow up or down),
- wrist ``w``: the sign of theta5 (wrist flipped or not).

The planner keeps the branch of the configuration the arm is in when it grasps the object (the arm already
holds the valve when the vehicle moves, so it cannot jump branches). Everything is vectorised with numpy over
any leading batch shape; unreachable targets and joint-limit violations are reported in a feasibility mask,
never raised.

Frames: the DH frames of ``rig.arm.dh`` (frame 0 = arm_base, frame 6 = tool0); the tcp hangs at a fixed
offset from tool0 (``rig.arm.model.DEFAULT_TOOL.tcp``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig.arm.dh import UR3_DH, DHParams, dh_forward

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]

Branch = tuple[int, int, int]
"""(shoulder, elbow, wrist) signs, each +1 or -1."""

ALL_BRANCHES: tuple[Branch, ...] = tuple((s, e, w) for s in (1, -1) for e in (1, -1) for w in (1, -1))

_SINGULAR_S5 = 1e-9
"""|sin(theta5)| below this: wrist singularity, theta6 is free and is taken from the reference."""


@dataclass(frozen=True)
class IKSolution:
    """Joint solutions q (..., 6) and which of them are feasible (..., ); infeasible rows of q are NaN."""

    q: Vec
    feasible: BoolVec


def _wrap_pi(angle: Vec) -> Vec:
    """Angles to [-pi, pi)."""
    return angle - (2.0 * np.pi) * np.floor((angle + np.pi) * (0.5 / np.pi))


def _check_branch(branch: Branch) -> Branch:
    if len(branch) != 3 or any(b not in (1, -1) for b in branch):
        raise ValueError(f"branch must be three signs (shoulder, elbow, wrist) in {{+1, -1}}, got {branch!r}")
    return (int(branch[0]), int(branch[1]), int(branch[2]))


def _check_transforms(T: Vec, name: str) -> Vec:
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {T.shape}")
    return T


def check_ur_structure(dh: DHParams) -> None:
    """Raise ValueError unless dh has the UR family's DH structure (UR3/5/10 and e-series): the closed forms
    hold for it only."""
    ur_alpha = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
    if (
        dh.n != 6
        or not np.allclose(dh.alpha, ur_alpha)
        or not np.allclose(dh.a[[0, 3, 4, 5]], 0.0)
        or not np.allclose(dh.d[[1, 2]], 0.0)
        or not np.allclose(dh.theta_offset, 0.0)
    ):
        raise ValueError("dh must have the UR structure (alpha, zero a1/a4/a5/a6, d2/d3, theta offsets)")


def ur_ik_principal(
    T_tool0: Vec, branch: Branch, dh: DHParams = UR3_DH, theta6_ref: Vec | float = 0.0
) -> tuple[Vec, BoolVec]:
    """The analytic UR IK of one branch, angles in [-pi, pi): T (..., 4, 4) base->tool0 -> (q, reachable).

    ``reachable`` is False where the target is outside the arm's workspace (one of the three arccos
    arguments leaves [-1, 1]); there q is NaN. At the wrist singularity (sin theta5 = 0) theta6 is free and
    is set to ``theta6_ref``.
    """
    branch = _check_branch(branch)
    check_ur_structure(dh)
    T = _check_transforms(T_tool0, "T_tool0")
    axes = [np.moveaxis(T[..., :3, k], -1, 0) for k in range(4)]
    q, reachable, _ = ur_ik_components(*axes, branch, dh, theta6_ref)
    return np.moveaxis(_wrap_pi(q), 0, -1), reachable


@dataclass(frozen=True)
class JointFrames:
    """What the geometric Jacobian needs of a configuration, batch-last (3, ...): the joint axes z1 (= z2 =
    z3: joints 2-4 are parallel), z4, z5 and the origins p1 .. p5 of the DH frames 1..5 (joint i turns about
    z_{i-1} through p_{i-1}; joint 1 about z0 = e_z through the base origin)."""

    z1: Vec
    z4: Vec
    z5: Vec
    origins: tuple[Vec, Vec, Vec, Vec, Vec]


def ur_ik_components(
    x6: Vec, y6: Vec, z6: Vec, p06: Vec, branch: Branch, dh: DHParams, theta6_ref: Vec | float = 0.0
) -> tuple[Vec, BoolVec, JointFrames]:
    """The UR IK of one branch on batch-last components, without argument checks: the planner's fast path.

    x6, y6, z6, p06 (3, ...): the columns of the base->tool0 transform (broadcastable batch shapes, e.g.
    rotations (3, 1, m) with positions (3, n, m)) -> (q (6, ...), reachable (...), the solution's
    JointFrames: the IK constructs them on the way, so the Jacobian needs no forward kinematics). The angles
    are not wrapped (each is some 2 pi-equivalent in (-3 pi, 3 pi)): :func:`ur_ik_principal` wraps them to
    [-pi, pi), :func:`nearest_turn_within_limits` picks the turn.
    Every step is a closed-form expression of the target's entries (no 4x4 products): the frames the
    textbook solution inverts, A1^-1 T (A5 A6)^-1, reduce for the UR's DH structure to the expressions below.
    """
    s_sign, e_sign, w_sign = branch
    d1, a2, a3 = dh.d[0], dh.a[1], dh.a[2]
    d4, d5, d6 = dh.d[3], dh.d[4], dh.d[5]

    with np.errstate(invalid="ignore", divide="ignore"):  # unreachable targets: NaN, masked at the end
        # theta1: the wrist-2 centre p05 lies at distance d4 from the plane of the shoulder; arccos is NaN
        # where |d4 / r05| > 1 (inside the cylinder of radius d4 about z0: unreachable).
        p05 = p06 - d6 * z6
        phi = np.arccos(d4 / np.hypot(p05[0], p05[1]))
        theta1 = np.arctan2(p05[1], p05[0]) + (s_sign * phi + np.pi / 2.0)
        s1, c1 = np.sin(theta1), np.cos(theta1)

        # theta5 from the tool position along the joint-1 normal (NaN where |c5| > 1).
        c5 = (p06[0] * s1 - p06[1] * c1 - d4) / d6
        theta5 = w_sign * np.arccos(c5)
        s5 = w_sign * np.sqrt(1.0 - c5 * c5)

        # theta6 from the base axes seen in frame 6 (rows of R06).
        singular = np.abs(s5) < _SINGULAR_S5
        safe_s5 = np.where(singular, 1.0, s5)
        theta6 = np.arctan2((c1 * y6[1] - s1 * y6[0]) / safe_s5, (s1 * x6[0] - c1 * x6[1]) / safe_s5)
        if np.any(singular):
            theta6 = np.where(singular, np.broadcast_to(theta6_ref, singular.shape), theta6)
        s6, c6 = np.sin(theta6), np.cos(theta6)

        # theta2, theta3: frame 4's origin p04 = p06 - R06 (R56^T p46) = p05 + d5 (s6 x6 + c6 y6); joints
        # 2-4 are parallel to z1, so p04 in frame 1 is a planar two-link point
        # (a2 c2 + a3 c23, a2 s2 + a3 s23, d4), frame 1 = Rz(theta1) Tz(d1) Rx(pi/2).
        minus_z4 = s6 * x6 + c6 * y6  # R04 e_z = -(s6 x6 + c6 y6)
        p04 = p05 + d5 * minus_z4
        x14 = c1 * p04[0] + s1 * p04[1]
        y14 = p04[2] - d1
        c3 = (x14 * x14 + y14 * y14 - (a2 * a2 + a3 * a3)) / (2.0 * a2 * a3)
        theta3 = e_sign * np.arccos(c3)  # NaN where |c3| > 1: out of the two links' reach
        # theta2 = atan2(y14, x14) - atan2(a3 s3, a2 + a3 c3), as one atan2 of the difference angle
        u, v = a2 + a3 * c3, a3 * (e_sign * np.sqrt(1.0 - c3 * c3))
        Y, X = y14 * u - x14 * v, x14 * u + y14 * v
        theta2 = np.arctan2(Y, X)

        # theta4 = theta234 - theta2 - theta3, with R14 = Rz(theta234) Rx(pi/2): the x axis of frame 4 is
        # R06 R56^T e_x = c5 (c6 x6 - s6 y6) - s5 z6, and in frame 1 it is (c234, s234, 0).
        x4 = c5 * (c6 * x6 - s6 * y6) - s5 * z6
        theta4 = np.arctan2(x4[2], c1 * x4[0] + s1 * x4[1]) - theta2 - theta3

        # NaN propagates: theta3 depends on theta1, theta5 (through theta6) and c3
        reachable = ~np.isnan(theta1 + theta5 + theta3)
        q = np.stack([theta1, theta2, theta3, theta4, theta5, theta6])
        q[:, ~reachable] = np.nan

        # the frames: z4, p04 and p05 above, p3 = p4 - d4 z1, p2 = p1 + a2 (c1 c2, s1 c2, s2) with
        # (c2, s2) = (X, Y) / |(X, Y)|
        z1 = np.stack([s1, -c1, np.zeros_like(s1)])
        p3 = p04 - d4 * z1
        a2_h = a2 / np.hypot(X, Y)
        a2c2 = a2_h * X
        p2 = np.stack([c1 * a2c2, s1 * a2c2, d1 + a2_h * Y])
    p1 = np.broadcast_to(np.array([0.0, 0.0, d1]).reshape((3,) + (1,) * (p05.ndim - 1)), p05.shape)
    frames = JointFrames(z1, -minus_z4, np.broadcast_to(z6, p05.shape), (p1, p2, p3, p04, p05))
    return q, reachable, frames


def ur_ik(
    T_tool0: Vec,
    branch: Branch,
    q_min: Vec,
    q_max: Vec,
    q_ref: Vec | None = None,
    dh: DHParams = UR3_DH,
) -> IKSolution:
    """Closed-form IK of one branch, batched: T (..., 4, 4) base->tool0 -> IKSolution.

    Each joint is placed on the 2*pi-equivalent angle closest to ``q_ref`` (6, or broadcastable to the batch;
    default zero) inside [q_min, q_max] — the arm's joints turn more than one revolution, so this keeps the
    solution continuous with the configuration the arm is in. Infeasible: unreachable, or no equivalent
    angle inside the joint limits.
    """
    q_min = np.asarray(q_min, dtype=float)
    q_max = np.asarray(q_max, dtype=float)
    if q_min.shape != (6,) or q_max.shape != (6,) or np.any(q_min >= q_max):
        raise ValueError("q_min and q_max must be shape (6,) with q_min < q_max")
    branch = _check_branch(branch)
    check_ur_structure(dh)
    T = _check_transforms(T_tool0, "T_tool0")
    ref = np.broadcast_to(
        np.zeros(6) if q_ref is None else np.asarray(q_ref, dtype=float), T.shape[:-2] + (6,)
    )
    axes = [np.moveaxis(T[..., :3, k], -1, 0) for k in range(4)]
    q_principal, reachable, _ = ur_ik_components(*axes, branch, dh, theta6_ref=ref[..., 5])
    q, within = nearest_turn_within_limits(q_principal, np.moveaxis(ref, -1, 0), q_min, q_max)
    feasible = reachable & within
    q[:, ~feasible] = np.nan
    return IKSolution(q=np.moveaxis(q, 0, -1), feasible=feasible)


def nearest_turn_within_limits(q: Vec, q_ref: Vec, q_min: Vec, q_max: Vec) -> tuple[Vec, BoolVec]:
    """Each joint of q (6, ...) on its 2*pi-equivalent nearest q_ref (6, ... broadcastable), then pulled into
    [q_min, q_max] (6,) if a whole turn allows it -> (q (6, ...), every joint within its limits (...))."""
    lo, hi = q_min.reshape((6,) + (1,) * (q.ndim - 1)), q_max.reshape((6,) + (1,) * (q.ndim - 1))
    q = q + (2.0 * np.pi) * np.round((q_ref - q) * (0.5 / np.pi))
    q = np.where(q > hi, q - 2.0 * np.pi, q)
    q = np.where(q < lo, q + 2.0 * np.pi, q)
    return q, np.all((q >= lo) & (q <= hi), axis=0)


def branch_of(q: Vec, dh: DHParams = UR3_DH) -> Branch:
    """The (shoulder, elbow, wrist) branch of one configuration q (6,): the branch whose IK returns q."""
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q must be a finite array of shape (6,), got {q!r}")
    T = dh_forward(q, dh)
    best, best_err = ALL_BRANCHES[0], np.inf
    for branch in ALL_BRANCHES:
        q_b, ok = ur_ik_principal(T, branch, dh, theta6_ref=q[5])
        if not ok:
            continue
        err = float(np.max(np.abs(_wrap_pi(q_b - q))))
        if err < best_err:
            best, best_err = branch, err
    return best


def tcp_target_to_tool0(T_tcp: Vec, tcp: Pose) -> Vec:
    """Tool0 poses (..., 4, 4) that put the tcp (tool0 -> tcp offset ``tcp``) at T_tcp (..., 4, 4)."""
    return _check_transforms(T_tcp, "T_tcp") @ tcp.inverse().matrix()


def geometric_jacobian(q: Vec, tcp: Pose | None = None, dh: DHParams = UR3_DH) -> Vec:
    """The geometric Jacobian at the tcp, batched: q (..., 6) -> J (..., 6, 6).

    Rows [v; w] in arm_base axes, the linear rows for the velocity of the tcp point (Pinocchio's
    LOCAL_WORLD_ALIGNED); column i is [z_{i-1} x (p_tcp - p_{i-1}); z_{i-1}] for revolute joint i.
    """
    check_ur_structure(dh)
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (6,):
        raise ValueError(f"q must have shape (..., 6), got {q.shape}")
    offset = np.zeros(3) if tcp is None else np.asarray(tcp.position, dtype=float)
    frames, p_tcp = ur_joint_frames(np.moveaxis(q, -1, 0), offset, dh)
    return np.moveaxis(jacobian_from_frames(frames, p_tcp), (0, 1), (-2, -1))


def ur_joint_frames(q: Vec, tcp_offset: Vec, dh: DHParams) -> tuple[JointFrames, Vec]:
    """Forward kinematics to the JointFrames and the tcp position (3, ...) of q (6, ...), batch-last.

    Closed form for the UR's DH structure: joints 2-4 are parallel (alpha2 = alpha3 = 0), so z1 = z2 = z3,
    and the frames follow from theta1, theta2 + theta3 and theta234 without 4x4 products:
    R04 = Rz(theta1) Rx(pi/2) Rz(theta234) Rx(pi/2) has columns x4 = (c1 c234, s1 c234, s234),
    z1 = (s1, -c1, 0), z4 = (c1 s234, s1 s234, -c234); R05 = R04 Rz(theta5) Rx(-pi/2), R06 = R05 Rz(theta6).
    """
    d1, a2, a3 = dh.d[0], dh.a[1], dh.a[2]
    d4, d5, d6 = dh.d[3], dh.d[4], dh.d[5]
    q1, q2, q3, q4, q5, q6 = q
    q23 = q2 + q3
    angles = np.stack([q1, q2, q23, q23 + q4, q5, q6])
    (c1, c2, c23, c234, c5, c6), (s1, s2, s23, s234, s5, s6) = np.cos(angles), np.sin(angles)

    zero = np.zeros_like(c1)
    x4 = np.stack([c1 * c234, s1 * c234, s234])
    z1 = np.stack([s1, -c1, zero])  # z1 = z2 = z3 = R04 e_y
    z4 = np.stack([c1 * s234, s1 * s234, -c234])
    z5 = c5 * z1 - s5 * x4  # = z6

    # joint origins: p1 = (0, 0, d1), p2 = p1 + a2 R1 (c2, s2, 0), p3 = p2 + a3 R1 (c23, s23, 0), then d4 z1,
    # d5 z4, d6 z5 along the axes.
    a2c2, a3c23 = a2 * c2, a3 * c23
    p1 = np.stack([zero, zero, zero + d1])
    p2 = np.stack([c1 * a2c2, s1 * a2c2, d1 + a2 * s2])
    p3 = p2 + np.stack([c1 * a3c23, s1 * a3c23, a3 * s23])
    p4 = p3 + d4 * z1
    p5 = p4 + d5 * z4
    p_tcp = p5 + (d6 + tcp_offset[2]) * z5
    if tcp_offset[0] != 0.0 or tcp_offset[1] != 0.0:
        x5 = c5 * x4 + s5 * z1
        x6, y6 = c6 * x5 - s6 * z4, -s6 * x5 - c6 * z4
        p_tcp = p_tcp + tcp_offset[0] * x6 + tcp_offset[1] * y6
    return JointFrames(z1, z4, z5, (p1, p2, p3, p4, p5)), p_tcp


def jacobian_from_frames(frames: JointFrames, p_tcp: Vec) -> Vec:
    """The geometric Jacobian at the tcp p_tcp (3, ...) from the joint frames, batch-last -> J (6, 6, ...).

    Column i is [z_{i-1} x (p_tcp - p_{i-1}); z_{i-1}] (revolute joints); column 1: z0 = e_z at the origin.
    """
    J = np.empty((6, 6) + p_tcp.shape[1:])
    J[0, 0], J[1, 0], J[2, 0] = -p_tcp[1], p_tcp[0], 0.0
    J[3, 0], J[4, 0], J[5, 0] = 0.0, 0.0, 1.0
    z = np.stack([frames.z1, frames.z1, frames.z1, frames.z4, frames.z5], axis=1)  # (3, 5, ...)
    r = p_tcp[:, None] - np.stack(frames.origins, axis=1)
    J[0, 1:] = z[1] * r[2] - z[2] * r[1]
    J[1, 1:] = z[2] * r[0] - z[0] * r[2]
    J[2, 1:] = z[0] * r[1] - z[1] * r[0]
    J[3:, 1:] = z
    return J
