"""`hil bench parallel` in quick mode: the run's step graph weighed, its bounds consistent."""

import json

from hil.bench import parallel


def test_quick_parallel_bench_bounds_the_run(fmu_dir_env):
    result = parallel.run(quick=True)
    assert result["name"] == "parallel"
    bare, dispatched = result["steps_only"], result["with_dispatch"]
    # 2 s of the scenario: at least the arm's 250 ticks and its sensors' (the world's spans are fewer
    # records than its 2000 ticks)
    assert bare["steps"] == dispatched["steps"] > 250 * 6
    for figures in (bare, dispatched):
        assert 0 < figures["critical_path_s"] <= figures["work_s"]
        assert figures["two_core_bound_s"] >= max(figures["critical_path_s"], figures["work_s"] / 2) - 1e-4
        for makespan in figures["two_core_greedy_s"].values():  # an actual schedule: never below the bound
            assert makespan >= figures["two_core_bound_s"] - 1e-4
    # the engine's dispatch adds to every step: the bounds only grow with it
    assert dispatched["critical_path_s"] >= bare["critical_path_s"]
    assert dispatched["work_s"] >= bare["work_s"]
    # the sequential run did all the work on one core: no bound is slower than it
    assert result["rtf_bound"]["critical_path"] >= result["rtf_sequential"]
    assert 0 < result["pipe_latency_us"]["p50"] <= result["pipe_latency_us"]["p99"]
    assert json.loads(json.dumps(result)) == result
