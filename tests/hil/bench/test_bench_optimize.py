"""Smoke test of `hil bench optimize` (quick mode: one seed, 10 iterations)."""

import json

import numpy as np

from hil.bench import available, load


def test_quick_run_reports_both_optimisers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # pyswarms must not leave a report.log behind
    assert "optimize" in available()
    result = load("optimize")(quick=True)
    assert json.loads(json.dumps(result)) == result
    assert list(result)[:3] == ["name", "ours", "pyswarms"] and result["name"] == "optimize"
    for key in ("ours", "pyswarms"):
        assert result[key]["wall_s"] > 0.0
        assert np.isfinite(result[key]["o_total"])
    # Ours improves on the fixed base and its optimum is feasible by construction (Algorithm 1 keeps feasible
    # bests only); pyswarms' best after 10 iterations may be infeasible (reported as o_total 0), so only the
    # type of its figure is checked above.
    assert result["ours"]["o_total"] > result["o_total_fixed"]
    # the compiled candidate evaluation and the numpy path plan the disturbed scenario's search alike
    assert result["ours_tightened_numpy"]["same_plan"] is True
    assert result["ours_tightened_numpy"]["cpu_s"] > 0.0
    assert list(tmp_path.iterdir()) == []
