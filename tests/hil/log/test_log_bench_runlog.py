"""hil bench runlog (quick): the three modes ran, and only the background one has a writer process."""

import hil.system.run as system_run
from hil.bench import runlog
from hil.log import RunLog


def test_runlog_bench_quick():
    out = runlog.run(quick=True)
    assert out["name"] == "runlog" and out["sim_time_s"] == 2.0 and out["rounds"] == 1
    none, inproc, bg = out["no log"], out["in-process"], out["background"]
    assert none["size_bytes"] == 0 and none["writer_cpu_median_s"] == 0.0
    assert inproc["writer_cpu_median_s"] == 0.0 and bg["writer_cpu_median_s"] > 0.0
    # the same messages; the files differ only in the wall-clock metadata (a few bytes of the zstd chunks)
    assert inproc["size_bytes"] > 100_000 and abs(bg["size_bytes"] - inproc["size_bytes"]) < 2_000
    for mode in (none, inproc, bg):
        assert mode["wall_min_s"] <= mode["wall_median_s"]
        assert abs(mode["rtf_median"] - 2.0 / mode["wall_median_s"]) < 1e-9
    assert system_run.RunLog is RunLog  # the bench's wrapper is gone
