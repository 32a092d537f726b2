"""`hil bench engine`: the engine's real-time pacing on a 125 Hz + 33 Hz + 30 Hz test system.

Measured: wake-up lateness p50/p99/max (us) and deadline misses of the real-time mode over 60 s (quick:
2 s), under SCHED_FIFO where permitted and under the default policy; and the real-time factor the same
test system reaches as fast as possible (engine overhead only).
And ``rtf``: the real-time factor of the built-in scenario ``valve-uvms-disturbed`` (the real components,
hil.system.run_scenario, no log) run as fast as possible over its 12 s (quick: 1 s), the optimiser included.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hil.engine import NS_PER_S, AsFastAsPossible, FunctionComponent, RealTime, Scheduler, System
from hil.scenario import load_scenario
from hil.system.run import run_scenario

FIFO_PRIORITY = 10


def test_system() -> System:
    """Three periodic components with the project's rates and a little numpy work each, wired like the
    loop: camera (30 Hz, 50 ms latency) -> arm (125 Hz) -> vehicle (33 Hz, 1 ms CAN latency) -> arm."""
    A = np.eye(6) + 0.01 * np.arange(36.0).reshape(6, 6)

    def arm(t: int, i: dict[str, Any]) -> dict[str, Any]:
        return {"cmd": np.linalg.solve(A, i["meas"] + i["base"])}

    def vehicle(t: int, i: dict[str, Any]) -> dict[str, Any]:
        return {"pose": 0.5 * i["wrench"]}

    def camera(t: int, i: dict[str, Any]) -> dict[str, Any]:
        return {"tag": np.full(6, t * 1e-9)}

    s = System()
    s.add(
        FunctionComponent(
            "arm", arm, rate_hz=125, inputs={"meas": np.zeros(6), "base": np.zeros(6)}, outputs=("cmd",)
        )
    )
    s.add(
        FunctionComponent("vehicle", vehicle, rate_hz=33, inputs={"wrench": np.zeros(6)}, outputs=("pose",))
    )
    s.add(FunctionComponent("camera", camera, rate_hz=30, outputs=("tag",)))
    s.connect("camera.tag", "arm.meas", delay_ns=50_000_000)
    s.connect("arm.cmd", "vehicle.wrench", delay_ns=1_000_000)
    s.connect("vehicle.pose", "arm.base", feedback=True)
    return s


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark's result (module docstring: pacing lateness and misses, the test system's and the
    scenario's real-time factors); ``quick``: 2 s paced and 1 s of the scenario, for a smoke test."""
    duration_s = 2 if quick else 60
    duration_ns = duration_s * NS_PER_S
    # as a HIL machine would run it: SCHED_FIFO where permitted (the result names the policy in force),
    # and, for comparison, under the default policy, where other processes can take the core
    paced = Scheduler(test_system()).run(duration_ns, pacer=RealTime(fifo_priority=FIFO_PRIORITY))
    shared = Scheduler(test_system()).run(duration_ns, pacer=RealTime())
    fast = Scheduler(test_system()).run((2 if quick else 20) * NS_PER_S, pacer=AsFastAsPossible())
    scenario = load_scenario("valve-uvms-disturbed", {"duration_s": 1.0} if quick else None)
    full = run_scenario(scenario)
    return {
        "name": "engine",
        "system": "test system 125 + 33 + 30 Hz",
        "realtime_duration_s": duration_s,
        "realtime_instants": paced.instants,
        "policy": paced.policy,
        "paced_rtf": round(paced.rtf, 4),
        "test_system_fast_rtf": round(fast.rtf, 1),
        "rtf": round(full.rtf, 3),
        "rtf_scenario": f"{scenario.name}, {scenario.duration_s:g} s, wall {full.wall_time_s:.2f} s",
        "lateness_us_sched_other": _rounded(shared.lateness_us),
        "deadline_misses_sched_other": shared.deadline_misses,
        "lateness_us": _rounded(paced.lateness_us),
        "deadline_misses": paced.deadline_misses,
    }


def _rounded(lat: dict[str, float] | None) -> dict[str, float | None]:
    if lat is None:
        return {"p50": None, "p99": None, "max": None}
    return {k: round(v, 1) for k, v in lat.items()}
