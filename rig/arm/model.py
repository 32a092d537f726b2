"""The UR3 (CB3) kinematics and dynamics model, on Pinocchio, with the tool hanging at tool0.

`ArmModel` wraps one `pinocchio.Model` built from `ur3.urdf` (link frames = the DH frames of `rig.arm.dh`)
plus the tool of a `ToolSpec` (F/T sensor + adaptor + gripper) rigidly appended to the last joint, and one
reused `pinocchio.Data`, so that each call costs what Pinocchio costs plus a copy. Conventions
(docs/architecture.md): poses arm_base -> frame, 6-vectors [linear; angular], Jacobians in arm_base axes at
the frame origin (Pinocchio LOCAL_WORLD_ALIGNED), gravity along -z of arm_base unless `set_gravity` tilts it.

Methods take q, qd, qdd, tau as arrays of shape (6,) and check the shape only: finiteness is the caller's
concern (the controllers reject NaN before they reach the model): a check here would cost on every call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesvd

from hil.frames import Pose

Vec = NDArray[np.float64]

URDF_PATH = Path(__file__).with_name("ur3.urdf")
STANDARD_GRAVITY = 9.81
FRAMES = ("tool0", "ft_sensor", "tcp")


@dataclass(frozen=True)
class ToolSpec:
    """What hangs rigidly at tool0: F/T sensor + adaptor + gripper.

    mass (kg) and com (tool0 frame, m) of the whole tool; ft_sensor and tcp are the poses tool0 -> frame;
    inertia is the 3x3 rotational inertia about the com in tool0 axes (None: a point mass).
    """

    mass: float
    com: Vec
    ft_sensor: Pose = field(default_factory=Pose)
    tcp: Pose = field(default_factory=Pose)
    inertia: Vec | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass) and self.mass >= 0.0):
            raise ValueError(f"mass must be finite and >= 0, got {self.mass}")
        com = np.asarray(self.com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ValueError(f"com must be a finite 3-vector, got {self.com}")
        object.__setattr__(self, "com", com)
        if self.inertia is not None:
            inertia = np.asarray(self.inertia, dtype=float)
            if (
                inertia.shape != (3, 3)
                or not np.all(np.isfinite(inertia))
                or not np.allclose(inertia, inertia.T)
                or np.linalg.eigvalsh(inertia)[0] < 0.0
            ):
                raise ValueError("inertia must be a finite symmetric positive semi-definite 3x3 matrix")
            object.__setattr__(self, "inertia", inertia)
        for name in ("ft_sensor", "tcp"):
            pose = getattr(self, name)
            if not isinstance(pose, Pose) or not (
                np.all(np.isfinite(pose.position)) and np.allclose(pose.rotation.T @ pose.rotation, np.eye(3))
            ):
                raise ValueError(f"{name} must be a Pose with a finite position and a rotation matrix")


def _coaxial_cylinders(parts: list[tuple[float, float, float, float]]) -> tuple[float, Vec, Vec]:
    """Mass, com and inertia about the com (tool0 axes) of solid cylinders stacked on the tool0 z axis.

    parts: (mass, z of the bottom face, height, radius) each. Parallel-axis theorem for the transverse axes.
    """
    masses = np.array([p[0] for p in parts])
    z_com = np.array([p[1] + 0.5 * p[2] for p in parts])
    mass = float(masses.sum())
    z_total = float(masses @ z_com / mass)
    ixx = sum(
        m * (3 * r * r + h * h) / 12 + m * (zc - z_total) ** 2
        for (m, _, h, r), zc in zip(parts, z_com, strict=True)
    )
    izz = sum(0.5 * m * r * r for (m, _, _, r) in parts)
    return mass, np.array([0.0, 0.0, z_total]), np.diag([ixx, ixx, izz])


# The paper's tool (§3.1): tool0 -> mechanical adaptor -> ATI Gamma F/T sensor -> Robotiq 2F-140, coaxial.
ADAPTOR_MASS, ADAPTOR_HEIGHT = 0.060, 0.010  # our estimate: 10 mm aluminium plate, diameter 75 mm
GAMMA_MASS, GAMMA_HEIGHT, GAMMA_RADIUS = 0.255, 0.0333, 0.0377  # ATI Gamma (SI-130-10) data sheet
GRIPPER_MASS = 1.025  # Robotiq 2F-140 data sheet (with its coupling)
GRIPPER_BODY_HEIGHT = 0.146  # our estimate: com taken 0.073 m above the coupling face (housing mid-height)
GRIPPER_TCP_DEPTH = 0.232  # our estimate: fingertip centre below the coupling face, from the 2F-140 drawing


def _default_tool() -> ToolSpec:
    sensor_top = ADAPTOR_HEIGHT + GAMMA_HEIGHT  # the sensor's tool-side face, where the gripper couples
    mass, com, inertia = _coaxial_cylinders(
        [
            (ADAPTOR_MASS, 0.0, ADAPTOR_HEIGHT, GAMMA_RADIUS),
            (GAMMA_MASS, ADAPTOR_HEIGHT, GAMMA_HEIGHT, GAMMA_RADIUS),
            (GRIPPER_MASS, sensor_top, GRIPPER_BODY_HEIGHT, GAMMA_RADIUS),
        ]
    )
    return ToolSpec(
        mass=mass,
        com=com,
        # ATI's sensing frame: origin on the tool-side face, z along tool0 z (our mounting: axes aligned).
        ft_sensor=Pose(np.array([0.0, 0.0, sensor_top])),
        tcp=Pose(np.array([0.0, 0.0, sensor_top + GRIPPER_TCP_DEPTH])),
        inertia=inertia,
    )


DEFAULT_TOOL: ToolSpec = _default_tool()
"""ATI Gamma + adaptor + Robotiq 2F-140: 1.34 kg, com 0.094 m, F/T face 0.0433 m, tcp 0.2753 m on tool0 z."""


def smallest_singular_value(J: Vec) -> float:
    """sigma_min of a matrix (LAPACK dgesvd without vectors: about half the cost of numpy.linalg.svd)."""
    s, info = dgesvd(J, compute_uv=0)[1::2]
    if info != 0:
        raise np.linalg.LinAlgError(f"dgesvd did not converge (info {info})")
    return float(s[-1])


def _se3(pose: Pose) -> pin.SE3:
    return pin.SE3(np.array(pose.rotation, dtype=float), np.array(pose.position, dtype=float))


class _DataRefs(NamedTuple):
    """References into one pinocchio.Data (ArmModel._data_refs) and the scratch objects used with them."""

    data: pin.Data
    joint1_placement: pin.SE3  # data.liMi[1]: arm_base -> joint 1
    joint1_force: pin.Force  # data.f[1]: the wrench the base transmits into the arm (RNEA)
    last_joint_placement: pin.SE3  # data.oMi[last joint]
    tcp_in_joint: pin.SE3  # SE3(R^T, p_jt) of _external_forces
    tcp_force: pin.Force


class ArmModel:
    """Kinematics and dynamics of the UR3 with its tool: Pinocchio model + one reused Data."""

    def __init__(self, urdf_path: Path | str = URDF_PATH, tool: ToolSpec | None = None) -> None:
        self.pin_model: pin.Model = pin.buildModelFromUrdf(str(urdf_path))
        self.tool = tool
        model = self.pin_model
        tool0_id = model.getFrameId("tool0")
        tool0 = model.frames[tool0_id]
        self._last_joint = tool0.parentJoint
        joint_M_tool0 = tool0.placement
        if tool is not None:
            inertia = np.zeros((3, 3)) if tool.inertia is None else tool.inertia
            model.appendBodyToJoint(
                self._last_joint, pin.Inertia(tool.mass, tool.com, inertia), joint_M_tool0
            )
            ft_sensor, tcp = tool.ft_sensor, tool.tcp
        else:
            ft_sensor, tcp = Pose(), Pose()
        for name, pose in (("ft_sensor", ft_sensor), ("tcp", tcp)):
            model.addFrame(
                pin.Frame(
                    name, self._last_joint, tool0_id, joint_M_tool0 * _se3(pose), pin.FrameType.OP_FRAME
                )
            )
        self._joint_p_tcp = (joint_M_tool0 * _se3(tcp)).translation.copy()
        self.data: pin.Data = model.createData()
        self._frame_ids = {name: model.getFrameId(name) for name in FRAMES}
        self._frame_ids["arm_base"] = model.getFrameId("arm_base")
        self.nq: int = model.nq
        self.q_min: Vec = model.lowerPositionLimit.copy()
        self.q_max: Vec = model.upperPositionLimit.copy()
        self.qd_max: Vec = model.velocityLimit.copy()
        self.tau_max: Vec = model.effortLimit.copy()
        self.joint_names: list[str] = list(model.names)[1:]
        self._fext = pin.StdVec_Force()
        self._zero_fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            self._fext.append(pin.Force.Zero())
            self._zero_fext.append(pin.Force.Zero())
        self._lower = np.tril_indices(self.nq, -1)

    @classmethod
    def ur3(cls, tool: ToolSpec | None = DEFAULT_TOOL) -> ArmModel:
        """The UR3 (CB3) of ur3.urdf with `tool` at tool0 (None: the bare flange, tcp = ft_sensor = tool0)."""
        return cls(URDF_PATH, tool)

    @property
    def total_mass(self) -> float:
        """Mass of the moving links and the tool (kg): what the base carries."""
        return float(sum(self.pin_model.inertias[i].mass for i in range(1, self.pin_model.njoints)))

    # --- helpers -------------------------------------------------------------------------------------------

    def _vec(self, x: Vec, name: str) -> Vec:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nq,):
            raise ValueError(f"{name} must have shape ({self.nq},), got {x.shape}")
        return x

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame index of "tool0", "ft_sensor", "tcp" (or "arm_base")."""
        try:
            return self._frame_ids[frame]
        except KeyError:
            raise ValueError(f"frame must be one of {(*FRAMES, 'arm_base')}, got {frame!r}") from None

    def _external_forces(self, wrench_tcp: Vec | None) -> pin.StdVec_Force:
        """The tcp wrench as Pinocchio's per-joint external forces (local joint frames); needs data.oMi."""
        if wrench_tcp is None:
            return self._zero_fext
        w = np.asarray(wrench_tcp, dtype=float)
        if w.shape != (6,):
            raise ValueError(f"wrench_tcp must have shape (6,), got {w.shape}")
        # [f; tau] at the tcp point in arm_base axes -> rotate into the last joint's axes (R^T), then move the
        # moment from the tcp to the joint origin: tau_j = R^T tau + p_jt x R^T f (p_jt: tcp in joint frame).
        # That is the wrench transform of SE3(R^T, p_jt) acting on the Force (one Pinocchio call).
        refs = self._data_refs()
        tcp_in_joint, force = refs.tcp_in_joint, refs.tcp_force
        tcp_in_joint.rotation = refs.last_joint_placement.rotation.T  # SE3(R^T, p_jt), written in place
        force.vector = w
        self._fext[self._last_joint] = tcp_in_joint.act(force)
        return self._fext

    def _q_and_external_forces(self, q: Vec, wrench_tcp: Vec | None) -> tuple[Vec, pin.StdVec_Force]:
        """q checked, and the tcp wrench as external forces (placing the joints first when there is one)."""
        q = self._vec(q, "q")
        if wrench_tcp is not None:
            pin.forwardKinematics(self.pin_model, self.data, q)
        return q, self._external_forces(wrench_tcp)

    # --- kinematics ----------------------------------------------------------------------------------------

    def placement(self, q: Vec, frame: str = "tcp") -> Pose:
        """Pose arm_base -> frame at configuration q."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.pin_model, self.data, self._vec(q, "q"))
        oMf = pin.updateFramePlacement(self.pin_model, self.data, fid)
        return Pose(oMf.translation.copy(), oMf.rotation.copy())

    def jacobian(self, q: Vec, frame: str = "tcp", reference: str = "arm_base") -> Vec:
        """6x6 frame Jacobian [v; w] at the frame origin, in arm_base axes (reference "arm_base", Pinocchio
        LOCAL_WORLD_ALIGNED) or in the frame's own axes (reference "frame", Pinocchio LOCAL; the task frame
        when frame is the tcp, whose orientation is the contact's, paper §2.1)."""
        if reference == "arm_base":
            rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        elif reference == "frame":
            rf = pin.ReferenceFrame.LOCAL
        else:
            raise ValueError(f"reference must be 'arm_base' or 'frame', got {reference!r}")
        return pin.computeFrameJacobian(
            self.pin_model, self.data, self._vec(q, "q"), self.frame_id(frame), rf
        )

    def sigma_min(self, q: Vec, frame: str = "tcp") -> float:
        """Smallest singular value of the 6x6 Jacobian (m and rad mixed, as in paper eq. (6))."""
        return smallest_singular_value(self.jacobian(q, frame))

    # --- dynamics ------------------------------------------------------------------------------------------

    def mass_matrix(self, q: Vec) -> Vec:
        """Joint-space inertia M(q), full and symmetric (Pinocchio's crba fills the upper triangle only)."""
        M = pin.crba(self.pin_model, self.data, self._vec(q, "q")).copy()
        M[self._lower] = M.T[self._lower]
        return M

    def gravity(self, q: Vec) -> Vec:
        """Generalised gravity g(q) = dV/dq (N m): the joint torques that hold the arm still."""
        return pin.computeGeneralizedGravity(self.pin_model, self.data, self._vec(q, "q")).copy()

    def set_gravity(self, g_base: Vec) -> None:
        """Gravity acceleration vector in arm_base axes (m/s^2), e.g. for a base tilted on the platform."""
        g = np.asarray(g_base, dtype=float)
        # the sum is NaN when any entry is NaN or +-inf (cheaper than np.isfinite(...).all(): the platform
        # moves g, so this runs at every vehicle step); the model's gravity is written in place (its angular
        # part stays zero)
        if g.shape != (3,) or not math.isfinite(sum(g.tolist())):
            raise ValueError(f"g_base must be a finite 3-vector, got {g_base}")
        self.pin_model.gravity.linear = g

    def rnea(self, q: Vec, qd: Vec, qdd: Vec, wrench_tcp: Vec | None = None) -> Vec:
        """Inverse dynamics tau = M qdd + C qd + g - J_tcp^T wrench_tcp.

        wrench_tcp: the wrench the environment applies on the arm at the tcp, [f; tau] in arm_base axes.
        """
        return self._rnea(q, qd, qdd, wrench_tcp).copy()

    def _rnea(self, q: Vec, qd: Vec, qdd: Vec, wrench_tcp: Vec | None) -> Vec:
        """:meth:`rnea` without the copy: Pinocchio's data.tau, valid until the next call on this data."""
        q, fext = self._q_and_external_forces(q, wrench_tcp)
        return pin.rnea(self.pin_model, self.data, q, self._vec(qd, "qd"), self._vec(qdd, "qdd"), fext)

    def aba(self, q: Vec, qd: Vec, tau: Vec, wrench_tcp: Vec | None = None) -> Vec:
        """Forward dynamics qdd = M^-1 (tau + J_tcp^T wrench_tcp - C qd - g) (wrench_tcp as in `rnea`)."""
        q, fext = self._q_and_external_forces(q, wrench_tcp)
        return pin.aba(self.pin_model, self.data, q, self._vec(qd, "qd"), self._vec(tau, "tau"), fext).copy()

    def base_wrench(self, q: Vec, qd: Vec, qdd: Vec, wrench_tcp: Vec | None = None) -> Vec:
        """f_b of paper eq. (14): the wrench the arm applies on its base (the vehicle), [f; tau] in arm_base
        axes about the arm_base origin.

        RNEA's backward pass leaves in data.f[1] the wrench that the base transmits through the first joint
        into the moving arm (gravity enters RNEA as a base acceleration -g, so it is included), in joint 1's
        frame. Newton's third law gives the arm's action on the base: f_b = -(liMi[1] . data.f[1]). A static
        arm therefore gives f_b = [m g; c x m g] + the tcp wrench moved to the origin (tested). The base
        link's own mass is not in f_b: it is rigidly part of the vehicle.
        """
        self._rnea(q, qd, qdd, wrench_tcp)
        # RNEA updates liMi but not oMi; joint 1 hangs from the base, so liMi[1] is arm_base -> joint 1.
        refs = self._data_refs()
        return -refs.joint1_placement.act(refs.joint1_force).vector

    def _data_refs(self) -> _DataRefs:
        """The entries of ``self.data`` that RNEA's callers read at every vehicle step, as Pinocchio's
        references into it (they follow every computation on that data), taken once per data object
        (indexing a std::vector of SE3 or Force from Python costs ~2 us), and the scratch SE3 and Force the
        tcp wrench is moved with (written in place: constructing them costs ~2.4 us each)."""
        data = self.data
        refs: _DataRefs | None = self.__dict__.get("_refs")
        if refs is None or refs.data is not data:
            refs = self._refs = _DataRefs(
                data,
                data.liMi[1],
                data.f[1],
                data.oMi[self._last_joint],
                pin.SE3(np.eye(3), self._joint_p_tcp),
                pin.Force.Zero(),
            )
        return refs
