"""Running campaigns on Dask: results table, resumption, retries and failures, identity with in-process runs.

The orchestration is exercised with small deterministic run functions of this module passed as
``run_fn`` (the documented seam): they take (scenario, overrides, log_path) like execute_run and return a
result dict shaped like RunResult.to_dict(), with metrics computed from the overrides by formulas the
assertions recompute. They are shipped to the workers by value (cloudpickle), since this test module is
not importable by name in the worker processes.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from matplotlib.image import imread

import hil.campaign.run as campaign_run
from hil.campaign.command import campaign_command
from hil.campaign.run import execute_run, local_cluster, open_client, plot_summary, run_campaign, same_results
from hil.campaign.spec import expand, load_campaign
from hil.errors import BadInputError

cloudpickle.register_pickle_by_value(sys.modules[__name__])

CAMPAIGN = """
name = "tiny"
scenario = "valve-uvms-disturbed"
[overrides]
duration_s = 0.2
[grid]
"disturbance.amplitude_m" = [0.01, 0.02]
"control.reset.dr" = [0.5, 1.0]
"""


def _count_call(log_path: str | Path | None) -> None:
    """One line per execution in logs/calls-<pid>.txt: how the tests count what ran."""
    assert log_path is not None
    log = Path(log_path)
    with open(log.parent / "calls.txt", "a", encoding="utf-8") as f:
        f.write(log.stem + "\n")


def formula_run(scenario: str, overrides: dict[str, Any], log_path: str | Path | None) -> dict[str, Any]:
    """A deterministic stand-in for a scenario run: metrics from the overrides, a log file written."""
    _count_call(log_path)
    started = time.perf_counter()
    a, dr = overrides["disturbance.amplitude_m"], overrides["control.reset.dr"]
    Path(log_path).write_text(f"{scenario} {a} {dr}\n", encoding="utf-8")
    metrics = {
        # 1.25, not 1: no two runs of CAMPAIGN share a value of either metric
        "max_abs_position_error_m": a * (1.25 - dr) + 0.001,
        "max_force_n": 10.0 * a + dr,
        "events": [1],
    }
    return {
        "scenario": scenario,
        "sim_time_s": overrides["duration_s"],
        "wall_time_s": time.perf_counter() - started,
        "rtf": 1.0 / max(time.perf_counter() - started, 1e-9),
        "metrics": metrics,
        "log": str(log_path),
    }


def failing_run(scenario: str, overrides: dict[str, Any], log_path: str | Path | None) -> dict[str, Any]:
    """Like formula_run, but a reset ratio of 1 always raises."""
    if overrides["control.reset.dr"] == 1.0:
        _count_call(log_path)
        raise RuntimeError(f"diverged at dr = {overrides['control.reset.dr']}\n(second line)")
    return formula_run(scenario, overrides, log_path)


def flaky_run(scenario: str, overrides: dict[str, Any], log_path: str | Path | None) -> dict[str, Any]:
    """Like formula_run, but every run's first attempt raises (a marker file remembers the attempt)."""
    marker = Path(f"{log_path}.attempted")
    if not marker.exists():
        marker.write_text("1", encoding="utf-8")
        _count_call(log_path)
        raise ConnectionError("lost the simulated rig")
    return formula_run(scenario, overrides, log_path)


def _calls(out: Path) -> list[str]:
    path = out / "logs" / "calls.txt"
    return path.read_text(encoding="utf-8").split() if path.exists() else []


@pytest.fixture(scope="module")
def scheduler() -> str:
    """One LocalCluster of 2 single-threaded worker processes for the module (a start costs seconds)."""
    with local_cluster(2) as cluster:
        yield cluster.scheduler_address


@pytest.fixture
def campaign_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN, encoding="utf-8")
    return path


def count_figure_builds(monkeypatch: pytest.MonkeyPatch, out: Path) -> list[int]:
    """A list that receives, each time the campaign builds its summary figure, how many run records existed
    in ``out`` then (the campaign module's SummaryFigure replaced by a counting subclass)."""
    built_with_records: list[int] = []

    class CountedFigure(campaign_run.SummaryFigure):
        def __init__(self, layout: campaign_run.SummaryLayout) -> None:
            built_with_records.append(len(list((out / "runs").glob("*.json"))))
            super().__init__(layout)

    monkeypatch.setattr(campaign_run, "SummaryFigure", CountedFigure)
    return built_with_records


def test_a_campaign_writes_records_logs_table_and_plot(scheduler, campaign_file, tmp_path, monkeypatch):
    out = tmp_path / "out"
    built_with_records = count_figure_builds(monkeypatch, out)
    result = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=formula_run)
    # one figure, built when no run waited for a worker any more: 2 of the 4 runs finished, the other 2
    # executing on the 2 workers. Its layout is the final one (built once): the keys' values are the
    # campaign's, and any two runs make both metrics vary (no two share a value of either)
    assert built_with_records == [2]
    assert (result.runs, result.done, result.failed, result.skipped) == (4, 4, 0, 0)
    runs = expand(load_campaign(campaign_file))
    table = pq.read_table(result.table).to_pylist()
    assert [row["run_id"] for row in table] == [r.run_id for r in runs]  # campaign order
    for row in table:
        a, dr = row["disturbance.amplitude_m"], row["control.reset.dr"]
        assert row["status"] == "done" and row["attempts"] == 1 and row["error"] is None
        assert row["max_abs_position_error_m"] == pytest.approx(a * (1.25 - dr) + 0.001, rel=1e-12)
        assert row["max_force_n"] == pytest.approx(10 * a + dr, rel=1e-12)
        assert row["sim_time_s"] == 0.2
        assert "events" not in row  # non-scalar metrics stay in the record, out of the table
        assert Path(row["log"]) == out.resolve() / "logs" / f"{row['run_id']}.mcap"
        assert Path(row["log"]).read_text(encoding="utf-8").split() == [
            "valve-uvms-disturbed",
            str(a),
            str(dr),
        ]
        record = json.loads((out / "runs" / f"{row['run_id']}.json").read_text(encoding="utf-8"))
        assert record["status"] == "done" and record["result"]["metrics"]["events"] == [1]
    csv_rows = pacsv.read_csv(result.csv).to_pylist()
    assert [r["run_id"] for r in csv_rows] == [r["run_id"] for r in table]
    assert result.plot is not None and result.plot.stat().st_size > 10_000
    # the campaign built the plot's figure while its last runs executed: the same PNG as one built after
    after = plot_summary(result.records, load_campaign(campaign_file).swept_keys, tmp_path / "after.png")
    assert np.array_equal(imread(result.plot), imread(after))
    assert sorted(_calls(out)) == sorted(r.run_id for r in runs)
    assert result.to_dict() == {
        "campaign": "tiny",
        "runs": 4,
        "done": 4,
        "failed": 0,
        "skipped": 0,
        "table": str(result.table),
        "wall_time_s": round(result.wall_time_s, 3),
    }


def test_no_figure_is_built_ahead_from_one_finished_run(scheduler, tmp_path, monkeypatch):
    """2 runs on the 2 workers: no run ever waits, but one finished run cannot tell which metrics vary, so
    the figure is built once, at the end, with both records."""
    path = tmp_path / "two.toml"
    path.write_text(CAMPAIGN.replace("[0.01, 0.02]", "[0.01]"), encoding="utf-8")
    out = tmp_path / "out"
    built_with_records = count_figure_builds(monkeypatch, out)
    result = run_campaign(path, scheduler=scheduler, out_dir=out, run_fn=formula_run)
    assert (result.runs, result.done) == (2, 2) and result.plot is not None
    assert built_with_records == [2]


def test_a_second_run_executes_nothing_new_and_an_extended_grid_only_the_new_runs(
    scheduler, campaign_file, tmp_path
):
    out = tmp_path / "out"
    first = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=formula_run)
    assert first.done == 4 and len(_calls(out)) == 4
    again = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=formula_run)
    assert (again.runs, again.done, again.failed, again.skipped) == (4, 0, 0, 4)
    assert len(_calls(out)) == 4  # nothing executed
    assert pq.read_table(again.table).to_pylist() == pq.read_table(first.table).to_pylist()
    campaign_file.write_text(CAMPAIGN.replace("[0.5, 1.0]", "[0.5, 1.0, 0.25]"), encoding="utf-8")
    extended = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=formula_run)
    assert (extended.runs, extended.done, extended.skipped) == (6, 2, 4)
    new = [r.run_id for r in expand(load_campaign(campaign_file)) if r.point["control.reset.dr"] == 0.25]
    assert _calls(out)[4:] == new or sorted(_calls(out)[4:]) == sorted(new)


def test_a_failing_run_is_retried_once_and_reported_without_stopping_the_others(
    scheduler, campaign_file, tmp_path
):
    out = tmp_path / "out"
    result = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=failing_run)
    assert (result.done, result.failed) == (2, 2)
    rows = {
        (r["disturbance.amplitude_m"], r["control.reset.dr"]): r
        for r in pq.read_table(result.table).to_pylist()
    }
    for a in (0.01, 0.02):
        bad, good = rows[(a, 1.0)], rows[(a, 0.5)]
        assert bad["status"] == "failed" and bad["attempts"] == 2
        assert bad["error"] == "RuntimeError: diverged at dr = 1.0 (second line)"  # one line
        assert bad["max_force_n"] is None
        assert good["status"] == "done" and good["max_force_n"] == pytest.approx(10 * a + 0.5)
    calls = _calls(out)
    failed_ids = {r.run_id for r in result.records if r.status == "failed"}
    assert all(calls.count(rid) == 2 for rid in failed_ids)  # first attempt + one retry
    assert "failed" in result.summary() and "diverged" in result.summary()
    # failed runs are not "finished": the next invocation tries them again
    again = run_campaign(campaign_file, scheduler=scheduler, out_dir=out, run_fn=failing_run)
    assert (again.skipped, again.failed, again.done) == (2, 2, 0)


def test_a_run_that_fails_once_succeeds_on_its_retry(scheduler, campaign_file, tmp_path):
    result = run_campaign(campaign_file, scheduler=scheduler, out_dir=tmp_path / "out", run_fn=flaky_run)
    assert (result.done, result.failed) == (4, 0)
    assert [r.attempts for r in result.records] == [2, 2, 2, 2]
    no_retry = run_campaign(
        campaign_file, scheduler=scheduler, out_dir=tmp_path / "out2", run_fn=flaky_run, retries=0
    )
    assert (no_retry.done, no_retry.failed) == (0, 4)
    assert {r.error for r in no_retry.records} == {"ConnectionError: lost the simulated rig"}


def test_cluster_results_equal_the_same_runs_done_one_by_one_in_process(scheduler, campaign_file, tmp_path):
    result = run_campaign(campaign_file, scheduler=scheduler, out_dir=tmp_path / "out", run_fn=formula_run)
    campaign = load_campaign(campaign_file)
    (tmp_path / "direct").mkdir()
    for run, record in zip(expand(campaign), result.records, strict=True):
        direct = formula_run(campaign.scenario, run.overrides, tmp_path / "direct" / f"{run.run_id}.mcap")
        assert same_results(direct, record.result)
        assert direct != record.result  # the wall-clock fields differ, and only they
    assert not same_results(
        {**result.records[0].result, "metrics": {"max_force_n": 0.0}}, result.records[0].result
    )


def held_run(event_name: str, i: int) -> int:
    """A task that waits (at most 30 s) until the test sets the named distributed Event."""
    from distributed import Event

    Event(event_name).wait(timeout=30)
    return i


def _assignments(dask_scheduler: Any) -> tuple[list[int], int]:
    """Tasks assigned to each worker (running or waiting there), and tasks waiting on the scheduler."""
    return sorted(len(ws.processing) for ws in dask_scheduler.workers.values()), len(dask_scheduler.queued)


def test_the_local_cluster_gives_each_worker_one_run_at_a_time_and_samples_no_profile(scheduler):
    """Six held tasks submitted together on the 2 single-threaded workers: one on each worker, four
    waiting on the scheduler for the first worker free (Dask's default worker-saturation 1.1 would put two
    on each, and a worker falling idle could not take the one waiting behind another worker's run). No
    worker runs the statistical profiler's callback."""
    from distributed import Client, Event

    with Client(scheduler) as client:
        name = f"release-{time.time_ns()}"
        release = Event(name, client=client)
        # submitted together, as run_campaign submits a campaign's runs
        futures = client.map(held_run, [name] * 6, range(6), key=[f"held-{i}-{name}" for i in range(6)])
        try:
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline:  # the scheduler places the six tasks as it receives them
                per_worker, queued = client.run_on_scheduler(_assignments)
                if sum(per_worker) + queued == 6:
                    break
                time.sleep(0.02)
            assert (per_worker, queued) == ([1, 1], 4)
            callbacks = client.run(lambda dask_worker: sorted(dask_worker.periodic_callbacks))
            assert len(callbacks) == 2 and all("profile" not in names for names in callbacks.values())
        finally:
            release.set()
        assert client.gather(futures) == list(range(6))


def _intervals_ms(server: Any) -> dict[str, float]:
    """A Dask server's periodic callbacks and their intervals (ms)."""
    return {name: pc.callback_time for name, pc in server.periodic_callbacks.items()}


def test_a_scaled_local_cluster_runs_its_new_worker_and_nanny_with_the_campaign_settings():
    """Every server of a local_cluster scaled from 1 to 2 workers, the new worker's nanny (in this process)
    included, runs the event-loop tick every 1 s, the memory monitor every 1 s and the system monitor every
    2 s (CLUSTER_CONFIG; Dask's defaults are 20 ms, 100 ms and 500 ms), and no worker the profiler."""
    from distributed import Client

    expected = {"tick": 1000.0, "monitor": 2000.0, "memory_monitor": 1000.0}
    with local_cluster(1) as cluster, Client(cluster) as client:
        with pytest.raises(ValueError, match="workers"):
            campaign_run.scale_local_cluster(cluster, client, 0)
        campaign_run.scale_local_cluster(cluster, client, 2)
        assert len(client.nthreads()) == 2
        nannies = [_intervals_ms(nanny) for nanny in cluster.workers.values()]
        workers = list(client.run(_intervals_ms_of_worker).values())
        for intervals in [*nannies, *workers, _intervals_ms(cluster.scheduler)]:
            assert {k: intervals[k] for k in ("tick", "monitor")} == {"tick": 1000.0, "monitor": 2000.0}
        for intervals in [*nannies, *workers]:
            assert {k: intervals[k] for k in expected} == expected
        assert len(workers) == 2 and all(not any("profile" in k for k in w) for w in workers)


def _intervals_ms_of_worker(dask_worker: Any) -> dict[str, float]:
    return _intervals_ms(dask_worker)


def test_the_default_local_cluster(campaign_file, tmp_path, monkeypatch):
    """No scheduler: run_campaign starts (and stops) its own LocalCluster of `workers` processes. On one
    worker the summary figure is built when one run is left (the others finished, none waiting)."""
    out = tmp_path / "out"
    built_with_records = count_figure_builds(monkeypatch, out)
    result = run_campaign(campaign_file, workers=1, out_dir=out, run_fn=formula_run)
    assert (result.done, result.failed) == (4, 0)
    assert built_with_records == [3]


def test_bad_cluster_options(campaign_file, tmp_path):
    with (
        pytest.raises(BadInputError, match="--workers: not with --scheduler"),
        open_client(2, "tcp://127.0.0.1:1"),
    ):
        pass
    with (
        pytest.raises(BadInputError, match="expected an address like tcp://HOST:8786"),
        open_client(None, "host"),
    ):
        pass
    with pytest.raises(BadInputError, match="--workers: expected an integer >= 1"), open_client(0, None):
        pass


def test_an_invalid_run_stops_the_campaign_before_it_starts(campaign_file, tmp_path):
    campaign_file.write_text(CAMPAIGN.replace("[0.5, 1.0]", "[0.5, 1.5]"), encoding="utf-8")
    with pytest.raises(BadInputError, match=r"tiny.toml: run \w{12} \(.*control.reset.dr = 1.5\)"):
        run_campaign(campaign_file, workers=1, out_dir=tmp_path / "out", run_fn=formula_run)
    assert not (tmp_path / "out").exists()


def test_execute_run_is_importable_by_name():
    # what a remote worker does with the task: import the function by its qualified name
    module = __import__("hil.campaign.run", fromlist=["execute_run"])
    assert module.execute_run is execute_run


def test_the_cli_function_prints_the_json_line_last_and_returns_the_exit_code(
    scheduler, campaign_file, tmp_path, capsys
):
    out = tmp_path / "out"
    code = campaign_command(campaign_file, scheduler=scheduler, out=out, as_json=True, run_fn=failing_run)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    data = json.loads(last)
    assert code == 1  # two runs failed
    assert set(data) == {"campaign", "runs", "done", "failed", "skipped", "table", "wall_time_s"}
    assert (data["campaign"], data["runs"], data["done"], data["failed"], data["skipped"]) == (
        "tiny",
        4,
        2,
        2,
        0,
    )
    assert Path(data["table"]) == out.resolve() / "results.parquet"
    code = campaign_command(campaign_file, scheduler=scheduler, out=tmp_path / "ok", run_fn=formula_run)
    text = capsys.readouterr().out
    assert code == 0
    assert text.startswith("campaign tiny: 4 runs, 4 done, 0 failed, 0 skipped")


def test_real_runs_through_the_cluster_equal_the_same_runs_done_in_process(scheduler, tmp_path):
    """The real run function (execute_run -> run_scenario) on two tiny runs: the cluster's results are
    those of calling execute_run here, one run after the other (all but the wall-clock fields)."""
    from hil.log.reader import log_info

    path = tmp_path / "real.toml"
    path.write_text(
        'name = "real"\nscenario = "valve-uvms-disturbed"\n[overrides]\nduration_s = 0.1\n'
        '[grid]\n"control.reset.dr" = [0.35, 1.0]\n',
        encoding="utf-8",
    )
    result = run_campaign(path, scheduler=scheduler, out_dir=tmp_path / "out")
    assert (result.done, result.failed) == (2, 0)
    campaign = load_campaign(path)
    (tmp_path / "direct").mkdir()
    for run, record in zip(expand(campaign), result.records, strict=True):
        direct = execute_run(campaign.scenario, run.overrides, tmp_path / "direct" / f"{run.run_id}.mcap")
        assert record.result["sim_time_s"] == pytest.approx(0.1)
        assert same_results(direct, record.result)
        info = log_info(record.result["log"])
        assert not info["truncated"] and info["message_count"] > 0
        assert info["message_count"] == log_info(direct["log"])["message_count"]
