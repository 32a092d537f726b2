"""Smoke test of `hil bench campaign` (quick mode: the example's first 2 x 2 grid values, 4 runs of 0.1 s, on
a LocalCluster of 1 and then 2 workers; 20-30 s on this machine, mostly the workers' start and imports).
No timed assertion: the speed-up depends on the machine's load, the test checks what the bench reports."""

import json

import pytest

from hil.bench import available, load


def test_quick_run_reports_both_campaigns_with_identical_results():
    assert "campaign" in available()
    result = load("campaign")(quick=True)
    assert json.loads(json.dumps(result)) == result and result["name"] == "campaign"
    assert result["quick"] is True and result["runs"] == 4  # 2 amplitudes x 2 reset ratios
    assert result["failed"] == [0, 0]
    assert result["identical"] is True  # the 4 results of the two campaigns, all but the wall-clock fields
    assert result["sim_time_s_total"] == 0.4  # 4 runs of 0.1 s
    # the ratio of the unrounded wall times: equal to that of the rounded ones within their rounding
    assert result["speedup"] == pytest.approx(
        result["wall_time_s_1_worker"] / result["wall_time_s_2_workers"], rel=0.005
    )
    for n in (1, 2):
        assert result[f"worker_cpu_per_wall_{n}"] > 0.0  # the workers ran the runs
