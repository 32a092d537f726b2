"""Bad input (issue 9 item 4): one line on stderr starting "hil: error:", exit code 2, no traceback.

Run in-process through ``hil.cli.main`` with pytest's capsys (no subprocess start-up per case).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hil.cli import main

VALID = """\
name = "robust-check"
duration_s = 0.2
seed = 1

[vehicle]
kind = "ground"

[task]
kind = "valve"
angle_rad = 1.5707963267948966
turn_time_s = 5.0

[optimise]
dims = 0

[disturbance]
kind = "none"
"""


def _bad_input(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run the CLI, assert the bad-input contract, return the one error line."""
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith("hil: error:"), err
    return lines[0]


def _scenario(tmp_path: Path, text: str) -> str:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return str(path)


def test_valid_scenario_text_is_accepted_by_the_loader(tmp_path: Path) -> None:
    # The bad-scenario cases below are one edit away from this text, so it must itself load.
    from hil.scenario.loader import load_scenario

    scenario = load_scenario(_scenario(tmp_path, VALID))
    # every value as VALID writes it (the loader neither drops nor coerces them)
    assert (scenario.name, scenario.duration_s, scenario.seed) == ("robust-check", 0.2, 1)
    kinds = (scenario.vehicle.kind, scenario.task.kind, scenario.disturbance.kind)
    assert kinds == ("ground", "valve", "none")
    assert (scenario.task.angle_rad, scenario.task.turn_time_s) == (1.5707963267948966, 5.0)
    assert scenario.optimise.dims == 0


def test_malformed_toml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, VALID.replace('kind = "valve"', 'kind = "valve'))
    line = _bad_input(capsys, ["run", path, "--log", str(tmp_path / "x.mcap")])
    assert "malformed TOML" in line


def test_misspelled_key_suggests_the_near_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, VALID.replace("angle_rad", "angel_rad"))
    line = _bad_input(capsys, ["run", path, "--log", str(tmp_path / "x.mcap")])
    assert "angel_rad" in line and "did you mean 'angle_rad'" in line


def test_out_of_range_value(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, VALID.replace("turn_time_s = 5.0", "turn_time_s = -5.0"))
    line = _bad_input(capsys, ["run", path, "--log", str(tmp_path / "x.mcap")])
    assert "turn_time_s" in line


def test_missing_fmu(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["run", "valve-fixed", "--vehicle", "fmu:/nonexistent.fmu", "--duration", "0.1"]
    line = _bad_input(capsys, [*argv, "--log", str(tmp_path / "x.mcap")])
    assert "nonexistent.fmu" in line


def test_garbled_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "garbled.mcap"
    path.write_bytes(os.urandom(4096))
    _bad_input(capsys, ["log", "info", str(path)])


def test_missing_log_for_replay(capsys: pytest.CaptureFixture[str]) -> None:
    line = _bad_input(capsys, ["replay", "/nonexistent.mcap"])
    assert "/nonexistent.mcap" in line


def test_fmu_check_on_a_non_fmu_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "not-an.fmu"
    path.write_text("this is not a zip archive\n")
    _bad_input(capsys, ["fmu", "check", str(path)])
