"""The safety supervisor of a run (hil.safety) wired into the scenario's system: its signals, its streams,
its stop flags to the world (arm servo stop), the platform (hold) and the vehicle (hold station)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from hil.engine import System
from hil.frames import Pose
from hil.safety.supervisor import SafetySupervisorComponent, supervisor_for_scenario
from hil.scenario.models import Scenario
from rig.arm.model import ArmModel
from rig.stewart.geometry import StewartGeometry

SIGNAL_PORTS = (
    "wrench",
    "wrench_ft",
    "base_motion",
    "platform_pose",
    "platform_legs",
    "platform_legs_cmd",
    "fmu_error",
    "vehicle_fault",
)


def add_safety(
    system: System,
    scenario: Scenario,
    world: Any,
    model: ArmModel,
    geometry: StewartGeometry,
    vehicle_start: Pose,
    *,
    joints_source: str = "world.joints",
    arm_stop: str = "world.stop_arm",
    camera_delay_ns: int | None = None,
) -> SafetySupervisorComponent:
    """Add the ``safety`` component (at the arm rate) and its connections; returns it.

    ``joints_source``: the output of the measured (q, qd); ``arm_stop``: the input its stop_arm flag goes
    to (the simulated world's, or the hardware arm's servo, hil.system.hardware); ``camera_delay_ns``: the
    delay of the camera's stamps (default the camera latency: the simulated camera's measurements are
    delayed by it; a real camera's arrive late by themselves); ``world.arm.tau``: the joint torques where
    known (None: not checked).

    Checked each arm tick: the measured joints (q, qd, the servo's joint torques, the tcp speed |J_v qd|
    relative to the arm base), the arm command (q_cmd, qd_cmd, the controller's fault), the compensated
    contact wrench f_m (the interaction wrench), the raw F/T reading, p_v, the platform's commanded pose and
    legs and its measured legs, the vehicle position and its step errors; streams: F/T, camera (stamped at
    capture, delivered with the camera latency), platform feedback, vehicle (FMU) steps.
    """

    supervisor = supervisor_for_scenario(scenario, geometry=geometry, vehicle_start=vehicle_start.position)

    # ArmModel.jacobian(q) (the tcp's LOCAL_WORLD_ALIGNED Jacobian) as its one Pinocchio call, the frame's
    # id and the reference frame looked up once: the same floats, without the wrapper's checks each tick
    # (q is the joints output's float array; Pinocchio itself refuses another size)
    jacobian, pin_model = pin.computeFrameJacobian, model.pin_model
    tcp, aligned = model.frame_id("tcp"), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def joints(j: tuple[np.ndarray, np.ndarray]) -> dict[str, Any]:
        q, qd = j
        # the tcp's linear velocity relative to the arm base, J_v(q) qd; the supervisor checks its norm.
        # ndarray.dot: the BLAS product `@` calls (the same floats, tested), without matmul's dispatch
        v = jacobian(pin_model, model.data, q, tcp, aligned)[:3].dot(qd)
        signals = {"q": q, "qd": qd, "tcp_speed": v}
        tau = world.arm.tau
        if tau is not None:  # a real UR reports joint torques only on request (rig.arm.rtde_driver)
            signals["tau"] = tau  # read, not kept: the supervisor converts it to floats at once
        return signals

    def command(c: Any) -> dict[str, Any]:
        return {"q_cmd": c.q, "qd_cmd": c.qd, "controller_fault": c.fault}

    def vehicle(pose: Pose) -> dict[str, Any]:
        return {"vehicle_position": pose.position}

    safety = SafetySupervisorComponent(
        supervisor,
        rate_hz=scenario.timing.arm_hz,
        signals=SIGNAL_PORTS,
        adapters={"joints": joints, "command": command, "vehicle_pose": vehicle},
    )
    system.add(safety)
    c = system.connect
    c(joints_source, "safety.joints")
    c("arm.command", "safety.command")
    c("arm.f_m", "safety.wrench")
    c("ft.wrench", "safety.wrench_ft")
    c("ft.stamp", "safety.ft_stamp")
    c("estimator.base_motion", "safety.base_motion")
    latency = scenario.timing.camera_latency_ns if camera_delay_ns is None else camera_delay_ns
    c("camera.stamp", "safety.camera_stamp", delay_ns=latency, feedback=latency == 0)
    c("platform.pose_cmd", "safety.platform_pose")
    c("platform.legs", "safety.platform_legs")
    c("platform.legs_cmd", "safety.platform_legs_cmd")
    c("platform.stamp", "safety.platform_stamp")
    c("vehicle.pose", "safety.vehicle_pose")
    c("vehicle.fmu_error", "safety.fmu_error")
    c("vehicle.fault", "safety.vehicle_fault")
    c("vehicle.stamp", "safety.fmu_stamp")
    # the stop flags act from the next step of each (the world's is 1 ms later, within the arm tick)
    c("safety.stop_arm", arm_stop, feedback=True)
    c("safety.hold_platform", "platform.hold", feedback=True)
    c("safety.hold_vehicle", "vehicle.hold", feedback=True)
    return safety
