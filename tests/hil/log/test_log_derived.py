"""Derived messages (RunLog.derive / RunLog.derived): a channel's function runs where the file is written (the
forked writer process, or in-process), on the arguments the loop ships. The file must be the one the
channel's own method writes with the function's result, in either writer; the function's failure surfaces
where the log's errors do (at the call in-process, at close with the writer's traceback in the background)."""

import math
import sys

import numpy as np
import pytest

from hil.frames import Pose
from hil.log import RunLog, log_info
from tests.hil.log.test_log_background import read_log

MS = 1_000_000
# closed over by the derived function: fixed for the run (the forked writer has its own copy)
TOOL = Pose.from_rpy([0.0, 0.0, 0.1], [0.1, -0.2, 1 / 3])


def frame_tree(angle: float, x: float) -> list:
    """A frame tree from two numbers: the vehicle turned by ``angle`` about z at x (a matrix's rows), and
    the fixed tool."""
    c, s = math.cos(angle), math.sin(angle)
    return [
        ("world", "vehicle", [[c, -s, 0.0, x], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]),
        ("tool0", "tcp", TOOL),
    ]


def planner_index(k: int, value: float) -> dict | None:
    """No message at every third call (the decision is the function's), else three scalars."""
    return None if k % 3 == 0 else {"o": value, "o_total": k * value, "sigma_min": 1.0 / k}


def tcp_pose(x: float) -> tuple:
    return "world", Pose(np.array([x, -0.0, 1 / 7]), TOOL.rotation)


STEPS = 120


def write(path, background_writer: bool, derived: bool) -> None:
    """The same messages, ``derived``: through derived channels, else with each channel's method directly
    (in-process: the reference)."""
    log = RunLog(path, background=background_writer)
    if derived:
        log.derive("/tf", frame_tree)
        log.derive("/planner/index", planner_index)
        log.derive("/tcp/pose", tcp_pose)
    with log:
        for k in range(STEPS):
            t = k * 8 * MS
            angle, x, value = 0.01 * k, 1 / (k + 3), 2.5 + k / 7
            log.scalars("/control/error", t, {"x": x})  # an ordinary message between the derived ones
            if derived:
                log.derived("/tf", t, angle, x)
                log.derived("/planner/index", t, k, value)
                log.derived("/tcp/pose", t, x)
            else:
                log.transforms(t, frame_tree(angle, x))
                body = planner_index(k, value)
                if body is not None:
                    log.scalars("/planner/index", t, body)
                log.pose("/tcp/pose", t, *tcp_pose(x))
    assert log.counts["/planner/index"] == STEPS - STEPS // 3 and log.counts["/tf"] == STEPS


def test_a_derived_message_is_the_channel_s_message_in_process_and_in_the_background(tmp_path):
    write(tmp_path / "direct.mcap", background_writer=False, derived=False)
    write(tmp_path / "inproc.mcap", background_writer=False, derived=True)
    write(tmp_path / "bg.mcap", background_writer=True, derived=True)
    direct = read_log(tmp_path / "direct.mcap")
    assert len(direct["messages"]) == 3 * STEPS + STEPS - STEPS // 3
    # the same bytes, sequence numbers and interleaving (the attachments' wall-clock create_time aside)
    assert read_log(tmp_path / "inproc.mcap") == direct
    assert read_log(tmp_path / "bg.mcap") == direct


def test_a_writer_that_does_not_fork_gets_the_derived_messages_computed_here(tmp_path, monkeypatch):
    """Off Linux the writer is spawned: it does not hold the functions (closures do not pickle), so RunLog
    calls them in the parent and ships their messages: the same file."""
    import hil.log.writer as writer

    monkeypatch.setattr(writer, "background_forks", lambda: False)
    write(tmp_path / "direct.mcap", background_writer=False, derived=False)
    write(tmp_path / "bg.mcap", background_writer=True, derived=True)
    assert read_log(tmp_path / "bg.mcap") == read_log(tmp_path / "direct.mcap")
    scale = [2.0]
    log = RunLog(tmp_path / "scaled.mcap", background=True)
    log.derive("/control/error", lambda x: {"x": scale[0] * x})
    with log:
        scale[0] = 3.0  # called here: the parent's value at the call
        log.derived("/control/error", 0, 1.5)
    assert b'"x":4.5' in read_log(tmp_path / "scaled.mcap")["messages"][0][-1]


def fails_at(k: int) -> dict:
    return {"o": 1.0 / (3 - k), "o_total": 0.0, "sigma_min": 0.0}


def nan_tree(x: float) -> list:
    return [("world", "vehicle", Pose(np.array([x, 0.0, 0.0])))]


def test_a_derived_function_s_error_is_raised_at_the_call_in_process_and_at_close_in_the_background(tmp_path):
    for background_writer in (False, True):
        path = tmp_path / f"{background_writer}.mcap"
        log = RunLog(path, background=background_writer)
        log.derive("/planner/index", fails_at)
        log.derive("/tf", nan_tree)
        log.open()
        for k in range(3):
            log.derived("/planner/index", k * 8 * MS, k)
            log.derived("/tf", k * 8 * MS, float(k))
        if background_writer:
            log.derived("/planner/index", 3 * 8 * MS, 3)  # in the writer: ZeroDivisionError
            with pytest.raises(
                RuntimeError, match=r"(?s)log writer process failed.*fails_at.*ZeroDivisionError"
            ):
                log.close()
        else:
            with pytest.raises(ZeroDivisionError):
                log.derived("/planner/index", 3 * 8 * MS, 3)
            log.close()
        info = log_info(path)  # finalised with the messages before the failure
        assert not info["truncated"] and info["message_count"] == 6
    # the message's own checks run on the function's result: the same error as the channel's method's
    log = RunLog(tmp_path / "nan-inproc.mcap")
    log.derive("/tf", nan_tree)
    with log, pytest.raises(ValueError, match="/tf: NaN or inf in a message at t = 8000000 ns"):
        log.derived("/tf", 8 * MS, math.nan)
    log = RunLog(tmp_path / "nan-bg.mcap", background=True)
    log.derive("/tf", nan_tree)
    log.open()
    log.derived("/tf", 8 * MS, math.nan)
    with pytest.raises(RuntimeError, match="/tf: NaN or inf in a message at t = 8000000 ns"):
        log.close()


def test_derive_is_checked(tmp_path):
    log = RunLog(tmp_path / "x.mcap", background=True)
    with pytest.raises(KeyError, match="no channel '/nowhere'"):
        log.derive("/nowhere", planner_index)
    with log:
        with pytest.raises(RuntimeError, match="before the log is opened"):
            log.derive("/planner/index", planner_index)
        with pytest.raises(KeyError, match="no derived channel '/tf'"):
            log.derived("/tf", 0, 0.0, 0.0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the writer forks on Linux")
def test_the_writer_s_function_is_the_one_of_open_time(tmp_path):
    """What RunLog.derive says a function may close over: the forked writer holds the parent's objects as
    they were at open, so a change made later in the parent is not seen there (in-process it is)."""
    scale = [2.0]

    def scaled(x: float) -> dict:
        return {"x": scale[0] * x}

    logs = {}
    for background_writer in (False, True):
        path = tmp_path / f"{background_writer}.mcap"
        log = RunLog(path, background=background_writer)
        log.derive("/control/error", scaled)
        with log:
            scale[0] = 3.0
            log.derived("/control/error", 0, 1.5)
        scale[0] = 2.0
        logs[background_writer] = read_log(path)["messages"][0][-1]
    assert b'"x":4.5' in logs[False] and b'"x":3.0' in logs[True]
