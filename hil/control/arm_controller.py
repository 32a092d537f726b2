"""The arm's task-space position-force controller at 125 Hz (paper §2.2, Fig. 4).

One tick (``ArmController.step``):

1. Guard: a NaN or infinite joint reading, wrench, base motion or reference is a fault: the last safe
   command is held (its q, with qd = 0: the servo holds position) and ``ArmCommand.fault`` says why. No
   controller state advances on a faulty tick.
2. F/T: the raw sensor wrench minus bias and the gripper's weight (``hil.frames.compensate_ft``, applied
   as its linear map in the up axis, sampled once), negated to the wrench the arm applies on the
   environment (``wrench_on_environment``), moved to the task frame at the tcp (§2.1,
   ``wrench_to_task_frame`` of the fixed sensor -> tcp mounting, its matrix built once): f_m. Gravity's
   direction comes from the nominal base's tilt (``nominal_base_rpy``), the measured base rotation and the
   arm's FK.
3. Reference: the held contact pose (nominal arm_base frame) embedded with the measured base motion p_v
   (``base_stabilised_reference``, the chicken-head stabilisation); pose error e = [p_des - p_tcp;
   log(R_des R_tcp^T)] in arm_base axes, rotated into the task axes (the tcp's axes: tRb = eRb, §2.1).
4. Velocity-controlled axes (default x, y, yaw): v_p = ResetPI(e) (eq. (2)-(3)).
   Force-controlled axes (default z, roll, pitch): v_f = Σ Admittance(f_m, p_o) (eq. (4)). With
   ``admittance_displacement="measured"`` (default) p_o = e_lin and the admittance alone moves these axes;
   with ``"tracked"`` the admittance integrates its own displacement x_a (= -p_o, the compliant offset of
   the reference) and the reset PI also runs on the force axes, on e + x_a: the admittance sets where the
   contact should be, the PI makes the arm track it as on the velocity axes.
5. The task twist v_p + v_f, in arm_base axes, integrates a target tcp pose (its position kept within
   ``max_target_lead`` of the measured tcp, so that a blocked or speed-limited arm does not wind the target
   up); the ForwardDynamicsController (eq. (5)-(6)) turns the target into the joint command (the
   integration and the FDC's cycle are one call into its compiled core, ``step_twist``). With
   ``embed_base_motion_in_target`` the target is also carried along with the measured base
   motion (``follow_base_motion``): p_v is embedded in the trajectory the FDC tracks, and the PI and the
   admittance only correct what remains (the chicken-head stabilisation at the position level); with
   ``embed_reference_motion_in_target`` it is carried along with each new contact reference too
   (``follow_reference_motion``: Fig. 4's reference trajectory, e.g. the valve's turn), extrapolated
   ``reference_lead_s`` ahead (the feedforward of a planned reference through the loop's lag).
   docs/control.md has the reasoning and the measurements; all four are off by default, on in the scenario
   runner.

Defaults are Table 1. Not in Table 1, our choices: the reset band's h = 0.016 s (two ticks: the §2.2
rule h = loop dead time; a command computed at tick k reaches the servo at k + 1 and shows in the
measurement at k + 2), the ė filter time constant 0.02 s, d_r and gamma applied to both the position and
the orientation channels (Table 1 lists each once), PI output limits 0.25 m/s and 1 rad/s, f_r = 0 (the
gripper holds the valve: the admittance keeps the contact free of force on z, roll, pitch). The FDC runs
with FdcParams' defaults.
"""

from __future__ import annotations

import math
import operator
import struct
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from hil.control.admittance import Admittance
from hil.control.fdc import FdcParams, ForwardDynamicsController
from hil.control.reset import (
    RESET_RULES,
    ResetPI,
    follow_base_motion_values,
    follow_reference_motion_values,
    rpy_matrix,
    stabilised_reference_values,
)
from hil.frames import Pose, compensate_ft, wrench_on_environment, wrench_to_task_frame
from hil.getters import tuple_getter
from rig import vec3
from rig.arm.model import GRIPPER_BODY_HEIGHT, GRIPPER_MASS, ArmModel
from rig.vec3 import mmt, mtv, rotation_vector, rpy_rows  # the tick's: one lookup fewer a call

Vec = NDArray[np.float64]

#: Which task axes are force- and which velocity-controlled, [x, y, z, roll, pitch, yaw] at the contact.
#: valve: §2.2 / Table 1 (fu = [0 0 1 1 1 0], vu = [1 1 0 0 0 1]); hold and pendulum: the contact point
#: is held in place on all six axes (Exp. 1 holds the tcp; Exp. 2 holds the pendulum and measures, not
#: controls, the restoring force).
TASK_AXES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "valve": ((0.0, 0.0, 1.0, 1.0, 1.0, 0.0), (1.0, 1.0, 0.0, 0.0, 0.0, 1.0)),
    "hold": ((0.0,) * 6, (1.0,) * 6),
    "pendulum": ((0.0,) * 6, (1.0,) * 6),
}

ADMITTANCE_DISPLACEMENTS = ("measured", "tracked")

_SHAPE_6 = (6,)
# native doubles into the bytearrays behind the tick's numpy inputs (exact: float64 both ways)
_pack_9_floats = struct.Struct("@9d").pack_into
_pack_18_floats = struct.Struct("@18d").pack_into


@dataclass(frozen=True)
class ArmControlParams:
    """The arm controller's parameters; defaults are the paper's Table 1 (see the module doc for the rest)."""

    dt: float = 1.0 / 125.0
    # reset PI (Table 1: kp 20, ip 2, dr 0.7 position; ko 2, io 1, gamma 1e-4 orientation)
    pi_kp_position: float = 20.0
    pi_ki_position: float = 2.0
    pi_kp_orientation: float = 2.0
    pi_ki_orientation: float = 1.0
    reset_ratio: float = 0.7
    reset_band_gamma: float = 1e-4
    reset_band_h: float = 0.016
    reset_rule: str = "entry"  # or "every_tick" (hil.control.reset)
    derivative_tau: float = 0.02
    max_linear_speed: float = 0.25
    max_angular_speed: float = 1.0
    max_target_lead: float = 0.05  # [m] how far the integrated target may run ahead of the measured tcp
    # §2.2 chicken-head stabilisation at the position level: the target the FDC tracks moves with the
    # measured base motion p_v (False: p_v enters only the error of the PI / admittance). Off by default
    # until the runner's chain is settled: it passes p_v's estimation noise into the target (docs/control.md)
    embed_base_motion_in_target: bool = False
    # Fig. 4's reference trajectory at the position level: the target the FDC tracks moves with each new
    # contact reference (the valve's turn, the pendulum's push). False: the reference's motion enters only
    # the error, and the PI must make it from an error (0.25 rad of yaw lag in the valve's turn)
    embed_reference_motion_in_target: bool = False
    # [s] with embed_reference_motion_in_target: the target is carried with the reference extrapolated this
    # far ahead (its velocity from the last two references), the feedforward of a planned, smooth reference
    # through the loop's lag (the runner: servoJ's ramp lag lookahead + time plus the two ticks of dead
    # time, docs/control.md); 0: carried with the reference itself
    reference_lead_s: float = 0.0
    # how eq. (4)'s displacement -p_o reaches the force axes: "measured" = p_o is the pose error e_lin to
    # the stabilised reference (the tcp's offset, the servo's lag included), the admittance alone moves the
    # force axes; "tracked" = the admittance integrates its own displacement x_a (the compliant offset of
    # the reference) and the reset PI tracks reference + x_a on the force axes as on the velocity axes
    # (docs/control.md: the servo's lag then no longer passes uncorrected to the contact)
    admittance_displacement: str = "measured"
    # admittance (Table 1: mp 2 kg, dp 350 N s/m, kp 250 N/m; mo 0.2, do 7, ko 0)
    adm_mass_position: float = 2.0
    adm_damping_position: float = 350.0
    adm_stiffness_position: float = 250.0
    adm_mass_orientation: float = 0.2
    adm_damping_orientation: float = 7.0
    adm_stiffness_orientation: float = 0.0
    reference_wrench: tuple[float, ...] = (0.0,) * 6
    # task axes (valve default); entries 0 or 1, an axis in neither set is held still
    force_axes: tuple[float, ...] = TASK_AXES["valve"][0]
    velocity_axes: tuple[float, ...] = TASK_AXES["valve"][1]
    # F/T: bias (sensor frame) and the load beyond the sensor (the gripper; com in the sensor frame)
    ft_bias: tuple[float, ...] = (0.0,) * 6
    ft_load_mass: float = GRIPPER_MASS
    ft_load_com: tuple[float, ...] = (0.0, 0.0, 0.5 * GRIPPER_BODY_HEIGHT)
    gravity: float = 9.81
    nominal_base_rpy: tuple[float, ...] = (0.0, 0.0, 0.0)  # nominal arm_base axes in the z-up world
    fdc: FdcParams = field(default_factory=FdcParams)

    def __post_init__(self) -> None:
        positive = ("dt", "reset_band_gamma", "max_linear_speed", "max_angular_speed", "max_target_lead")
        positive += ("adm_mass_position", "adm_damping_position", "adm_mass_orientation")
        positive += ("adm_damping_orientation",)
        vectors = {"reference_wrench": 6, "force_axes": 6, "velocity_axes": 6, "ft_bias": 6}
        vectors |= {"ft_load_com": 3, "nominal_base_rpy": 3}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("embed_base_motion_in_target", "embed_reference_motion_in_target"):
                if not isinstance(value, bool):
                    raise ValueError(f"{f.name} must be a bool, got {value!r}")
            elif f.name == "admittance_displacement":
                if value not in ADMITTANCE_DISPLACEMENTS:
                    raise ValueError(
                        f"admittance_displacement must be one of {ADMITTANCE_DISPLACEMENTS}, got {value!r}"
                    )
            elif f.name == "reset_rule":
                if value not in RESET_RULES:
                    raise ValueError(f"reset_rule must be one of {RESET_RULES}, got {value!r}")
            elif f.name == "fdc":
                if not isinstance(value, FdcParams):
                    raise ValueError(f"fdc must be an FdcParams, got {type(value).__name__}")
                if value.frame != "tcp":  # the FDC's core integrates the target in its frame's axes
                    raise ValueError(
                        f"fdc.frame must be 'tcp' (the target is the tcp pose), got {value.frame!r}"
                    )
            elif f.name in vectors:
                arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
                if arr is None or arr.shape != (vectors[f.name],) or not np.isfinite(arr).all():
                    raise ValueError(f"{f.name} must be {vectors[f.name]} finite numbers, got {value!r}")
                object.__setattr__(self, f.name, tuple(float(x) for x in arr))
            else:
                if not _is_numeric(value) or np.ndim(value) != 0 or not math.isfinite(float(value)):
                    raise ValueError(f"{f.name} must be a finite number, got {value!r}")
                if float(value) < 0.0 or (f.name in positive and float(value) == 0.0):
                    raise ValueError(
                        f"{f.name} must be {'> 0' if f.name in positive else '>= 0'}, got {value}"
                    )
        if self.reset_ratio > 1.0:
            raise ValueError(f"reset_ratio (d_r) must lie in [0, 1], got {self.reset_ratio}")
        for name in ("force_axes", "velocity_axes"):
            if any(a not in (0.0, 1.0) for a in getattr(self, name)):
                raise ValueError(f"{name} entries must be 0 or 1, got {getattr(self, name)}")
        both = [i for i in range(6) if self.force_axes[i] and self.velocity_axes[i]]
        if both:
            raise ValueError(f"force_axes and velocity_axes overlap on axes {both}")

    @classmethod
    def for_task(cls, task: str, **overrides: object) -> ArmControlParams:
        """Table 1 defaults with the task axes of ``task`` (a key of TASK_AXES) and any field overridden."""
        if task not in TASK_AXES:
            raise ValueError(f"task must be one of {sorted(TASK_AXES)}, got {task!r}")
        force_axes, velocity_axes = TASK_AXES[task]
        return cls(**({"force_axes": force_axes, "velocity_axes": velocity_axes} | overrides))


def _is_numeric(value: object) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


@dataclass(slots=True)  # slots: cheaper to build and read on the 125 Hz path
class ArmInputs:
    """One tick's measurements (arm_base frame unless said otherwise).

    t [s]; q, qd (6,) joint readings; wrench_ft (6,) the raw F/T reading in the sensor frame; base_motion
    (6,) = [xyz; rpy] the estimated pose of the current arm_base in its nominal pose (p_v of §2.2);
    reference: a new contact-pose reference in the nominal arm_base frame (None: keep the last one).
    """

    t: float
    q: Vec
    qd: Vec
    wrench_ft: Vec
    base_motion: Vec
    reference: Pose | None = None


@dataclass(slots=True)  # slots: cheaper to build and read on the 125 Hz path
class ArmCommand:
    """The joint command for a 125 Hz servo; ``fault`` is None, or why the last safe command is held."""

    q: Vec
    qd: Vec
    fault: str | None = None


class ArmController:
    """Reset PI (eq. (2)-(3)) + admittance (eq. (4)) in the task space, FDC (eq. (5)-(6)) to joints."""

    def __init__(self, model: ArmModel, params: ArmControlParams | None = None) -> None:
        self.model = model
        self.params = p = ArmControlParams() if params is None else params
        self.dt = p.dt
        self._velocity_idx = np.flatnonzero(np.asarray(p.velocity_axes) > 0.0)
        self._force_idx = np.flatnonzero(np.asarray(p.force_axes) > 0.0)
        self._tracked = p.admittance_displacement == "tracked"
        # the PI's channels: the velocity axes, then (tracked) the force axes
        pi_idx = self._velocity_idx
        if self._tracked:
            pi_idx = np.concatenate([self._velocity_idx, self._force_idx])
        # (no channel: one idle channel, never stepped; ResetPI needs at least one)
        angular = pi_idx >= 3 if len(pi_idx) else np.zeros(1, dtype=bool)
        self.reset_pi = ResetPI(
            kp=np.where(angular, p.pi_kp_orientation, p.pi_kp_position),
            ki=np.where(angular, p.pi_ki_orientation, p.pi_ki_position),
            d_r=p.reset_ratio,
            h=p.reset_band_h,
            gamma=p.reset_band_gamma,
            dt=p.dt,
            n_axes=max(len(pi_idx), 1),
            derivative_tau=p.derivative_tau,
            u_max=np.where(angular, p.max_angular_speed, p.max_linear_speed),
            reset_rule=p.reset_rule,
        )
        self.admittance = Admittance(
            [p.adm_mass_position] * 3 + [p.adm_mass_orientation] * 3,
            [p.adm_damping_position] * 3 + [p.adm_damping_orientation] * 3,
            [p.adm_stiffness_position] * 3 + [p.adm_stiffness_orientation] * 3,
            p.dt,
            reference_wrench=p.reference_wrench,
            selection=p.force_axes,
        )
        self._has_force_axes = any(p.force_axes)
        self._velocity_list = self._velocity_idx.tolist()
        self._pi_list = pi_idx.tolist()
        self._force_list = self._force_idx.tolist() if self._tracked else []
        # the PI's errors taken from the pose error (and x_a), and its outputs added into the twist, by
        # itemgetters: one call each instead of a loop over the axes; the output slot of each task axis when
        # the PI runs on all six (the tracked admittance), else None (the loop adds the channels)
        self._take_velocity = tuple_getter(self._velocity_list)
        self._take_force = tuple_getter(self._force_list)
        every_axis = sorted(self._pi_list) == list(range(6))
        slots = [self._pi_list.index(i) for i in range(6)] if every_axis else None
        self._pi_output_of_axis = tuple_getter(slots) if slots is not None else None
        self.fdc = ForwardDynamicsController(model, p.fdc)
        tool = model.tool
        tool0_ft = tool.ft_sensor if tool is not None else Pose()
        tool0_tcp = tool.tcp if tool is not None else Pose()
        tcp_ft = tool0_tcp.inverse() @ tool0_ft  # the sensor in the task (tcp) frame, fixed
        # §2.1 composed once into one affine map of the tick's two varying inputs (numpy's per-call cost
        # dominates 6-vectors): f_m = X N (raw - bias - W u_s), with X the sensor -> tcp map of
        # wrench_to_task_frame, N = wrench_on_environment (f_e = -f_s), W the tool-weight map of compensate_ft
        # and u_s the world's up axis in sensor axes, u_s = R_tf^T (R_tcp^T up). So
        # f_m = [X N, -X N W R_tf^T] [raw; R_tcp^T up] - X N bias. X N is wrench_to_task_frame of N's columns.
        XN = wrench_to_task_frame(wrench_on_environment(np.eye(6)), tcp_ft.rotation, tcp_ft.position)
        W = _gravity_wrench_map(p.ft_load_mass, np.array(p.ft_load_com), p.gravity)
        # with the bias as a last column: f_m = ft_map [raw; u_tcp; 1], u_tcp = R_tcp^T up
        self._ft_map = np.hstack([XN, -XN @ W @ tcp_ft.rotation.T, (-XN @ np.array(p.ft_bias))[:, None]])
        # [raw; u_tcp; 1] lives in a bytearray: the tick writes its nine floats with one struct.pack_into, a
        # third of the cost of numpy's conversion of a Python sequence into an array slice
        self._ft_in_bytes = bytearray(10 * 8)
        self._ft_in = np.frombuffer(self._ft_in_bytes, dtype=np.float64)
        self._ft_in[9] = 1.0
        R_wn = rpy_matrix(np.array(p.nominal_base_rpy))
        self._world_z_in_nominal = None if np.allclose(R_wn, np.eye(3)) else R_wn[2].tolist()
        # the parameters the tick reads, as attributes (one lookup each instead of two)
        self._embed_base_motion = p.embed_base_motion_in_target
        self._embed_reference_motion = p.embed_reference_motion_in_target
        self._max_target_lead = p.max_target_lead
        # the FDC's input (the twist and the target it moves, one struct.pack_into a tick, as the F/T input)
        # and the core's target array it leaves the moved target in
        self._fdc_target = self.fdc.target_buffer
        self._twist_in = self.fdc.twist_buffer
        self.reference: Pose | None = None
        self._target_p: list[float] | None = None  # the integrated target tcp pose, floats (see `target`)
        self._target_R: vec3.M3 | None = None
        self._last_safe: ArmCommand | None = None
        # diagnostics of the last good tick, for logging
        self.f_m = np.zeros(6)  # measured wrench in the task frame
        self.error_task = [0.0] * 6  # pose error in task axes [linear; angular]
        self.fault_count = 0

    def reset(self, q: Vec, reference: Pose) -> None:
        """Start at joint configuration q with the contact-pose reference (tcp in the nominal arm_base)."""
        q = np.array(q, dtype=np.float64)
        if q.shape != (self.model.nq,) or not np.isfinite(q).all():
            raise ValueError(f"q must be {self.model.nq} finite numbers, got {q}")
        if not (np.isfinite(reference.position).all() and np.isfinite(reference.rotation).all()):
            raise ValueError("reference must be a finite Pose")
        self._set_reference(reference)
        self._led_p, self._led_R = self._reference_p, self._reference_R
        self._reference_t: float | None = None
        tcp = self.model.placement(q, "tcp")
        self._target_p, self._target_R = tcp.position.tolist(), vec3.mat(tcp.rotation)
        self.reset_pi.clear()
        self.admittance.clear()
        self.fdc.reset(q)
        self._last_safe = ArmCommand(q.copy(), np.zeros(self.model.nq), None)
        self._base_prev = None
        self.fault_count = 0

    @property
    def target(self) -> Pose | None:
        """The target tcp pose (arm_base) the FDC tracked on the last tick (its state after `reset`), built
        on each access from the floats the tick integrates; None before `reset`."""
        if self._target_p is None:
            return None
        return vec3.pose(self._target_p, self._target_R)

    def _set_reference(self, reference: Pose) -> None:
        self.reference = reference
        self._reference_p, self._reference_R = vec3.vec(reference.position), vec3.mat(reference.rotation)

    def _led_reference(self, p_now: vec3.V3, R_now: vec3.M3, t: float) -> tuple[vec3.V3, vec3.M3]:
        """The new reference extrapolated ``reference_lead_s`` ahead along its motion since the previous
        one (a first-order hold: p + s (p - p_prev), exp(s log(R R_prev^T)) R, s = lead / interval)."""
        lead, t_prev = self.params.reference_lead_s, self._reference_t
        if lead == 0.0 or t_prev is None or t <= t_prev:
            return p_now, R_now
        s = lead / (t - t_prev)
        p0 = self._reference_p
        p = [p_now[i] + s * (p_now[i] - p0[i]) for i in range(3)]
        w = vec3.rotation_vector(vec3.mmt(R_now, self._reference_R))
        return p, vec3.mm(vec3.exp3((s * w[0], s * w[1], s * w[2])), R_now)

    def _hold(self, fault: str) -> ArmCommand:
        self.fault_count += 1
        held = self._last_safe
        return ArmCommand(held.q.copy(), np.zeros_like(held.qd), fault)

    def step(self, inputs: ArmInputs) -> ArmCommand:
        """One 125 Hz tick: measurements in, joint command out (never NaN: faults hold the last command).

        Written for speed (the tick bounds the run's real-time factor): numpy's per-call overhead (~1-2 us
        here) dominates 3- and 6-vectors, so numpy does only the F/T map's matrix product and holds the FDC's
        arrays (read with tolist, written with struct.pack_into); the FDC's core integrates the target with
        its cycle (one call); the rest is Python floats (rig.vec3's tuples), and no Pose or array is built on
        the way.
        """
        if self._last_safe is None:
            raise RuntimeError("ArmController.reset(q, reference) must be called before step()")
        q, qd, wrench, base = inputs.q, inputs.qd, inputs.wrench_ft, inputs.base_motion
        if q.shape != _SHAPE_6 or qd.shape != _SHAPE_6 or wrench.shape != _SHAPE_6 or base.shape != _SHAPE_6:
            raise ValueError("q, qd, wrench_ft and base_motion must have shape (6,)")
        wrench_values, base_values = wrench.tolist(), base.tolist()
        # one sum propagates any NaN/inf of the four readings (the cheap test of every good tick; the builtin
        # sum, not math.fsum, which raises on inf + -inf instead of returning NaN)
        if not math.isfinite(sum(q.tolist()) + sum(qd.tolist()) + sum(wrench_values) + sum(base_values)):
            return self._hold(_which_not_finite(inputs))
        ref = inputs.reference
        if ref is not None:
            ref_p, ref_R = ref.position.tolist(), ref.rotation.ravel().tolist()
            if not math.isfinite(sum(ref_p) + sum(ref_R)):
                return self._hold("reference is not finite")

        # the tcp pose from the FDC's kinematics pass at q (kept for the FDC's cycle below: q is given once)
        fdc = self.fdc
        p_tcp_arr, R_tcp_arr = fdc.frame_pose(q)
        p_tcp, R_tcp = p_tcp_arr.tolist(), R_tcp_arr.ravel().tolist()
        d = base_values[:3]
        R_nb = rpy_rows(base_values[3], base_values[4], base_values[5])  # arm_base axes in the nominal ones
        if self._embed_base_motion:
            # the target keeps its pose relative to the world-fixed reference as the base moves under it
            if self._base_prev is not None:
                d_prev, R_prev = self._base_prev
                self._target_p, self._target_R = follow_base_motion_values(
                    self._target_p, self._target_R, d_prev, R_prev, d, R_nb
                )
            self._base_prev = (d, R_nb)
        if ref is not None:
            if self._embed_reference_motion:
                # the target keeps its offset from the stabilised (led) reference as the reference moves
                # (Fig. 4)
                led_p, led_R = self._led_reference(ref_p, ref_R, inputs.t)
                self._target_p, self._target_R = follow_reference_motion_values(
                    self._target_p, self._target_R, self._led_p, self._led_R, led_p, led_R, d, R_nb,
                )  # fmt: skip
                self._led_p, self._led_R = led_p, led_R
            self.reference = ref
            self._reference_p, self._reference_R = ref_p, ref_R
            self._reference_t = inputs.t

        # F/T -> f_m in the task frame (§2.1; the composed map of __init__), with the world's up axis in the
        # tcp axes, u = R_tcp^T R_nb^T z_nominal
        up = R_nb[6:9] if self._world_z_in_nominal is None else mtv(R_nb, self._world_z_in_nominal)
        _pack_9_floats(self._ft_in_bytes, 0, *wrench_values, *mtv(R_tcp, up))  # [raw; u_tcp] of _ft_in
        f_m = self._ft_map.dot(self._ft_in)  # the method: less fixed cost per call than np.dot or the @ ufunc

        # the pose error to the base-stabilised reference (the FDC's e, arm_base axes), in task (tcp) axes
        p_des, R_des = stabilised_reference_values(self._reference_p, self._reference_R, d, R_nb)
        e_lin = mtv(R_tcp, (p_des[0] - p_tcp[0], p_des[1] - p_tcp[1], p_des[2] - p_tcp[2]))
        error = e_lin + mtv(R_tcp, rotation_vector(mmt(R_des, R_tcp)))

        # eq. (4) on the force axes, eq. (2)-(3) on the velocity axes: the task twist (Python floats)
        if self._has_force_axes:
            # p_o = e_lin, or (tracked) None: the admittance integrates its own displacement x_a
            twist = self.admittance.step_values(f_m.tolist(), None if self._tracked else e_lin)
        else:
            twist = [0.0] * 6
        if self._pi_list:
            pi_error = self._take_velocity(error)
            if self._force_list:  # tracked: on the force axes the PI tracks reference + x_a (x_a = -p_o)
                take = self._take_force
                pi_error += tuple(map(operator.add, take(error), take(self.admittance.displacement_values())))
            u = self.reset_pi.step_values(pi_error)
            if (output_of_axis := self._pi_output_of_axis) is not None:
                twist = list(map(operator.add, twist, output_of_axis(u)))
            else:
                for i, v in zip(self._pi_list, u, strict=True):
                    twist[i] += v

        # the twist moves the target tcp pose (in arm_base axes, R_tcp (v; w) dt, within max_target_lead of
        # the tcp) and the FDC tracks it: one call (ForwardDynamicsController.step_twist), the moved target
        # read back for the next tick
        _pack_18_floats(self._twist_in, 0, *twist, *self._target_p, *self._target_R)
        command = fdc.step_twist(self.dt, self._max_target_lead)  # at the q of frame_pose above
        target = self._fdc_target.tolist()
        self._target_p, self._target_R = target[:3], target[3:]
        if command is None:
            return self._hold("FDC produced a non-finite command")
        q_cmd, qd_cmd = command
        self.f_m = f_m
        self.error_task = error
        self._last_safe = cmd = ArmCommand(q_cmd, qd_cmd, None)
        return cmd


def _gravity_wrench_map(mass: float, com: Vec, g: float) -> Vec:
    """The 6x3 map W with compensate_ft(raw, bias, mass, com, R, g) = raw - bias - W (R^T e_z).

    The tool-gravity compensation of hil.frames.compensate_ft is linear in the world's up axis expressed
    in the sensor frame, u = R^T e_z; W is sampled from that one implementation with three rotations whose
    up axis in the sensor frame is each coordinate axis, so that the tick can apply it as one matmul
    (compensate_ft's input checks cost ~40 us a call here).
    """
    zero = np.zeros(6)
    W = np.empty((6, 3))
    for j in range(3):
        u = np.zeros(3)
        u[j] = 1.0
        a = np.zeros(3)
        a[(j + 1) % 3] = 1.0  # any unit vector orthogonal to u
        R = np.vstack([a, np.cross(u, a), u])  # rows: R^T e_z = third row^T = u, det = +1
        W[:, j] = -compensate_ft(zero, zero, mass, com, R, g)
    return W


def _which_not_finite(inputs: ArmInputs) -> str:
    bad = [
        name
        for name in ("q", "qd", "wrench_ft", "base_motion")
        if not np.isfinite(getattr(inputs, name)).all()
    ]
    return f"non-finite {', '.join(bad)} at t = {inputs.t:.3f} s: holding the last safe command"
