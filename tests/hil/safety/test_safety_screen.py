"""The supervisor's per-tick screen (one pass over a tick's values as floats) says the same as the checks
signal by signal: the same events, values and order, at any tick. The expected events come from a second
supervisor that never screens (its layouts are refused, so every tick goes through the per-signal checks,
the pre-screen implementation), or from numpy and hand computations given next to each case."""

import math

import numpy as np
import pytest

from hil.frames import Pose
from hil.safety.limits import SafetyLimits
from hil.safety.supervisor import SafetySupervisor
from rig.stewart.geometry import DEFAULT_GEOMETRY
from tests.safety_signals import nominal_tick

MS = 1_000_000
HOME_LEGS = DEFAULT_GEOMETRY.home_leg_lengths()


def nominal() -> dict:
    """A healthy tick of every numeric signal, the joints moving at 0.1 rad/s."""
    return nominal_tick(joint_speed=0.1)


def unscreened() -> SafetySupervisor:
    """A supervisor whose every tick goes through the per-signal checks."""
    sup = SafetySupervisor(continue_on_fault=True, vehicle_radius_m=1.0)
    sup._all_clear = lambda signals: False  # type: ignore[method-assign]
    return sup


def events(sup: SafetySupervisor, ticks: list[dict]) -> list[list[tuple]]:
    """Each tick's events as (what, value, limit), NaN written "nan" (NaN != NaN)."""

    def number(x: float) -> float | str:
        return "nan" if math.isnan(x) else x

    out = []
    for k, signals in enumerate(ticks):
        verdict = sup.check(k * 8 * MS, signals)
        out.append([(e.what, number(e.value), number(e.limit)) for e in verdict.events])
    return out


def test_random_ticks_give_the_same_events_as_the_per_signal_checks():
    """Random perturbations of a nominal tick (values beyond or exactly at a limit, NaN, inf, a moved
    platform, a far vehicle, a reported fault): the screened supervisor records exactly the events of the
    unscreened one, value for value."""
    rng = np.random.default_rng(7)
    ticks = []
    limits = SafetyLimits()
    for _ in range(600):
        s = nominal()
        s["vehicle_position"] = np.array([0.1, 0.0, 0.0])
        for _ in range(rng.integers(0, 3)):
            name = rng.choice(["q", "qd", "tau", "q_cmd", "qd_cmd", "wrench", "wrench_ft", "base_motion"])
            v = s[name].copy()
            i = int(rng.integers(0, 6))
            kind = rng.integers(0, 4)
            if kind == 0:
                v[i] = rng.choice([np.nan, np.inf, -np.inf])
            elif kind == 1:
                v[i] = rng.normal() * 100.0
            elif kind == 2 and name in ("q", "q_cmd"):
                v[i] = limits.q_max[i]  # at the limit: not a fault
            else:
                v[i] = v[i] * 1.5 + 0.3
            s[name] = v
        if rng.random() < 0.2:
            s["tcp_speed"] = rng.normal(size=6) * 0.4  # a twist: its linear part's norm
        if rng.random() < 0.2:
            home = DEFAULT_GEOMETRY.home_pose()
            s["platform_pose"] = Pose(home.position + rng.normal(size=3) * 0.04, home.rotation)
        if rng.random() < 0.1:
            s["platform_legs_cmd"] = s["platform_legs_cmd"] + rng.normal(size=6) * 0.03
        if rng.random() < 0.1:
            s["vehicle_position"] = rng.normal(size=3) * 1.2
        if rng.random() < 0.05:
            s["controller_fault"] = "SETPOINT_TIMEOUT"
        ticks.append(s)
    screened = SafetySupervisor(continue_on_fault=True, vehicle_radius_m=1.0)
    expected = events(unscreened(), ticks)
    assert events(screened, ticks) == expected
    assert sum(map(len, expected)) > 100  # the perturbations did fault


def test_tcp_speed_of_a_velocity_is_numpys_norm_to_the_bit():
    """The speed of a velocity signal is |v[:3]|: the event's value equals np.linalg.norm's float."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        v = rng.normal(size=3) * 2.0 + 1.0
        sup = SafetySupervisor()
        out = sup.check(0, {"tcp_speed": v})
        expected = float(np.linalg.norm(v))
        if expected > 0.5:
            assert out.events[0].what == "tcp_speed" and out.events[0].value == expected
        else:
            assert out.events == ()


def test_a_pose_changed_in_place_is_checked_again():
    """The platform check is redone for a new value, also in the same object: home then moved 0.06 m in x
    (box +-0.05 m) by writing into its position array."""
    sup = SafetySupervisor()
    pose = DEFAULT_GEOMETRY.home_pose()
    assert sup.check(0, {"platform_pose": pose}).events == ()
    assert sup.check(8 * MS, {"platform_pose": pose}).events == ()
    pose.position[0] += 0.06
    out = sup.check(16 * MS, {"platform_pose": pose})
    assert out.stop_arm and [e.what for e in out.events] == ["platform.x"]
    assert out.events[0].value == pytest.approx(0.06, abs=1e-15)


def test_a_layout_that_changes_under_the_same_names_is_still_checked():
    """The same names with a value of another size or kind: the size error as without the screen, and a
    speed given as a number after a velocity."""
    sup = SafetySupervisor()
    assert sup.check(0, {"q": np.zeros(6), "tcp_speed": np.zeros(3)}).events == ()
    with pytest.raises(ValueError, match="'q' must have 6 entries, got 5"):
        sup.check(8 * MS, {"q": np.zeros(5), "tcp_speed": np.zeros(3)})
    out = sup.check(16 * MS, {"q": np.zeros(6), "tcp_speed": 0.75})
    assert [(e.what, e.value) for e in out.events] == [("tcp_speed", 0.75)]


def test_a_list_or_integer_signal_is_checked_as_floats():
    """Values that are not float64 arrays (a list, ints) are converted as before: q = [0, 0, 4, 0, 0, 0]
    puts the elbow beyond +-pi."""
    sup = SafetySupervisor()
    out = sup.check(0, {"q": [0, 0, 4, 0, 0, 0], "qd": np.zeros(6, dtype=int)})
    assert [(e.what, e.value, e.limit) for e in out.events] == [("q[2]", 4.0, math.pi)]


@pytest.mark.parametrize(
    "q",
    [
        np.array([0, 0, 4, 0, 0, 0]),  # int64: its bytes read as float64 would be ~2e-323, in range
        np.array([0.0, 0.0, 4.0, 0.0, 0.0, 0.0], dtype=">f8"),  # big-endian: its bytes are another float
        np.array([0.0, 9.0, 0.0, 9.0, 4.0, 9.0, 0.0, 9.0, 0.0, 9.0, 0.0, 9.0])[::2],  # a strided view
    ],
    ids=["int64", "big-endian", "strided"],
)
def test_arrays_whose_bytes_are_not_their_floats_are_checked_as_floats(q: np.ndarray) -> None:
    """The screen copies a tick's arrays as bytes: after a screened float64 tick, a q of the same length whose
    bytes are not six native doubles in a row must still be read as the numbers it holds, [0, 0, 4, 0, 0,
    0], and the elbow (limit pi, UR3) reported at 4.0, as the per-signal check does."""
    sup = SafetySupervisor()
    assert sup.check(0, {"q": np.zeros(6), "qd": np.zeros(6)}).events == ()
    out = sup.check(8 * MS, {"q": q, "qd": np.zeros(6)})
    assert [(e.what, e.value, e.limit) for e in out.events] == [("q[2]", 4.0, math.pi)]


def test_a_two_dimensional_array_is_refused_after_a_screened_tick() -> None:
    """A (6, 1) q (six in-range values, contiguous float64: the same bytes as a good q) is refused with the
    per-signal check's error, not passed by the screen."""
    sup = SafetySupervisor()
    assert sup.check(0, {"q": np.zeros(6), "qd": np.zeros(6)}).events == ()
    with pytest.raises(ValueError, match="must be a number or a 1-D array"):
        sup.check(8 * MS, {"q": np.zeros((6, 1)), "qd": np.zeros(6)})
