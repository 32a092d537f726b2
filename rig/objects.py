"""Objects of the simulated world: the valve and the pendulum, the grasp coupling, contact detection.

Both objects are one-degree-of-freedom bodies on a hinge (the valve's wheel on its pipe, the pendulum's rod
on its pivot). The world applies a wrench at the object's grasp point; the object integrates

    J theta'' = a . (tau + r x f) + tau_gravity(theta) - b theta' - tau_c sign(theta')

(a the hinge axis, r from the hinge to the grasp point, wrench [f; tau] in world axes) with a semi-implicit
(symplectic) Euler step: the rate first, viscous friction implicit, Coulomb friction as a velocity-level
impulse bounded by tau_c dt (so the body sticks exactly when the applied torque cannot break it free and never
reverses because of friction), then the angle with the new rate. The wrench the pipe or pivot reacts (the
five constrained directions) does not move the object.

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
from rig import vec3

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
    """The shared 1-DoF integrator; subclasses say where the hinge and the grasp point are."""

    inertia: float
    coulomb: float
    viscous: float
    limits: tuple[float, float] | None

    def __init__(self, angle: float, rate: float) -> None:
        if not (np.isfinite(angle) and np.isfinite(rate)):
            raise ValueError(f"angle and rate must be finite, got {angle!r}, {rate!r}")
        self.state = HingeState(float(angle), float(rate))
        self._hinge_cache: tuple[Pose, vec3.V3, vec3.M3, vec3.V3] | None = None
        self._grasp_cache: tuple[float, Pose, vec3.V3, vec3.M3, vec3.V3] | None = None
        self._grasp_pose: tuple[object, Pose] | None = None

    # geometry, per object
    def hinge_pose(self) -> Pose:  # world -> hinge frame; the hinge axis is hinge_axis in that frame
        raise NotImplementedError

    hinge_axis_local = np.array([0.0, 0.0, 1.0])

    def grasp_local(self, angle: float) -> tuple[vec3.V3, vec3.M3]:
        """hinge frame -> grasp frame at this angle: (position, row-major rotation) as floats."""
        raise NotImplementedError

    def gravity_torque(self, angle: float) -> float:
        """Torque of gravity about the hinge axis (N m); zero unless the object's mass is off the axis."""
        return 0.0

    def _hinge(self) -> tuple[Pose, vec3.V3, vec3.M3, vec3.V3]:
        """(hinge pose, its position, rotation and axis in world axes as floats), cached per hinge pose."""
        hinge = self.hinge_pose()
        cached = self._hinge_cache
        if cached is None or cached[0] is not hinge:
            R = vec3.mat(hinge.rotation)
            cached = (hinge, vec3.vec(hinge.position), R, vec3.mv(R, self.hinge_axis_local.tolist()))
            self._hinge_cache = cached
        return cached

    def grasp_frame(self) -> tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3]:
        """(grasp position, rotation (row-major), lever r from the hinge origin, hinge axis), world axes, as
        floats; cached while angle and hinge are unchanged (the world's 1 kHz path)."""
        hinge, p_h, R_h, axis = self._hinge()
        angle = self.state.angle
        cached = self._grasp_cache
        if cached is None or cached[0] != angle or cached[1] is not hinge:
            p_l, R_l = self.grasp_local(angle)
            r = vec3.mv(R_h, p_l)
            cached = (angle, hinge, vec3.add(p_h, r), vec3.mm(R_h, R_l), r)
            self._grasp_cache = cached
        return cached[2], cached[3], cached[4], axis

    # the Protocol
    def grasp_pose(self) -> Pose:
        """world -> grasp frame."""
        p, R, _, _ = self.grasp_frame()
        made = self._grasp_pose
        if made is None or made[0] is not self._grasp_cache:
            made = (self._grasp_cache, vec3.pose(p, R))
            self._grasp_pose = made
        return made[1]

    def axis(self) -> np.ndarray:
        """The hinge axis in world axes."""
        return np.array(self._hinge()[3])

    def grasp_twist_floats(self) -> tuple[vec3.V3, vec3.V3]:
        """(v, w) of the grasp frame in world axes as floats (v = w x r)."""
        _, _, r, axis = self.grasp_frame()
        w = vec3.scale(self.state.rate, axis)
        return vec3.cross(w, r), w

    def grasp_twist(self) -> np.ndarray:
        """[v; w] of the grasp frame in world axes (v = w x r)."""
        v, w = self.grasp_twist_floats()
        return np.array(v + w)

    def axial_torque(self, wrench: np.ndarray) -> float:
        """The applied wrench's torque about the hinge axis: a . (tau + r x f)."""
        w = np.asarray(wrench, dtype=float).tolist()
        return self._axial_torque(w)

    def _axial_torque(self, w: list[float] | tuple[float, ...]) -> float:
        _, _, r, axis = self.grasp_frame()
        rf = vec3.cross(r, w[:3])
        return axis[0] * (w[3] + rf[0]) + axis[1] * (w[4] + rf[1]) + axis[2] * (w[5] + rf[2])

    def step(self, dt: float, wrench: np.ndarray) -> HingeState:
        """One semi-implicit Euler step (module docstring) under ``wrench`` at the grasp point."""
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a positive finite time step, got {dt!r}")
        w = np.asarray(wrench, dtype=float).reshape(-1)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be 6 finite numbers [f; tau], got {wrench!r}")
        return self.step_floats(float(dt), w.tolist())

    def step_floats(self, dt: float, wrench: list[float] | tuple[float, ...]) -> HingeState:
        """`step` for an already checked dt > 0 and 6 finite floats (the world's 1 kHz path)."""
        theta, omega = self.state.angle, self.state.rate
        J = self.inertia
        torque = self._axial_torque(wrench) + self.gravity_torque(theta)
        implicit = 1.0 + dt * self.viscous / J
        omega_free = (omega + dt * torque / J) / implicit
        friction_limit = dt * self.coulomb / J / implicit  # the largest rate change friction can cause
        stuck = abs(omega_free) <= friction_limit
        omega_new = 0.0 if stuck else omega_free - math.copysign(friction_limit, omega_free)
        theta_new = theta + dt * omega_new
        if self.limits is not None:  # inelastic end stops
            lo, hi = self.limits
            if theta_new < lo or theta_new > hi:
                theta_new = min(max(theta_new, lo), hi)
                omega_new = 0.0
        self.state = HingeState(theta_new, omega_new, stuck)
        return self.state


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

    def grasp_local(self, angle: float) -> tuple[vec3.V3, vec3.M3]:
        """The valve frame turned by ``angle`` about z, then out by grasp_radius along its x."""
        c, s = math.cos(angle), math.sin(angle)
        radius = self.params.grasp_radius
        return (radius * c, radius * s, 0.0), (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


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

    def grasp_local(self, angle: float) -> tuple[vec3.V3, vec3.M3]:
        """The pivot frame turned by ``angle`` about y, the bob at -l along the turned z."""
        c, s = math.cos(angle), math.sin(angle)
        length = self.params.length
        return (-length * s, 0.0, -length * c), (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)

    def gravity_torque(self, angle: float) -> float:
        """a . (r x m g): -m g l sin(angle) for an upright pivot frame (r: pivot -> bob, the grasp point)."""
        _, _, R_h, axis = self._hinge()
        if angle == self.state.angle:
            r = self.grasp_frame()[2]
        else:
            r = vec3.mv(R_h, self.grasp_local(angle)[0])
        weight = vec3.scale(self.params.mass, self.params.gravity.tolist())
        return vec3.dot(axis, vec3.cross(r, weight))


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
    _rest_floats: tuple[vec3.V3, vec3.M3] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("k_lin", "d_lin", "k_rot", "d_rot"):
            _check_positive(name, getattr(self, name), allow_zero=True)
        object.__setattr__(self, "_rest_floats", (vec3.vec(self.rest.position), vec3.mat(self.rest.rotation)))

    @staticmethod
    def attach(tcp: Pose, grasp: Pose, **gains: float) -> GraspCoupling:
        """The coupling at rest for the current tcp and grasp poses (the moment the gripper closes)."""
        return GraspCoupling(rest=grasp.inverse() @ tcp, **gains)

    def wrench(
        self, tcp: Pose, tcp_twist: np.ndarray, grasp: Pose, grasp_twist: np.ndarray
    ) -> CouplingWrench:
        """The coupling wrench for the tcp and grasp frames' poses and twists ([v; w], world axes)."""
        tw, gw = np.asarray(tcp_twist, dtype=float).tolist(), np.asarray(grasp_twist, dtype=float).tolist()
        f, tau, lever = self.wrench_floats(
            vec3.vec(tcp.position), vec3.mat(tcp.rotation), tw[:3], tw[3:],
            vec3.vec(grasp.position), vec3.mat(grasp.rotation), gw[:3], gw[3:],
        )  # fmt: skip
        on_object = np.array(f + vec3.add(tau, vec3.cross(lever, f)))
        return CouplingWrench(on_object=on_object, on_tcp=-np.array(f + tau))

    def wrench_floats(
        self,
        p_tcp: vec3.V3,
        R_tcp: vec3.M3,
        v_tcp: vec3.V3,
        w_tcp: vec3.V3,
        p_grasp: vec3.V3,
        R_grasp: vec3.M3,
        v_grasp: vec3.V3,
        w_grasp: vec3.V3,
    ) -> tuple[vec3.V3, vec3.V3, vec3.V3]:
        """The spring-damper law on floats: (f, tau) the grasp's wrench on the tcp's side *reversed* (the
        wrench on the object at the attachment point a), and the lever grasp point -> a (world axes).
        The wrench on the object at its grasp point is [f; tau + lever x f]; on the tcp, -[f; tau]."""
        p_rest, R_rest = self._rest_floats
        lever = vec3.mv(R_grasp, p_rest)  # a = grasp @ rest
        p_a = vec3.add(p_grasp, lever)
        R_a = vec3.mm(R_grasp, R_rest)
        v_a = vec3.add(v_grasp, vec3.cross(w_grasp, lever))  # the attachment point's velocity
        k, d = self.k_lin, self.d_lin
        f = (
            k * (p_tcp[0] - p_a[0]) + d * (v_tcp[0] - v_a[0]),
            k * (p_tcp[1] - p_a[1]) + d * (v_tcp[1] - v_a[1]),
            k * (p_tcp[2] - p_a[2]) + d * (v_tcp[2] - v_a[2]),
        )
        e = vec3.rotation_vector(vec3.mmt(R_tcp, R_a))
        k, d = self.k_rot, self.d_rot
        tau = (
            k * e[0] + d * (w_tcp[0] - w_grasp[0]),
            k * e[1] + d * (w_tcp[1] - w_grasp[1]),
            k * e[2] + d * (w_tcp[2] - w_grasp[2]),
        )
        return f, tau, lever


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
