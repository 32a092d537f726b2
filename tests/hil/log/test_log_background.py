"""RunLog(background=True): the MCAP file encoded and written by a child process is the file the in-process
writer gives (read back with the mcap library, record by record), checked at the call, finalised on every
exit path."""

import json
import os
import struct
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader

import hil.log.background as background
import hil.log.writer as writer
import hil.system.run as system_run
from hil.frames import Pose
from hil.log import RunLog, log_info
from hil.scenario import load_scenario
from tests.processes import process_exited, sigkill_after_first_line

MS = 1_000_000
# wall-clock figures of a timing window: they differ between any two runs (everything else must not)
WALL_CLOCK_FIELDS = {"step_median_us", "step_p99_us", "step_max_us", "step_mean_us"}


def read_log(path) -> dict:
    """Everything the file holds, as plain values: channels (topic, schema name and text, encoding,
    metadata), every message (topic, log and publish time, sequence, bytes), metadata, attachments."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {
            c.id: (
                c.topic,
                summary.schemas[c.schema_id].name,
                summary.schemas[c.schema_id].data,
                c.message_encoding,
                dict(c.metadata),
            )
            for c in summary.channels.values()
        }
        messages = [
            (channels[m.channel_id][0], m.log_time, m.publish_time, m.sequence, m.data)
            for _, _, m in reader.iter_messages(log_time_order=False)
        ]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, a.log_time, a.data) for a in reader.iter_attachments()]
    return {
        "channels": sorted(channels.values()),
        "messages": messages,
        "metadata": metadata,
        "attachments": attachments,
    }


def write_sample(path, background_writer: bool) -> None:
    """A little of every record kind, including a Pose with non-trivial floats, transforms that repeat,
    signed zeros, rows of numpy floats, and a NaN scalar (null)."""
    scenario = load_scenario("valve-uvms-disturbed")
    plus = np.eye(4)[:3].tolist()
    signed_zeros = [[1.0, -0.0, 0.0, -0.0], [0.0, 1.0, -0.0, 0.0], [-0.0, 0.0, 1.0, -0.0]]
    with RunLog(path, background=background_writer) as log:
        system_run.write_run_header(log, scenario)
        for k in range(300):
            t = k * 8 * MS
            pose = Pose.from_rpy([0.1 * k, -0.2, 1 / 3], [0.3, -0.01 * k, 2.9])
            log.transforms(
                t,
                [
                    ("world", "vehicle", pose),
                    ("vehicle", "platform", pose.matrix()[:3].tolist()),  # a matrix's rows
                    ("tool0", "tcp", Pose()),  # the same numbers at every step (their text is kept)
                    ("tcp", "contact", signed_zeros if k % 2 else [[np.float64(v) for v in r] for r in plus]),
                ],
            )
            log.pose("/tcp/pose", t, "world", pose)
            log.pose("/tcp/reference", t, "world", Pose() if k % 3 else Pose(np.array([-0.0, 0.0, -0.0])))
            log.wrench("/ft/wrench", t, "ft_sensor", np.arange(6.0) / 7 + k)
            log.joints("/arm/joints", t, ["j1", "j2"], np.array([0.1, k / 3]), [0.0, 1e-300], [])
            # numpy strings as names: they cross the pipe as numpy strings (pickled)
            log.joints("/arm/command", t, np.array(["j1", "j2"]), [k, 0.5], [], [])
            log.scalars("/control/error", t, {"x": np.float64(1e-3 * k), "z": float("nan"), "norm": k})
            log.scalars("/planner/index", t, {"o": 1.5, "o_total": 0.0, "sigma_min": np.float32(0.25)})
        log.event(2_400 * MS, "contact: |f| = 2.3 N > 2 N", "warning")
        log.metadata("result", {"answer": 42, "text": "done"})


def test_background_file_equals_in_process_file(tmp_path):
    write_sample(tmp_path / "inproc.mcap", background_writer=False)
    write_sample(tmp_path / "bg.mcap", background_writer=True)
    inproc, bg = read_log(tmp_path / "inproc.mcap"), read_log(tmp_path / "bg.mcap")
    assert len(inproc["messages"]) == 300 * 8 + 1  # eight messages a step, one event
    # the same bytes; the attachment's create_time (the wall clock at attach) is not compared
    assert bg == inproc


def _run(tmp_path, monkeypatch, background_writer: bool):
    """The README's main job, its first 5 s (the turn, and /planner/index, starts at 4.672 s), through
    run_scenario, with the log's writer forced in or out of
    process (run_scenario itself asks for the background writer)."""

    def run_log(*args, **kwargs):
        return RunLog(*args, **(kwargs | {"background": background_writer}))

    monkeypatch.setattr(system_run, "RunLog", run_log)
    scenario = load_scenario("valve-uvms-disturbed").model_copy(update={"duration_s": 5.0})
    path = tmp_path / f"{'bg' if background_writer else 'inproc'}.mcap"
    system_run.run_scenario(scenario, log_path=path)
    return read_log(path)


def _without_wall_clock(log: dict) -> dict:
    messages = []
    for topic, log_time, publish_time, sequence, data in log["messages"]:
        if topic == "/engine/timing":
            data = {k: v for k, v in json.loads(data).items() if k not in WALL_CLOCK_FIELDS}
        messages.append((topic, log_time, publish_time, sequence, data))
    return log | {"messages": messages}


def test_main_job_log_is_the_same_with_the_background_writer(tmp_path, monkeypatch):
    inproc = _without_wall_clock(_run(tmp_path, monkeypatch, False))
    bg = _without_wall_clock(_run(tmp_path, monkeypatch, True))
    assert inproc["channels"] == bg["channels"] and len(bg["channels"]) == 18  # every channel has messages
    by_topic = {}
    for name, log in (("inproc", inproc), ("bg", bg)):
        for message in log["messages"]:
            by_topic.setdefault(message[0], {}).setdefault(name, []).append(message)
    for topic, logs in by_topic.items():  # channel by channel: the same messages in the same order
        assert logs.get("bg") == logs.get("inproc"), topic
    # 5 s of the 125 Hz monitor: a /tf and an /arm/joints message at k * 8 ms, k = 0 ... 624
    assert [m[1] for m in by_topic["/tf"]["bg"]] == [k * 8 * MS for k in range(625)]
    assert len(by_topic["/arm/joints"]["bg"]) == 625 and len(by_topic["/planner/index"]["bg"]) > 0
    assert inproc["messages"] == bg["messages"]  # also the interleaving of the channels in the file
    # metadata: equal but for the wall-clock records of the run (times, RTF, per-component timing)
    wall = {"result", "timing"}
    assert {k: v for k, v in inproc["metadata"].items() if k not in wall} == {
        k: v for k, v in bg["metadata"].items() if k not in wall
    }
    assert inproc["metadata"]["result"].keys() == bg["metadata"]["result"].keys()
    assert inproc["attachments"] == bg["attachments"]


def test_background_log_finalised_on_keyboard_interrupt_and_exception(tmp_path):
    for exc in (KeyboardInterrupt, RuntimeError):
        path = tmp_path / f"{exc.__name__}.mcap"
        with pytest.raises(exc), RunLog(path, background=True) as log:
            log.scalars("/control/error", 0, {"x": 1.0})
            log.pose("/tcp/pose", 8 * MS, "world", Pose())
            raise exc
        info = log_info(path)
        assert not info["truncated"] and info["message_count"] == 2


@pytest.mark.parametrize("background_writer", [False, True], ids=["in-process", "background"])
def test_checks_at_the_call(tmp_path, background_writer):
    """Both writers check a message when it is given (the background one before it crosses the pipe)."""
    with RunLog(tmp_path / "x.mcap", background=background_writer) as log:
        with pytest.raises(ValueError, match="frame 'platform' has parent 'vehicle'"):
            log.transforms(0, [("world", "platform", Pose())])
        with pytest.raises(TypeError, match="carries foxglove.PoseInFrame"):
            log.wrench("/tcp/pose", 0, "tcp", np.zeros(6))
        with pytest.raises(KeyError, match="no fields"):
            log.scalars("/control/error", 0, {"w": 1.0})
        with pytest.raises(ValueError, match="/tcp/pose: NaN"):
            log.pose("/tcp/pose", 0, "world", Pose(np.array([np.nan, 0, 0])))
        with pytest.raises(ValueError, match="/ft/wrench: NaN"):
            log.wrench("/ft/wrench", 0, "ft_sensor", np.array([0, 0, np.inf, 0, 0, 0]))
        with pytest.raises(ValueError, match="/arm/joints: NaN"):
            log.joints("/arm/joints", 0, ["j1"], [0.0], [np.nan])
        rotation = np.eye(3)
        rotation[1, 2] = np.nan
        with pytest.raises(ValueError, match="/tf: NaN"):
            log.transforms(0, [("world", "vehicle", Pose(np.zeros(3), rotation))])
        with pytest.raises(ValueError, match="/tf: NaN"):  # an edge as a matrix's rows
            log.transforms(0, [("world", "vehicle", [[1.0, 0, 0, np.nan], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])])
        log.pose("/tcp/pose", 0, "world", Pose())
        assert log.counts["/tcp/pose"] == 1 and log.counts["/tf"] == 0
    assert log_info(tmp_path / "x.mcap")["message_count"] == 1
    if background_writer:
        assert log.writer_cpu_s is not None and log.writer_cpu_s > 0.0  # the child's own CPU time
    with pytest.raises(FileExistsError):
        RunLog(tmp_path / "x.mcap", background=True).open()
    with pytest.raises(ValueError, match="background"):
        RunLog(tmp_path / "y.mcap", live=True, background=True)


def test_finite_of_rows():
    # sums that are finite, that overflow with finite numbers (still finite), and with a NaN or an inf
    assert background.finite([1.0, 2.0], [3.0])
    assert background.finite([1e308, 1e308], [-1e308])  # the sum overflows: each number is checked
    assert not background.finite([1.0], [float("nan")])
    assert not background.finite([float("inf"), float("-inf")])
    assert background.finite()


def test_a_failing_worker_is_reported_and_the_file_still_finalised(tmp_path):
    path = tmp_path / "x.mcap"
    log = RunLog(path, background=True)
    log.open()
    log.pose("/tcp/pose", 0, "world", Pose())
    log._worker.message("no-such-kind", "/tcp/pose", 8 * MS, ())  # a record the worker cannot encode
    with pytest.raises(RuntimeError, match="no encoder 'no-such-kind'"):
        log.close()
    info = log_info(path)
    assert not info["truncated"] and info["message_count"] == 1


def test_in_process_where_a_child_is_not_allowed(tmp_path, monkeypatch):
    """A daemonic process (a Dask worker of a campaign) may not start the child: the same file in-process."""
    monkeypatch.setattr(writer, "background_available", lambda: False)
    with RunLog(tmp_path / "x.mcap", background=True) as log:
        assert log._worker is None
        log.pose("/tcp/pose", 0, "world", Pose())
    assert log_info(tmp_path / "x.mcap")["message_count"] == 1


def test_a_file_the_worker_cannot_create_fails_at_open(tmp_path):
    # a directory where the file should be: the SDK refuses it (in-process: FileExistsError from open too)
    with pytest.raises(FileExistsError, match="cannot create log"):
        RunLog(tmp_path, overwrite=True).open()
    with pytest.raises(FileExistsError, match="cannot create log"):
        RunLog(tmp_path, overwrite=True, background=True).open()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; the writer forks on Linux")
def test_the_writer_finalises_and_exits_when_the_run_is_sigkilled(tmp_path):
    """A run killed with SIGKILL cannot close its log: the forked writer notices that its parent is gone
    (the pipe need not close: forked processes hold copies of its ends), finalises the file with what it
    received and exits instead of waiting for ever (it did: an orphan per SIGKILLed run)."""
    path = tmp_path / "killed.mcap"
    script = (
        "import sys, time\n"
        "from hil.log import RunLog\n"
        f"log = RunLog({str(path)!r}, background=True)\n"
        "log.open()\n"
        "for k in range(50):\n"
        "    log.scalars('/control/error', k * 8_000_000, {'x': 0.001 * k})\n"
        "log._worker.flush()\n"
        "print(log._worker._process.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    child = sigkill_after_first_line(script, settle_s=0.3)  # the batch reaches the writer
    assert process_exited(child, within_s=5.0), "the log writer outlived the SIGKILLed run"
    info = log_info(path)
    assert {c["topic"]: c["count"] for c in info["channels"]}["/control/error"] == 50


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the writer forks on Linux")
def test_the_writer_exits_on_a_message_cut_by_its_parent_s_death(tmp_path):
    """What a SIGKILL in the middle of a batch leaves: a message's header and part of its body, then the
    parent's end closed. The writer must see the pipe's end, finalise and exit (its parent alive here). It
    could not while it held its own inherited copy of that end (fork copies every descriptor): its read of
    the rest of the message waited for ever (an orphan found after the SIGKILL test)."""
    log = RunLog(tmp_path / "cut.mcap", background=True)
    log.open()
    worker = log._worker
    log.scalars("/control/error", 0, {"x": 0.0})
    worker.flush()
    time.sleep(0.2)  # the pump has sent that batch and waits for the next
    os.write(worker._batches_in.fileno(), struct.pack("!i", 1000) + b"\x80" * 10)  # 10 of 1000 bytes
    worker._batches_in.close()
    worker._process.join(10.0)
    assert worker._process.exitcode is not None, "the writer waits on a pipe it holds open itself"
    worker._queue.put(None)  # the pump thread ends (its send fails on the closed end)
    worker._pump.join(5.0)
