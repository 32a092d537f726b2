"""Forward dynamics control (FDC): task-space targets to joint commands through a simulated nominal arm.

Paper eq. (5)-(6), after Scherzinger et al. (2017, 2019) (FZI cartesian_controllers' ForwardDynamicsSolver)
and Lee et al. (2020): instead of inverting the Jacobian (eq. (1)), a nominal model of the arm is simulated
under the joint torque tau_c = J^T f_c + G_m(q) - B qd with f_c = K e + D edot; its joint trajectory is the
command. Near a singularity the Jacobian transpose maps the pose error to small torques instead of to the
huge joint speeds of J^+, and the injected damping B = b(sigma_min) I of eq. (6) drains the energy there.

The nominal model P_m. The kinematics are the UR3's (the `ArmModel`'s, so frames and Jacobians agree), the
inertias are FZI's virtual ones, not the real UR3 masses: every moving link 0.1 kg with 1e-6 kg m^2 at its
DH frame origin, the last link 1 kg with 1 kg m^2 at the controlled frame (the tcp). With that model the
joint inertia is dominated by the end mass, H ~ J^T diag(1 kg, 1 kg m^2) J, so the simulated tcp answers the
pose error like a unit mass-spring (rates kp / 1 kg and ko / 1 kg m^2) in every non-singular configuration,
and the simulation stays stable with FZI's large internal step; with the real masses, the light wrist
(about 1e-3 kg m^2 about joint 6) under ko = 5 N m/rad would oscillate at ~70 rad/s, unstable at a 0.02 s
step. Gravity: the paper adds G_m(q) to cancel the nominal model's gravity g_m(q); with G_m = g_m the two
cancel exactly, so the nominal model runs without gravity and both terms are omitted. The Coriolis term c_m
is kept (FZI drops it).

Integration. FZI's explicit Euler with internal step h = `internal_dt`, q += h qd, qd = 0.9 (qd + h qdd),
`iterations` steps per control cycle, the measured q copied into the model at the start of every cycle (the
sim keeps its velocity), the pose error clamped (1 m, 1 rad). Two departures, both for the 125 Hz budget and
stability: (i) within one cycle H, J and the Coriolis matrix C (c_m = C qd) are frozen at the measured q
and the pose error is linearised, e(q + dq) = e - J_e dq (J_e: J with the SO(3) log map's Jacobian on its
angular rows), which turns the internal steps into one linear map (one cycle moves q by at most
qd_max dt, 0.025 rad, and the error is re-evaluated exactly every cycle; a test compares against the
step-by-step nonlinear integration); (ii) B qd is integrated implicitly, (H + h b I) qd+ = H qd + h (...):
with the 0.1 kg virtual links, H is tiny near a singularity and explicit damping b h / H > 1 chatters.

Limits. Outputs, for a 125 Hz servo (ur_rtde servoJ): q_cmd = the simulated q after the cycle, inside the
UR3 position limits, and qd_cmd its rate, inside the speed limits (times `speed_scale`; the step scaled,
keeping its direction). ``speed_bound_from="set_point"`` bounds the set-point stream's own rate,
qd_cmd = (q_cmd - q_cmd_prev) / dt, against the previous set point, what the servo follows. A servo lags
its set points (servoJ's lookahead: by qd (lookahead + time), 0.108 s of motion with ur_rtde's defaults),
so q_cmd - q_meas is several cycles of motion; ``"measured"`` (default, the earlier rule) bounds that,
qd_cmd = (q_cmd - q_meas) / dt, which caps the arm at qd_max dt / lag (0.23 rad/s with ur_rtde's servo
defaults: Exp. 1's 0.18 m/s heave is then not followed, docs/control.md) but, as a saturation, also damps
the ringing of a stiff servo (0.03 s / 2000) under the FDC. The velocity the simulation carries into the
next cycle is bounded by the speed limits (in simulated time), so that it does not wind up while the arm
is held back (a far target, a blocked arm).

Non-finite input: `step` raises ValueError naming the input (q_meas, target, dt) before touching any state,
so no command is produced from NaN; the last safe command stays in `last_command` for the caller to hold
(the ArmController does so and reports the fault).

Negligible damping. b of eq. (6) below NEGLIGIBLE_DAMPING (1e-12 N m s/rad) is applied as 0. That is the
case exactly when sigma_min > a sqrt(ln(b_max / 1e-12)) (0.106 with Table 1's a = 0.02), which one Cholesky
factorisation decides (J^T J - sigma^2 I is positive definite iff sigma_min > sigma, half the cost of an
SVD); sigma_min itself (a one-sided Jacobi SVD) is computed only inside that radius, near singularities.

Where it runs. The cycle's numerics, eq. (5)-(6) and the limits, are compiled C (rig/native/fdc_core.c's
`fdc_step`, bound by `rig.native.FdcCore`; docs/native.md): the nominal arm is a `rig.native.Chain` read from
the Pinocchio model `nominal_model` builds, and its terms are computed as Pinocchio defines them (the frame's
LOCAL_WORLD_ALIGNED Jacobian, Jlog3, CRBA with the armature, computeCoriolisMatrix; tests/hil/control/
test_fdc_native.py proves the cycle equal to the former Pinocchio/numpy implementation, hil.bench.fdc's
`PinocchioFdc`, to 1e-10). One ctypes call a cycle on arrays this class owns; the C core is compiled at first
use (rig.native.ensure_built): without a C compiler the controller cannot be built and says so
(`BadInputError: no C compiler found ...`), as the simulated world does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hil.frames import Pose
from rig import native
from rig.arm.model import ArmModel
from rig.native import singularity_damping

Vec = NDArray[np.float64]

__all__ = [
    "NEGLIGIBLE_DAMPING", "FdcParams", "ForwardDynamicsController", "core_parameters", "nominal_model",
    "pose_error", "singularity_damping",
]  # fmt: skip

SPEED_BOUND_FROM = ("measured", "set_point")
NEGLIGIBLE_DAMPING = 1e-12  # [N m s/rad] b of eq. (6) below this is applied as 0 (module doc)


@dataclass(frozen=True)
class FdcParams:
    """FDC gains (paper Table 1) and the nominal-model / integration settings (FZI's values).

    kp, ko: K = diag(kp I3, ko I3) (N/m, N m/rad); dp, do: D = diag(dp I3, do I3) (N s/m, N m s/rad);
    b_max, a: eq. (6) damping (N m s/rad; a in the units of sigma_min, the paper uses 0.01..0.03);
    iterations, internal_dt: internal Euler steps per control cycle and their length (s);
    link_mass, link_inertia, last_link_mass, last_link_inertia: the virtual nominal model (kg, kg m^2);
    velocity_damping: FZI's per-step velocity factor; max_position_error, max_orientation_error: the error
    clamps (m, rad);
    speed_scale: fraction of the UR3 speed limits the command may use; frame: the controlled frame.
    """

    kp: float = 50.0
    ko: float = 5.0
    dp: float = 0.02
    do: float = 0.02
    b_max: float = 1.25
    a: float = 0.02
    iterations: int = 10
    internal_dt: float = 0.02
    link_mass: float = 0.1
    link_inertia: float = 1e-6
    last_link_mass: float = 1.0
    last_link_inertia: float = 1.0
    velocity_damping: float = 0.9
    max_position_error: float = 1.0
    max_orientation_error: float = 1.0
    speed_scale: float = 1.0
    frame: str = "tcp"
    speed_bound_from: str = "measured"  # or "set_point" (see the module doc, Limits)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "frame":
                continue
            if f.name == "speed_bound_from":
                if value not in SPEED_BOUND_FROM:
                    raise ValueError(f"speed_bound_from must be one of {SPEED_BOUND_FROM}, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
        for name in ("kp", "ko", "dp", "do", "b_max"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("a", "internal_dt", "link_mass", "link_inertia", "last_link_mass", "last_link_inertia"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("max_position_error", "max_orientation_error"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {self.iterations!r}")
        if not 0.0 < self.velocity_damping <= 1.0:
            raise ValueError(f"velocity_damping must be in (0, 1], got {self.velocity_damping}")
        if not 0.0 < self.speed_scale <= 1.0:
            raise ValueError(f"speed_scale must be in (0, 1], got {self.speed_scale}")


def pose_error(p: Vec, R: Vec, p_target: Vec, R_target: Vec, max_position: float, max_angle: float) -> Vec:
    """Task-space pose error e = [p_t - p; log(R_t R^T)] in arm_base axes, each part clamped in norm (the
    cycle's own, rig/native/fdc_core.c's fdc_pose_error).

    The rotation part is the rotation vector (SO(3) log map) that turns the current orientation onto the
    target, expressed in the base axes, so that K e is a restoring wrench in the same axes as J.
    """
    return native.fdc_pose_error(p, R, p_target, R_target, max_position, max_angle)


def core_parameters(params: FdcParams) -> Vec:
    """The parameters as rig.native.FdcCore takes them (fdc_core.c's layout)."""
    p = params
    return np.array(
        [p.kp, p.ko, p.dp, p.do, p.b_max, p.a, p.iterations, p.internal_dt, p.velocity_damping,
         p.max_position_error, p.max_orientation_error, NEGLIGIBLE_DAMPING,
         float(p.speed_bound_from == "set_point")]
    )  # fmt: skip


def nominal_model(arm: ArmModel, params: FdcParams) -> pin.Model:
    """The FDC's nominal model P_m: the arm's kinematics with FZI's virtual inertias (see the module doc)."""
    model = pin.Model(arm.pin_model)
    model.gravity = pin.Motion.Zero()  # G_m cancels g_m exactly (module doc)
    last = model.njoints - 1
    controlled = model.frames[model.getFrameId(params.frame)]
    for j in range(1, model.njoints):
        if j == last:
            m, c, inertia = params.last_link_mass, controlled.placement.translation, params.last_link_inertia
        else:
            m, inertia = params.link_mass, params.link_inertia
            c = model.frames[model.getFrameId(f"dh_link_{j}")].placement.translation
        model.inertias[j] = pin.Inertia(m, np.array(c), inertia * np.eye(3))
    return model


class ForwardDynamicsController:
    """Paper eq. (5)-(6): forward dynamics control of the UR3 (see the module docstring for the choices).

    The cycle is rig/native/fdc_core.c's `fdc_step` (eq. (5) over the cycle, eq. (6)'s damping, the limits),
    run on the arrays of a `rig.native.FdcCore`: the simulated velocity, the last command and the status
    (b of eq. (6), saturated) live there."""

    def __init__(self, model: ArmModel, params: FdcParams | None = None) -> None:
        self.params = FdcParams() if params is None else params
        p = self.params
        model.frame_id(p.frame)  # raises ValueError for an unknown frame
        self.arm = model
        self.nominal = nominal_model(model, p)
        self.nq = model.nq
        frame = self.nominal.frames[self.nominal.getFrameId(p.frame)]
        if frame.parentJoint < 1:
            raise ValueError(f"frame {p.frame!r} is fixed to the base: the FDC controls a moving frame")
        limits = (model.q_min, model.q_max, p.speed_scale * model.qd_max)
        self._core = core = native.FdcCore(
            native.Chain(self.nominal), frame.parentJoint - 1, frame.placement, core_parameters(p), limits
        )
        self._step = core.step
        self._q, self._status = core.q, core.status
        self._target_p, self._target_R = core.target[:3], core.target[3:].reshape(3, 3)  # views
        self._pose = core.pose[:3], core.pose[3:].reshape(3, 3)  # views
        self._q_cmd, self._qd_cmd, self._qd_sim = core.q_cmd, core.qd_cmd, core.qd_sim
        self._started = False
        self._step_twist, self._twist_in = core.step_twist, core.twist

    @property
    def damping(self) -> float:
        """b of eq. (6) in the last step (N m s/rad)."""
        return float(self._status[0])

    @property
    def saturated(self) -> bool:
        """Whether the last step had to scale speeds down to the limits."""
        return bool(self._status[1])

    @property
    def simulated_velocity(self) -> Vec:
        """The nominal arm's joint velocity carried into the next cycle (a copy)."""
        return self._qd_sim.copy()

    @property
    def last_command(self) -> tuple[Vec, Vec] | None:
        """The last (q_cmd, qd_cmd) produced, None before `reset`/the first step."""
        if not self._started:
            return None
        return self._q_cmd.copy(), self._qd_cmd.copy()

    def reset(self, q: Vec) -> None:
        """Start from rest at the measured configuration q (the command holds q)."""
        q = self._check_q(q, "q")
        self._qd_sim[:] = 0.0
        self._q_cmd[:] = q
        self._qd_cmd[:] = 0.0
        self._started = True

    def _check_q(self, q: Vec, name: str) -> Vec:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"{name} must have shape ({self.nq},), got {q.shape}")
        if not math.isfinite(sum(q.tolist())):  # a NaN or inf anywhere: a non-finite sum
            raise ValueError(f"{name} must be finite, got {q}")
        return q

    def step(self, q_meas: Vec, target: Pose, dt: float) -> tuple[Vec, Vec]:
        """One control cycle: measured q, desired pose of the controlled frame in arm_base -> (q_cmd, qd_cmd).

        Raises ValueError, without changing any state, if q_meas, the target or dt is not finite (or has the
        wrong shape): the previous command is then in `last_command`.
        """
        q_meas = self._check_q(q_meas, "q_meas")
        p_t, R_t = target.position, target.rotation
        if (
            getattr(p_t, "shape", None) != (3,)
            or getattr(R_t, "shape", None) != (3, 3)
            or not math.isfinite(sum(p_t.tolist()) + sum(R_t.ravel().tolist()))
        ):
            raise ValueError("target must be a Pose with a finite position (3,) and rotation (3, 3)")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        if not self._started:
            self.reset(q_meas)
        return self.step_unchecked(q_meas, p_t, R_t, dt)

    def frame_pose(self, q: Vec) -> tuple[Vec, Vec]:
        """The controlled frame's (position, rotation) in arm_base at q, from the nominal model (the arm's
        kinematics). The core keeps q and these kinematics for the cycle at the same q (`step_unchecked`,
        `step_twist`), so that a caller who needs the pose too (the ArmController) pays
        for one kinematics pass a tick. The arrays are the core's, rewritten by the next call: do not modify
        them."""
        self._q[:] = q
        self._core.frame_pose()
        return self._pose

    @property
    def target_buffer(self) -> Vec:
        """The core's target array (12,), position then rotation row-major: the target the cycle steps
        towards (`step_unchecked` writes it; `step_twist` leaves the moved target there)."""
        return self._core.target

    def step_unchecked(self, q_meas: Vec, p_t: Vec, R_t: Vec, dt: float) -> tuple[Vec, Vec]:
        """Paper eq. (5)-(6) over one cycle (rig/native/fdc_core.c's fdc_step): `step` without its input
        checks, for a caller that has checked q_meas (6,) finite, the target and dt > 0 itself and has called
        `reset`. Returns new arrays (q_cmd, qd_cmd); NaN ones if the nominal inertia was not positive
        definite (only for a non-finite q, which `step` refuses; the state is left as it was) or the
        command came out non-finite."""
        self._q[:] = q_meas
        self._target_p[:] = p_t
        self._target_R[:] = R_t
        if not self._step(dt):  # the core checks the command's finiteness
            return np.full(self.nq, np.nan), np.full(self.nq, np.nan)
        return self._q_cmd.copy(), self._qd_cmd.copy()

    @property
    def twist_buffer(self) -> Vec:
        """The input array (18,) of `step_twist`: a task twist [v; w] (6, the frame's axes at the last
        `frame_pose`), then the target's position (3) and rotation row-major (9) it moves."""
        return self._twist_in

    def step_twist(self, dt: float, max_lead: float) -> tuple[Vec, Vec] | None:
        """The cycle of `step_unchecked` at the q of the last `frame_pose`, towards the target of
        `twist_buffer` moved by its twist (rig/native/fdc_core.c's fdc_step_twist; the ArmController's tick):
        the twist in base axes, R v and R w (R, p the frame's pose at the last `frame_pose`), moves the
        target over dt, to p_t + dt R v, pulled back to ``max_lead`` from p when it leads it by more (the
        target's anti-windup: a blocked or speed-limited arm does not leave it running away), and
        exp(dt R w) R_t. The moved target is in `target_buffer` afterwards (also when the command is
        refused). New arrays (q_cmd, qd_cmd), or None where the core finds the command not finite."""
        if not self._step_twist(dt, max_lead):
            return None
        return self._q_cmd.copy(), self._qd_cmd.copy()
