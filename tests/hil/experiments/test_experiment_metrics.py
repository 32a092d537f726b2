"""The experiments' indices against hand computations (paper §3.2)."""

import math

import numpy as np
import pytest

from hil.experiments import json_summary
from hil.experiments.exp3 import optimum_offset, task_start
from hil.experiments.metrics import joint_effort_index, relative_change


def test_joint_effort_index_is_the_norm_of_the_mean_torque_vector():
    # two samples: the mean per joint is (2, 2, 2, 2, 2, 2) -> |.| = sqrt(6 * 4) = 4.8990 (by hand)
    tau = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [3.0, 2.0, 1.0, 0.0, -1.0, -2.0]])
    assert joint_effort_index(tau) == pytest.approx(math.sqrt(24.0), rel=1e-12)
    # not the mean of the per-sample norms: opposite torques cancel (paper: ||sum_i tau(j, i) / n||)
    assert joint_effort_index(np.array([[1.0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0]])) == 0.0
    # one sample (3, 4, 0, 0, 0, 12): 13
    assert joint_effort_index([[3.0, 4.0, 0.0, 0.0, 0.0, 12.0]]) == pytest.approx(13.0)


@pytest.mark.parametrize("bad", [np.zeros((0, 6)), np.zeros((3, 5)), np.full((2, 6), np.nan)])
def test_joint_effort_index_rejects_bad_windows(bad):
    with pytest.raises(ValueError, match="tau"):
        joint_effort_index(bad)


def test_relative_change_gives_the_paper_s_percentages():
    # (exp1's ||E|| is hil.system.metrics.position_error_norm, tested in tests/hil/system.) The paper's two
    # numbers give its -27 %: (0.154 - 0.212) / 0.212 = -0.2736 (by hand); an increase is positive.
    assert relative_change(0.212, 0.154) == pytest.approx(-0.27358, abs=1e-5)
    assert relative_change(2.0, 3.0) == 0.5
    for before, after in ((0.0, 1.0), (math.nan, 1.0), (1.0, math.inf)):
        with pytest.raises(ValueError, match="relative_change"):
            relative_change(before, after)


def test_optimum_and_task_start_from_the_run_events():
    result = {"metrics": {"events": [
        {"t_s": 0.008, "level": "info", "text": "first contact (|f_m| > f_th)"},
        {"t_s": 2.008, "level": "info",
         "text": "optimiser: offset [-0.1363, 0.0374, 0.0502] m (world), o_total 4571.31 vs 1092.01 fixed",
         "offset_world_m": [-0.13631, 0.03742, 0.05021]},
        {"t_s": 8.0303, "level": "info", "text": "vehicle at the optimum"},
    ]}}  # fmt: skip
    # the structured field, not the (rounded) text
    np.testing.assert_allclose(optimum_offset(result), [-0.13631, 0.03742, 0.05021], rtol=0, atol=1e-12)
    assert task_start(result) == 8.0303
    fixed = {"metrics": {"events": result["metrics"]["events"][:1]}}
    assert optimum_offset(fixed) is None and task_start(fixed) == 0.008


def test_json_summary_has_the_issue_fields_and_nulls_for_non_finite():
    summary = {
        "exp1": {"e_pi": 0.3, "e_reset": 0.2, "reduction": 1 / 3, "max_error_m": 0.01, "extra": 1},
        "wall_time_s": 12.0,
    }
    out = json_summary(summary)
    expected = {"e_pi": 0.3, "e_reset": 0.2, "reduction": 1 / 3, "max_error_m": 0.01}
    assert out == {"exp1": expected, "wall_time_s": 12.0}
    summary["exp1"]["e_pi"] = math.nan
    assert json_summary(summary)["exp1"]["e_pi"] is None
