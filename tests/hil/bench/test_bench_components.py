"""`hil bench components` in quick mode: the run's per-component figures and the focused timings."""

import json

from hil.bench import components


def test_quick_components_bench_reports_the_run_and_the_focused_timings(fmu_dir_env):
    result = components.run(quick=True)
    assert result["name"] == "components"
    # 1 s of the scenario, ticks in [0, 1 s): the F/T, the estimator, the safety and the monitor at the
    # arm's 125 Hz, the camera at 30 Hz, the vehicle at 33 Hz
    counts = {name: figures["count"] for name, figures in result["run_us"].items()}
    assert counts == {"ft": 125, "estimator": 125, "safety": 125, "monitor": 125, "camera": 30, "vehicle": 33}
    for figures in result["run_us"].values():
        assert 0 < figures["median"] <= figures["p99"]
        # total = count x the unrounded mean, both printed to 0.1: they agree to the two roundings
        tolerance = figures["count"] * 0.05 / 1e3 + 0.05 + 1e-9
        assert abs(figures["total_ms"] - figures["count"] * figures["mean"] / 1e3) <= tolerance
    assert result["run_cpu_s"] > 0 and result["run_wall_s"] > 0
    expected_n = {"ft_record": 300, "camera_capture": 300, "vehicle_step": 100, "kalman_update": 100}
    for key, n in expected_n.items():
        assert 0 < result["focused_us"][key]["median"] <= result["focused_us"][key]["p99"]
        assert result["focused_us"][key]["n"] == n
    # every component of the run, with the six above among them at their count x mean
    totals = result["run_total_ms"]
    assert {"world", "arm", "platform", "task", "contact", "path"} <= set(totals)
    for name, figures in result["run_us"].items():
        assert (
            abs(totals[name] - figures["count"] * figures["mean"] / 1e3)
            <= figures["count"] * 0.05 / 1e3 + 0.1
        )
    assert list(totals.values()) == sorted(totals.values(), reverse=True)
    loop = sum(ms for name, ms in totals.items() if name != "planner")
    assert abs(result["loop_total_ms"] - loop) <= 0.05 * len(totals) + 0.1  # each total rounded to 0.1
    assert result["loop_total_ms"] / 1e3 < result["run_wall_s"]  # the steps are part of the run
    assert json.loads(json.dumps(result)) == result  # what `hil bench components --json` prints
