"""The scenario's [safety] and [[faults]] tables: defaults, a full example, and malformed input (hypothesis)
that must give BadInputError and never another exception."""

import json
import tomllib

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hil.errors import BadInputError
from hil.safety.faults import FAULT_KINDS, FaultSchedule
from hil.scenario import load_scenario

EXAMPLE = """
name = "faulty"
duration_s = 3.0
[safety]
continue_on_fault = true
[safety.limits]
force_n = 20.0
qd_max = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
[[faults]]
kind = "ft_loss"
start_s = 1.0
end_s = 1.5
rate = 0.5
[[faults]]
kind = "stuck_leg"
start_s = 2.0
leg = 4
[[faults]]
kind = "noise_spike"
signal = "q"
magnitude = 0.5
axis = 2
"""


def test_defaults_have_no_faults_and_the_default_limits():
    scenario = load_scenario("valve-fixed")
    assert scenario.faults == [] and scenario.safety.continue_on_fault is False
    assert scenario.safety.limits.force_n == 50.0


def test_a_full_example(tmp_path):
    path = tmp_path / "faulty.toml"
    path.write_text(EXAMPLE)
    scenario = load_scenario(path)
    assert scenario.safety.continue_on_fault and scenario.safety.limits.force_n == 20.0
    assert [f.kind for f in scenario.faults] == ["ft_loss", "stuck_leg", "noise_spike"]
    assert scenario.faults[1].end_s is None and scenario.faults[1].leg == 4
    schedule = FaultSchedule(scenario.faults, seed=scenario.seed)
    assert [f.kind for f in schedule.active(2_100_000_000)] == ["stuck_leg", "noise_spike"]
    assert schedule.stuck_legs(2_100_000_000) == {3}


def test_errors_name_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[[faults]]\nkind = "stuck_leg"\nleeg = 2\n')
    with pytest.raises(BadInputError, match=r"faults\[0\]\.leeg: unknown key; did you mean 'leg'\?"):
        load_scenario(path)
    path.write_text('name = "bad"\n[[faults]]\nkind = "can_delay"\nstart_s = 2.0\nend_s = 1.0\n')
    with pytest.raises(BadInputError, match=r"faults\[0\]\.end_s: expected a number > start_s = 2, found 1"):
        load_scenario(path)


KEYS = ["kind", "start_s", "end_s", "rate", "direction", "delay_s", "signal", "magnitude", "axis", "leg", "x"]
toml_value = st.one_of(
    st.sampled_from([*FAULT_KINDS, "both", "command", "wrench", "q", "nope"]),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.booleans(),
    st.lists(st.floats(-1, 1, width=32), max_size=3),
)
fault_table = st.dictionaries(st.sampled_from(KEYS), toml_value, max_size=6)


def toml_literal(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(fault_table, max_size=3),
    st.dictionaries(st.sampled_from(["force_n", "watchdog_periods", "q_min", "y"]), toml_value, max_size=2),
)
def test_fault_tables_load_or_give_bad_input_error(tmp_path, faults, limits):
    lines = ['name = "prop"']
    if limits:
        lines.append("[safety.limits]")
        lines += [f"{k} = {toml_literal(v)}" for k, v in limits.items()]
    for table in faults:
        lines.append("[[faults]]")
        lines += [f"{k} = {toml_literal(v)}" for k, v in table.items()]
    path = tmp_path / "prop.toml"
    path.write_text("\n".join(lines) + "\n")
    try:
        scenario = load_scenario(path)
    except BadInputError as exc:
        assert "\n" not in str(exc)  # one line
        return
    assert len(scenario.faults) == len(faults)
    FaultSchedule(scenario.faults, scenario.seed).active(0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(max_size=200))
@example("\n# a comment\n")  # adds nothing: loads
@example("start_s = 0.5\n")  # a valid key of faults[0]: loads
@example("leeg = 2\n")  # an unknown key of faults[0]: named
@example("[safety]\ncontinue_on_fault = true\n")  # a valid new table: loads
@example("[zzz]\n")  # an unknown table: named
@example("kind = ")  # not TOML
def test_garbage_after_a_faults_table_gives_bad_input_error(tmp_path, tail):
    # The expectation of each case from Python's own TOML parser (tomllib), independent of the loader:
    # text it refuses must give one line of "malformed TOML"; text that adds nothing (blank lines,
    # comments) must load with the one fault; text that adds keys or tables loads with the faults tomllib
    # reads, or gives one line naming what was added (a key of faults[0], or a new top-level key).
    head = 'name = "g"\n[[faults]]\nkind = "nan"\n'
    path = tmp_path / "garbage.toml"
    path.write_text(head + tail, encoding="utf-8")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError:
        with pytest.raises(BadInputError) as info:
            load_scenario(path)
        assert "\n" not in str(info.value) and f"{path}: malformed TOML" in str(info.value)
        return
    base = tomllib.loads(head)
    if data == base:
        assert [f.kind for f in load_scenario(path).faults] == ["nan"]
        return
    added = [key for key in data if key not in base]
    if data["faults"] != base["faults"]:
        added.append("faults")
    try:
        scenario = load_scenario(path)
    except BadInputError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"{path}: ")
        assert any(key in message for key in added), (message, added)
        return
    assert [f.kind for f in scenario.faults] == [table.get("kind") for table in data["faults"]]
