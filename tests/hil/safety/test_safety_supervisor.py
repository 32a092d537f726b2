"""SafetySupervisor: each limit trips with the right event, the stop is latched at the tick that sees the
fault, NaN/inf in any input trips, continue_on_fault records and goes on. Expected values are the limits'
documented numbers and hand computations given next to each case."""

import math

import numpy as np
import pytest

from hil.engine import Component, FunctionComponent, Scheduler, System
from hil.frames import Pose
from hil.safety.limits import SafetyLimits
from hil.safety.supervisor import (
    CONTINUE_ACTION,
    SIGNALS,
    STOP_ACTION,
    STOPPED_ACTION,
    SafeStopHold,
    SafetySupervisor,
    SafetySupervisorComponent,
)
from rig.stewart.geometry import DEFAULT_GEOMETRY
from tests.safety_signals import nominal_tick, with_value

MS = 1_000_000
TICK = 8 * MS  # 125 Hz
HOME_LEGS = DEFAULT_GEOMETRY.home_leg_lengths()  # 0.3429 m each (docs/rig.md)


def nominal() -> dict:
    """A healthy tick: every signal well inside its limit, the joints at rest."""
    return nominal_tick()


def with_(name: str, index: int | None, value: object) -> dict:
    """A nominal tick with one signal (or one entry of it) replaced (tests.safety_signals.with_value)."""
    return with_value(nominal(), name, index, value)


PI, TWO_PI = math.pi, 2 * math.pi
shifted = Pose(DEFAULT_GEOMETRY.home_pose().position + [0.06, 0.0, 0.0])
legs_up = HOME_LEGS.copy()
legs_up[4] = 0.46  # stroke [0.25, 0.45] m
legs_cmd = HOME_LEGS.copy()
legs_cmd[1] += 0.04  # 4 cm tracking error > 3 cm

CASES = [
    # (signals, what, value, limit): the first event, i.e. the stop
    (with_("wrench", None, np.array([0, 0, 51.0, 0, 0, 0])), "force", 51.0, 50.0),
    (with_("wrench", None, np.array([30.0, 40.0, 0.6, 0, 0, 0])), "force", math.sqrt(2500.36), 50.0),
    (with_("wrench", None, np.array([0, 0, 0, 3.0, 3.0, 3.0])), "torque", math.sqrt(27.0), 5.0),
    (with_("q", 2, 3.2), "q[2]", 3.2, PI),  # elbow limited to +-pi
    (with_("q", 0, -6.3), "q[0]", -6.3, -TWO_PI),
    (with_("qd", 3, -6.5), "qd[3]", -6.5, TWO_PI),  # wrists 360 deg/s
    (with_("qd", 1, 3.2), "qd[1]", 3.2, PI),  # shoulder 180 deg/s
    (with_("tau", 2, 29.0), "tau[2]", 29.0, 28.0),
    (with_("tau", 5, -12.5), "tau[5]", -12.5, 12.0),
    (with_("q_cmd", 1, 7.0), "q_cmd[1]", 7.0, TWO_PI),
    (with_("qd_cmd", 0, 3.2), "qd_cmd[0]", 3.2, PI),
    (with_("tcp_speed", None, 0.6), "tcp_speed", 0.6, 0.5),
    (with_("tcp_speed", None, np.array([0.4, 0.4, 0.0, 1.0, 1.0, 1.0])), "tcp_speed", math.sqrt(0.32), 0.5),
    (with_("platform_pose", None, shifted), "platform.x", 0.06, 0.05),  # workspace box +-0.05 m
    (with_("platform_legs", None, legs_up), "platform_legs[4]", 0.46, 0.45 + 1e-6),
    (with_("platform_legs_cmd", None, legs_cmd), "leg_tracking[1]", 0.04, 0.03),
    (
        with_("vehicle_position", None, np.array([0.2, 0.05, 0.0])),
        "vehicle_excursion",
        math.hypot(0.2, 0.05),
        0.2,
    ),
]


@pytest.mark.parametrize(("signals", "what", "value", "limit"), CASES, ids=[c[1] for c in CASES])
def test_each_limit_trips_at_the_tick_that_sees_it(signals, what, value, limit):
    sup = SafetySupervisor(SafetyLimits(), vehicle_start=np.zeros(3), vehicle_radius_m=0.15)
    for k in range(3):
        out = sup.check(k * TICK, nominal())
        assert not (out.stop_arm or out.hold_platform or out.hold_vehicle) and out.events == ()
    out = sup.check(3 * TICK, signals)
    assert out.stop_arm and out.hold_platform and out.hold_vehicle
    first = out.events[0]
    assert (first.t_ns, first.what, first.action) == (3 * TICK, what, STOP_ACTION)
    assert first.value == pytest.approx(value, rel=1e-9)
    assert first.limit == pytest.approx(limit, rel=1e-9)
    assert out.stop_reason == what and sup.stop_event == first
    # latched: healthy signals after the stop keep the flags and record nothing
    out = sup.check(4 * TICK, nominal())
    assert out.stop_arm and out.hold_platform and out.hold_vehicle and out.events == ()
    assert sup.summary()["safety_stop"] == what


def test_values_at_the_limit_are_not_faults():
    sup = SafetySupervisor(vehicle_start=np.zeros(3), vehicle_radius_m=0.15)
    s = nominal()
    s["wrench"] = np.array([30.0, 40.0, 0.0, 0.0, 0.0, 5.0])  # |f| = 50, |tau| = 5 exactly
    s["q"] = np.array([TWO_PI, -TWO_PI, PI, 0, 0, 0])
    s["qd"] = np.array([PI, -PI, PI, TWO_PI, -TWO_PI, TWO_PI])
    s["tcp_speed"] = 0.5
    s["vehicle_position"] = np.array([0.2, 0.0, 0.0])  # radius 0.15 + margin 0.05
    assert sup.check(0, s).events == ()
    assert not sup.stopped


def test_controller_and_fmu_errors_stop_with_their_message():
    sup = SafetySupervisor()
    out = sup.check(0, with_("fmu_error", None, "FMU auv.fmu: doStep at t = 1 s failed"))
    assert out.stop_arm and out.events[0].what == "fmu_error" and "doStep" in out.events[0].detail
    assert math.isnan(out.events[0].value) and out.events[0].to_dict()["value"] is None
    sup = SafetySupervisor()
    assert sup.check(0, with_("controller_fault", None, "singular")).events[0].what == "controller_fault"
    sup = SafetySupervisor()
    out = sup.check(0, with_("vehicle_fault", None, "MAVLink link silent for 1.02 s (> 1 s)"))
    assert out.hold_vehicle and out.events[0].what == "vehicle_fault" and "MAVLink" in out.events[0].detail


NUMERIC = [n for n, v in nominal().items() if isinstance(v, np.ndarray | float)]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", NUMERIC)
def test_a_non_finite_value_in_any_input_trips(name, bad):
    sup = SafetySupervisor()
    s = nominal()
    if isinstance(s[name], float):
        s[name] = bad
        expected = f"nonfinite.{name}[0]"
    else:
        s[name] = s[name].copy()
        s[name][-1] = bad
        expected = f"nonfinite.{name}[{s[name].size - 1}]"
    out = sup.check(TICK, s)
    assert out.stop_arm and out.events[0].what == expected
    assert out.events[0].to_dict()["limit"] is None


def test_a_non_finite_platform_pose_trips():
    sup = SafetySupervisor()
    pose = Pose(np.array([0.0, math.nan, 0.3]))
    out = sup.check(0, with_("platform_pose", None, pose))
    assert out.stop_arm and out.events[0].what == "nonfinite.platform_pose[1]"


def test_every_signal_is_covered_by_the_tests():
    assert set(nominal()) == set(SIGNALS)


def test_continue_on_fault_records_each_episode_once_and_never_stops():
    sup = SafetySupervisor(continue_on_fault=True)
    high = with_("wrench", None, np.array([0, 0, 60.0, 0, 0, 0]))
    seq = [nominal(), high, high, high, nominal(), high]
    outs = [sup.check(k * TICK, s) for k, s in enumerate(seq)]
    assert not any(o.stop_arm or o.hold_platform or o.hold_vehicle for o in outs)
    assert [(e.t_ns, e.what, e.action) for e in sup.events] == [
        (1 * TICK, "force", CONTINUE_ACTION),
        (5 * TICK, "force", CONTINUE_ACTION),
    ]
    assert sup.summary()["safety_stop"] is None and len(sup.summary()["events"]) == 2


def test_faults_after_the_stop_are_recorded_as_such():
    sup = SafetySupervisor()
    sup.check(0, with_("tau", 0, 60.0))
    out = sup.check(TICK, with_("qd", 0, 4.0))
    assert out.stop_arm
    assert [(e.what, e.action) for e in sup.events] == [("tau[0]", STOP_ACTION), ("qd[0]", STOPPED_ACTION)]
    assert sup.stop_event.what == "tau[0]"
    sup.reset()
    assert not sup.stopped and sup.events == []


def test_a_silent_stream_stops_after_three_periods():
    # F/T at 125 Hz fed every tick up to 40 ms: silent > 24 ms first at the 72 ms tick (32 ms silent)
    sup = SafetySupervisor(streams={"ft": 0.008})
    first_stop = None
    for k in range(1, 12):
        t = k * TICK
        out = sup.check(t, nominal(), {"ft": t if t <= 40 * MS else None})
        if out.stop_arm and first_stop is None:
            first_stop = t
    assert first_stop == 72 * MS
    (event,) = sup.events
    assert (
        event.what == "stream.ft"
        and event.value == pytest.approx(0.032)
        and event.limit == pytest.approx(0.024)
    )


def test_sphere_centre_defaults_to_the_first_position_and_unknown_signals_are_refused():
    sup = SafetySupervisor(vehicle_radius_m=0.1, limits=SafetyLimits(vehicle_margin_m=0.0))
    assert sup.check(0, {"vehicle_position": np.array([1.0, 2.0, 3.0])}).events == ()
    out = sup.check(TICK, {"vehicle_position": np.array([1.0, 2.0, 3.11])})
    assert out.events[0].what == "vehicle_excursion" and out.events[0].value == pytest.approx(0.11)
    with pytest.raises(ValueError, match="unknown safety signal"):
        sup.check(0, {"wrenh": np.zeros(6)})
    with pytest.raises(ValueError, match="6 entries"):
        SafetySupervisor().check(0, {"q": np.zeros(5)})
    with pytest.raises(ValueError, match="integer ns"):
        SafetySupervisor(streams={"ft": 0.008}).check(0, {}, {"ft": 0.5})


def test_safe_stop_hold_freezes_the_commands_at_the_stop():
    hold = SafeStopHold()
    q_cmd, qd_cmd = np.ones(6), np.full(6, 0.1)
    q, qd = hold.arm(False, np.zeros(6), q_cmd, qd_cmd)
    assert q is q_cmd and qd is qd_cmd
    q_meas = np.arange(6.0)
    q, qd = hold.arm(True, q_meas, q_cmd, qd_cmd)
    np.testing.assert_array_equal(q, q_meas)
    np.testing.assert_array_equal(qd, np.zeros(6))
    q, _ = hold.arm(True, q_meas + 1.0, q_cmd, qd_cmd)  # later measurements do not move the hold
    np.testing.assert_array_equal(q, q_meas)
    assert hold.platform(False, "pose-1") == "pose-1"
    assert hold.platform(True, "pose-2") == "pose-1"
    assert hold.platform(True, "pose-3") == "pose-1"
    here, there = Pose(np.ones(3)), Pose(np.zeros(3))
    assert hold.vehicle(False, there, here) is there
    assert hold.vehicle(True, there, here) is here
    assert hold.vehicle(True, there, Pose(np.full(3, 5.0))) is here


class ArmStandIn(Component):
    """A stand-in for the arm servo: records (t, stop flag) at 1 kHz, like the world stepping the arm."""

    def __init__(self) -> None:
        super().__init__("arm", rate_hz=1000.0, inputs={"stop": False})
        self.seen = []

    def reset(self) -> None:
        self.seen = []

    def step(self, t_ns, inputs):
        self.seen.append((t_ns, inputs["stop"]))
        return {}


def test_component_stops_the_arm_within_one_arm_tick():
    # The force source jumps to 55 N at t = 100 ms (a 125 Hz tick: 12.5 x 8 ms is not; 13 x 8 = 104 ms is).
    def source(t, _inputs):
        f = 55.0 if t >= 100 * MS else 1.0
        return {"wrench": np.array([0.0, 0.0, f, 0.0, 0.0, 0.0]), "ft_stamp": t}

    system = System()
    system.add(FunctionComponent("ft", source, rate_hz=125.0, outputs=("wrench", "ft_stamp")))
    component = SafetySupervisorComponent(SafetySupervisor(streams={"ft": 0.008}), signals=("wrench",))
    system.add(component)
    arm = system.add(ArmStandIn())
    events = []
    system.add(
        FunctionComponent("events", lambda t, i: events.extend(i["e"]) or {}, trigger="e", inputs=("e",))
    )
    system.connect("ft.wrench", "safety.wrench")
    system.connect("ft.ft_stamp", "safety.ft_stamp")
    system.connect("safety.stop_arm", "arm.stop", feedback=True)  # the world runs on its own clock
    system.connect("safety.events", "events.e")
    Scheduler(system).run(200 * MS)
    (event,) = events
    assert event.t_ns == 104 * MS and event.what == "force" and event.value == pytest.approx(55.0)
    first_stopped = next(t for t, stop in arm.seen if stop)
    assert first_stopped - 100 * MS <= TICK  # the fault appeared at 100 ms; the arm stopped at 105 ms
    assert first_stopped == 105 * MS
    assert all(stop for t, stop in arm.seen if t >= first_stopped)
    assert set(component.input_defaults) == {"wrench", "ft_stamp"}


def test_supervisor_for_a_scenario():
    from hil.safety.supervisor import supervisor_for_scenario
    from hil.scenario import load_scenario

    scenario = load_scenario(
        "valve-fixed", {"safety.continue_on_fault": True, "optimise.radius_m": 0.1, "timing.camera_hz": 20.0}
    )
    sup = supervisor_for_scenario(scenario, vehicle_start=np.zeros(3))
    assert sup.continue_on_fault and sup.vehicle_radius_m == 0.1
    assert sup.streams == ("ft", "camera", "platform", "fmu")
    w = sup.watchdogs.watchdogs
    # camera: 3 x 50 ms + the 50 ms latency; ft: 3 x 8 ms; platform: 3 x round(1e9 / 33) ns
    assert w["camera"].timeout_ns == 200_000_000 and w["ft"].timeout_ns == 24_000_000
    assert w["platform"].timeout_ns == 3 * 30_303_030
    with pytest.raises(ValueError, match="streams"):
        supervisor_for_scenario(scenario, streams=("lidar",))


def test_component_adapters_turn_port_values_into_signals():
    comp = SafetySupervisorComponent(
        SafetySupervisor(),
        signals=("wrench",),
        adapters={"joints": lambda j: {"q": j[0], "qd": j[1]}},
    )
    assert set(comp.input_defaults) == {"wrench", "joints"}
    q = np.zeros(6)
    qd = np.zeros(6)
    qd[4] = 7.0  # > 2 pi rad/s on a wrist
    out = comp.step(0, {"wrench": None, "joints": (q, qd)})
    assert out["stop_arm"] and out["events"][0].what == "qd[4]" and out["stop_reason"] == "qd[4]"
    out = comp.step(TICK, {"wrench": None, "joints": (q, np.zeros(6))})
    assert out["stop_arm"] and "events" not in out  # latched, nothing new: no sample on the events port
    with pytest.raises(ValueError, match="clash"):
        SafetySupervisorComponent(SafetySupervisor(), signals=("q",), adapters={"q": lambda v: {}})
