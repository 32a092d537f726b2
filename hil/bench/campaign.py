"""`hil bench campaign`: the shipped example campaign on a LocalCluster of 1 and then 2 workers.

The example (hil/campaign/examples/disturbance-reset.toml, 16 runs of valve-uvms-disturbed) is run twice
into fresh output directories, on a LocalCluster of 1 and then (scaled) 2 single-threaded worker processes,
with the real run function (``execute_run`` -> ``run_scenario``). The cluster is started, its workers are
restarted before each campaign and warmed alike (one 0.05 s run of the scenario each: the imports and the
per-process caches), and the driver imports matplotlib and pyarrow, before the clock starts: the figure
is the campaign's throughput, not the cluster's start-up or the imports (reported separately). Without
the restart the 2-worker campaign would run on one process the 1-worker campaign had warmed (its
vehicle model imported, the filter noise of every swept amplitude cached) beside a cold one.
``identical`` compares every run's result of the two campaigns except the wall-clock fields.
``quick=True``: 4 runs (the first two values of each grid key) of 0.1 s.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from importlib import import_module
from pathlib import Path
from typing import Any

from hil.campaign.examples import example_path
from hil.campaign.run import default_workers, local_cluster, run_campaign, same_results, scale_local_cluster
from hil.campaign.spec import Campaign, expand, load_campaign


def _quick(campaign: Campaign) -> Campaign:
    grid = {key: values[:2] for key, values in campaign.spec.grid.items()}
    overrides = {**campaign.spec.overrides, "duration_s": 0.1}
    return dataclasses.replace(
        campaign, spec=campaign.spec.model_copy(update={"grid": grid, "overrides": overrides})
    )


def _worker_cpu_s(client: Any) -> float:
    """CPU seconds used so far by all the cluster's worker processes."""
    return sum(client.run(time.process_time).values())


WARM_UP_S = 0.05
"""Sim time of the one short run of the campaign's scenario each worker makes before a clock starts."""


def warm_up_worker(scenario: str) -> None:
    """One short run of ``scenario`` (no log): the worker imports what the runs import (the runner, the
    scenario's vehicle model, FMPy, Pinocchio) and builds its per-process caches (the base scenario's
    matched filter noise) before the clock starts."""
    from hil.campaign.run import execute_run

    execute_run(scenario, {"duration_s": WARM_UP_S}, None)


def _timed_campaign(client: Any, campaign: Campaign, out_dir: Path, workers: int) -> dict[str, Any]:
    """Wall time, workers' CPU time and result of the campaign on ``workers`` fresh worker processes,
    each warmed alike (``warm_up_worker``): neither campaign inherits a process the other has used."""
    client.restart(wait_for_workers=False)
    client.wait_for_workers(workers)
    client.run(warm_up_worker, campaign.scenario)
    cpu0 = _worker_cpu_s(client)
    t0 = time.perf_counter()
    result = run_campaign(campaign, scheduler=client.scheduler.address, out_dir=out_dir)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "cpu_s": _worker_cpu_s(client) - cpu0, "result": result}


def run(quick: bool = False) -> dict[str, Any]:
    """Speed-up of the example campaign from 1 to 2 workers, and whether the results are identical."""
    try:
        import hil.system.run  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(f"bench campaign needs the scenario runner hil.system.run ({exc})") from None
    campaign = load_campaign(example_path("disturbance-reset"))
    if quick:
        campaign = _quick(campaign)
    n_runs = len(expand(campaign))
    from distributed import Client

    # the driver's own imports for the results table and the summary plot, once before either clock starts
    # (else the 1-worker campaign alone would pay matplotlib's ~0.7 s import, flattering the speed-up)
    import_module("matplotlib").use("Agg")
    for module in ("matplotlib.pyplot", "pyarrow.csv", "pyarrow.parquet"):
        import_module(module)

    # one LocalCluster, first with 1 worker, then scaled to 2 (one start-up instead of two)
    with tempfile.TemporaryDirectory(prefix="hil-bench-campaign-") as tmp:
        t0 = time.perf_counter()
        with local_cluster(1) as cluster, Client(cluster) as client:
            client.wait_for_workers(1)
            startup = time.perf_counter() - t0
            one = _timed_campaign(client, campaign, Path(tmp) / "w1", 1)
            scale_local_cluster(cluster, client, 2)  # its nanny with the same settings as the first
            two = _timed_campaign(client, campaign, Path(tmp) / "w2", 2)
    r1, r2 = one["result"], two["result"]
    identical = (
        r1.failed == 0
        and r2.failed == 0
        and all(
            a.run_id == b.run_id and same_results(a.result, b.result)
            for a, b in zip(r1.records, r2.records, strict=True)
        )
    )
    return {
        "name": "campaign",
        "runs": n_runs,
        "speedup": round(one["wall_s"] / two["wall_s"], 3),
        "identical": identical,
        "wall_time_s_1_worker": round(one["wall_s"], 3),
        "wall_time_s_2_workers": round(two["wall_s"], 3),
        # CPU seconds the workers got per wall second: 2 workers can reach 2 only on 2 idle cores;
        # on a loaded machine this, not the campaign code, bounds the speed-up
        "worker_cpu_per_wall_1": round(one["cpu_s"] / one["wall_s"], 3),
        "worker_cpu_per_wall_2": round(two["cpu_s"] / two["wall_s"], 3),
        "cluster_start_s": round(startup, 3),
        "failed": [r1.failed, r2.failed],
        "sim_time_s_total": round(sum(r.result["sim_time_s"] for r in r1.records if r.result), 3),
        "cores": default_workers(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "quick": quick,
    }
