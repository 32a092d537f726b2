"""AuvVehicle: the project's AUV FMU (paper eq. (13)) with a 33 Hz station-keeping / trajectory controller.

The controller is a PID on the pose error with feed-forward, producing the body-frame control wrench tau_r:

    a_cmd = a_d + k_d (v_d - v) + k_p e + k_i int(e)      (world axes, per axis; likewise for the attitude)
    tau_r = sat( M_diag R^T a_cmd + R^T [0, 0, W - B] )     (body axes; M_diag = rigid-body + added mass)

The reference velocity and acceleration v_d, a_d are finite differences of the setpoints it is given (samples
of the planner's quartic spline). The gains put the three closed-loop poles of each axis at -bandwidth
(k_p = 3 w^2, k_d = 3 w, k_i = w^3), on the model's diagonal inertia. The net weight W - B is fed forward; the
damping, Coriolis and restoring moments are left to the PID. Saturation is per body axis, with conditional
integration (the integrator holds while any axis saturates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fmus.auv import MAPPING, ParameterSet, parameter_set
from fmus.build import ensure_built
from hil.frames import Pose
from rig import vec3
from vehicle_models.base import VehicleInputs, VehicleState
from vehicle_models.fmu import FmuVehicle

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class StationKeepingParams:
    """Bandwidth of the pose loops and the per-axis thrust limits of the body-frame wrench."""

    bandwidth_rad_s: float = 1.5
    max_force_n: float = 3000.0
    max_torque_nm: float = 1500.0

    def __post_init__(self) -> None:
        for name in ("bandwidth_rad_s", "max_force_n", "max_torque_nm"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be > 0 and finite, got {value}")


class StationKeepingController:
    """PID with feed-forward on the body-frame wrench, thrust saturation; follows a setpoint pose over time.

    inertia: the diagonal of M = M_RB + M_A in body axes (kg, kg m^2); net_weight: W - B in N (> 0 sinks).
    """

    def __init__(self, inertia: Vec, net_weight: float, params: StationKeepingParams) -> None:
        inertia = np.asarray(inertia, dtype=float)
        if inertia.shape != (6,) or not np.all(inertia > 0):
            raise ValueError(f"inertia must be 6 positive numbers, got {inertia}")
        if not math.isfinite(net_weight):
            raise ValueError(f"net_weight must be finite, got {net_weight}")
        self.inertia = inertia
        self.net_weight = float(net_weight)
        self.params = params
        w = params.bandwidth_rad_s
        self.kp, self.kd, self.ki = 3 * w * w, 3 * w, w**3
        self._inertia = tuple(inertia.tolist())
        self._limit = (float(params.max_force_n),) * 3 + (float(params.max_torque_nm),) * 3
        self.saturated = False
        self.reset(Pose())

    def reset(self, setpoint: Pose) -> None:
        """Forget the integrators and the setpoint history; hold ``setpoint``."""
        self._integral = (0.0,) * 6
        self._last_setpoint = setpoint
        self._last_position = setpoint.position.tolist()
        self._last_velocity = (0.0,) * 6
        self._have_history = False
        self._held_turn: vec3.V3 | None = None  # log(R_d R_d^T) of the setpoint held since the last step

    def update(self, dt: float, state: VehicleState, setpoint: Pose | None) -> Vec:
        """The control wrench [f; tau] (body axes x fwd, y left, z up) for the next ``dt`` seconds.

        On Python floats (33 Hz, 6-vectors: numpy's per-call cost was most of the step), the law of the
        module docstring with the operations of its numpy form in their order, so the same numbers (tested
        against that form to the bit); the two rotation products stay numpy's (its 3x3 matrix product
        rounds differently from a sum of products). The 6-vectors are written out component by component:
        a comprehension over six floats costs more than its arithmetic."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0 and finite, got {dt}")
        if setpoint is None:
            setpoint = self._last_setpoint
        R_d = setpoint.rotation
        held = self._have_history and setpoint is self._last_setpoint  # checked when it was new
        if held:
            position_d = self._last_position
        else:
            position_d = setpoint.position.tolist()
            if not _finite(position_d + R_d.ravel().tolist()):
                raise ValueError("setpoint pose contains NaN or inf")
            self._held_turn = None
        xd, yd, zd = position_d
        # reference velocity v_d and acceleration a_d from the setpoint sequence (world axes)
        if self._have_history:
            lx, ly, lz = self._last_position
            if not held:
                tx, ty, tz = vec3.rotation_vector((R_d @ self._last_setpoint.rotation.T).ravel().tolist())
            else:  # log(R_d R_d^T) of a held setpoint (Poses are immutable): computed at its first repeat
                if self._held_turn is None:
                    self._held_turn = vec3.rotation_vector((R_d @ R_d.T).ravel().tolist())
                tx, ty, tz = self._held_turn
            velocity_d = ((xd - lx) / dt, (yd - ly) / dt, (zd - lz) / dt, tx / dt, ty / dt, tz / dt)
            v0, v1, v2, v3, v4, v5 = velocity_d
            u0, u1, u2, u3, u4, u5 = self._last_velocity
            a0, a1, a2 = (v0 - u0) / dt, (v1 - u1) / dt, (v2 - u2) / dt
            a3, a4, a5 = (v3 - u3) / dt, (v4 - u4) / dt, (v5 - u5) / dt
        else:
            velocity_d = (0.0,) * 6
            v0 = v1 = v2 = v3 = v4 = v5 = a0 = a1 = a2 = a3 = a4 = a5 = 0.0
        self._last_setpoint, self._last_position = setpoint, position_d
        self._last_velocity, self._have_history = velocity_d, True

        R = state.pose.rotation
        x, y, z = state.pose.position.tolist()
        e0, e1, e2 = xd - x, yd - y, zd - z
        e3, e4, e5 = vec3.rotation_vector((R_d @ R.T).ravel().tolist())
        i0, i1, i2, i3, i4, i5 = self._integral
        if not self.saturated:  # conditional integration
            i0, i1, i2 = i0 + e0 * dt, i1 + e1 * dt, i2 + e2 * dt
            i3, i4, i5 = i3 + e3 * dt, i4 + e4 * dt, i5 + e5 * dt
            self._integral = (i0, i1, i2, i3, i4, i5)
        w0, w1, w2, w3, w4, w5 = state.twist.tolist()
        kp, kd, ki = self.kp, self.kd, self.ki
        # a_cmd = a_d + k_d (v_d - v) + k_p e + k_i int(e), then M_diag R^T a_cmd + R^T [0, 0, W - B]
        R_rows = R.ravel().tolist()
        bx, by, bz = vec3.mtv(R_rows, (
            a0 + kd * (v0 - w0) + kp * e0 + ki * i0,
            a1 + kd * (v1 - w1) + kp * e1 + ki * i1,
            a2 + kd * (v2 - w2) + kp * e2 + ki * i2,
        ))  # fmt: skip
        cx, cy, cz = vec3.mtv(R_rows, (
            a3 + kd * (v3 - w3) + kp * e3 + ki * i3,
            a4 + kd * (v4 - w4) + kp * e4 + ki * i4,
            a5 + kd * (v5 - w5) + kp * e5 + ki * i5,
        ))  # fmt: skip
        gx, gy, gz = vec3.mtv(R_rows, (0.0, 0.0, self.net_weight))  # hold the net weight (world +z is up)
        m0, m1, m2, m3, m4, m5 = self._inertia
        f0, f1, f2, f3, f4, f5 = m0 * bx + gx, m1 * by + gy, m2 * bz + gz, m3 * cx, m4 * cy, m5 * cz
        # per-axis saturation: min(max()) keeps a NaN, and NaN != NaN counts it as saturated
        F, T = self._limit[0], self._limit[3]
        c0, c1, c2 = min(max(f0, -F), F), min(max(f1, -F), F), min(max(f2, -F), F)
        c3, c4, c5 = min(max(f3, -T), T), min(max(f4, -T), T), min(max(f5, -T), T)
        self.saturated = c0 != f0 or c1 != f1 or c2 != f2 or c3 != f3 or c4 != f4 or c5 != f5
        return np.array([c0, c1, c2, c3, c4, c5])


def _finite(values: list[float]) -> bool:
    """True if every value is finite (a finite sum says so at once; an overflow of finite terms does not)."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


class ControlledVehicle:
    """A vehicle FMU under a StationKeepingController that follows setpoints (a VehicleModel).

    At each step the controller computes the body-frame wrench from the state at the start of the step, then
    the plant advances by ``dt``; a control wrench given in the inputs is added to the controller's.
    """

    def __init__(self, plant: FmuVehicle, controller: StationKeepingController) -> None:
        self.plant = plant
        self.controller = controller
        self.rate_hz = plant.rate_hz
        self.last_control_wrench = np.zeros(6)

    @property
    def state(self) -> VehicleState:
        """The plant's state after the last reset or step."""
        return self.plant.state

    def reset(self, pose: Pose) -> None:
        """Start at rest at ``pose`` (world, z-up), holding it."""
        self.plant.reset(pose)
        self.controller.reset(pose)
        self.last_control_wrench = np.zeros(6)

    def step(self, dt: float, inputs: VehicleInputs) -> VehicleState:
        """Controller (from the state at the start of the step) then one FMU step of ``dt``."""
        wrench = self.controller.update(dt, self.plant.state, inputs.setpoint)
        if inputs.control_wrench is not None:
            wrench = wrench + np.asarray(inputs.control_wrench, dtype=float)
        self.last_control_wrench = wrench
        return self.plant.step(
            dt, VehicleInputs(inputs.setpoint, inputs.arm_wrench, inputs.disturbance, control_wrench=wrench)
        )

    def close(self) -> None:
        """Free the plant's FMU."""
        self.plant.close()


class AuvVehicle(ControlledVehicle):
    """The AUV FMU (FMI 2.0 or 3.0) stepped at 33 Hz under a station-keeping controller (a VehicleModel).

    params: a shipped parameter set name ("rexrov", "bluerov2_heavy") or a ParameterSet; parameters: extra FMU
    start values; controller: overrides the set's [controller] table; arm_mount: the arm_base pose in the
    vehicle frame (eq. (14)); current: a constant water current, world axes (m/s); fmu_dir: where the FMU
    is built (default: fmus.build.default_output_dir()).
    """

    def __init__(
        self,
        params: str | ParameterSet = "rexrov",
        fmi_version: int = 2,
        parameters: dict[str, float] | None = None,
        controller: StationKeepingParams | None = None,
        arm_mount: Pose | None = None,
        current: Vec | None = None,
        fmu_dir: Path | None = None,
    ) -> None:
        if fmi_version not in (2, 3):
            raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version}")
        pset = parameter_set(params) if isinstance(params, str) else params
        self.parameter_set = pset
        fmu = ensure_built(f"auv_fmi{fmi_version}", fmu_dir)
        plant = FmuVehicle(
            fmu,
            MAPPING,
            parameters={**pset.parameters, **(parameters or {})},
            arm_mount=arm_mount,
            current=current,
            rate_hz=33.0,
        )
        p = plant.parameters
        inertia = np.array(
            [
                p["mass"] + p["MA_11"],
                p["mass"] + p["MA_22"],
                p["mass"] + p["MA_33"],
                p["Ixx"] + p["MA_44"],
                p["Iyy"] + p["MA_55"],
                p["Izz"] + p["MA_66"],
            ]
        )
        net_weight = (p["mass"] - p["rho"] * p["volume"]) * p["gravity"]
        params_ = controller or StationKeepingParams(**pset.controller)
        super().__init__(plant, StationKeepingController(inertia, net_weight, params_))
