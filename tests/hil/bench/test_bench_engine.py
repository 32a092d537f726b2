"""`hil bench engine` and `hil bench faults` in quick mode: the fields the README's table is made of."""

import json

from hil.bench import engine, faults
from hil.engine import Rate
from hil.safety.faults import FAULT_KINDS


def test_quick_engine_bench_reports_pacing_and_rtf():
    result = engine.run(quick=True)
    assert result["name"] == "engine"
    # the test system's instants over its 2 s: the union of the 125, 33 and 30 Hz ticks in [0, 2 s)
    # (integer-ns tick times), counted here from the rates alone
    ticks = {
        Rate(hz).time_ns(k) for hz in (125, 33, 30) for k in range(300) if Rate(hz).time_ns(k) < 2 * 10**9
    }
    assert result["realtime_instants"] == len(ticks)
    for key in ("lateness_us", "lateness_us_sched_other"):
        lat = result[key]
        assert 0 <= lat["p50"] <= lat["p99"] <= lat["max"]
    assert result["deadline_misses"] >= 0 and result["deadline_misses_sched_other"] >= 0
    # paced at real time: 2 s of sim in about 2 s of wall (never faster than the clock)
    assert 0.5 < result["paced_rtf"] <= 1.0 + 1e-3
    assert result["test_system_fast_rtf"] > 1.0 and result["rtf"] > 0.0
    assert json.loads(json.dumps(result)) == result


def test_quick_faults_bench_stops_every_fault_safely():
    result = faults.run(quick=True)
    assert result["name"] == "faults"
    assert sorted(r["fault"] for r in result["rows"]) == sorted(FAULT_KINDS)
    for row in result["rows"]:
        # each fault, injected at 0.3 s, ends in a safe stop (exit code 1) after it starts, its log complete
        assert row["action"].startswith("safe stop: "), row
        assert row["exit_code"] == 1
        assert row["stop_t_s"] >= result["fault_start_s"]
        assert row["log_ok"] and all(row["log"]["checks"].values())
    assert result["all_logs_ok"]
    assert result["max_time_to_safe_stop_ms"] == max(r["time_to_safe_stop_ms"] for r in result["rows"])
