"""Smoke test of `hil bench offload` (quick mode: a 3 s valve-uvms-disturbed each way, the stall test, the
fork start cost, 1 s of the engine alone)."""

import json
import multiprocessing

from hil.bench import available, load
from hil.engine import Rate

MS = 1_000_000


def test_quick_run_reports_both_ways_and_identical_metrics():
    assert "offload" in available()
    result = load("offload")(quick=True)
    assert json.loads(json.dumps(result)) == result and result["name"] == "offload"
    scenario = result["scenario"]
    assert scenario["metrics_identical"] is True  # the PSO in its process changes no metric's bit
    assert scenario["inline"]["worker_cpu_s"]["best"] < 0.05  # inline: no worker ran the search
    assert scenario["worker_process"]["worker_cpu_s"]["best"] > 0.0
    # the 1 kHz loop's instants in [10 ms, 300 ms): k = 10..299
    assert result["stall"]["thread"]["instants"] == result["stall"]["process"]["instants"] == 290
    assert result["start_ms"]["fork"]["first_result_ms"] >= result["start_ms"]["fork"]["start_ms"] > 0.0
    # the stubbed system steps every tick of the real one in 1 s (counted by hand): the world 1000, seven
    # components at the arm rate (125 Hz), the camera 30, three at the vehicle rate (33 Hz: k = 0..32), the
    # planner once
    assert result["engine_us_per_instant"]["steps"] == 1000 + 7 * 125 + 30 + 3 * 33 + 1
    # paced: one instant per distinct tick time of the 125, 33 and 30 Hz components in [8, 508) ms (the
    # 1 kHz world is batched between them in real time too: its inner ticks are no instants)
    ticks = set()
    for hz in (125, 33, 30):
        rate = Rate(hz)
        ticks |= {rate.time_ns(k) for k in range(rate.ticks_before(8 * MS), rate.ticks_before(508 * MS))}
    for kind in ("thread", "process"):
        (run,) = result["realtime"][kind]
        assert run["search"]["instants"] == len(ticks) == 91
    assert multiprocessing.active_children() == []
