"""The frame algebra of paper §2.1, in one place.

Conventions (docs/architecture.md; converted at boundaries, never inside): SI units; the rig world frame
is z-up (ROS REP 103); rotations are 3x3 matrices, quaternions are ordered (x, y, z, w) as in Foxglove and
ROS; twists and wrenches are 6-vectors ordered [linear; angular] = [v; w] and [f; tau].
Frame names: world, vehicle, platform, arm_base, tool0, ft_sensor, tcp, contact, valve, camera, tag.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from rig import vec3

Vec = NDArray[np.float64]


def skew(v: Vec) -> Vec:
    """The skew-symmetric matrix [v]x with [v]x @ w == cross(v, w) (paper §1.1 notation)."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_vector(R: Vec) -> Vec:
    """The rotation vector (axis times angle, angle in [0, pi]) of a rotation matrix: the SO(3) log map.

    `rig.vec3.rotation_vector` on the matrix's floats (the project's one log map: the atan2 form, accurate
    to a half turn; scipy's Rotation costs ~100x more per call, and this runs at 33 Hz twice per step).
    """
    return np.array(vec3.rotation_vector(np.asarray(R, dtype=float).ravel().tolist()))


@dataclass(frozen=True)
class Pose:
    """A rigid transform: the pose of a child frame in a parent frame (p, R) with x_parent = R x_child + p."""

    position: Vec = field(default_factory=lambda: np.zeros(3))
    rotation: Vec = field(default_factory=lambda: np.eye(3))

    @staticmethod
    def from_matrix(T: Vec) -> Pose:
        """The Pose of a 4x4 homogeneous transform (copies of its blocks)."""
        return Pose(np.array(T[:3, 3], dtype=float), np.array(T[:3, :3], dtype=float))

    @staticmethod
    def from_rpy(position: Vec, rpy: Vec) -> Pose:
        """Roll-pitch-yaw about fixed x, y, z axes (R = Rz(yaw) Ry(pitch) Rx(roll)), as in URDF."""
        return Pose(np.asarray(position, dtype=float), Rotation.from_euler("xyz", rpy).as_matrix())

    def matrix(self) -> Vec:
        """The 4x4 homogeneous transform [[R, p], [0, 1]]."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    def quat_xyzw(self) -> Vec:
        """The rotation as a unit quaternion ordered (x, y, z, w), as Foxglove and ROS order it."""
        return Rotation.from_matrix(self.rotation).as_quat()

    def rpy(self) -> Vec:
        """Roll, pitch, yaw about fixed x, y, z (the inverse of :meth:`from_rpy`)."""
        return Rotation.from_matrix(self.rotation).as_euler("xyz")

    def __matmul__(self, other: Pose) -> Pose:
        """Composition: (parent<-a) @ (a<-b) = parent<-b."""
        return Pose(self.rotation @ other.position + self.position, self.rotation @ other.rotation)

    def inverse(self) -> Pose:
        """The inverse transform, child <- parent: (-R^T p, R^T)."""
        Rt = self.rotation.T
        return Pose(-Rt @ self.position, Rt)

    def apply(self, point: Vec) -> Vec:
        """A point of the child frame in the parent frame: R point + p."""
        return self.rotation @ point + self.position


# --- paper §2.1: wrenches and the contact point ------------------------------------------------------------


def wrench_transform(R_ab: Vec, p_ab: Vec) -> Vec:
    """The 6x6 wrench transform [[R, 0], [[p]x R, R]] from frame b to frame a.

    A wrench [f; tau] about the origin of b, in b axes, becomes the same wrench about the origin of a, in a
    axes: f_a = R f_b, tau_a = R tau_b + p x (R f_b), with R = R_ab (b's axes in a) and p = p_ab (b's origin
    in a). The matrix of paper §2.1 (sensor -> task frame) and of eq. (14) (arm base -> vehicle).
    """
    R = np.asarray(R_ab, dtype=float)
    p = np.asarray(p_ab, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R_ab must be a finite 3x3 matrix, got shape {R.shape}")
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"p_ab must be a finite 3-vector, got {p_ab}")
    X = np.zeros((6, 6))
    X[:3, :3] = R
    X[3:, 3:] = R
    X[3:, :3] = skew(p) @ R
    return X


def wrench_to_task_frame(f_e: Vec, R_te: Vec, p_ts: Vec) -> Vec:
    """Paper §2.1: f_m = [[tRe, 0], [[p_ts]x tRe, tRe]] f_e, the arm's wrench moved to the task frame.

    f_e: the wrench the arm applies on the environment, measured at the sensor origin s, in end-effector axes
    (f_e = `wrench_on_environment(compensate_ft(...))`), shape (6,); or wrenches as the columns of a (6, n)
    matrix (the arm controller maps its linear map of the sensor reading once, f_e = -I). R_te: end-effector
    axes in the task frame; p_ts: the sensor origin in the task frame. Returns f_m about the task-frame
    origin, in task axes (the same shape as f_e).
    """
    f = np.asarray(f_e, dtype=float)
    if f.ndim not in (1, 2) or f.shape[0] != 6:
        raise ValueError(f"f_e must have shape (6,) or (6, n), got {f.shape}")
    return wrench_transform(R_te, p_ts) @ f


def compensate_ft(
    raw: Vec, bias: Vec, tool_mass: float, tool_com: Vec, R_sensor_in_world: Vec, g: float = 9.81
) -> Vec:
    """The refined F/T reading of paper §2.1: sensor bias and the tool's own weight removed.

    raw, bias: [f; tau] in the sensor frame (the bias is the reading with no load and no tool weight, e.g.
    from a calibration; not the Net F/T's software bias taken with the tool on). tool_mass, tool_com: the
    mass on the tool side of the sensor and its centre of mass in the sensor frame; R_sensor_in_world: the
    sensor's axes in the gravity-aligned world frame (z up), g the gravity magnitude. The sensor reads the
    load on its tool side, so the tool's weight appears as f_w = m R^T [0, 0, -g] at tool_com; the result is
    the wrench the environment applies on the end effector (f_s of the paper), in the sensor frame.
    """
    raw = np.asarray(raw, dtype=float)
    bias = np.asarray(bias, dtype=float)
    com = np.asarray(tool_com, dtype=float)
    R = np.asarray(R_sensor_in_world, dtype=float)
    if raw.shape != (6,):
        raise ValueError(f"raw must have shape (6,), got {raw.shape}")
    if bias.shape != (6,) or not np.all(np.isfinite(bias)):
        raise ValueError(f"bias must be a finite 6-vector, got {bias}")
    if not (np.isfinite(tool_mass) and tool_mass >= 0.0):
        raise ValueError(f"tool_mass must be finite and >= 0, got {tool_mass}")
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        raise ValueError(f"tool_com must be a finite 3-vector, got {tool_com}")
    if R.shape != (3, 3):
        raise ValueError(f"R_sensor_in_world must be 3x3, got shape {R.shape}")
    if not (np.isfinite(g) and g >= 0.0):
        raise ValueError(f"g must be finite and >= 0, got {g}")
    return raw - bias - tool_weight_wrench(tool_mass, com, R, g)


def tool_weight_wrench(tool_mass: float, tool_com: Vec, R_sensor_in_world: Vec, g: float = 9.81) -> Vec:
    """What the F/T sensor reads of the tool's own weight in free space (what `compensate_ft` removes):
    f_w = m R^T [0, 0, -g] at tool_com, [f; tau] in the sensor frame (arguments as compensate_ft's)."""
    f_weight = tool_mass * (np.asarray(R_sensor_in_world, dtype=float).T @ np.array([0.0, 0.0, -g]))
    com = np.asarray(tool_com, dtype=float)
    return np.concatenate([f_weight, skew(com) @ f_weight])  # skew: np.cross costs ~10x more


def wrench_on_environment(f_s: Vec) -> Vec:
    """Paper §2.1 (after Jamisola et al. 2005): f_e = -f_s, the wrench the arm applies on the environment is
    the negative of the refined reading (the environment's wrench on the end effector)."""
    return -np.asarray(f_s, dtype=float)
