"""The campaign's summary plot: its layout from the finished runs, its ticks, and the figure built ahead.

Records are made here with metrics computed from the swept values by formulas, so which metrics vary
(and are plotted) is known by construction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from hil.campaign.run import RunRecord, SummaryFigure, SummaryLayout, plot_summary

KEYS = ["disturbance.amplitude_m", "control.reset.dr"]
AMPLITUDES = [0.0, 0.01, 0.02, 0.03]
RATIOS = [0.0, 0.35, 0.7, 1.0]


def _record(a: float, dr: float, **extra: Any) -> RunRecord:
    point = {KEYS[0]: a, KEYS[1]: dr}
    metrics = {
        "position_error_norm": 0.05 + 2.0 * a - 0.001 * dr,
        "max_force_n": 15.0 + 1000.0 * a,
        "deadline_misses": 0,  # equal in every run: left out
        "safety_stop": None,  # never numeric: left out
        "events": [],  # not a scalar: left out
        **extra,
    }
    result = {"scenario": "s", "sim_time_s": 2.0, "wall_time_s": 0.5, "rtf": 4.0, "metrics": metrics}
    return RunRecord(f"{a}-{dr}", "s", {"duration_s": 2.0, **point}, point, "done", 1, None, result)


def _grid(**extra: Any) -> list[RunRecord]:
    return [_record(a, dr, **extra) for a in AMPLITUDES for dr in RATIOS]


def test_the_layout_keeps_the_numeric_metrics_that_vary_and_the_values_of_each_key():
    layout = SummaryLayout.of(_grid(), KEYS)
    assert layout.metrics == ("position_error_norm", "max_force_n")
    assert layout.swept_keys == tuple(KEYS)
    assert layout.categories == (None, None)
    assert layout.levels == (tuple(AMPLITUDES), tuple(RATIOS))
    failed = RunRecord("x", "s", {}, {}, "failed", 2, "RuntimeError: diverged")
    assert SummaryLayout.of([failed], KEYS) is None  # no finished run: no plot
    assert SummaryLayout.of(_grid(), []) is None  # no swept key


def test_a_non_numeric_key_is_on_categories_in_order_of_appearance():
    records = [_record(a, dr) for a in AMPLITUDES for dr in RATIOS]
    for r, kind in zip(records, ["auv", "ground"] * 8, strict=True):
        r.point["vehicle.kind"] = kind
    layout = SummaryLayout.of(records, [KEYS[0], "vehicle.kind"])
    assert layout.categories == (None, ("auv", "ground"))
    assert layout.levels[1] == (0.0, 1.0)


def test_a_grid_keys_ticks_are_its_values_and_the_y_axes_have_few(tmp_path):
    figure = SummaryFigure(SummaryLayout.of(_grid(), KEYS))
    figure.save(_grid(), tmp_path / "summary.png")
    for j, values in enumerate((AMPLITUDES, RATIOS)):
        for i in range(2):  # every panel of the column: the x axis is shared
            assert list(figure.axes[i][j].get_xticks()) == values
    for i in range(2):
        y_ticks = figure.axes[i][0].get_yticks()
        low, high = figure.axes[i][0].get_ylim()
        assert 3 <= sum(low <= y <= high for y in y_ticks) <= 6  # MaxNLocator(nbins=4)


def test_a_figure_built_ahead_gives_the_same_png_and_one_of_another_layout_is_not_used(tmp_path):
    records = _grid()
    fresh = plot_summary(records, KEYS, tmp_path / "fresh.png")
    # built while the last run executed: the layout of the first 15 is the layout of all 16
    ahead = SummaryFigure(SummaryLayout.of(records[:-1], KEYS))
    assert ahead.layout == SummaryLayout.of(records, KEYS)
    with_ahead = plot_summary(records, KEYS, tmp_path / "ahead.png", prepared=ahead)
    assert np.array_equal(imread(fresh), imread(with_ahead))
    # the last run is the only one with a deadline miss: a third metric, a third row, a new figure
    last = _record(AMPLITUDES[-1], RATIOS[-1], deadline_misses=1)
    changed = [*records[:-1], last]
    stale = SummaryFigure(SummaryLayout.of(records[:-1], KEYS))
    assert SummaryLayout.of(changed, KEYS).metrics == (
        "position_error_norm",
        "max_force_n",
        "deadline_misses",
    )
    from_stale = plot_summary(changed, KEYS, tmp_path / "stale.png", prepared=stale)
    expected = plot_summary(changed, KEYS, tmp_path / "expected.png")
    assert np.array_equal(imread(from_stale), imread(expected))
    assert imread(expected).shape[0] > imread(fresh).shape[0]  # three rows are taller than two


def test_no_plot_without_a_metric_that_varies(tmp_path):
    same = [_record(0.01, 0.5), _record(0.01, 0.5)]
    assert plot_summary(same, KEYS, tmp_path / "none.png") is None
    assert not Path(tmp_path / "none.png").exists()
    with pytest.raises(ValueError, match="layout: expected at least one metric"):
        SummaryFigure(SummaryLayout((), tuple(KEYS), (None, None), ((), ())))


def test_the_layout_of_a_campaign_part_done_takes_the_keys_values_from_its_runs():
    """Built while the last runs execute: with ``values_of`` (the campaign's runs) the levels and the
    categories are those of every run, so the layout of the first runs to finish is the final one; from
    the finished runs alone a value not reached yet is missing."""
    records = _grid()
    first = records[:6]  # the amplitude 0 at every ratio and 0.01 at two: both metrics vary
    assert SummaryLayout.of(first, KEYS).levels == ((0.0, 0.01), tuple(RATIOS))
    part_done = SummaryLayout.of(first, KEYS, values_of=records)
    assert part_done == SummaryLayout.of(records, KEYS)
    # categories in the order of the campaign's runs, although the finished one is the second kind
    for r, kind in zip(records, ["auv", "ground"] * 8, strict=True):
        r.point["vehicle.kind"] = kind
    keys = [KEYS[0], "vehicle.kind"]
    assert SummaryLayout.of(records[1:3], keys).categories[1] == ("ground", "auv")
    assert SummaryLayout.of(records[1:3], keys, values_of=records).categories[1] == ("auv", "ground")
    # the metrics are still those of the finished runs: none finished, no layout
    failed = RunRecord("x", "s", {}, {}, "failed", 2, "RuntimeError: diverged")
    assert SummaryLayout.of([failed], KEYS, values_of=records) is None


def test_the_unlabelled_axes_skip_the_label_placement_and_the_png_is_unchanged(tmp_path):
    """The empty labels of the inner axes have a fixed place (no measuring of tick-label boxes in the
    draw); the reference is the same figure with matplotlib's automatic placement on every axis."""
    records = _grid()
    fixed = SummaryFigure(SummaryLayout.of(records, KEYS))
    automatic = SummaryFigure(SummaryLayout.of(records, KEYS))
    rows, cols = len(fixed.axes), len(fixed.axes[0])
    for i in range(rows):
        for j in range(cols):
            x_auto, y_auto = fixed.axes[i][j].xaxis._autolabelpos, fixed.axes[i][j].yaxis._autolabelpos
            assert (x_auto, y_auto) == (i == rows - 1, j == 0)  # only the labelled axes place their label
            assert (fixed.axes[i][j].get_xlabel() != "", fixed.axes[i][j].get_ylabel() != "") == (
                x_auto,
                y_auto,
            )
            automatic.axes[i][j].xaxis._autolabelpos = automatic.axes[i][j].yaxis._autolabelpos = True
    fixed.save(records, tmp_path / "fixed.png")
    automatic.save(records, tmp_path / "automatic.png")
    assert np.array_equal(imread(tmp_path / "fixed.png"), imread(tmp_path / "automatic.png"))
