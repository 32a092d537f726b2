"""Executing a campaign on Dask distributed: a LocalCluster on this machine, or an existing cluster.

Each run is one task: the top-level function :func:`execute_run` (importable by any worker that has
vms-hil installed) loads the scenario with the run's overrides and calls the scenario runner. The
driver (this process) collects the results as they complete, retries a failed run once, writes each
run's record to ``out_dir/runs/<run_id>.json`` as soon as it is known (so an interrupted campaign
loses nothing), and at the end writes the results table and the summary plot. Layout of ``out_dir``::

    runs/<run_id>.json      one record per run: overrides, status, attempts, error, the run's result
    logs/<run_id>.mcap      the run's MCAP log (written by the worker)
    results.parquet         one row per run: run_id, status, attempts, error, swept keys, metrics
    results.csv             the same table
    summary.png             each metric against each swept key
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.campaign.spec import Campaign, RunSpec, check_runs, expand, load_campaign
from hil.errors import BadInputError

#: The run function's signature: (base scenario, overrides, log path or None) -> the run's result dict
#: (``RunResult.to_dict()``: scenario, sim_time_s, wall_time_s, rtf, metrics {...}, log, log_close_s).
RunFn = Callable[[str, dict[str, Any], "str | Path | None"], dict[str, Any]]

#: Result fields that depend on the wall clock or the output location, not on the simulation.
NONDETERMINISTIC_FIELDS = ("wall_time_s", "rtf", "log", "log_close_s")

_RECORD_VERSION = 1

#: The summary plot's resolution (dots per inch) and the most values of a key that are each a tick.
_PLOT_DPI = 110
_MAX_LEVEL_TICKS = 6
#: Tick labels and grid as matplotlib defaults while the figure is made: set per axis (tick_params, grid)
#: they would make every axis's ticks at once, and again in the draw.
_PLOT_STYLE = {"xtick.labelsize": 7, "ytick.labelsize": 7, "axes.grid": True, "grid.alpha": 0.3}


def execute_run(base: str, overrides: dict[str, Any], log_path: str | Path | None) -> dict[str, Any]:
    """One campaign run, as a worker executes it: ``run_scenario(load_scenario(base, overrides))``.

    Top-level and importable (``hil.campaign.run.execute_run``) so that Dask workers, local or remote,
    import it by name. Returns ``RunResult.to_dict()``; raises what the scenario loader or runner raises.
    """
    from hil.scenario import load_scenario
    from hil.system.run import run_scenario

    scenario = load_scenario(base, overrides)
    result = run_scenario(scenario, log_path=Path(log_path) if log_path is not None else None)
    return result.to_dict()


@dataclass
class RunRecord:
    """What is known about one run: stored as ``out_dir/runs/<run_id>.json``."""

    run_id: str
    scenario: str
    overrides: dict[str, Any]
    point: dict[str, Any]
    status: str  # "done" or "failed"
    attempts: int
    error: str | None = None
    result: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON record."""
        return {
            "version": _RECORD_VERSION,
            "run_id": self.run_id,
            "scenario": self.scenario,
            "overrides": self.overrides,
            "point": self.point,
            "status": self.status,
            "attempts": self.attempts,
            "error": self.error,
            "result": self.result,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunRecord:
        """Inverse of to_dict."""
        return cls(
            run_id=data["run_id"],
            scenario=data["scenario"],
            overrides=dict(data["overrides"]),
            point=dict(data["point"]),
            status=data["status"],
            attempts=int(data["attempts"]),
            error=data.get("error"),
            result=data.get("result"),
        )


@dataclass
class CampaignResult:
    """The outcome of :func:`run_campaign`.

    ``done`` and ``failed`` count the runs executed by this call; ``skipped`` the runs found finished in
    ``out_dir`` and not run again; ``runs`` = done + failed + skipped. ``records`` are in campaign order.
    """

    campaign: str
    runs: int
    done: int
    failed: int
    skipped: int
    table: Path
    csv: Path
    plot: Path | None
    wall_time_s: float
    records: list[RunRecord] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The `hil campaign --json` object."""
        return {
            "campaign": self.campaign,
            "runs": self.runs,
            "done": self.done,
            "failed": self.failed,
            "skipped": self.skipped,
            "table": str(self.table),
            "wall_time_s": round(self.wall_time_s, 3),
        }

    def summary(self) -> str:
        """What `hil campaign` prints without --json: counts, failures, where the outputs are."""
        lines = [
            f"campaign {self.campaign}: {self.runs} runs, {self.done} done, {self.failed} failed, "
            f"{self.skipped} skipped (finished before), {self.wall_time_s:.1f} s"
        ]
        for r in self.records:
            if r.status == "failed":
                lines.append(f"  failed {r.run_id} after {r.attempts} attempts: {r.error}")
        lines.append(f"  table: {self.table} (and {self.csv.name})")
        if self.plot is not None:
            lines.append(f"  plot:  {self.plot}")
        return "\n".join(lines)


# --- the cluster -------------------------------------------------------------------------------------------
def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A dask.distributed Client: to the scheduler at ``scheduler`` (``tcp://HOST:PORT``), or to a new
    LocalCluster of ``workers`` single-threaded worker processes bound to 127.0.0.1, dashboard off.
    The LocalCluster is shut down on exit.
    """
    from distributed import Client

    if scheduler is not None:
        if workers is not None:
            raise BadInputError("--workers: not with --scheduler (an existing cluster has its own workers)")
        if "://" not in scheduler:
            raise BadInputError(f"--scheduler: expected an address like tcp://HOST:8786, found {scheduler!r}")
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise BadInputError(
                f"--scheduler: cannot connect to the Dask scheduler at {scheduler} ({exc})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = default_workers() if workers is None else workers
    if n < 1:
        raise BadInputError(f"--workers: expected an integer >= 1, found {n}")
    with local_cluster(n) as cluster, Client(cluster) as client:
        yield client


#: Dask settings of the campaign's own LocalCluster (not of a cluster given by address: its settings are its
#: owner's). Measured on the example campaign (docs/campaigns.md): Dask's defaults cost the driver and each
#: worker 3-5 % of a core during the runs, which a worker's event loop takes from the simulation's thread
#: under the GIL, and let a worker sit idle at the end while another still holds a queued run.
CLUSTER_CONFIG: dict[str, Any] = {
    # one run in flight per single-threaded worker (the default 1.1 rounds up to 2: a run queued on a busy
    # worker is not taken by one that falls idle at the end of the campaign); the rest wait on the scheduler
    # and go to the first worker free
    "distributed.scheduler.worker-saturation": 1.0,
    # nothing is ever queued on a worker, so there is nothing to steal (the balancing runs every second)
    "distributed.scheduler.work-stealing": False,
    # the statistical profiler samples the running task every 10 ms on the worker's event loop, holding the
    # GIL the run needs; its only reader is the dashboard, off here
    "distributed.worker.profile.enabled": False,
    # every server's event-loop health check (every 20 ms by default); at 1 s it still reports a loop
    # blocked for longer than its 3 s limit
    "distributed.admin.tick.interval": "1s",
    # each worker and its nanny read the worker process's memory (psutil) every 100 ms by default, for the
    # spill/pause/terminate thresholds; a run stores nothing in Dask's memory, and at 1 s the nanny still
    # stops a worker that outgrows its memory limit
    "distributed.worker.memory.monitor-interval": "1s",
    # every server's system monitor (CPU, memory, disk and network counters for the dashboard and the
    # heartbeats) samples every 500 ms by default. With the two: an idle cluster of 2 workers costs 0.012
    # instead of 0.030 core (the driver 0.006 instead of 0.015, each worker 0.003 instead of 0.007)
    "distributed.admin.system-monitor.interval": "2s",
}


def local_cluster(workers: int) -> Any:
    """A dask LocalCluster on this machine: ``workers`` processes of one thread each (the runs are
    CPU-bound Python, threads would share the GIL), everything bound to 127.0.0.1, the dashboard off
    (the scheduler's small HTTP endpoint for health checks on an ephemeral port), logs below ERROR
    silenced, and :data:`CLUSTER_CONFIG` (one run per worker at a time, no profiler). Use it as a context
    manager; it stops its workers on exit. Add workers with :func:`scale_local_cluster`, which gives them
    (and their nannies) the same settings.
    """
    import dask
    from distributed import LocalCluster

    # the scheduler and the nannies (in this process) read their settings when they are made, here, and a
    # nanny hands them on to its worker process (Nanny merges dask.config.config into the worker's config)
    with dask.config.set(CLUSTER_CONFIG):
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        )


def scale_local_cluster(cluster: Any, client: Any, workers: int) -> None:
    """Scale a :func:`local_cluster` to ``workers`` worker processes and wait (``client``) until they are
    up. The nanny of a worker added by ``cluster.scale`` lives in this process and reads Dask's settings
    when it is made, i.e. during the wait: made outside :data:`CLUSTER_CONFIG` it would run Dask's default
    event-loop tick (20 ms), memory monitor (100 ms) and system monitor (500 ms), measured at 0.011 core
    more for this process than a nanny made by ``local_cluster``.
    """
    import dask

    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, found {workers}")
    with dask.config.set(CLUSTER_CONFIG):
        cluster.scale(workers)
        client.wait_for_workers(workers)


# --- records on disk ---------------------------------------------------------------------------------------
def _record_path(out_dir: Path, rid: str) -> Path:
    return out_dir / "runs" / f"{rid}.json"


def _write_record(out_dir: Path, record: RunRecord) -> None:
    """Atomically (write, then rename): a campaign killed mid-write leaves no half record."""
    path = _record_path(out_dir, record.run_id)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record.to_dict(), indent=1, default=str), encoding="utf-8")
    tmp.replace(path)


def _finished(out_dir: Path, run: RunSpec, scenario: str) -> RunRecord | None:
    """The stored record of a run finished before, or None (absent, failed, unreadable, or not this run)."""
    path = _record_path(out_dir, run.run_id)
    try:
        record = RunRecord.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    same = record.scenario == scenario and record.overrides == run.overrides
    return record if record.status == "done" and same else None


def _error_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- the campaign ------------------------------------------------------------------------------------------
def run_campaign(
    campaign: Campaign | str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    out_dir: Path,
    progress: bool = False,
    run_fn: RunFn = execute_run,
    retries: int = 1,
) -> CampaignResult:
    """Run every run of a campaign on Dask, skipping those finished before in ``out_dir``.

    ``campaign``: a loaded Campaign or the path of a campaign file. ``workers``: size of the
    LocalCluster (default: one per core); ``scheduler``: address of an existing cluster instead (its
    workers need vms-hil installed, and ``out_dir`` on a file system they share with this machine for the
    logs). ``progress``: a tqdm bar on stderr. ``run_fn``: the function each task calls with
    (scenario, overrides, log_path) — :func:`execute_run` unless a caller substitutes its own top-level
    function (tests do, to exercise the orchestration on cheap deterministic runs). A run whose task
    raises is submitted again up to ``retries`` times; if it still fails it is recorded as failed with
    its error message and the others go on. Every run is validated (scenario + overrides) before any
    starts: bad input raises BadInputError and nothing runs.
    """
    started = time.perf_counter()
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign)
    if retries < 0:
        raise ValueError(f"retries: expected an integer >= 0, found {retries}")
    runs = expand(campaign)
    check_runs(campaign, runs)
    out_dir = Path(out_dir).resolve()
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)

    records: dict[str, RunRecord] = {}
    for run in runs:
        record = _finished(out_dir, run, campaign.scenario)
        if record is not None:
            records[run.run_id] = record
    skipped = len(records)
    pending = [run for run in runs if run.run_id not in records]
    prepared: list[SummaryFigure] = []

    def prepare_plot(finished: Mapping[str, RunRecord]) -> None:
        # Called while every run left is executing (none waits for a worker): build the summary plot's
        # figure, the part of the plot that needs no data (about 40 % of its cost), for the runs known, so
        # that the campaign's serial end only draws the points. The keys' values are those of the campaign's
        # runs (known before they finish); the metrics those of the finished runs. Built again if a result
        # changes the layout (a metric that varied in no run before); at the end, if the finished runs' own
        # layout is another (a run failed), plot_summary builds its own.
        known = [r for r in (records.get(run.run_id) or finished.get(run.run_id) for run in runs) if r]
        if len(known) < 2:  # one run says nothing about which metrics vary (on many workers: the start)
            return
        layout = SummaryLayout.of(known, campaign.swept_keys, values_of=runs)
        if layout is not None and (not prepared or prepared[-1].layout != layout):
            prepared[:] = [SummaryFigure(layout)]

    if pending:
        records.update(
            _execute(campaign, pending, workers, scheduler, out_dir, progress, run_fn, retries, prepare_plot)
        )
    ordered = [records[run.run_id] for run in runs]
    table, csv = write_table(ordered, campaign.swept_keys, out_dir)
    plot = plot_summary(
        ordered, campaign.swept_keys, out_dir / "summary.png", prepared[0] if prepared else None
    )
    failed = sum(r.status == "failed" for r in ordered)
    return CampaignResult(
        campaign=campaign.name,
        runs=len(runs),
        done=len(runs) - skipped - failed,
        failed=failed,
        skipped=skipped,
        table=table,
        csv=csv,
        plot=plot,
        wall_time_s=time.perf_counter() - started,
        records=ordered,
    )


def _execute(
    campaign: Campaign,
    pending: list[RunSpec],
    workers: int | None,
    scheduler: str | None,
    out_dir: Path,
    progress: bool,
    run_fn: RunFn,
    retries: int,
    while_last_runs: Callable[[Mapping[str, RunRecord]], None] | None = None,
) -> dict[str, RunRecord]:
    """Submit the pending runs, collect them as they complete (retrying failures), write each record.

    ``while_last_runs(finished)`` is called with the records so far whenever no run is left waiting for a
    worker: the runs not finished are no more than the cluster's worker threads (one run in flight per
    thread, CLUSTER_CONFIG), so each is executing and the driver only waits. Measured on the example
    (docs/campaigns.md): the runs of equal cost end together on 2 workers, so work left for the moment
    one run is left would run after the last one, with both cores idle; at this moment it shares the
    cores with the last runs instead (and on one worker it has the second core to itself).
    """
    from distributed import as_completed
    from tqdm import tqdm

    by_id = {run.run_id: run for run in pending}
    out: dict[str, RunRecord] = {}
    with (
        open_client(workers, scheduler) as client,
        tqdm(total=len(pending), desc=campaign.name, unit="run", disable=not progress) as bar,
    ):
        token = uuid.uuid4().hex[:8]
        run_of: dict[str, str] = {}  # task key -> run id

        def submit(runs: list[RunSpec], attempt: int) -> list[Any]:
            # a key per run, attempt and invocation: a retry is a new task, a long-lived scheduler never
            # confuses two invocations, and the dashboard names the run
            keys = [f"{campaign.name}-{run.run_id}-{attempt}-{token}" for run in runs]
            run_of.update(zip(keys, (run.run_id for run in runs), strict=True))
            return client.map(
                run_fn,
                [campaign.scenario] * len(runs),
                [run.overrides for run in runs],
                [str(out_dir / "logs" / f"{run.run_id}.mcap") for run in runs],
                key=keys,
                pure=False,
            )

        attempts = {run.run_id: 1 for run in pending}
        # all the runs in one submission: the scheduler sees one group of independent tasks and queues
        # them, handing each worker one at a time (CLUSTER_CONFIG) in campaign order. Submitted one by one,
        # the first few would be placed on the workers directly, two on each.
        futures = as_completed(submit(pending, 1))

        # the worker threads when the runs are submitted (workers joining later only make it early)
        slots = max(1, sum(client.nthreads().values()))

        def none_waiting() -> None:
            if while_last_runs is not None and 0 < len(run_of) <= slots:
                while_last_runs(out)

        try:
            none_waiting()
            for future in futures:
                rid = run_of.pop(future.key)
                run = by_id[rid]
                if future.status == "finished":
                    record = RunRecord(
                        rid,
                        campaign.scenario,
                        run.overrides,
                        run.point,
                        "done",
                        attempts[rid],
                        None,
                        future.result(),
                    )
                else:
                    try:
                        exc = future.exception()
                    except Exception as lost:  # cancelled: the scheduler lost the task
                        exc = lost
                    if attempts[rid] <= retries:
                        attempts[rid] += 1
                        futures.add(submit([run], attempts[rid])[0])
                        continue
                    record = RunRecord(
                        rid,
                        campaign.scenario,
                        run.overrides,
                        run.point,
                        "failed",
                        attempts[rid],
                        _error_line(exc),
                    )
                future.release()
                _write_record(out_dir, record)
                out[rid] = record
                bar.update(1)
                none_waiting()
        except BaseException:
            client.cancel(list(futures.futures))
            raise
    return out


# --- the results table -------------------------------------------------------------------------------------
def _cell(value: Any) -> Any:
    """Table cell: scalars as they are, anything else (a per-axis list) as its JSON text."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value, separators=(",", ":"))


def _scalar_metrics(result: Mapping[str, Any] | None) -> dict[str, Any]:
    """The run's top-level numbers (sim_time_s, wall_time_s, rtf) and its scalar metrics."""
    if not result:
        return {}
    row = {k: result[k] for k in ("sim_time_s", "wall_time_s", "rtf") if k in result}
    for key, value in (result.get("metrics") or {}).items():
        if value is None or isinstance(value, bool | int | float | str):
            row[key] = value
    return row


def table_rows(records: list[RunRecord], swept_keys: list[str]) -> list[dict[str, Any]]:
    """One dict per run: run_id, status, attempts, error, the swept keys, the scalar metrics, log."""
    rows = []
    for r in records:
        row: dict[str, Any] = {
            "run_id": r.run_id,
            "status": r.status,
            "attempts": r.attempts,
            "error": r.error,
        }
        row.update({key: _cell(r.point.get(key, r.overrides.get(key))) for key in swept_keys})
        row.update(_scalar_metrics(r.result))
        row["log"] = (r.result or {}).get("log")
        rows.append(row)
    return rows


def write_table(records: list[RunRecord], swept_keys: list[str], out_dir: Path) -> tuple[Path, Path]:
    """results.parquet and results.csv in out_dir (pyarrow), one row per run in campaign order."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    rows = table_rows(records, swept_keys)
    columns: list[str] = list(dict.fromkeys(k for row in rows for k in row))
    log_last = [c for c in columns if c != "log"] + ["log"]
    table = pa.table({c: pa.array([row.get(c) for row in rows]) for c in log_last})
    parquet_path, csv_path = out_dir / "results.parquet", out_dir / "results.csv"
    pq.write_table(table, parquet_path)
    pacsv.write_csv(table, csv_path)
    return parquet_path, csv_path


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _x_value(record: RunRecord | RunSpec, key: str) -> Any:
    return _cell(record.point.get(key, record.overrides.get(key)))


@dataclass(frozen=True)
class SummaryLayout:
    """What the summary plot's panels are, decided by the finished runs: the metrics (rows) and, for each
    swept key (columns), its category names (a non-numeric key) or None (a numeric one) and its values."""

    metrics: tuple[str, ...]
    swept_keys: tuple[str, ...]
    categories: tuple[tuple[str, ...] | None, ...]
    levels: tuple[tuple[float, ...], ...]

    @classmethod
    def of(
        cls,
        records: list[RunRecord],
        swept_keys: list[str],
        values_of: Sequence[RunRecord | RunSpec] | None = None,
    ) -> SummaryLayout | None:
        """The layout for these records; None when there is no swept key, no finished run or no metric
        that varies (numeric metrics only; a metric equal in every run is left out). The keys' values
        (levels, categories in order of appearance) are those of the finished runs, or of ``values_of``
        (a campaign's runs, in campaign order: the layout its finished runs will have, before they finish).
        """
        done = [r for r in records if r.status == "done" and r.result]
        if not done or not swept_keys:
            return None
        metric_rows = [_scalar_metrics({"metrics": r.result.get("metrics")}) for r in done]
        metrics = [
            m
            for m in dict.fromkeys(k for row in metric_rows for k in row)
            if _numeric([row.get(m) for row in metric_rows if row.get(m) is not None])
            and any(row.get(m) is not None for row in metric_rows)
        ]
        if len(done) > 1:  # a metric equal in every run (no deadline miss anywhere) says nothing here
            metrics = [m for m in metrics if len({row.get(m) for row in metric_rows}) > 1]
        if not metrics:
            return None
        categories: list[tuple[str, ...] | None] = []
        levels: list[tuple[float, ...]] = []
        for key in swept_keys:
            xs_raw = [_x_value(r, key) for r in (done if values_of is None else values_of)]
            if _numeric(xs_raw):
                categories.append(None)
                levels.append(tuple(sorted({float(x) for x in xs_raw})))
            else:
                names = tuple(dict.fromkeys(str(x) for x in xs_raw))
                categories.append(names)
                levels.append(tuple(float(i) for i in range(len(names))))
        return cls(tuple(metrics), tuple(swept_keys), tuple(categories), tuple(levels))


class SummaryFigure:
    """The summary plot's figure for a :class:`SummaryLayout`: panels, labels, locators and tick objects,
    built before the data are known (a campaign builds it while its last runs execute, see run_campaign);
    :meth:`save` adds the runs' points and writes the PNG. ``figure``: the matplotlib Figure; ``axes``:
    its panels, ``axes[i][j]`` metric i against key j.

    Rows are metrics (the y axis shared along a row), columns swept keys (the x axis shared down a column).
    A numeric key's ticks are its values when it takes at most a few (a grid axis), a non-numeric key (a
    vehicle kind) is placed on categories.
    """

    #: ticks made ahead on each y axis: MaxNLocator(nbins=4) shows 3 to 6 (more are made in the draw)
    _Y_TICKS_AHEAD = 6

    def __init__(self, layout: SummaryLayout) -> None:
        from matplotlib import rc_context
        from matplotlib.figure import Figure
        from matplotlib.ticker import FixedLocator, MaxNLocator

        if not layout.metrics or not layout.swept_keys:
            raise ValueError(f"layout: expected at least one metric and one swept key, found {layout}")
        self.layout = layout
        rows, cols = len(layout.metrics), len(layout.swept_keys)
        width, height = 3.2 * cols, 2.4 * rows
        with rc_context(_PLOT_STYLE):
            # a Figure of its own, not pyplot's: nothing global to register and close
            self.figure = Figure(figsize=(width, height), dpi=_PLOT_DPI)
            self.axes = self.figure.subplots(rows, cols, squeeze=False, sharex="col", sharey="row")
            # Fixed margins in inches (room for the 7-8 pt tick labels and axis labels) instead of
            # tight_layout, which draws the whole figure once more to measure it.
            self.figure.subplots_adjust(
                left=0.75 / width,
                right=1.0 - 0.12 / width,
                bottom=0.6 / height,
                top=1.0 - 0.12 / height,
                wspace=0.3,  # fractions of a panel's width / height: the neighbours' tick labels
                hspace=0.3,
            )
            # Ticks where they say something, and few: matplotlib makes every tick of every panel (marks,
            # grid line, label), most of the plot's cost. The locator of a shared axis is its column's or
            # row's: set once.
            for j, (key, names, levels) in enumerate(
                zip(layout.swept_keys, layout.categories, layout.levels, strict=True)
            ):
                bottom = self.axes[-1][j]
                if names is not None:
                    bottom.set_xticks(range(len(names)), names, rotation=30, fontsize=7)
                else:
                    bottom.xaxis.set_major_locator(
                        FixedLocator(levels) if len(levels) <= _MAX_LEVEL_TICKS else MaxNLocator(nbins=4)
                    )
                bottom.set_xlabel(key, fontsize=8)
            for i, metric in enumerate(layout.metrics):
                self.axes[i][0].yaxis.set_major_locator(MaxNLocator(nbins=4))
                self.axes[i][0].set_ylabel(metric, fontsize=8)
            for j, levels in enumerate(layout.levels):
                n_x = len(levels) if len(levels) <= _MAX_LEVEL_TICKS else 6
                for i in range(rows):  # the tick objects the draw would make, made now
                    self.axes[i][j].xaxis.get_major_ticks(n_x)
                    self.axes[i][j].yaxis.get_major_ticks(self._Y_TICKS_AHEAD)
                    # An axis without a label (all but the bottom row's x, the left column's y) fixes its
                    # empty label's place: else each draw places it clear of the tick labels, measuring
                    # their boxes and the spine's (5 % of the draw, measured; the pixels are the same).
                    if i != rows - 1:
                        self.axes[i][j].xaxis.set_label_coords(0.5, 0.0)
                    if j != 0:
                        self.axes[i][j].yaxis.set_label_coords(0.0, 0.5)

    def save(self, records: list[RunRecord], path: Path) -> Path:
        """Every finished run a point in each panel, the mean at each value of a key that repeats (a grid
        axis), written as a PNG to ``path``. ``records`` must give this figure's layout."""
        from matplotlib import rc_context

        layout = self.layout
        done = [r for r in records if r.status == "done" and r.result]
        metric_rows = [_scalar_metrics({"metrics": r.result.get("metrics")}) for r in done]
        with rc_context(_PLOT_STYLE):
            for j, (key, names) in enumerate(zip(layout.swept_keys, layout.categories, strict=True)):
                xs_raw = [_x_value(r, key) for r in done]
                xs = (
                    [float(x) for x in xs_raw]
                    if names is None
                    else [float(names.index(str(x))) for x in xs_raw]
                )
                for i, metric in enumerate(layout.metrics):
                    ax = self.axes[i][j]
                    pairs = [
                        (x, float(row[metric]))
                        for x, row in zip(xs, metric_rows, strict=True)
                        if row.get(metric) is not None and math.isfinite(float(row[metric]))
                    ]
                    if not pairs:
                        continue
                    ax.scatter(*zip(*pairs, strict=True), s=14, alpha=0.75)
                    # the mean over the other keys at each value: the trend of a grid axis
                    levels = sorted({x for x, _ in pairs})
                    if len(levels) < len(pairs):
                        means = [
                            sum(y for x, y in pairs if x == lv) / sum(x == lv for x, _ in pairs)
                            for lv in levels
                        ]
                        ax.plot(levels, means, color="C1", linewidth=1.2, label="mean")
            self.figure.savefig(path)
        return path


def plot_summary(
    records: list[RunRecord], swept_keys: list[str], path: Path, prepared: SummaryFigure | None = None
) -> Path | None:
    """One panel per (scalar metric, swept key): the metric of every finished run against the key, and
    its mean at each value of the key where the key takes a value more than once (a grid axis).

    Rows are metrics, columns swept keys; a non-numeric key (a vehicle kind) is placed on categories.
    Metrics equal in every run are left out. Returns None (and writes nothing) when there is no swept key,
    no finished run or no metric that varies. ``prepared``: a SummaryFigure built ahead (unused, and a new
    one built, unless its layout is these records' layout); the PNG is the same either way.
    """
    layout = SummaryLayout.of(records, swept_keys)
    if layout is None:
        return None
    figure = prepared if prepared is not None and prepared.layout == layout else SummaryFigure(layout)
    return figure.save(records, path)


def same_results(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Two run results are the same simulation: equal in every field but the wall-clock ones
    (wall_time_s, rtf, log_close_s) and the log location."""

    def strip(d: Mapping[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in d.items() if k not in NONDETERMINISTIC_FIELDS}

    return strip(a) == strip(b)
