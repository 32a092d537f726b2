"""The simulated UR3: a servoJ-like joint servo on rigid-body arm dynamics, its base carried by the platform.

The model, in three layers (docs/arm-sim.md has the derivation and what is neglected):

1. `ServoJTracker` -- what servoJ makes of a stream of joint set points. Each set point is linearly
   interpolated over the servo time (0.008 s on a CB3), and a reference joint state (q_r, qd_r) follows the
   interpolated target q_i with UR's gain and lookahead time,

       qdd_r = gain * (q_i - (q_r + lookahead * qd_r)),

   i.e. the position error is taken against the reference predicted ``lookahead`` seconds ahead (the
   description of UR's servoj documentation). This is a second-order filter with natural frequency
   sqrt(gain) and damping ratio lookahead * sqrt(gain) / 2 (the defaults, gain 1000 and lookahead 0.05:
   31.6 rad/s, 0.79); a ramp is followed with a lag of lookahead + time (0.058 s). Reference speeds are
   clamped to the joint speed limits.
2. `JointLoopParams` -- the controller's joint position loop, which UR does not publish: per joint a PID
   on the reference, tau = Kp e + Kd de/dt + Ki int(e) + g_nominal(q) with e = q_r - q, tuned on the joint's
   start inertia I0 (the diagonal of the mass matrix at q0): Kp = w^2 I0, Kd = 2 w I0 (a double pole at -w,
   w = 2 pi 15 Hz) and a slow integral Ki = w_i Kp, w_i = 2 pi 0.75 Hz. The integral makes the arm hold its
   position under a static load as a UR does; kept a decade and more below w, it leaves the loop stable for
   any joint inertia up to 2 w / w_i = 40 I0 (Routh: Kd Kp > I Ki), e.g. the 8 kg pendulum held at the tcp.
   Its state is clamped to the torque limits (anti-windup). The gravity feed-forward is the controller's own
   model (the arm on a base at rest, its installation gravity): it knows neither the platform's motion nor
   the contact. Torques are clipped to the UR3's limits.
3. The plant -- the arm's rigid-body dynamics (Featherstone's CRBA and RNEA on the Pinocchio model's chain,
   in rig.native's compiled core) with the contact wrench at the tcp, integrated semi-implicitly (qd first,
   then q with the new qd) at the world rate (>= 1 kHz), the servo's damping term implicitly (it is stiff
   against the small, coupled inertias of the wrist). The moving base enters as an effective gravity
   g_eff = R_wb^T (g - a_b) in arm_base axes (the base's linear acceleration a_b); the base's angular velocity
   and acceleration (centrifugal, Coriolis and Euler terms of the moving frame) are neglected.

The arm's reaction on its base, f_b of paper eq. (14), comes from `ArmModel.base_wrench` (RNEA) with the
joint state, the last joint acceleration and the contact wrench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.frames import Pose
from rig import native
from rig.arm.interface import ArmState, ServoJParams, Vec, check_joint_vector
from rig.arm.model import STANDARD_GRAVITY, ArmModel

GRAVITY_AT_REST = np.array([0.0, 0.0, -STANDARD_GRAVITY])  # arm_base axes, upright mounting, base at rest
UR3_HOME = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
"""A start configuration: elbow up, tool pointing down (UR's usual "home" seen from above), away from
singularities."""


class ServoJTracker:
    """The reference joint trajectory servoJ makes of streamed set points (layer 1 of the module doc).

    ``command`` starts a linear interpolation from the current interpolated target to the new set point over
    ``params.time``; ``update(h)`` advances the reference (q_r, qd_r) by h seconds (rig.native's
    `servoj_update`, the C core the simulated arm's step also runs); ``stop`` decelerates the reference to
    rest at ``deceleration`` (rad/s^2, per joint), like servoStop.

    The state is one float64 array in `servoj_update`'s layout: q_r, qd_r, start, goal, then elapsed,
    stopping (0/1), deceleration.
    """

    def __init__(self, q0: Vec, params: ServoJParams, qd_max: Vec) -> None:
        self.params = params
        self.qd_max = check_joint_vector(qd_max, "qd_max")
        q0 = check_joint_vector(q0, "q0")
        n = q0.shape[0]
        self.state = np.zeros(4 * n + native.TRACKER_MISC)
        s = self.state
        self._q_r, self._qd_r, self._start, self._goal = (
            s[:n],
            s[n : 2 * n],
            s[2 * n : 3 * n],
            s[3 * n : 4 * n],
        )
        self._q_r[:], self._start[:], self._goal[:] = q0, q0, q0
        s[4 * n] = params.time  # elapsed: the interpolation is complete
        self.servo = np.array([params.time, params.gain, params.lookahead])

    @property
    def q_r(self) -> Vec:
        """The reference position now (a copy)."""
        return self._q_r.copy()

    @property
    def qd_r(self) -> Vec:
        """The reference velocity now (a copy)."""
        return self._qd_r.copy()

    @property
    def _misc(self) -> Vec:  # elapsed, stopping, deceleration
        return self.state[4 * self._q_r.shape[0] :]

    def target(self) -> Vec:
        """The interpolated set point q_i now."""
        s = min(self._misc[0] / self.params.time, 1.0)
        return self._start + s * (self._goal - self._start)

    def command(self, q_cmd: Vec) -> None:
        """A new set point (already checked finite, shape (6,)): the interpolation restarts from the
        interpolated target now (rig.native's `servoj_command`, which SimulatedArm.servo calls directly)."""
        native.servoj_command(self.servo, self.state, q_cmd)

    def stop(self, deceleration: float) -> None:
        """Leave servo mode: the reference decelerates to rest at ``deceleration`` rad/s^2."""
        if not (np.isfinite(deceleration) and deceleration > 0.0):
            raise ValueError(f"deceleration must be > 0 rad/s^2, got {deceleration}")
        self._misc[1:] = (1.0, deceleration)

    @property
    def stopped(self) -> bool:
        """True once a stop has brought the reference to rest."""
        return bool(self._misc[1]) and not np.any(self._qd_r)

    def update(self, h: float) -> None:
        """Advance the reference by h seconds (semi-implicit Euler; h << 1/sqrt(gain))."""
        native.servoj_update(self.servo, self.qd_max, self.state, float(h))


@dataclass(frozen=True)
class JointLoopParams:
    """The controller's joint position loop (layer 2 of the module doc): our model, UR does not publish it.

    bandwidth_hz: the PD's double-pole frequency for each joint's start inertia; integral_hz: the integral's
    corner w_i / 2 pi (0: a PD only); gravity_feedforward: add the controller's gravity model g_nominal(q)
    (a real UR does); enabled: False leaves the joints limp (zero torque, brakes released: a passive arm).
    """

    bandwidth_hz: float = 15.0
    integral_hz: float = 0.75
    gravity_feedforward: bool = True
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.bandwidth_hz) and self.bandwidth_hz > 0.0):
            raise ValueError(f"bandwidth_hz must be > 0, got {self.bandwidth_hz}")
        if not (np.isfinite(self.integral_hz) and 0.0 <= self.integral_hz <= 0.1 * self.bandwidth_hz):
            raise ValueError(f"integral_hz must be in [0, bandwidth_hz / 10], got {self.integral_hz}")


class SimulatedArm:
    """The simulated UR3; implements `rig.arm.interface.Arm` and is stepped by the world.

    The step (servo reference, joint loop, plant dynamics, integration) runs in the compiled core
    (`rig.native.ArmCore`, on a `rig.native.Chain` read from each Pinocchio model at construction: model,
    gains and limits are fixed from then on). Pinocchio remains the model of everything off the 1 kHz path
    (`base_wrench`, `tcp_pose`, `tcp_twist`, the gains' start inertia).

    Parameters
    ----------
    model: the plant (true dynamics; a UR3 with the default tool when None). The arm owns it: it sets its
        gravity to the base's effective gravity (when `base_wrench` evaluates it), so do not share it with a
        controller or another SimulatedArm.
    q0: start configuration (at rest).
    servo: servoJ parameters; joint_loop: the joint position loop.
    controller_model: the controller's own model for the gravity feed-forward (default: a second UR3 with the
        same tool, on a base at rest). Give a different tool here to simulate a wrong payload setting.
    stop_deceleration: the joint deceleration of ``stop`` (rad/s^2).
    """

    def __init__(
        self,
        model: ArmModel | None = None,
        q0: Vec = UR3_HOME,
        servo: ServoJParams | None = None,
        joint_loop: JointLoopParams | None = None,
        controller_model: ArmModel | None = None,
        stop_deceleration: float = 3.0,
    ) -> None:
        self.model = model if model is not None else ArmModel.ur3()
        self.controller_model = (
            controller_model if controller_model is not None else ArmModel(tool=self.model.tool)
        )
        self.controller_model.set_gravity(GRAVITY_AT_REST)
        self.servo_params = servo if servo is not None else ServoJParams()
        self.joint_loop = joint_loop if joint_loop is not None else JointLoopParams()
        if not (np.isfinite(stop_deceleration) and stop_deceleration > 0.0):
            raise ValueError(f"stop_deceleration must be > 0 rad/s^2, got {stop_deceleration}")
        self.stop_deceleration = float(stop_deceleration)
        q0 = check_joint_vector(q0, "q0")
        if np.any(q0 < self.model.q_min) or np.any(q0 > self.model.q_max):
            raise ValueError(f"q0 must be within the joint limits, got {q0}")
        self.tracker = ServoJTracker(q0, self.servo_params, self.model.qd_max)
        self._qd_limit = self.model.qd_max * (1.0 + 1e-9)  # servo's check: a command clamped at the limit
        inertia0 = np.diag(self.model.mass_matrix(q0))
        w = 2.0 * np.pi * self.joint_loop.bandwidth_hz
        self.kp, self.kd = w * w * inertia0, 2.0 * w * inertia0
        self.ki = 2.0 * np.pi * self.joint_loop.integral_hz * self.kp
        integral_bound = self.model.tau_max / np.where(self.ki > 0.0, self.ki, 1.0)
        self.t = 0.0
        # The state, in arrays the core reads and writes in place (never replaced).
        self._q, self._qd, self._qdd, self._tau = q0.copy(), np.zeros(6), np.zeros(6), np.zeros(6)
        self._error_integral = np.zeros(6)
        self._g = GRAVITY_AT_REST.copy()
        self._model_gravity: tuple[float, ...] | None = None  # what the Pinocchio plant model holds
        self._contact = False  # the last step had a contact wrench (in the core's wrench buffer)
        self.qd_cmd = np.zeros(6)
        loop = self.joint_loop
        flags = (
            (native.LOOP_ENABLED if loop.enabled else 0)
            | (native.LOOP_INTEGRAL if loop.integral_hz > 0.0 else 0)
            | (native.LOOP_FEEDFORWARD if loop.gravity_feedforward else 0)
        )
        tcp = self.model.pin_model.frames[self.model.frame_id("tcp")]
        p = self.servo_params
        self._core = native.ArmCore(
            native.Chain(self.model.pin_model),
            native.Chain(self.controller_model.pin_model),
            flags,
            gains=(self.kp, self.kd, self.ki),
            limits=(
                self.model.tau_max,
                integral_bound,
                self.model.q_min,
                self.model.q_max,
                self.model.qd_max,
            ),
            servo=(p.time, p.gain, p.lookahead),
            controller_gravity=self.controller_model.pin_model.gravity.linear,
            tcp_joint=tcp.parentJoint - 1,
            tcp=tcp.placement,
            state=(
                self._q,
                self._qd,
                self._qdd,
                self._tau,
                self._error_integral,
                self.tracker.state,
                self._g,
            ),
        )
        self._wrench = self._core.wrench  # the core's copy of the contact wrench
        frames = self.model.pin_model.frames
        self._frames = {
            name: native.FramePose(self._core, frames[fid].parentJoint - 1, frames[fid].placement)
            for name, fid in ((name, self.model.frame_id(name)) for name in ("ft_sensor", "tcp"))
        }
        # servo()'s C call: its argument buffers and the limits, bound once
        self._command_q, self._command_qd = np.zeros(6), np.zeros(6)
        self._command_limits = tuple(  # owned copies: the C call holds their addresses
            np.array(x, dtype=float, order="C") for x in (self.model.q_min, self.model.q_max, self._qd_limit)
        )
        self._servoj_command = self._core._lib.servoj_command
        self._servoj_command_args = (
            6, self.tracker.servo.ctypes.data, self.tracker.state.ctypes.data, self._command_q.ctypes.data,
            self._command_qd.ctypes.data, *(x.ctypes.data for x in self._command_limits),
        )  # fmt: skip
        self._connected = True

    # --- the state (copies: the core updates its arrays in place) -------------------------------------------

    @property
    def q(self) -> Vec:
        """Joint positions (rad)."""
        return self._q.copy()

    @property
    def qd(self) -> Vec:
        """Joint velocities (rad/s)."""
        return self._qd.copy()

    @property
    def qdd(self) -> Vec:
        """The joint accelerations of the last step (rad/s^2)."""
        return self._qdd.copy()

    @property
    def tau(self) -> Vec:
        """The servo torque of the last step (N m): the joint loop's, less the implicit damping's share."""
        return self._tau.copy()

    @property
    def g_base(self) -> Vec:
        """The effective gravity in arm_base axes (m/s^2)."""
        return self._g.copy()

    # --- the Arm interface ---------------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        """Always True: the simulated arm is connected from its construction."""
        return self._connected

    def servo(self, q_cmd: Vec, qd_cmd: Vec) -> None:
        """One servoJ set point. Like servoJ, the servo follows positions: qd_cmd is checked (finite, within
        the speed limits) and kept for logging, not fed forward. ValueError on a bad command (ignored).

        The checks and the tracker's command run in one C call (`rig.native.servoj_command`, at the
        controller's 125 Hz); a refused command is checked again by `_check_command` for the message."""
        if getattr(q_cmd, "shape", None) != (6,) or getattr(qd_cmd, "shape", None) != (6,):
            q_cmd, qd_cmd = self._check_command(q_cmd, qd_cmd)  # ValueError, or (6,) float arrays
        self._command_q[:] = q_cmd
        self._command_qd[:] = qd_cmd
        if self._servoj_command(*self._servoj_command_args) != 0:
            self._check_command(self._command_q, self._command_qd)
            raise AssertionError("servoj_command refused a command the Python checks accept")
        self.qd_cmd = np.asarray(qd_cmd, dtype=float)

    def _check_command(self, q_cmd: Vec, qd_cmd: Vec) -> tuple[Vec, Vec]:
        """The servo's checks (ValueError naming the argument), as the C call makes them."""
        q = check_joint_vector(q_cmd, "q_cmd")
        qd = check_joint_vector(qd_cmd, "qd_cmd")
        if ((q < self.model.q_min) | (q > self.model.q_max)).any():
            raise ValueError(f"q_cmd outside the joint limits: {q}")
        if (np.abs(qd) > self._qd_limit).any():  # a command clamped at the limit passes
            raise ValueError(f"qd_cmd exceeds the joint speed limits {self.model.qd_max}: {qd}")
        return q, qd

    def read(self) -> ArmState:
        """The simulated joint state: tau the servo torque, wrench_tcp the contact wrench (arm_base axes)."""
        return ArmState(
            t=self.t,
            q=self._q.copy(),
            qd=self._qd.copy(),
            tau=self._tau.copy(),
            wrench_tcp=self.wrench_tcp.copy(),
        )

    def stop(self) -> None:
        """servoStop: the reference decelerates to rest at ``stop_deceleration``, then holds."""
        self.tracker.stop(self.stop_deceleration)

    # --- the physics ---------------------------------------------------------------------------------------

    def set_base_gravity(self, g_base: Vec | tuple[float, float, float]) -> None:
        """The effective gravity in arm_base axes: R_wb^T (g - a_b) for a base accelerating at a_b (world)."""
        g = tuple(g_base.tolist()) if isinstance(g_base, np.ndarray) else tuple(map(float, g_base))
        if len(g) != 3 or not math.isfinite(g[0] + g[1] + g[2]):
            raise ValueError(f"g_base must be a finite 3-vector, got {g_base}")
        self._g[:] = g

    def step(self, h: float, wrench_tcp: Vec | None = None) -> None:
        """Advance by h seconds under the environment's wrench on the tcp ([f; tau], arm_base axes).

        In the compiled core (`rig.native.ArmCore`): the servoJ reference (layer 1), the joint loop (layer 2:
        PID + the controller's gravity model, clipped, the integral clamped), the plant's forward dynamics
        (CRBA + RNEA + Cholesky) with the contact wrench and the servo's damping taken implicitly (it is stiff
        against the small, coupled inertias of the wrist: tau_d = -Kd qd_next = -Kd (qd + h qdd), an armature
        h Kd, MuJoCo's implicit damping; joints whose torque saturated keep it explicit), then semi-implicit
        Euler (qd += h qdd, q += h qd) and hard stops at the position limits.
        """
        self._contact = wrench_tcp is not None
        if self._contact:
            self._wrench[:] = np.asarray(wrench_tcp, dtype=float)
        self._core.step(h, self._contact)
        self.t += h

    @property
    def core(self) -> native.ArmCore:
        """The compiled core stepping this arm (rig.native.WorldCore steps it within the world's span)."""
        return self._core

    def stepped_by_core(self, steps: list[float] | float, contact: bool) -> None:
        """The world's core (rig.native.WorldCore) has stepped the arm by ``steps`` (s; a list, or one step),
        the last under the contact wrench it left in the core's wrench buffer (``contact``) or none."""
        if isinstance(steps, float):
            self.t += steps
        else:
            for h in steps:
                self.t += h
        self._contact = contact

    @property
    def frames(self) -> dict[str, native.FramePose]:
        """The core's "ft_sensor" and "tcp" frames (their joints and placements, for the world's core)."""
        return dict(self._frames)

    @property
    def in_contact(self) -> bool:
        """True if the last step had a contact wrench."""
        return self._contact

    @property
    def wrench_tcp(self) -> Vec:
        """The environment's wrench on the tcp in the last step ([f; tau], arm_base axes; zero without
        contact): a copy."""
        return self._wrench.copy() if self._contact else np.zeros(6)

    def is_finite(self) -> bool:
        """True while the joint state is finite (a diverged simulation is not)."""
        return math.isfinite(sum(self._q.tolist()) + sum(self._qd.tolist()))

    def base_wrench(self) -> Vec:
        """f_b of paper eq. (14) now: the wrench the arm applies on its base, arm_base axes at its origin.

        From RNEA (`ArmModel.base_wrench`) with the joint state, the last joint acceleration, the contact
        wrench and the effective gravity (so the base's linear acceleration is included).
        """
        g = tuple(self._g.tolist())
        if self._model_gravity != g:
            self.model.set_gravity(self._g)
            self._model_gravity = g
        return self.model.base_wrench(self._q, self._qd, self._qdd, self._wrench if self._contact else None)

    def frame_floats(self, frame: str) -> tuple[list[float], list[float]]:
        """The pose of "ft_sensor" or "tcp" in arm_base now as floats: (p, R row-major), from the core's
        kinematics (as `ArmModel.placement`)."""
        pose = self._frames[frame].pose()
        return pose[:3], pose[3:]

    def tcp_pose(self) -> Pose:
        """tcp in arm_base."""
        return self.model.placement(self._q, "tcp")

    def tcp_twist(self) -> Vec:
        """tcp twist [v; w] relative to arm_base, arm_base axes at the tcp (J(q) qd)."""
        return self.model.jacobian(self._q, "tcp") @ self._qd
