"""The supervisor's fast "all clear" path (SafetySupervisor._all_clear: one buffer, one range comparison,
the norms, the platform's memo) says "clear" exactly when the per-signal checks (_signal_violations, the
reference implementation) find nothing: on random ticks near and across every limit, and for each check
alone just beyond and just at its limit (a fast path that skipped a check would call the first clear).

The expected verdicts are the per-signal checks' own; the limits are the documented defaults
(hil.safety.limits: 50 N, 5 N m, the UR3's joint limits, 0.5 m/s, the platform's stroke, 3 cm tracking,
a 1 m sphere + 5 cm margin here)."""

import math

import numpy as np
import pytest

from hil.frames import Pose
from hil.safety.limits import SafetyLimits
from hil.safety.supervisor import LIMIT_RTOL, SafetySupervisor
from rig.stewart.geometry import DEFAULT_GEOMETRY
from tests.safety_signals import nominal_tick, with_value

LIMITS = SafetyLimits()
HOME = DEFAULT_GEOMETRY.home_pose()
LEG_MIN, LEG_MAX = DEFAULT_GEOMETRY.leg_min, DEFAULT_GEOMETRY.leg_max
ALLOWED = 1.0 + LIMITS.vehicle_margin_m  # the sphere's radius (given below) + its margin


def supervisor() -> SafetySupervisor:
    """Continue on faults, a 1 m sphere around the origin (its centre given, so no tick sets it)."""
    return SafetySupervisor(continue_on_fault=True, vehicle_radius_m=1.0, vehicle_start=np.zeros(3))


def verdicts(sup: SafetySupervisor, signals: dict) -> tuple[bool, list[str]]:
    """(the fast path's "clear", what the per-signal checks report)."""
    return sup._all_clear(signals), [v.what for v in sup._signal_violations(signals)]


def at_norm(rng: np.random.Generator, n: int, norm: float) -> np.ndarray:
    """A random direction scaled to ``norm`` (its computed norm within an ulp or two of it)."""
    u = rng.normal(size=n)
    return u / np.linalg.norm(u) * norm


def near(rng: np.random.Generator, limit: float) -> float:
    """A value at, just inside or just beyond ``limit``: a few ulps, LIMIT_RTOL, or 1e-3 relative away."""
    kind = rng.integers(0, 4)
    if kind == 0:
        return float(limit + rng.integers(-3, 4) * math.ulp(limit))
    if kind == 1:
        return float(limit * (1.0 + rng.choice([-1.0, 1.0]) * LIMIT_RTOL * rng.choice([0.5, 1.0, 2.0])))
    if kind == 2:
        return float(limit * (1.0 + rng.choice([-1e-3, 1e-3])))
    return float(limit)


def perturbed_tick(rng: np.random.Generator) -> dict:
    """A nominal tick with one to three quantities moved near or across their limits."""
    s = nominal_tick(joint_speed=0.1)
    s["vehicle_position"] = np.array([0.1, 0.0, 0.0])
    for _ in range(rng.integers(1, 4)):
        kind = rng.choice(
            ["force", "torque", "q", "q_cmd", "qd", "qd_cmd", "tau", "tcp", "tcp_number", "legs", "legs_cmd",
             "tracking", "platform", "vehicle", "nonfinite", "reported"]
        )  # fmt: skip
        i = int(rng.integers(0, 6))
        if kind in ("force", "torque"):
            w = s["wrench"].copy()
            part = slice(0, 3) if kind == "force" else slice(3, 6)
            w[part] = at_norm(rng, 3, near(rng, LIMITS.force_n if kind == "force" else LIMITS.torque_nm))
            s["wrench"] = w
        elif kind in ("q", "q_cmd"):
            v = s[kind].copy()
            v[i] = near(rng, LIMITS.q_max[i] if rng.random() < 0.5 else LIMITS.q_min[i])
            s[kind] = v
        elif kind in ("qd", "qd_cmd", "tau"):
            v = s[kind].copy()
            limit = LIMITS.tau_max[i] if kind == "tau" else LIMITS.qd_max[i]
            v[i] = near(rng, limit) * float(rng.choice([-1.0, 1.0]))
            s[kind] = v
        elif kind == "tcp":
            s["tcp_speed"] = np.concatenate(
                [at_norm(rng, 3, near(rng, LIMITS.tcp_speed_mps)), rng.normal(size=3)]
            )
        elif kind == "tcp_number":
            s["tcp_speed"] = float(near(rng, LIMITS.tcp_speed_mps) * rng.choice([-1.0, 1.0]))
        elif kind in ("legs", "legs_cmd"):
            name = "platform_legs" if kind == "legs" else "platform_legs_cmd"
            v = s[name].copy()
            tol = LIMITS.platform_tolerance
            v[i] = near(rng, LEG_MAX + tol if rng.random() < 0.5 else LEG_MIN - tol)
            s[name] = v
            other = "platform_legs_cmd" if kind == "legs" else "platform_legs"
            s[other] = v.copy() if rng.random() < 0.7 else s[other]  # tracking kept small, mostly
        elif kind == "tracking":
            v = s["platform_legs"].copy()
            v[i] = v[i] + rng.choice([-1.0, 1.0]) * near(rng, LIMITS.leg_tracking_m)
            s["platform_legs_cmd"] = v
        elif kind == "platform":
            p = HOME.position.copy()
            p[rng.integers(0, 3)] += rng.choice([-1.0, 1.0]) * rng.choice(
                [0.01, 0.049, 0.05, 0.0500011, 0.06]
            )
            s["platform_pose"] = Pose(p, HOME.rotation.copy())
        elif kind == "vehicle":
            s["vehicle_position"] = at_norm(rng, 3, near(rng, ALLOWED))
        elif kind == "nonfinite":
            name = rng.choice(
                ["wrench", "wrench_ft", "base_motion", "q", "qd_cmd", "platform_legs", "vehicle_position"]
            )
            v = s[name].copy()
            v[rng.integers(0, v.shape[0])] = rng.choice([np.nan, np.inf, -np.inf])
            s[name] = v
        else:
            s[rng.choice(["controller_fault", "fmu_error", "vehicle_fault"])] = "a fault"
    if rng.random() < 0.3:  # another layout: some signals not connected (the screen is made per layout)
        for name in rng.choice(sorted(s), size=rng.integers(1, 6), replace=False):
            del s[name]
    return s


def test_fast_path_and_per_signal_checks_agree_near_and_across_every_limit():
    """2000 random ticks near and across every limit: clear exactly when nothing is reported, and both
    kinds of tick occur often (the perturbations land on both sides)."""
    rng = np.random.default_rng(11)
    sup = supervisor()
    counts = {True: 0, False: 0}
    for _ in range(2000):
        s = perturbed_tick(rng)
        clear, reported = verdicts(sup, s)
        assert clear == (not reported), (clear, reported)
        counts[clear] += 1
    assert counts[True] > 300 and counts[False] > 300


def nominal() -> dict:
    s = nominal_tick(joint_speed=0.1)
    s["vehicle_position"] = np.array([0.1, 0.0, 0.0])
    return s


def replaced(name: str, index: int | None, value: object) -> dict:
    """A nominal tick with one signal (or one entry of it) replaced (tests.safety_signals.with_value)."""
    return with_value(nominal(), name, index, value)


def legs_at(index: int, value: float) -> dict:
    """Both leg signals (measured and commanded) with leg ``index`` at ``value``."""
    s = nominal()
    legs = s["platform_legs"].copy()
    legs[index] = value
    s["platform_legs"], s["platform_legs_cmd"] = legs, legs.copy()
    return s


def beyond(x: float) -> float:
    """The next float away from zero after the last one a check accepts (x's LIMIT_RTOL slack included by
    the caller)."""
    return float(np.nextafter(x, math.copysign(math.inf, x)))


def bound_ok(v: float) -> float:
    """The last value a bound v accepts: v + LIMIT_RTOL |v| (hil.safety.supervisor's _Bounds)."""
    return v + LIMIT_RTOL * abs(v)


HI_Q2 = bound_ok(LIMITS.q_max[2])
LEG_HI = bound_ok(LEG_MAX + LIMITS.platform_tolerance)
SHIFTED = Pose(HOME.position + [0.06, 0.0, 0.0], HOME.rotation.copy())  # workspace box +-0.05 m
FAR = np.array([0.0, 0.0, -beyond(ALLOWED)])
NAN_POSE = Pose(np.array([0.0, math.nan, 0.4]))
# each check alone: a tick just beyond its limit (the check's "what"), and one at its limit (clear)
SINGLE = [
    ("force", replaced("wrench", None, np.array([0.0, 0.0, beyond(50.0), 0, 0, 0])), "force"),
    ("torque", replaced("wrench", None, np.array([0, 0, 0, 0.0, -beyond(5.0), 0.0])), "torque"),
    ("q", replaced("q", 2, beyond(HI_Q2)), "q[2]"),
    ("q_cmd", replaced("q_cmd", 2, -beyond(HI_Q2)), "q_cmd[2]"),
    ("qd", replaced("qd", 4, beyond(LIMITS.qd_max[4] * (1 + LIMIT_RTOL))), "qd[4]"),
    ("qd_cmd", replaced("qd_cmd", 0, -beyond(LIMITS.qd_max[0] * (1 + LIMIT_RTOL))), "qd_cmd[0]"),
    ("tau", replaced("tau", 1, beyond(LIMITS.tau_max[1] * (1 + LIMIT_RTOL))), "tau[1]"),
    ("tcp_speed", replaced("tcp_speed", None, np.array([0.0, beyond(0.5), 0.0])), "tcp_speed"),
    ("tcp_speed number", replaced("tcp_speed", None, -beyond(0.5)), "tcp_speed"),
    ("legs", legs_at(3, beyond(LEG_HI)), ["platform_legs[3]", "platform_legs_cmd[3]"]),
    (
        "leg tracking",
        replaced("platform_legs_cmd", 5, float(nominal()["platform_legs"][5] + 0.0300001)),
        "leg_tracking[5]",
    ),
    ("platform workspace", replaced("platform_pose", None, SHIFTED), "platform.x"),
    ("vehicle excursion", replaced("vehicle_position", None, FAR), "vehicle_excursion"),
    ("nonfinite wrench_ft", replaced("wrench_ft", 1, math.nan), "nonfinite.wrench_ft[1]"),
    ("nonfinite base_motion", replaced("base_motion", 5, -math.inf), "nonfinite.base_motion[5]"),
    ("nonfinite pose", replaced("platform_pose", None, NAN_POSE), "nonfinite.platform_pose[1]"),
    ("controller fault", replaced("controller_fault", None, "SETPOINT_TIMEOUT"), "controller_fault"),
    ("fmu error", replaced("fmu_error", None, "fmi2Error"), "fmu_error"),
    ("vehicle fault", replaced("vehicle_fault", None, "link lost"), "vehicle_fault"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "signals", "what"), SINGLE, ids=[c[0] for c in SINGLE])
def test_each_check_alone_just_beyond_its_limit_is_not_clear(case, signals, what):
    """Every check, alone just beyond its limit (one float past the last accepted value, or a NaN/inf, or a
    fault): the per-signal checks report it, and the fast path does not call the tick clear."""
    sup = supervisor()
    clear, reported = verdicts(sup, signals)
    assert reported == (what if isinstance(what, list) else [what])
    assert not clear


AT_LIMIT = [
    ("force", replaced("wrench", None, np.array([0.0, 0.0, 50.0, 0, 0, 0]))),
    ("torque", replaced("wrench", None, np.array([0, 0, 0, 0.0, -5.0, 0.0]))),
    ("q", replaced("q", 2, HI_Q2)),
    ("qd", replaced("qd", 4, LIMITS.qd_max[4] * (1 + LIMIT_RTOL))),
    ("tcp_speed", replaced("tcp_speed", None, np.array([0.0, 0.5, 0.0]))),
    ("legs", legs_at(3, LEG_HI)),
    ("leg tracking", replaced("platform_legs_cmd", 5, float(nominal()["platform_legs"][5] + 0.0299999))),
    (
        "platform workspace",
        replaced("platform_pose", None, Pose(HOME.position + [0.05, 0, 0], HOME.rotation)),
    ),
    ("vehicle excursion", replaced("vehicle_position", None, np.array([0.0, 0.0, ALLOWED]))),
]


@pytest.mark.parametrize(("case", "signals"), AT_LIMIT, ids=[c[0] for c in AT_LIMIT])
def test_each_check_at_its_limit_is_clear(case, signals):
    """At the limit (the last accepted value) nothing is reported, and the fast path clears the tick (it
    does not send the usual tick to the per-signal checks)."""
    sup = supervisor()
    assert verdicts(sup, signals) == (True, [])


def test_a_pose_found_clear_is_not_taken_for_a_new_pose_with_other_values():
    """The platform's memo is keyed by the pose's floats: the same object moved out of the box in place,
    and a new object with the moved values, are both checked again."""
    sup = supervisor()
    s = nominal()
    pose = Pose(HOME.position.copy(), HOME.rotation.copy())
    s["platform_pose"] = pose
    assert verdicts(sup, s) == (True, [])
    pose.position[1] += 0.06
    assert verdicts(sup, s) == (False, ["platform.y"])
    s["platform_pose"] = Pose(HOME.position.copy(), HOME.rotation.copy())
    assert verdicts(sup, s) == (True, [])
