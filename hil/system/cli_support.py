"""The library behind `hil run` and `hil replay` (the lead wires them into hil/cli.py).

    hil run SCENARIO_OR_PATH [--vehicle KIND|fmu:PATH|replay:LOG] [--duration S] [--realtime] [--live]
            [--log PATH] [--seed N] [--json]
    hil replay LOG [--topic T] [--scenario S] [--json]

``run_command(...)`` and ``replay_command(...)`` return ``(exit_code, result_dict, summary_text)``: exit 0
on success, 1 when the run ended in a safety stop, was interrupted or a metric is not finite; bad input raises
hil.errors.BadInputError (exit 2 in the CLI). With --json the CLI prints ``json.dumps(result_dict)`` as the
last stdout line, else ``summary_text``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hil.errors import BadInputError
from hil.log.reader import existing_log, log_info
from hil.scenario import load_scenario
from hil.scenario.loader import parse_vehicle_option
from hil.system.run import RunResult, run_scenario

DEFAULT_REPLAY_SCENARIO = "valve-uvms-disturbed"
PROGRESS_MIN_S = 1.0
SUMMARY_EVENTS = 5


CORE_METRICS = ("position_error_norm", "max_abs_position_error_m", "max_force_n", "max_torque_nm")


def exit_code(result: RunResult) -> int:
    """0 for a completed run; 1 for a safety stop, an interrupted run or a failed metric (not finite)."""
    m = result.metrics
    failed = any(not math.isfinite(m[k]) for k in CORE_METRICS)
    return 1 if (m.get("safety_stop") or m.get("interrupted") or failed) else 0


def summary(result: RunResult) -> str:
    """A few readable lines about a run."""
    m = result.metrics
    o_total = "-" if m["o_total"] is None else f"{m['o_total']:.2f}"
    lines = [
        f"{result.scenario}: {result.sim_time_s:.2f} s simulated in {result.wall_time_s:.2f} s "
        f"(RTF {result.rtf:.2f})",
        f"  contact position error: ||E|| {m['position_error_norm']:.4f}, "
        f"max {1e3 * m['max_abs_position_error_m']:.2f} mm",
        f"  contact wrench: max |f| {m['max_force_n']:.2f} N, max |tau| {m['max_torque_nm']:.3f} N m",
        f"  o_total {o_total}; deadline misses {m['deadline_misses']}",
    ]
    if result.rig == "hardware":
        lines.insert(1, "  rig: hardware, paced by the wall clock (real time forced)")
    if m.get("safety_stop"):
        lines.append(f"  SAFETY STOP: {m['safety_stop']}")
    events = m.get("safety_events") or []
    for e in events[:SUMMARY_EVENTS]:  # what, when, value, limit (hil.safety)
        detail = f" ({e['detail']})" if e.get("detail") else ""
        lines.append(
            f"  safety event at {e['t_s']:.3f} s: {e['what']} = {e['value']}, limit {e['limit']}{detail}: "
            f"{e['action']}"
        )
    if len(events) > SUMMARY_EVENTS:
        lines.append(f"  ... {len(events) - SUMMARY_EVENTS} more safety events (the log's /events)")
    if m.get("interrupted"):
        lines.append("  interrupted")
    if result.log:
        lines.append(f"  log: {result.log}")
    return "\n".join(lines)


def run_command(
    scenario: str,
    *,
    vehicle: str | None = None,
    duration: float | None = None,
    realtime: bool = False,
    live: bool = False,
    log: str | None = None,
    seed: int | None = None,
    progress: bool = True,
) -> tuple[int, dict[str, Any], str]:
    """`hil run`: load the scenario with the options as overrides, run it, write the log (``log`` or the
    scenario's log.path template), return (exit code, the --json object, the summary)."""
    overrides: dict[str, Any] = {}
    if vehicle is not None:
        overrides |= parse_vehicle_option(vehicle)
    if duration is not None:
        overrides["duration_s"] = float(duration)
    if seed is not None:
        overrides["seed"] = int(seed)
    sc = load_scenario(scenario, overrides)
    log_path = Path(log) if log is not None else sc.log_path()
    result = run_scenario(
        sc,
        log_path=log_path,
        realtime=realtime,
        live=live or sc.log.live,
        progress=progress and sc.duration_s > PROGRESS_MIN_S,
    )
    return exit_code(result), result.to_dict(), summary(result)


def replay_command(
    log: str,
    *,
    topic: str = "/vehicle/pose",
    scenario: str | None = None,
    out_log: str | None = None,
    duration: float | None = None,
    progress: bool = True,
) -> tuple[int, dict[str, Any], str]:
    """`hil replay LOG`: run a scenario (``scenario``, else the one recorded in the log's metadata, else
    valve-uvms-disturbed) with the vehicle replayed from LOG's ``topic``, for ``duration`` s (default: the
    recorded run's duration), writing a new log (``out_log`` or the scenario's log.path template)."""
    path = existing_log(log)
    recorded = log_info(path).get("metadata", {}).get("scenario", {})
    if scenario is None:
        scenario = recorded.get("name") or DEFAULT_REPLAY_SCENARIO
        if recorded.get("source") not in (None, "built-in"):
            source = Path(str(recorded["source"]))
            scenario = str(source) if source.exists() else scenario
    overrides = parse_vehicle_option(f"replay:{path}") | {"vehicle.topic": topic}
    if duration is not None:
        overrides["duration_s"] = float(duration)
    elif recorded.get("duration_s"):
        overrides["duration_s"] = float(recorded["duration_s"])  # as long as the recorded run
    sc = load_scenario(scenario, overrides)
    log_path = Path(out_log) if out_log is not None else sc.log_path()
    result = run_scenario(sc, log_path=log_path, progress=progress and sc.duration_s > PROGRESS_MIN_S)
    return exit_code(result), result.to_dict(), summary(result)


__all__ = ["BadInputError", "exit_code", "replay_command", "run_command", "summary"]
