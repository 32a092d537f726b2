"""Paper Exp. 1 (§3.2, Fig. 7) at the control level: the arm holds its tcp still in the world while its base
heaves in z, the base motion measured by a delayed, noisy camera and estimated by the Kalman filter.

The loop, per 125 Hz tick k (t_k = k dt):

1. the camera: every 1 / camera_hz s the true base displacement is captured with Gaussian noise
   (``camera_noise_m`` per axis) and becomes available ``camera_latency_s`` later; available measurements
   are fused into `hil.estimation.kalman.BaseMotionFilter` (stamped with their capture time), whose
   prediction at t_k is the measured p_v;
2. the `ArmController` (hold task: velocity control on all six axes) turns (q, qd, F/T, p_v) into a joint
   command, streamed to the simulated UR3 (`rig.arm.sim.SimulatedArm`: servoJ's lookahead filter and the
   joint loop on the arm's dynamics), which then runs for dt at ``world_hz`` with the base's acceleration in
   its effective gravity;
3. the error is the tcp's displacement in the world from where it started, e = d(t) + p_tcp(t) - p_tcp(0)
   (the base only translates), sampled at the ticks as in the paper's ||E|| (§3.2).

This is the controller's experiment in isolation (arm, base motion, camera + filter); the full co-simulation
with vehicle, platform and logging is the scenario runner's built-in ``chicken-head`` scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from hil.control.arm_controller import ArmController, ArmControlParams, ArmInputs
from hil.control.fdc import FdcParams
from hil.estimation.kalman import BaseMotionFilter, BaseMotionFilterParams
from hil.frames import tool_weight_wrench
from rig.arm.interface import ServoJParams
from rig.arm.model import STANDARD_GRAVITY, ArmModel
from rig.arm.sim import UR3_HOME, SimulatedArm

Vec = NDArray[np.float64]


#: ur_rtde's servoJ defaults (lookahead 0.1 s, gain 300): the servo of the Exp. 1 measurements.
UR_SERVOJ = ServoJParams(lookahead=0.1, gain=300.0)

EXP1_PARAMS = ArmControlParams.for_task(
    "hold", embed_base_motion_in_target=True, fdc=FdcParams(speed_bound_from="set_point")
)
"""The controller for Exp. 1: Table 1, hold task, p_v embedded in the FDC's target and the FDC's speed bound
against the set point (docs/control.md: 2.2 mm max error here vs 9.3 mm and 174 mm without them)."""


@dataclass(frozen=True)
class ChickenHeadResult:
    """One run. t (n,) [s] at the 125 Hz ticks; base_z (n,) the true heave [m]; tcp_world (n, 3) the tcp's
    displacement in the world from its start [m]; error_xyz (n, 3) = the tcp's position error (the same, as
    the reference is the start) [m]; e_norm = ||E|| = sqrt(sum of e^2 over x, y, z and the samples) (§3.2);
    max_error the largest |e| [m]; integral_state (n, 3) the reset PI's integrator x on x, y, z [m s];
    reset_count (3,) resets per position channel; base_estimate_error (n,) the filter's p_v error in z [m].
    """

    t: Vec
    base_z: Vec
    tcp_world: Vec
    error_xyz: Vec
    e_norm: float
    max_error: float
    integral_state: Vec
    reset_count: Vec
    base_estimate_error: Vec


def heave(t: float, amplitude: float, peak_speed: float) -> tuple[float, float, float]:
    """The base's heave from its start, z = A (1 - cos w t), w = v_peak / A, and its velocity and
    acceleration: ±A about the mid position at |vz| <= v_peak, starting at rest at a turning point (the
    built-in chicken-head scenario's sinusoid, A sin(w t), shifted by a quarter period so that the run does
    not start at full speed)."""
    w = peak_speed / amplitude
    c, s = math.cos(w * t), math.sin(w * t)
    return amplitude * (1.0 - c), peak_speed * s, amplitude * w * w * c


def simulate_chicken_head(
    reset: bool,
    *,
    duration_s: float = 20.0,
    amplitude_m: float = 0.18,
    peak_speed: float = 0.18,
    params: ArmControlParams | None = None,
    servo: ServoJParams | None = None,
    camera_hz: float = 30.0,
    camera_latency_s: float = 0.05,
    camera_noise_m: float = 1.0e-4,
    world_hz: float = 1000.0,
    q0: Vec = UR3_HOME,
    seed: int = 0,
) -> ChickenHeadResult:
    """Run Exp. 1: PI + reset (``reset=True``, Table 1's d_r = 0.7) or the plain PI (d_r = 0).

    ``params``: the controller's parameters (default EXP1_PARAMS); ``reset`` sets their reset_ratio
    to 0 when False, else keeps it. ``servo``: servoJ's parameters (default UR_SERVOJ: ur_rtde's
    lookahead 0.1 s, gain 300, the values the Exp. 1 figures in docs/control.md were measured with; the
    simulated arm's own default is stiffer).
    Camera: rate, latency (capture -> available) and position noise sigma.
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    if not (math.isfinite(amplitude_m) and amplitude_m > 0.0):
        raise ValueError(f"amplitude_m must be > 0, got {amplitude_m}")
    if not (math.isfinite(peak_speed) and peak_speed > 0.0):
        raise ValueError(f"peak_speed must be > 0, got {peak_speed}")
    if not (math.isfinite(camera_hz) and camera_hz > 0.0):
        raise ValueError(f"camera_hz must be > 0, got {camera_hz}")
    if not (math.isfinite(camera_latency_s) and camera_latency_s >= 0.0):
        raise ValueError(f"camera_latency_s must be >= 0, got {camera_latency_s}")
    if not (math.isfinite(camera_noise_m) and camera_noise_m >= 0.0):
        raise ValueError(f"camera_noise_m must be >= 0, got {camera_noise_m}")
    params = EXP1_PARAMS if params is None else params
    if not reset:
        params = replace(params, reset_ratio=0.0)
    dt = params.dt
    substeps = max(1, round(world_hz * dt))
    h = dt / substeps
    model = ArmModel.ur3()
    arm = SimulatedArm(ArmModel.ur3(), q0=q0, servo=UR_SERVOJ if servo is None else servo)
    ctrl = ArmController(model, params)
    reference = model.placement(q0, "tcp")
    ctrl.reset(q0, reference)
    kf = BaseMotionFilter(BaseMotionFilterParams(meas_std_linear=max(camera_noise_m, 1e-5)))
    kf.reset(0, np.zeros(6))
    rng = np.random.default_rng(seed)
    camera_period_ns = round(1e9 / camera_hz)
    latency_ns = round(camera_latency_s * 1e9)
    pending: list[tuple[int, int, Vec]] = []  # (available, captured, displacement), in capture order
    next_capture_ns = 0
    wrench = _gripper_weight_reading(model, params)
    p0 = reference.position
    n = round(duration_s / dt)
    t = np.arange(n) * dt
    base_z, tcp_world, integral = np.empty(n), np.empty((n, 3)), np.zeros((n, 3))
    estimate_error = np.empty(n)
    position_channels = [i for i, idx in enumerate(ctrl._velocity_list) if idx < 3]
    for k in range(n):
        t_ns = round(t[k] * 1e9)
        z, _, _ = heave(t[k], amplitude_m, peak_speed)
        while next_capture_ns <= t_ns:  # the camera's frames up to now, each available after the latency
            z_c = heave(next_capture_ns * 1e-9, amplitude_m, peak_speed)[0]
            d = np.zeros(6)
            d[:3] = rng.normal(0.0, camera_noise_m, 3)
            d[2] += z_c
            pending.append((next_capture_ns + latency_ns, next_capture_ns, d))
            next_capture_ns += camera_period_ns
        while pending and pending[0][0] <= t_ns:
            _, captured, d = pending.pop(0)
            kf.update(captured, d)
        p_v = kf.predict(t_ns).position
        state = arm.read()
        R_tcp = model.placement(state.q, "tcp").rotation
        cmd = ctrl.step(ArmInputs(t[k], state.q, state.qd, wrench(R_tcp), p_v))
        if cmd.fault is not None:
            raise RuntimeError(f"the controller faulted at t = {t[k]:.3f} s: {cmd.fault}")
        p_tcp = model.placement(state.q, "tcp").position
        base_z[k] = z
        tcp_world[k] = p_tcp - p0
        tcp_world[k, 2] += z
        estimate_error[k] = p_v[2] - z
        integral[k, : len(position_channels)] = ctrl.reset_pi.integral[position_channels]
        arm.servo(cmd.q, cmd.qd)
        for j in range(substeps):
            a_z = heave(t[k] + j * h, amplitude_m, peak_speed)[2]
            arm.set_base_gravity(np.array([0.0, 0.0, -STANDARD_GRAVITY - a_z]))
            arm.step(h)
    error = tcp_world
    return ChickenHeadResult(
        t=t,
        base_z=base_z,
        tcp_world=tcp_world,
        error_xyz=error,
        e_norm=float(np.sqrt(np.sum(error * error))),
        max_error=float(np.max(np.linalg.norm(error, axis=1))),
        integral_state=integral,
        reset_count=ctrl.reset_pi.reset_count[position_channels],
        base_estimate_error=estimate_error,
    )


def _gripper_weight_reading(model: ArmModel, params: ArmControlParams) -> Callable[[Vec], Vec]:
    """The F/T reading of the gripper's weight alone (free space), as a function of the tcp's rotation."""
    tool = model.tool
    R_tcp_ft = (tool.tcp.inverse() @ tool.ft_sensor).rotation

    def reading(R_tcp: Vec) -> Vec:
        return tool_weight_wrench(params.ft_load_mass, params.ft_load_com, R_tcp @ R_tcp_ft, params.gravity)

    return reading
