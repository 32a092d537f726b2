"""What the MCAP log costs the README's main job (`hil run valve-uvms-disturbed`, 12 s): the run without a
log, with the log written in-process, and with the background writer (hil.log.background, what
run_scenario uses for a file), back to back, rounds alternating the three.

Per mode: wall time of run_scenario (median and min) and its RTF (sim time / median wall), the run's
process CPU (time.process_time: the loop and its threads), the background writer's own CPU, and the log's
size. The in-process/background choice is forced by wrapping run_scenario's RunLog (restored after).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import hil.system.run as system_run
from hil.log import RunLog
from hil.scenario import load_scenario

SCENARIO = "valve-uvms-disturbed"
MODES = ("no log", "in-process", "background")


def _one(mode: str, duration_s: float, where: Path) -> dict[str, Any]:
    scenario = load_scenario(SCENARIO).model_copy(update={"duration_s": duration_s})
    logs: list[RunLog] = []

    def run_log(*args: Any, **kwargs: Any) -> RunLog:
        log = RunLog(*args, **(kwargs | {"background": mode == "background"}))
        logs.append(log)
        return log

    path = where / f"{mode.replace(' ', '-')}.mcap" if mode != "no log" else None
    original: Callable[..., RunLog] = system_run.RunLog
    system_run.RunLog = run_log  # type: ignore[misc, assignment]
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        system_run.run_scenario(scenario, log_path=path)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    finally:
        system_run.RunLog = original  # type: ignore[misc]
    writer_cpu = logs[0].writer_cpu_s if logs else None
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "writer_cpu_s": writer_cpu or 0.0,
        "size_bytes": path.stat().st_size if path is not None else 0,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark's result (module docstring: per mode wall time, RTF, CPU and log size); ``quick``: one
    round of 2 s runs, for a smoke test."""
    duration_s = 2.0 if quick else 12.0
    rounds = 1 if quick else 3
    samples: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(rounds):
            for mode in MODES:
                samples[mode].append(_one(mode, duration_s, Path(tmp)))
    out: dict[str, Any] = {
        "name": "runlog",
        "scenario": SCENARIO,
        "sim_time_s": duration_s,
        "rounds": rounds,
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    for mode, runs in samples.items():
        wall = np.array([r["wall_s"] for r in runs])
        out[mode] = {
            "wall_median_s": float(np.percentile(wall, 50)),
            "wall_min_s": float(wall.min()),
            "rtf_median": duration_s / float(np.percentile(wall, 50)),
            "cpu_median_s": float(np.percentile([r["cpu_s"] for r in runs], 50)),
            "writer_cpu_median_s": float(np.percentile([r["writer_cpu_s"] for r in runs], 50)),
            "size_bytes": int(runs[-1]["size_bytes"]),
        }
    return out
