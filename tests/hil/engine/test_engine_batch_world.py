"""The batchable world in a real run: a short valve-uvms-disturbed with the world batched gives the same
log payloads (every channel but the wall-clock /engine/timing), metrics and step counts as the same run
with every world tick stepped (``Scheduler(batch=False)``, the reference)."""

import functools

from hil.engine import Scheduler
from hil.log import iter_messages
from hil.scenario import load_scenario
from hil.system import run as system_run
from hil.system.run import run_scenario


def test_batched_world_gives_the_per_tick_run(tmp_path, monkeypatch):
    overrides = {"duration_s": 0.5, "optimise.dims": 0}
    runs = []
    for batch in (True, False):
        monkeypatch.setattr(system_run, "Scheduler", functools.partial(Scheduler, batch=batch))
        log = tmp_path / f"batch_{batch}.mcap"
        result = run_scenario(load_scenario("valve-uvms-disturbed", overrides), log_path=log)
        payloads = [
            (m.topic, m.log_time_ns, repr(m.data)) for m in iter_messages(log) if m.topic != "/engine/timing"
        ]
        runs.append((result, payloads))
    (batched, batched_log), (per_tick, per_tick_log) = runs
    # the reference steps the world at each of its 500 ms ticks; the batched run has far fewer instants
    assert per_tick.engine["instants"] > 500 > 2 * batched.engine["instants"]
    assert batched.engine["steps"] == per_tick.engine["steps"] and batched.engine["steps"]["world"] == 500
    assert len(batched_log) > 400 and batched_log == per_tick_log
    keys = ("position_error_norm", "max_abs_position_error_m", "max_force_n", "max_torque_nm")
    assert [batched.metrics[k] for k in keys] == [per_tick.metrics[k] for k in keys]
