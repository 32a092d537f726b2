"""Logs lose nothing (issue 9 item 3): SIGINT and SIGKILL during a `hil run`, then the log read back.

Each test starts `python -m hil.cli run valve-fixed --duration 20` in a temporary directory, waits (bounded)
until the MCAP log has grown, signals it, and reads the file with `hil.log.reader.log_info`.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.cli import main
from hil.log.reader import log_info

REPO = Path(__file__).resolve().parents[3]
ARM_RATE_HZ = 125.0  # /arm/joints is written once per arm tick (docs/engine.md, "Run logs")
CHUNK_BYTES = 512 * 1024  # the writer's chunk size (uncompressed), docs/engine.md


def _start_run(tmp_path: Path) -> tuple[subprocess.Popen[bytes], Path]:
    log = tmp_path / "run.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = [sys.executable, "-m", "hil.cli", "run", "valve-fixed", "--duration", "20", "--log", str(log)]
    stderr = (tmp_path / "stderr.txt").open("wb")
    proc = subprocess.Popen(argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=stderr)
    stderr.close()
    return proc, log


def _wait_for_growth(proc: subprocess.Popen[bytes], log: Path, min_bytes: int, max_s: float) -> int:
    """Poll (bounded in time) until the log holds min_bytes; return its size then."""
    deadline = time.monotonic() + max_s
    size = 0
    while time.monotonic() < deadline and proc.poll() is None:
        size = log.stat().st_size if log.exists() else 0
        if size >= min_bytes:
            break
        time.sleep(0.05)
    return size


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


def _last_progress_s(tmp_path: Path) -> float:
    """The last simulated time the run's progress bar (tqdm, on stderr) showed before the signal."""
    text = (tmp_path / "stderr.txt").read_text(errors="replace")
    shown = re.findall(r"([0-9.]+)/20\.0 sim s", text)
    return float(shown[-1]) if shown else 0.0


def test_sigint_finalises_the_log(tmp_path: Path) -> None:
    proc, log = _start_run(tmp_path)
    try:
        size = _wait_for_growth(proc, log, 200_000, 15.0)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        assert size >= 200_000, f"log only {size} B after 15 s"
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    finally:
        _stop(proc)
    # The engine turns Ctrl-C into an orderly end of the run (docs/engine.md): the summary says
    # "interrupted" and the exit code is 1, the code of a run that did not complete
    # (hil.system.cli_support.exit_code); 130 is only for a Ctrl-C outside a run.
    assert proc.returncode == 1, proc.returncode
    assert "interrupted" in out.decode()
    info = log_info(log)
    assert not info["truncated"], info["truncated_reason"]
    joints = {c["topic"]: c["count"] for c in info["channels"]}.get("/arm/joints", 0)
    assert joints > 0
    # one /arm/joints message per arm tick over the logged time span (the rate is the engine's, not read here)
    assert abs(joints - (info["duration_s"] * ARM_RATE_HZ + 1)) <= 2


def _finalised_info(log: Path, within_s: float) -> dict:
    """log_info once the file reads as finalised (bounded in time), else the last reading."""
    deadline = time.monotonic() + within_s
    info = log_info(log)
    while info["truncated"] and time.monotonic() < deadline:
        time.sleep(0.05)
        info = log_info(log)
    return info


def test_sigkill_keeps_everything_up_to_the_last_chunk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    proc, log = _start_run(tmp_path)
    try:
        size = _wait_for_growth(proc, log, 600_000, 20.0)  # bounded; a loaded machine needs longer than 8 s
        assert proc.poll() is None, "the run ended before it could be killed"
        assert size > 100_000, f"log only {size} B after 20 s"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        _stop(proc)
    assert proc.returncode == -signal.SIGKILL
    reached_s = _last_progress_s(tmp_path)
    # The run cannot close its log, but its forked writer (hil.log.background) sees the pipe end with the
    # run's death and finalises the file with what it received (before it held its own copy of the run's end
    # of the pipe and could wait for ever in the middle of a batch, leaving the file truncated).
    info = _finalised_info(log, within_s=10.0)
    assert not info["truncated"], info["truncated_reason"]
    joints = {c["topic"]: c["count"] for c in info["channels"]}.get("/arm/joints", 0)
    assert joints > 0
    assert abs(joints - (info["duration_s"] * ARM_RATE_HZ + 1)) <= 2
    # What is lost is what the run had not yet handed to the writer when it died: the issue bounds it at
    # <= 1 s of data; the progress bar is a lower bound of the sim time reached (it updates every 0.2 sim s).
    recovered_s = info["end_ns"] / 1e9
    assert reached_s > 0.0
    assert reached_s - recovered_s <= 1.2, (reached_s, recovered_s)

    assert main(["log", "info", str(log)]) == 0
    assert "/arm/joints" in capsys.readouterr().out
