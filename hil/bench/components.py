"""`hil bench components`: the cost of the mid-sized components of a run, in the run and one by one.

``run_us``: each component's step median/p99 (us) and step count in one as-fast-as-possible run of the
built-in scenario ``valve-uvms-disturbed`` (hil.system.run_scenario, no log; quick: 1 s of its 12 s), as
the engine measures them (RunResult.engine["timing"]), with ``total_ms`` = count x median; the run's CPU
time (time.process_time) and wall time. In a run every component is stepped between the others, with
cold caches: its figure is about twice its cost in a loop of its own. ``run_total_ms``: every component's
count x mean step (ms) in that run, dearest first, and ``loop_total_ms`` their sum but the planner's (whose
search runs in its worker process): what the loop spends in the components' steps; the rest of its wall
time is the engine's.

``focused_us``: per-call median/p99 (us) of each component's own work, in a loop of its own:

- ``ft_record``: one 125 Hz F/T tick over the real wire, ``SimulatedNetFt.step`` (an RDT record sent over
  UDP on 127.0.0.1) then ``NetFtDriver.poll`` (received, decoded, converted);
- ``camera_capture``: ``FastCamera.capture`` of the tag in view;
- ``vehicle_step``: ``AuvVehicle.step`` at 33 Hz (station-keeping law, then the FMU stepped through
  FMPy's FMI 2.0 API) along a slow setpoint ramp;
- ``kalman_update``: ``BaseMotionFilter.update`` with a camera frame 50 ms late (predict, gate, filterpy's
  update) followed by ``predict`` at the arm tick.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hil.bench._timing import median_p99, time_calls
from hil.estimation.kalman import BaseMotionFilter
from hil.frames import Pose
from hil.scenario import load_scenario
from hil.system.run import run_scenario
from rig.camera.frames import CameraRig
from rig.camera.sim import FastCamera
from rig.ft_sensor.driver import NetFtDriver
from rig.ft_sensor.simulated import SimulatedNetFt
from vehicle_models.auv import AuvVehicle
from vehicle_models.base import VehicleInputs

#: The components of this benchmark, as the scenario's system names them.
COMPONENTS = ("ft", "vehicle", "safety", "monitor", "estimator", "camera")
ARM_TICK_NS = 8_000_000
CAMERA_FRAME_NS = 33_333_333


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark's result (module docstring: run_us, focused_us, CPU and wall time); ``quick``: 1 s of
    the scenario and short focused loops, for a smoke test."""
    scenario = load_scenario("valve-uvms-disturbed", {"duration_s": 1.0} if quick else None)
    cpu, wall = time.process_time(), time.perf_counter()
    result = run_scenario(scenario)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    timing = result.engine["timing"]
    run_us = {}
    for name in COMPONENTS:
        step = timing[name]["step_us"]
        count = timing[name]["count"]
        run_us[name] = {
            "median": round(step["median"], 1),
            "p99": round(step["p99"], 1),
            "count": count,
            "mean": round(step["mean"], 1),
            "total_ms": round(count * step["mean"] / 1e3, 1),
        }
    # every component's cost in the run, dearest first: its step count x its mean step (the planner's is
    # its search in its worker process, off the loop)
    totals = {
        name: figures["count"] * figures["step_us"]["mean"] / 1e3
        for name, figures in timing.items()
        if isinstance(figures, dict) and figures.get("step_us")
    }
    run_total_ms = {name: round(ms, 1) for name, ms in sorted(totals.items(), key=lambda kv: -kv[1])}
    n = 300 if quick else 3000
    return {
        "name": "components",
        "scenario": f"{scenario.name}, {scenario.duration_s:g} s",
        "run_cpu_s": round(cpu, 3),
        "run_wall_s": round(wall, 3),
        "rtf": round(result.rtf, 3),
        "run_us": run_us,
        "run_total_ms": run_total_ms,
        "loop_total_ms": round(sum(ms for name, ms in totals.items() if name != "planner"), 1),
        "focused_us": {
            "ft_record": _ft_record(n),
            "camera_capture": _camera_capture(n),
            "vehicle_step": _vehicle_step(n // 3),
            "kalman_update": _kalman_update(n // 3),
        },
    }


def _ft_record(n: int) -> dict[str, float]:
    truth = np.array([1.0, 2.0, -3.0, 0.1, 0.2, -0.05])
    sensor = SimulatedNetFt(lambda t: truth, rate_hz=125.0, seed=0)
    driver = NetFtDriver("127.0.0.1", sensor.port, calibration=sensor.calibration)
    try:
        driver.start()

        def tick(_: int) -> None:
            sensor.step(0.008)
            driver.poll()

        time_calls(tick, 100)  # warm-up (and the start request served)
        samples = time_calls(tick, n)
        if driver.received < n:
            raise RuntimeError(f"F/T bench: {driver.received} records received of {n + 100}")
    finally:
        driver.close()
        sensor.close()
    return median_p99(samples, digits=1)


def _camera_capture(n: int) -> dict[str, float]:
    rig = CameraRig()
    platform = rig.platform_nominal @ Pose(np.array([0.01, -0.01, 0.005]))
    camera = FastCamera(lambda t: platform, rig, seed=0)
    time_calls(lambda k: camera.capture(k * CAMERA_FRAME_NS), 50)
    return median_p99(time_calls(lambda k: camera.capture(k * CAMERA_FRAME_NS), n), digits=1)


def _vehicle_step(n: int) -> dict[str, float]:
    auv = AuvVehicle("rexrov")
    start = Pose(np.array([0.0, 0.0, -5.0]))
    auv.reset(start)
    dt = 1.0 / auv.rate_hz
    arm_wrench = np.array([1.0, 2.0, -3.0, 0.1, 0.2, -0.3])

    def setpoint(k: int) -> Pose:  # a slow ramp in x and yaw
        return Pose(
            start.position + [1e-3 * k, 0.0, 0.0], Rotation.from_rotvec([0.0, 0.0, 1e-4 * k]).as_matrix()
        )

    setpoints = [setpoint(k) for k in range(n + 20)]
    try:
        time_calls(lambda k: auv.step(dt, VehicleInputs(setpoints[k], arm_wrench)), 20)
        samples = time_calls(lambda k: auv.step(dt, VehicleInputs(setpoints[20 + k], arm_wrench)), n)
    finally:
        auv.close()
    return median_p99(samples, digits=1)


def _kalman_update(n: int) -> dict[str, float]:
    kf = BaseMotionFilter()
    rng = np.random.default_rng(0)
    frames = [0.002 * rng.standard_normal(6) for _ in range(n + 20)]
    t = [0]

    def frame(k: int) -> None:  # the next arm tick past the frame's arrival, 50 ms after its capture
        capture = (k + 1) * CAMERA_FRAME_NS
        t[0] = max(t[0], (capture + 50_000_000) // ARM_TICK_NS * ARM_TICK_NS + ARM_TICK_NS)
        kf.predict(t[0])
        kf.update(capture, frames[k])

    time_calls(frame, 20)
    return median_p99(time_calls(lambda k: frame(20 + k), n), digits=1)
