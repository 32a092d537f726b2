"""Objects of the simulated world: the valve and the pendulum, the grasp coupling, contact detection.

Both objects are one-degree-of-freedom bodies on a hinge (the valve's wheel on its pipe, the pendulum's rod
on its pivot). The world applies a wrench at the object's grasp point; the object integrates

    J theta'' = a . (tau + r x f) + tau_gravity(theta) - b theta' - tau_c sign(theta')

(a the hinge axis, r from the hinge to the grasp point, wrench [f; tau] in world axes) with a semi-implicit
(symplectic) Euler step: the rate first, viscous friction implicit, Coulomb friction as a velocity-level
impulse bounded by tau_c dt (so the body sticks exactly when the applied torque cannot break it free and never
reverses because of friction), then the angle with the new rate. The wrench the pipe or pivot reacts (the
five constrained directions) does not move the object. tau_gravity = a . (r x m g) for a point mass m at the
grasp point (the pendulum's bob; none for the valve). The grasp frame is the hinge frame turned by theta
about a (Rodrigues), at the turned grasp point.

The arithmetic has one implementation, in the compiled core: the grasp frame and its twist are computed by
rig/native/world_core.c `grasp_frame` / `grasp_twist`, the axial torque by `axial_torque`, the step by
`hinge_step`, the grasp's spring-damper (`GraspCoupling`) by `grasp_wrench` — the functions the world's
1 kHz sub-step runs — called here through their exported wrappers on a flat description of the hinge or the
grasp (`rig.native.HingeCore`, `rig.native.GraspCore`; docs/native.md). This module describes the model,
checks its inputs and keeps the Pose-based interfaces.

Valve (paper §2.4, §3.1: a rigid wheel of 0.1 m diameter, turned 0 -> pi/2). The paper gives no inertia or
friction; ours are stated assumptions (docs/sensing.md): a 0.2 kg hand wheel with its stem,
J = 5e-4 kg m^2; Coulomb 0.05 N m and viscous 0.02 N m s/rad, so turning it at the task's pace (pi/2 in
5 s) takes ~0.06 N m, within the paper's |torque| < 0.2 N m (§3.2). Pendulum (§3.2 Exp. 2): 8 kg point
mass on a massless rod of l = 0.26 m, with a small pivot damping (0.05 N m s/rad, assumed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from hil.frames import Pose
from rig import native, vec3

#: The paper's contact threshold f_th (§3.2, Exp. 2): contact is established when |f| exceeds it.
CONTACT_THRESHOLD_N = 2.0
#: Standard gravity, m/s^2 (world z up).
GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class HingeState:
    """Angle (rad) and rate (rad/s) of a hinged object, and whether Coulomb friction held it this step."""

    angle: float
    rate: float
    stuck: bool = False


@runtime_checkable
class WorldObject(Protocol):
    """An object the gripper can grasp: its grasp point's pose and twist, and a step under a wrench there."""

    def grasp_pose(self) -> Pose:
        """world -> grasp frame (on the object, moves with it)."""
        ...

    def grasp_twist(self) -> np.ndarray:
        """The grasp frame's twist [v; w] in world axes, v at the grasp point."""
        ...

    def step(self, dt: float, wrench: np.ndarray) -> HingeState:
        """Advance by ``dt`` under ``wrench`` [f; tau] on the object (world axes, at the grasp point)."""
        ...


def _check_positive(name: str, value: float, allow_zero: bool = False) -> None:
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(
            f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, got {value!r}"
        )


class _HingedBody:
    """The shared 1-DoF body (the module docstring's model); subclasses say where the hinge, its axis and the
    grasp point are and what the point mass weighs. Its grasp frame, twist and step are computed by
    rig/native/world_core.c (`grasp_frame`, `grasp_twist`, `hinge_step`) from its hinge description."""

    inertia: float
    coulomb: float
    viscous: float
    limits: tuple[float, float] | None
    params: object

    #: The hinge axis in the hinge frame (unit).
    hinge_axis_local = np.array([0.0, 0.0, 1.0])

    def __init__(self, angle: float, rate: float) -> None:
        if not (np.isfinite(angle) and np.isfinite(rate)):
            raise ValueError(f"angle and rate must be finite, got {angle!r}, {rate!r}")
        self.state = HingeState(float(angle), float(rate))
        self._core: native.HingeCore | None = None
        self._core_key: tuple[object, object] | None = None  # (hinge pose, params) the core was made for
        self._motion: list[float] = []
        self._motion_key: tuple[float, float, object] | None = None  # (angle, rate, core) of the motion
        self._grasp_pose: tuple[object, Pose] | None = None

    # geometry, per object
    def hinge_pose(self) -> Pose:
        """world -> hinge frame; the hinge axis is `hinge_axis_local` in that frame."""
        raise NotImplementedError

    def grasp_point_local(self) -> np.ndarray:
        """The grasp point in the hinge frame at angle 0 (the grasp frame there is the hinge frame's axes)."""
        raise NotImplementedError

    def point_weight(self) -> np.ndarray:
        """m g of a point mass at the grasp point (world axes, N); zero unless the object has one."""
        return np.zeros(3)

    def hinge_description(self) -> np.ndarray:
        """The hinge for the core (rig.native.HINGE_DESCRIPTION floats: the hinge pose, its local axis, the
        grasp point at angle 0, the point mass's weight, inertia, Coulomb and viscous friction, end stops)."""
        return np.frombuffer(self._hinge_core().description, dtype=np.float64).copy()

    def _hinge_core(self) -> native.HingeCore:
        """The core's hinge for the current hinge pose and parameters (made again when either is replaced)."""
        hinge = self.hinge_pose()
        key = self._core_key
        if self._core is None or key is None or key[0] is not hinge or key[1] is not self.params:
            if abs(float(np.linalg.norm(self.hinge_axis_local)) - 1.0) > 1e-12:  # Rodrigues needs a unit axis
                raise ValueError(f"hinge_axis_local must be a unit vector, got {self.hinge_axis_local!r}")
            limits = self.limits
            description = np.concatenate(
                [
                    hinge.position, hinge.rotation.ravel(), self.hinge_axis_local, self.grasp_point_local(),
                    self.point_weight(),
                    [self.inertia, self.coulomb, self.viscous, limits is not None, *(limits or (0.0, 0.0))],
                ]
            )  # fmt: skip
            self._core, self._core_key = native.HingeCore(description), (hinge, self.params)
        return self._core

    def _grasp_motion(self) -> list[float]:
        """The grasp frame's motion now (rig.native.HingeCore.motion's layout), cached while the angle, the
        rate and the hinge are unchanged (a stuck valve's grasp pose is made once)."""
        state, core = self.state, self._hinge_core()
        key = self._motion_key
        if key is None or key[0] != state.angle or key[1] != state.rate or key[2] is not core:
            self._motion = core.motion(state.angle, state.rate)
            self._motion_key = (state.angle, state.rate, core)
        return self._motion

    def grasp_frame(self) -> tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3]:
        """(grasp position, rotation (row-major), lever r from the hinge origin, hinge axis), world axes, as
        floats (world_core.c `grasp_frame`)."""
        m = self._grasp_motion()
        return tuple(m[0:3]), tuple(m[3:12]), tuple(m[18:21]), tuple(m[21:24])  # type: ignore[return-value]

    # the Protocol
    def grasp_pose(self) -> Pose:
        """world -> grasp frame."""
        m = self._grasp_motion()
        made = self._grasp_pose
        if made is None or made[0] is not m:
            made = (m, vec3.pose(m[0:3], m[3:12]))
            self._grasp_pose = made
        return made[1]

    def axis(self) -> np.ndarray:
        """The hinge axis in world axes."""
        return np.array(self._grasp_motion()[21:24])

    def grasp_twist(self) -> np.ndarray:
        """[v; w] of the grasp frame in world axes (v = w x r)."""
        return np.array(self._grasp_motion()[12:18])

    def axial_torque(self, wrench: np.ndarray) -> float:
        """The applied wrench's torque about the hinge axis: a . (tau + r x f) (world_core.c
        `axial_torque`)."""
        w = np.asarray(wrench, dtype=float).reshape(-1)
        if w.shape != (6,):
            raise ValueError(f"wrench must be 6 numbers [f; tau], got {wrench!r}")
        return self._hinge_core().axial_torque(self.state.angle, w.tolist())

    def step(self, dt: float, wrench: np.ndarray) -> HingeState:
        """One semi-implicit Euler step (module docstring) under ``wrench`` at the grasp point."""
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a positive finite time step, got {dt!r}")
        w = np.asarray(wrench, dtype=float).reshape(-1).tolist()
        if len(w) != 6 or not all(map(math.isfinite, w)):  # on floats: numpy's isfinite costs ~7 us here
            raise ValueError(f"wrench must be 6 finite numbers [f; tau], got {wrench!r}")
        return self.step_floats(float(dt), w)

    def step_floats(self, dt: float, wrench: list[float] | tuple[float, ...]) -> HingeState:
        """`step` for an already checked dt > 0 and 6 finite floats, computed by world_core.c `hinge_step`."""
        core, state = self._hinge_core(), self.state
        out = core.step(state.angle, state.rate, dt, wrench)
        self.state = state = HingeState(out[0], out[1], out[2] != 0.0)
        key = self._motion_key
        if key is None or key[0] != out[0] or key[1] != out[1] or key[2] is not core:
            self._motion, self._motion_key = out[3:], (out[0], out[1], core)  # the grasp frame after the step
        return state


@dataclass(frozen=True)
class ValveParams:
    """The valve wheel. grasp_radius: grasp point's distance from the axis (0: the gripper closes across the
    wheel's diameter, tcp on the axis — the 2F-140 opens 0.14 m > 0.1 m). limits: end stops (rad) or None."""

    diameter: float = 0.10
    inertia: float = 5.0e-4
    coulomb: float = 0.05
    viscous: float = 0.02
    grasp_radius: float = 0.0
    limits: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _check_positive("diameter", self.diameter)
        _check_positive("inertia", self.inertia)
        _check_positive("coulomb", self.coulomb, allow_zero=True)
        _check_positive("viscous", self.viscous, allow_zero=True)
        if not (np.isfinite(self.grasp_radius) and 0 <= self.grasp_radius <= self.diameter / 2):
            raise ValueError(f"grasp_radius must be in [0, diameter/2], got {self.grasp_radius!r}")
        if self.limits is not None and not (
            np.all(np.isfinite(self.limits)) and self.limits[0] < self.limits[1]
        ):
            raise ValueError(f"limits must be (low, high) with low < high, got {self.limits!r}")


class Valve(_HingedBody):
    """A wheel valve. ``pose``: world -> valve frame, origin at the wheel centre, z along the pipe axis (the
    wheel turns about +z); the grasp frame is the valve frame turned by the angle (then out by grasp_radius
    along its x)."""

    def __init__(
        self, pose: Pose, params: ValveParams | None = None, angle: float = 0.0, rate: float = 0.0
    ) -> None:
        self.params = params if params is not None else ValveParams()
        self.pose = pose
        self.inertia = self.params.inertia
        self.coulomb = self.params.coulomb
        self.viscous = self.params.viscous
        self.limits = self.params.limits
        super().__init__(angle, rate)

    def hinge_pose(self) -> Pose:
        """world -> valve frame (fixed)."""
        return self.pose

    def grasp_point_local(self) -> np.ndarray:
        """grasp_radius along the valve frame's x (turned with the wheel by the angle about z)."""
        return np.array([self.params.grasp_radius, 0.0, 0.0])


@dataclass(frozen=True)
class PendulumParams:
    """Point mass on a massless rod (paper Exp. 2: 8 kg, 0.26 m), with viscous pivot damping."""

    mass: float = 8.0
    length: float = 0.26
    damping: float = 0.05
    gravity: np.ndarray = field(default_factory=lambda: GRAVITY.copy())

    def __post_init__(self) -> None:
        _check_positive("mass", self.mass)
        _check_positive("length", self.length)
        _check_positive("damping", self.damping, allow_zero=True)
        if np.shape(self.gravity) != (3,) or not np.all(np.isfinite(self.gravity)):
            raise ValueError(f"gravity must be 3 finite numbers (world axes), got {self.gravity!r}")


class Pendulum(_HingedBody):
    """A pendulum. ``pivot``: world -> pivot frame, the hinge axis along its y; at angle 0 the bob hangs at
    (0, 0, -l) of the pivot frame (straight down when the frame is upright). The grasp frame is at the bob,
    turning with the rod."""

    hinge_axis_local = np.array([0.0, 1.0, 0.0])

    def __init__(
        self, pivot: Pose, params: PendulumParams | None = None, angle: float = 0.0, rate: float = 0.0
    ) -> None:
        self.params = params if params is not None else PendulumParams()
        self.pivot = pivot
        p = self.params
        self.inertia = p.mass * p.length**2
        self.coulomb = 0.0
        self.viscous = p.damping
        self.limits = None
        super().__init__(angle, rate)

    def hinge_pose(self) -> Pose:
        """world -> pivot frame (fixed)."""
        return self.pivot

    def grasp_point_local(self) -> np.ndarray:
        """The bob at -l along the pivot frame's z (turned with the rod by the angle about y)."""
        return np.array([0.0, 0.0, -self.params.length])

    def point_weight(self) -> np.ndarray:
        """The bob's weight m g: its torque a . (r x m g) is -m g l sin(angle) for an upright pivot frame."""
        return self.params.mass * self.params.gravity


@dataclass(frozen=True)
class CouplingWrench:
    """The grasp's wrench: on the object at its attachment point, and on the arm at the tcp (world axes).

    ``on_tcp`` is the environment's wrench on the arm (ArmModel's ``wrench_tcp`` once in arm_base axes); the
    F/T sensor measures it (expressed in the sensor frame, plus the tool's own weight).
    """

    on_object: np.ndarray
    on_tcp: np.ndarray


@dataclass(frozen=True)
class GraspCoupling:
    """The grasp as a spring-damper between the gripper tcp and the object's grasp frame.

    f = k_lin (p_tcp - p_a) + d_lin (v_tcp - v_a),  tau = k_rot rotvec(R_tcp R_a^T) + d_rot (w_tcp - w_a),
    where frame a = grasp @ rest (the tcp's pose in the grasp frame at the moment of grasping).

    The defaults model the **compliance of the gripper** (the Robotiq 2F-140's adaptive, under-actuated
    finger linkage and its silicone pads on the PVC rim), which the paper relies on: under the T3 disturbance
    it reports max |E| = 5 mm at the contact "which can be compensated with the compliance mechanism of the
    gripper" while the measured force stays below 2 N (§3.2, Fig. 12). A grasp that passes 5 mm of position
    error with < 2 N is at most 2 N / 5 mm = 400 N/m stiff: k_lin = 400 N/m (Robotiq publishes no finger
    stiffness; this is the paper's own bound). A stiff 1e4 N/m grasp would turn the same 5 mm into 50 N.
    d_lin = 20 N s/m damps the coupled mode of the valve rim (effective mass I / r^2 = 5e-4 / 0.05^2 =
    0.2 kg: 45 rad/s, damping ratio 1.1) and of the 8 kg pendulum bob (7 rad/s, damping ratio 0.18). The
    rotational compliance k_rot = 2 N m/rad (0.1 rad of wrist misalignment -> 0.2 N m, the paper's torque
    bound), d_rot = 0.02 N m s/rad. Stability of the explicit step: omega dt < 2 and d_lin dt / m < 2 hold at
    1 ms for any body above 0.01 kg on the other side.
    """

    k_lin: float = 400.0
    d_lin: float = 20.0
    k_rot: float = 2.0
    d_rot: float = 0.02
    rest: Pose = field(default_factory=Pose)
    _core: native.GraspCore = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("k_lin", "d_lin", "k_rot", "d_rot"):
            _check_positive(name, getattr(self, name), allow_zero=True)
        object.__setattr__(self, "_core", native.GraspCore(self.description()))

    def description(self) -> np.ndarray:
        """The coupling for the core (rig.native.GRASP_DESCRIPTION floats: k_lin, d_lin, k_rot, d_rot, the
        rest pose's position and row-major rotation)."""
        rest = self.rest
        return np.concatenate(
            [[self.k_lin, self.d_lin, self.k_rot, self.d_rot], rest.position, rest.rotation.ravel()]
        )

    @staticmethod
    def attach(tcp: Pose, grasp: Pose, **gains: float) -> GraspCoupling:
        """The coupling at rest for the current tcp and grasp poses (the moment the gripper closes)."""
        return GraspCoupling(rest=grasp.inverse() @ tcp, **gains)

    def wrench(
        self, tcp: Pose, tcp_twist: np.ndarray, grasp: Pose, grasp_twist: np.ndarray
    ) -> CouplingWrench:
        """The coupling wrench for the tcp and grasp frames' poses and twists ([v; w], world axes), computed
        by rig/native/world_core.c `grasp_wrench` (the law above)."""
        tw = np.asarray(tcp_twist, dtype=float).reshape(-1)
        gw = np.asarray(grasp_twist, dtype=float).reshape(-1)
        if tw.shape != (6,) or gw.shape != (6,):
            raise ValueError(f"twists must be 6 numbers [v; w], got {tcp_twist!r} and {grasp_twist!r}")
        out = self._core.wrench(
            [*tcp.position.tolist(), *tcp.rotation.ravel().tolist(), *tw.tolist()],
            [*grasp.position.tolist(), *grasp.rotation.ravel().tolist(), *gw.tolist()],
        )
        return CouplingWrench(on_object=np.array(out[0:3] + out[9:12]), on_tcp=-np.array(out[0:6]))


@dataclass
class ContactDetector:
    """Contact established when the measured force magnitude exceeds f_th (paper: 2 N) for ``samples``
    consecutive samples (1: the paper's plain threshold; more rejects single noisy F/T samples)."""

    threshold: float = CONTACT_THRESHOLD_N
    samples: int = 1
    _count: int = 0

    def __post_init__(self) -> None:
        _check_positive("threshold", self.threshold)
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples!r}")

    def update(self, wrench: np.ndarray) -> bool:
        """Feed one F/T sample ([f; tau] or just f); True while contact is established."""
        f = np.asarray(wrench, dtype=float).reshape(-1)[:3]
        if not np.all(np.isfinite(f)):
            raise ValueError(f"wrench must be finite, got {wrench!r}")
        self._count = self._count + 1 if np.linalg.norm(f) > self.threshold else 0
        return self._count >= self.samples

    def reset(self) -> None:
        """Forget the history."""
        self._count = 0
