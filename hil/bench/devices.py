"""`hil bench devices`: the per-call cost of the Stewart platform, F/T and gripper paths (drivers + twins).

Figures (median and p99 of per-call perf_counter_ns timings):
- stewart_ik_us, stewart_jacobian_us, stewart_fk_us (Newton warm-started from the previous pose, as the
  controller does each cycle; its iterations in the compiled core, rig/native/stewart_core.c),
  stewart_cueing_us (vehicle pose -> clipped platform pose);
- stewart_can_cycle_us: one 33 Hz cycle as the platform component runs it, over the in-process CAN bus
  (rig.stewart.bus.InProcessBus, the simulated rig's): set_pose (on floats, with the setpoint's legs),
  driver Command + setpoint pair, simulated controller step (decode, IK, actuators, FK, five feedback
  frames), driver poll and status, the controller's pose;
  stewart_can_cycle_virtual_bus_us the same cycle over python-can's ``virtual`` bus (the baseline, timed in
  alternating blocks in the same process), stewart_can_cycle_speedup the ratio of the medians, and the
  process time of each (``*_cpu_s``);
- netft_record_us: one RDT record over UDP on 127.0.0.1 (simulated sensor step + driver poll);
- gripper_status_ms: one Modbus status read (FC03, RTU over TCP on 127.0.0.1) round trip.
"""

from __future__ import annotations

import functools
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np

from hil.bench._timing import median_p99, time_calls
from hil.frames import Pose
from rig import vec3
from rig.ft_sensor.driver import NetFtDriver
from rig.ft_sensor.simulated import SimulatedNetFt
from rig.gripper.driver import RobotiqGripper
from rig.gripper.simulated import SimulatedGripperServer
from rig.stewart.cueing import MotionCueing
from rig.stewart.driver import CanStewartPlatform, open_bus
from rig.stewart.geometry import (
    DEFAULT_GEOMETRY,
    forward_kinematics,
    inverse_kinematics,
    leg_jacobian,
    pose_from_displacement,
)
from rig.stewart.simulated import SimulatedStewartController


def _timed(fn: Callable[[int], Any], n: int, unit_ns: float) -> dict[str, float]:
    return median_p99(time_calls(fn, n), unit_ns)


def _stewart(n: int) -> dict[str, Any]:
    g = DEFAULT_GEOMETRY
    t = np.arange(n + 1) / 33.0
    displacement = 0.02 * np.column_stack(
        [np.sin(t), np.cos(t), np.sin(2 * t), 0.1 * np.sin(t), 0 * t, 0 * t]
    )
    poses = [pose_from_displacement(g, d) for d in displacement]
    legs = [inverse_kinematics(g, p) for p in poses]
    cueing = MotionCueing(g)
    vehicles = [Pose(p.position - g.home_pose().position, p.rotation) for p in poses]
    out = {
        "stewart_ik_us": _timed(lambda i: inverse_kinematics(g, poses[i]), n, 1e3),
        "stewart_jacobian_us": _timed(lambda i: leg_jacobian(g, poses[i]), n, 1e3),
        "stewart_fk_us": _timed(lambda i: forward_kinematics(g, legs[i + 1], initial=poses[i]), n, 1e3),
        "stewart_cueing_us": _timed(lambda i: cueing.cue(vehicles[i]), n, 1e3),
    }
    out.update(_can_cycle(poses, n))
    return out


def _cycle(
    driver: CanStewartPlatform,
    controller: SimulatedStewartController,
    poses: list[tuple[vec3.V3, vec3.M3]],
    i: int,
) -> None:
    driver.set_pose_floats(*poses[i])
    driver.setpoint_leg_lengths  # noqa: B018 (the component's legs_cmd)
    driver.send_cycle()
    controller.step(1.0 / 33.0)
    driver.poll()
    driver.read_status()
    controller.pose_floats()


def _can_cycle(poses: list[Pose], n: int) -> dict[str, Any]:
    """One 33 Hz cycle as the platform component runs it, on the in-process bus (rig.stewart.bus, the
    simulated rig's) and on python-can's ``virtual`` bus (the baseline it replaced, in the same process):
    set_pose (floats, and the setpoint's legs), the driver's Command + setpoint pair, the controller's step
    (decode, IK, actuators, FK, five feedback frames), the driver's poll and status, the controller's pose.
    Timed in alternating blocks, so a load change on the machine falls on both; ``*_cpu_s`` is the process
    time of all the cycles on each."""
    rigs = {}
    for interface in ("inprocess", "virtual"):
        channel = f"bench-{uuid.uuid4().hex}"
        driver = CanStewartPlatform(open_bus(interface, channel), clock=lambda: 0.0)
        controller = SimulatedStewartController(open_bus(interface, channel))
        driver.enable()
        rigs[interface] = (driver, controller)
    samples: dict[str, list[np.ndarray]] = {k: [] for k in rigs}
    cpu = dict.fromkeys(rigs, 0.0)
    block = 50
    try:
        for start in range(0, n, block):
            count = min(block, n - start)
            chunk = [vec3.pose_floats(pose) for pose in poses[start : start + count]]
            for interface, (driver, controller) in rigs.items():
                cpu_start = time.process_time()
                cycle = functools.partial(_cycle, driver, controller, chunk)
                samples[interface].append(time_calls(cycle, count))
                cpu[interface] += time.process_time() - cpu_start
    finally:
        for driver, controller in rigs.values():
            driver.close()
            controller.close()
    fast, baseline = (median_p99(np.concatenate(samples[k]), 1e3) for k in ("inprocess", "virtual"))
    return {
        "stewart_can_cycle_us": fast,
        "stewart_can_cycle_virtual_bus_us": baseline,
        "stewart_can_cycle_speedup": round(baseline["median"] / fast["median"], 2),
        "stewart_can_cycle_cpu_s": round(cpu["inprocess"], 4),
        "stewart_can_cycle_virtual_bus_cpu_s": round(cpu["virtual"], 4),
    }


def _netft(n: int) -> dict[str, Any]:
    sensor = SimulatedNetFt(rate_hz=1000.0)
    driver = NetFtDriver("127.0.0.1", sensor.port, calibration=sensor.calibration)
    driver.start()

    def record(_: int) -> None:
        sensor.step(1e-3)
        driver.poll()

    try:
        result = _timed(record, n, 1e3)
        lost = driver.stats().lost
    finally:
        driver.close()
        sensor.close()
    return {"netft_record_us": result, "netft_lost": lost}


def _gripper(n: int) -> dict[str, Any]:
    server = SimulatedGripperServer()
    gripper = RobotiqGripper.rtu_over_tcp("127.0.0.1", server.port)
    try:
        return {"gripper_status_ms": _timed(lambda _: gripper.status(), n, 1e6)}
    finally:
        gripper.close()
        server.close()


def run(quick: bool = False) -> dict[str, Any]:
    """All device figures in one dict (``quick``: a few hundred calls each, a smoke test)."""
    n = 200 if quick else 2000
    return {
        "name": "devices",
        **_stewart(n),
        **_netft(n),
        **_gripper(50 if quick else 1000),
    }
