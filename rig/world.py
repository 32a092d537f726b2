"""The simulated rig's physics (>= 1 kHz): the platform carrying the UR3, the held object, the sensor truths.

One `World.step(dt)` advances, in fixed sub-steps of at most ``max_step`` (1 ms), deterministically:

1. the platform (`PlatformMotion`: a fixed pose, a given pose trajectory, or a pose followed from the
   simulated Stewart platform's 33 Hz output), giving the arm base's pose, velocity and acceleration in the
   world; the base enters the arm's dynamics as the effective gravity g_eff = R_wb^T (g - a_b);
2. the grasp: the spring-damper wrench between the tcp and the object's grasp frame, from both frames' poses
   and velocities at the start of the sub-step (the tcp velocity includes the base's motion);
3. the arm (`rig.arm.sim.SimulatedArm`: servo, ABA with the contact wrench, semi-implicit Euler) and the
   object, each with the same wrench (opposite signs): one semi-implicit step of the coupled system.

The sub-steps run in the compiled core (`rig.native.WorldCore`, rig/native/world_core.c: one C call per
`advance_to`, docs/native.md) for a fixed or followed platform and a valve, a pendulum or no object. Any
other object (a `WorldObject` that is not one of rig.objects' hinged bodies) or platform motion (a
`PlatformTrajectory`) goes through the objects' interfaces (`GraspCoupling.wrench`, `obj.step`: for
rig.objects' bodies the same C functions, called one at a time) with the arm stepped alone.

`World.state()` evaluates the sensor truths only when asked: the wrench at the F/T sensor in its frame
(contact + the weight of what hangs beyond the sensor, `FtLoad`), the tag pose in the camera on the
platform, the arm's reaction on its base f_b (paper eq. (14), from RNEA), and contact (|f| > f_th = 2 N).

Mounting (docs/arm-sim.md): the platform frame's nominal pose is 1.196 m above the ground, level (paper §3.1);
arm_base sits at the platform frame's origin, upright, turned by pi about z so that the arm works towards +x
of the platform; the camera (rig.camera.frames.CameraRig) looks along +x at a tag fixed in the world.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hil.frames import Pose, rotation_vector
from rig import native, vec3
from rig.arm.interface import Vec
from rig.arm.model import GRIPPER_BODY_HEIGHT, GRIPPER_MASS, STANDARD_GRAVITY
from rig.arm.sim import SimulatedArm
from rig.camera.frames import CameraRig
from rig.objects import (
    CONTACT_THRESHOLD_N,
    GraspCoupling,
    HingeState,
    Valve,
    ValveParams,
    WorldObject,
    _HingedBody,
)

GRAVITY_WORLD = np.array([0.0, 0.0, -STANDARD_GRAVITY])
NOMINAL_PLATFORM_POSE = Pose(np.array([0.0, 0.0, 1.196]))  # paper §3.1: 1.196 m above, parallel to the ground
DEFAULT_ARM_MOUNT = Pose(np.zeros(3), np.diag([-1.0, -1.0, 1.0]))  # platform -> arm_base: yaw pi
_PLATFORM_FIELDS = ((0, 3), (3, 12), (12, 15), (15, 18), (18, 21), (21, 24))  # p, R, v, w, a, alpha
PLATFORM_HISTORY = 256  # sub-steps of platform poses kept for the cameras (0.256 s at 1 kHz)
LEAD_TOLERANCE_S = 0.01  # a capture this far ahead of the world gets the latest pose


# --- the platform -------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlatformSample:
    """The platform frame's motion: pose (world -> platform), twist [v; w] and acceleration [a; alpha] of its
    origin, world axes."""

    pose: Pose
    twist: Vec
    acceleration: Vec
    floats: tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3, vec3.V3, vec3.V3] | None = field(
        default=None, repr=False, compare=False
    )  # (p, R row-major, v, w, a, alpha) as floats, when the source has them (the world's fast path)

    def as_floats(self) -> tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3, vec3.V3, vec3.V3]:
        """(p, R row-major, v, w, a, alpha) as Python floats."""
        if self.floats is not None:
            return self.floats
        tw, acc = self.twist.tolist(), self.acceleration.tolist()
        return (
            vec3.vec(self.pose.position), vec3.mat(self.pose.rotation), tw[:3], tw[3:], acc[:3], acc[3:]
        )  # fmt: skip


class PlatformMotion(Protocol):
    """Where the platform is at time t (s). Called with non-decreasing t; stateful sources advance to t."""

    def sample(self, t: float) -> PlatformSample:
        """The platform's pose, twist and acceleration at time ``t``."""
        ...


class FixedPlatform:
    """The platform at rest at ``pose`` (default: the paper's nominal pose)."""

    def __init__(self, pose: Pose = NOMINAL_PLATFORM_POSE) -> None:
        self._sample = PlatformSample(pose, np.zeros(6), np.zeros(6))

    def sample(self, t: float) -> PlatformSample:
        """The pose at rest, whatever ``t``."""
        return self._sample


class PlatformTrajectory:
    """A given pose trajectory ``pose_at(t) -> Pose`` (world -> platform); velocity and acceleration by
    central differences with step ``h`` (second order; the trajectory must be smooth over +-h)."""

    def __init__(self, pose_at: Callable[[float], Pose], h: float = 1e-3) -> None:
        if not (np.isfinite(h) and h > 0.0):
            raise ValueError(f"h must be > 0 s, got {h}")
        self.pose_at = pose_at
        self.h = float(h)

    def sample(self, t: float) -> PlatformSample:
        """The pose at ``t``, its velocity and acceleration by central differences."""
        h = self.h
        before, now, after = self.pose_at(t - h), self.pose_at(t), self.pose_at(t + h)
        v = (after.position - before.position) / (2.0 * h)
        a = (after.position - 2.0 * now.position + before.position) / (h * h)
        w_minus = rotation_vector(now.rotation @ before.rotation.T) / h  # world axes
        w_plus = rotation_vector(after.rotation @ now.rotation.T) / h
        twist = np.concatenate([v, 0.5 * (w_minus + w_plus)])
        return PlatformSample(now, twist, np.concatenate([a, (w_plus - w_minus) / h]))


def stewart_base_in_world(home: Pose, nominal: Pose = NOMINAL_PLATFORM_POSE) -> Pose:
    """world -> the Stewart platform's base frame, placed so that its home pose (base -> platform) is the
    nominal platform pose in the world: the platform's world pose is then this @ (its pose in its base)."""
    return nominal @ home.inverse()


class FollowedPlatform:
    """The platform following pose set points (e.g. the simulated Stewart platform's 33 Hz output, as
    ``set_target(stewart_base_in_world(geometry.home_pose()) @ controller.pose)``).

    The platform top follows the latest target through a critically damped second-order filter of natural
    frequency ``bandwidth_hz`` (our model of the mechanical smoothing between the actuators' updates; it gives
    a continuous velocity and a bounded acceleration). Rotation: the error is the rotation vector
    log(R_target R^T) (world axes); the orientation is advanced on SO(3) with exp. One semi-implicit Euler
    step per sample, in the compiled core (`rig.native.PlatformFilter`; the world's core steps the same
    state within its span). ``state``: the filter's state array (rig.native's platform layout).

    A target is either held (`set_target`) or ramped to (`ramp_to`: a first-order hold between the 33 Hz set
    points, evaluated by the core at the start of every filter step, so that the set points' staircase is
    not fed to the filter; see `ramp_to`).
    """

    def __init__(self, initial: Pose = NOMINAL_PLATFORM_POSE, bandwidth_hz: float = 20.0) -> None:
        if not (np.isfinite(bandwidth_hz) and bandwidth_hz > 0.0):
            raise ValueError(f"bandwidth_hz must be > 0, got {bandwidth_hz}")
        self.omega = 2.0 * np.pi * bandwidth_hz
        self.state = native.platform_state(initial.position, initial.rotation)
        self._filter = native.PlatformFilter(self.state, self.omega)
        self._target_pose: Pose | None = initial
        self._floats: tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3, vec3.V3, vec3.V3] | None = None
        self._floats_t = np.nan  # the state's time when _floats were made

    def set_target(self, pose: Pose) -> None:
        """A new platform pose set point (world -> platform), held from now on (it ends an active ramp)."""
        self.set_target_floats(pose.position, pose.rotation.ravel())
        self._target_pose = pose

    def set_target_floats(self, position: vec3.V3 | Vec, rotation: vec3.M3 | Vec) -> None:
        """`set_target` with the position and the row-major rotation as floats or arrays."""
        self._target_pose = None
        t = native.PLATFORM_TARGET
        self.state[t : t + 3] = position
        self.state[t + 3 : t + 12] = rotation
        self.state[native.PLATFORM_RAMP_ACTIVE] = 0.0

    def ramp_to(self, pose: Pose, t_ns: int, period_ns: int) -> None:
        """A new set point (world -> platform) arriving at t_ns, reached over period_ns: from the set point
        held at t_ns (the ramp's, or for the first one the new set point itself) to ``pose``, linear in
        position and along the geodesic in rotation, exp(s log(R_new R_from^T)) R_from with s = (t - t_ns) /
        period_ns, then held. A filter step from t follows the ramp's set point at t.

        Why: the platform's legs move continuously between the controller's 33 Hz cycles; held as a staircase,
        the followed platform would see a position step every cycle (0.18 m/s x 30 ms = 5.4 mm in Exp. 1) and
        its 20 Hz filter would turn each into ~85 m/s^2 of base acceleration, which the F/T reads as the
        gripper's weight swinging by tens of newtons. The price is one period of delay (30 ms at 33 Hz).
        """
        self._target_pose = None
        self._filter.ramp(int(t_ns), pose.position, pose.rotation, int(period_ns))

    def held_target(self, t_ns: int) -> Pose:
        """The set point in force at t_ns: the ramp's at t_ns while a ramp is active, else the target."""
        held = self._filter.held(t_ns)
        if held is None:
            return self.target
        return Pose(*held)

    @property
    def target(self) -> Pose:
        """The current set point (world -> platform): with a ramp, its set point at the state's time."""
        state = self.state
        if state[native.PLATFORM_RAMP_ACTIVE] != 0.0 and math.isfinite(state[native.PLATFORM_T_NS]):
            return self.held_target(int(state[native.PLATFORM_T_NS]))
        if self._target_pose is None:
            t = native.PLATFORM_TARGET
            self._target_pose = Pose(
                self.state[t : t + 3].copy(), self.state[t + 3 : t + 12].reshape(3, 3).copy()
            )
        return self._target_pose

    def sample(self, t: float) -> PlatformSample:
        """The followed platform's state after advancing its filter to ``t``."""
        self._filter.advance(t)
        p, R, v, w, a, alpha = floats = self.floats()
        return PlatformSample(vec3.pose(p, R), np.array(v + w), np.array(a + alpha), floats)

    def advance(self, t: float, t_ns: int | None = None) -> bool:
        """Advance the filter to time t (s; non-decreasing; t_ns: the same in integer ns, default
        round(t 1e9)); True if the state moved."""
        return self._filter.advance(t, t_ns)

    def floats(self) -> tuple[vec3.V3, vec3.M3, vec3.V3, vec3.V3, vec3.V3, vec3.V3]:
        """The state now as Python floats: (p, R row-major, v, w, a, alpha)."""
        t = self.state[native.PLATFORM_T]
        if self._floats is None or t != self._floats_t:
            x = self.state.tolist()
            self._floats = tuple(tuple(x[i:j]) for i, j in _PLATFORM_FIELDS)  # type: ignore[assignment]
            self._floats_t = t
        return self._floats


# --- the sensors' truths ------------------------------------------------------------------------


@dataclass(frozen=True)
class FtLoad:
    """What hangs beyond the F/T sensor's sensing plane (the gripper): mass (kg), com in the sensor frame (m).

    The default is the Robotiq 2F-140 of rig.arm.model (its com at half its body height above the coupling
    face). Tool-gravity compensation must use these numbers, not the whole tool's: the adaptor and the
    sensor's own body sit on the arm's side of the sensing plane.
    """

    mass: float = GRIPPER_MASS
    com: Vec = field(default_factory=lambda: np.array([0.0, 0.0, 0.5 * GRIPPER_BODY_HEIGHT]))


@dataclass(frozen=True)
class WorldState:
    """The world's state and the sensors' truths at time t.

    platform, arm_base, tcp: world -> frame. wrench_tcp: the object's wrench on the arm at the tcp, arm_base
    axes. wrench_ft: what an ideal F/T sensor reads: the wrench of everything beyond its sensing plane on it
    (contact + gripper weight, in the effective gravity), sensor axes at its origin, no bias or noise.
    base_wrench: f_b of paper eq. (14), arm_base axes at its origin. tag_in_camera: camera -> tag.
    contact: |contact force| > f_th (2 N).
    """

    t: float
    platform: Pose
    arm_base: Pose
    q: Vec
    qd: Vec
    tau: Vec
    tcp: Pose
    wrench_tcp: Vec
    wrench_ft: Vec
    base_wrench: Vec
    tag_in_camera: Pose
    contact: bool


class World:
    """The simulated rig (see the module docstring).

    Parameters
    ----------
    arm: the simulated UR3 (default: `SimulatedArm()` at its home pose).
    platform: the platform's motion (default: fixed at the nominal pose).
    obj: the object (rig.objects: Valve, Pendulum), grasped from the start if ``grasped``; grasp: the grasp
        coupling (default: rig.objects.GraspCoupling at rest for the start poses, i.e. `attach`).
    arm_mount: platform -> arm_base. camera_rig: camera on the platform and tag in the world.
    ft_load: what hangs beyond the F/T sensor. max_step: the largest physics sub-step (s).
    """

    def __init__(
        self,
        arm: SimulatedArm | None = None,
        platform: PlatformMotion | None = None,
        obj: WorldObject | None = None,
        grasp: GraspCoupling | None = None,
        grasped: bool = True,
        arm_mount: Pose = DEFAULT_ARM_MOUNT,
        camera_rig: CameraRig | None = None,
        ft_load: FtLoad | None = None,
        max_step: float = 1e-3,
    ) -> None:
        if not (np.isfinite(max_step) and 0.0 < max_step <= 1e-3):
            raise ValueError(f"max_step must be in (0, 1e-3] s (the world runs at >= 1 kHz), got {max_step}")
        self.arm = arm if arm is not None else SimulatedArm()
        self.platform = platform if platform is not None else FixedPlatform()
        self.obj = obj
        self.arm_mount = arm_mount
        self.camera_rig = camera_rig if camera_rig is not None else CameraRig()
        self.ft_load = ft_load if ft_load is not None else FtLoad()
        self.max_step = float(max_step)
        self._no_wrench = np.zeros(6)
        self._base_pose: Pose | None = None
        self.t_ns = 0
        self.t = 0.0
        self._max_step_ns = max(1, int(round(self.max_step * 1e9)))
        self._followed = isinstance(self.platform, FollowedPlatform)
        self._sample: PlatformSample | None = self.platform.sample(0.0)
        if isinstance(self.platform, FollowedPlatform):
            self._platform_state = self.platform.state  # the core steps the platform's own state
        else:
            self._platform_state = np.zeros(native.PLATFORM_STATE)
            self._set_platform_state(self._sample)
        self._base_state = np.zeros(native.BASE_STATE)
        self._hinge_state = np.zeros(3)
        self._core = native.WorldCore(
            self.arm.core,
            (arm_mount.position, arm_mount.rotation),
            GRAVITY_WORLD,
            self.platform.omega if isinstance(self.platform, FollowedPlatform) else None,
            self._platform_state,
            self._base_state,
            self._hinge_state,
            PLATFORM_HISTORY,
        )
        self._core.base_motion()
        self._core.record(0.0)
        self._advance_core = self._core.advance
        frames = self.arm.frames
        self._ft_wrench = native.FtWrench(
            self._core, frames["ft_sensor"], frames["tcp"], self.ft_load.mass, self.ft_load.com
        )
        self._native_key: tuple[object, ...] | None = None  # (obj, grasp, hinge pose) the core was given
        self._native = False  # the core runs the sub-steps (set by _native_ready)
        self._hinge_written: HingeState | None = None  # the hinge state the core holds
        self._hinge_floats: list[float] = []  # ... as the core's floats (angle, rate, stuck)
        self.grasp: GraspCoupling | None = None
        if obj is not None and grasped:
            self.attach(grasp)

    # --- physics ---------------------------------------------------------------------------------

    def _set_platform_state(self, sample: PlatformSample) -> None:
        """A (fixed or given) platform's sample into the core's platform state."""
        p, R, v, w, a, alpha = sample.as_floats()
        self._platform_state[: native.PLATFORM_T] = p + R + tuple(v) + tuple(w) + tuple(a) + tuple(alpha)

    @property
    def base_pose(self) -> Pose:
        """world -> arm_base now."""
        if self._base_pose is None:
            b = self._base_state
            self._base_pose = Pose(b[0:3].copy(), b[3:12].reshape(3, 3).copy())
        return self._base_pose

    @property
    def base_velocity(self) -> Vec:
        """arm_base's twist [v; w] now, world axes at its origin."""
        return self._base_state[12:18].copy()

    def tcp_in_world(self) -> tuple[Pose, Vec]:
        """world -> tcp, and the tcp twist [v; w] in world axes (the arm's own motion plus the base's)."""
        m = self._core.tcp()
        return Pose(m[0:3], m[3:12].reshape(3, 3)), m[12:18]

    def _native_ready(self) -> bool:
        """Whether the core can run the sub-steps (a fixed or followed platform; no object, or a hinged body
        of rig.objects: a valve, a pendulum), the object and the grasp handed to it when they changed."""
        obj, grasp = self.obj, self.grasp
        hinge = obj.hinge_pose() if isinstance(obj, _HingedBody) else None
        key = self._native_key
        if key is None or key[0] is not obj or key[1] is not grasp or key[2] is not hinge:
            self._native_key = (obj, grasp, hinge)
            platform_ok = isinstance(self.platform, FixedPlatform | FollowedPlatform)
            self._native = platform_ok and (obj is None or hinge is not None)
            if self._native:
                description = None if hinge is None else obj.hinge_description()
                self._core.set_object(description, None if grasp is None else grasp.description())
        return self._native

    def _substep(self, h: float, end_ns: int) -> None:
        """One sub-step on the objects' Python interfaces (a given platform trajectory, another object)."""
        wrench_base = None
        if self.grasp is not None:
            tcp, tcp_twist = self.tcp_in_world()
            coupling = self.grasp.wrench(tcp, tcp_twist, self.obj.grasp_pose(), self.obj.grasp_twist())
            R_t = self.base_pose.rotation.T
            w_tcp = coupling.on_tcp
            wrench_base = np.concatenate([R_t @ w_tcp[:3], R_t @ w_tcp[3:]])
            self.obj.step(h, coupling.on_object)
        elif self.obj is not None:
            self.obj.step(h, self._no_wrench)
        self.arm.step(h, wrench_base)
        self.t_ns = end_ns
        self.t = end_ns * 1e-9
        if isinstance(self.platform, FollowedPlatform):
            if self.platform.advance(self.t, end_ns):
                self._sample = None
                self._core.base_motion()
                self._base_pose = None
        else:
            sample = self.platform.sample(self.t)
            if sample is not self._sample:  # a fixed platform returns the same sample: nothing to update
                self._sample = sample
                self._set_platform_state(sample)
                self._core.base_motion()
                self._base_pose = None
        self._core.record(self.t)

    def _native_span(self, span: int, n: int) -> bool:
        """n sub-steps over span ns in the compiled core, then the Python objects brought up to date; False if
        the arm's state stopped being finite."""
        obj, start = self.obj, self.t_ns
        if obj is not None and obj.state is not self._hinge_written:  # set from outside since the last span
            hinge = self._hinge_state
            hinge[0], hinge[1] = obj.state.angle, obj.state.rate
        finite = self._advance_core(start, span, n)
        if obj is not None:
            hinge = self._hinge_state.tolist()
            if hinge != self._hinge_floats or obj.state is not self._hinge_written:  # a new HingeState
                self._hinge_floats = hinge
                obj.state = self._hinge_written = HingeState(hinge[0], hinge[1], hinge[2] != 0.0)
        if n == 1:
            self.arm.stepped_by_core(span * 1e-9, self.grasp is not None)
        elif span % n == 0:  # equal sub-steps (the 1 kHz world's spans): the same floats as below
            self.arm.stepped_by_core([(span // n) * 1e-9] * n, self.grasp is not None)
        else:
            ends = [start + (span * k) // n for k in range(n + 1)]
            self.arm.stepped_by_core(
                [(ends[k] - ends[k - 1]) * 1e-9 for k in range(1, n + 1)], self.grasp is not None
            )
        self.t_ns = start + span
        self.t = self.t_ns * 1e-9
        if self._followed:
            self._sample = None
            self._base_pose = None
        return finite

    @property
    def _platform(self) -> PlatformSample:
        """The platform's sample now (made from the state when asked)."""
        if self._sample is None:
            x = self._platform_state.tolist()
            self._sample = PlatformSample(vec3.pose(x[0:3], x[3:12]), np.array(x[12:18]), np.array(x[18:24]))
        return self._sample

    def step(self, dt: float) -> None:
        """Advance by dt seconds (rounded to the nanosecond): `advance_to` the current time + dt."""
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be > 0 s, got {dt}")
        self.advance_to(self.t_ns + max(1, round(dt * 1e9)))

    def advance_to(self, t_ns: int) -> None:
        """Advance to the integer time t_ns in ceil(span / max_step) sub-steps whose ends are rounded to the
        nanosecond (no float time accumulates): in one call of the compiled core for a fixed or followed
        platform with no object or a valve or pendulum (`rig.native.WorldCore`), else on the objects'
        Python interfaces. FloatingPointError if the arm's state stops being finite (a diverged simulation
        is reported, never carried on)."""
        span = int(t_ns) - self.t_ns
        if span <= 0:
            raise ValueError(f"t_ns must be after the world's time {self.t_ns} ns, got {t_ns}")
        n = -(-span // self._max_step_ns)
        if self._native_ready():
            finite = self._native_span(span, n)
        else:
            start = self.t_ns
            for k in range(1, n + 1):
                end = start + (span * k) // n
                self._substep((end - self.t_ns) * 1e-9, end)
            finite = self.arm.is_finite()
        if not finite:
            raise FloatingPointError(f"world physics diverged at t = {self.t:.6f} s: q = {self.arm.q}")

    def attach(self, grasp: GraspCoupling | None = None) -> None:
        """Close the grasp (the gripper has closed on the object): ``grasp``, or the default coupling at rest
        for the current tcp and grasp poses."""
        if self.obj is None:
            raise ValueError("no object to grasp")
        if grasp is None:
            tcp, _ = self.tcp_in_world()
            grasp = GraspCoupling.attach(tcp, self.obj.grasp_pose())
        self.grasp = grasp

    def detach(self) -> None:
        """Open the grasp."""
        self.grasp = None

    @property
    def grasped(self) -> bool:
        """True while the grasp couples the tcp and the object."""
        return self.grasp is not None

    # --- sensors' truths -------------------------------------------------------------------------

    def platform_pose(self, t_ns: int) -> Pose:
        """world -> platform at time t_ns, for the simulated cameras: the pose of the recorded sub-step
        nearest to t (the last PLATFORM_HISTORY sub-steps are kept). A capture up to LEAD_TOLERANCE_S ahead
        of the world (a camera ticking between two world steps) gets the latest pose. ValueError for a time
        outside that window (the caller is out of step with the world)."""
        found, row = self._core.platform_pose(t_ns * 1e-9, LEAD_TOLERANCE_S)  # the oldest of equally near
        if not found:
            raise ValueError(f"t_ns = {t_ns} is outside the recorded [{row[0]:.6f}, {row[1]:.6f}] s")
        return Pose(row[1:4], row[4:13].reshape(3, 3))

    def ft_wrench(self) -> Vec:
        """The ideal F/T reading: contact wrench + the load beyond the sensor in the effective gravity, sensor
        axes at the sensor origin (the load's acceleration relative to the base is neglected). In the core
        (`rig.native.FtWrench`)."""
        return self._ft_wrench(self.arm.in_contact)

    def state(self) -> WorldState:
        """The state now, with the sensors' truths."""
        tcp, _ = self.tcp_in_world()
        arm = self.arm
        return WorldState(
            t=self.t,
            platform=self._platform.pose,
            arm_base=self.base_pose,
            q=arm.q.copy(),
            qd=arm.qd.copy(),
            tau=arm.tau.copy(),
            tcp=tcp,
            wrench_tcp=arm.wrench_tcp.copy(),
            wrench_ft=self.ft_wrench(),
            base_wrench=arm.base_wrench(),
            tag_in_camera=self.camera_rig.tag_in_camera(self._platform.pose),
            contact=bool(np.linalg.norm(arm.wrench_tcp[:3]) > CONTACT_THRESHOLD_N),
        )


def valve_at_tcp(world: World, radius: float = 0.05) -> Valve:
    """A valve (rig.objects) placed so that its rim grasp point is the world's current tcp, its axis along the
    tcp's z (paper §2.4: the tool's z perpendicular to the valve's plane)."""
    tcp, _ = world.tcp_in_world()
    centre = tcp.position - tcp.rotation @ np.array([radius, 0.0, 0.0])
    return Valve(Pose(centre, tcp.rotation), ValveParams(grasp_radius=radius))


def time_world_step(n: int) -> dict:
    """Median and p99 (us) of one 1 ms world step over n steps: the arm holding the valve grasped at its rim
    on the fixed platform (the valve task's world). For the `rig` benchmark's "world_step_us"."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    world = World(obj=valve_at_tcp(World()))
    for _ in range(min(n, 100)):  # warm-up
        world.step(1e-3)
    samples = np.empty(n)
    for i in range(n):
        start = time.perf_counter_ns()
        world.step(1e-3)
        samples[i] = (time.perf_counter_ns() - start) * 1e-3
    return {"median": float(np.median(samples)), "p99": float(np.percentile(samples, 99)), "n": int(n)}
