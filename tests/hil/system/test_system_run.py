"""The scenario runner end to end on the simulated rig (short runs; the suite's budget is < 60 s)."""

import math

import numpy as np
import pytest

from hil.engine import Scheduler
from hil.log import iter_messages, log_info
from hil.scenario import load_scenario
from hil.scenario.loader import list_scenarios
from hil.system.build import GRASP_PRELOAD_M, build_system
from hil.system.run import run_scenario


@pytest.mark.parametrize("name", [n for n, _ in list_scenarios()])
def test_every_builtin_scenario_builds(name):
    sc = load_scenario(name)
    system, handles = build_system(sc)
    order = [c.name for c in system.order()]
    assert order[0] == "world"  # every sensor is ordered after the physics
    assert {"ft", "camera", "estimator", "arm", "vehicle", "platform", "monitor"} <= set(order)
    # the arm starts at first contact: the tcp is at the task's first contact pose in the world; at the
    # valve pressed GRASP_PRELOAD_M past it along the approach (the tcp z), the grasp at rest at the pose
    tcp, _ = handles.world.tcp_in_world()
    reference = handles.nominal_base_in_world @ handles.controller.reference
    press = GRASP_PRELOAD_M if sc.task.kind == "valve" else 0.0
    assert np.linalg.norm(tcp.position - reference.position - press * reference.rotation[:, 2]) < 1e-9
    if sc.task.kind == "valve":
        grasp = handles.world.grasp
        attached = handles.world.obj.grasp_pose() @ grasp.rest
        assert np.linalg.norm(attached.position - reference.position) < 1e-9
    for comp in system.components.values():
        comp.close()


def test_valve_uvms_disturbed_short_run(tmp_path):
    log = tmp_path / "run.mcap"
    sc = load_scenario(
        "valve-uvms-disturbed", {"duration_s": 3.0, "optimise.l_max": 5, "optimise.latency_s": 0.5}
    )
    result = run_scenario(sc, log_path=log)
    m = result.metrics
    assert result.sim_time_s == pytest.approx(3.0)
    assert m["safety_stop"] is None and not m["interrupted"]
    for key in ("position_error_norm", "max_abs_position_error_m", "max_force_n", "max_torque_nm"):
        assert math.isfinite(m[key])
    # the contact is held: the disturbance moves the base by up to 2 cm per axis (A = 0.02 m) and the vehicle
    # heads for the optimum (along world x, the valve axis) from 0.5 s. Across the valve axis (world y, z:
    # position-controlled) the contact point stays within 5 mm of its world reference (4.4 and 2.5 mm in this
    # run; unheld it would move with the base by 2 cm); the largest error is the grasp's squeeze at first
    # contact, along x: the reference lies GRASP_PRELOAD_M (7.5 mm) inside the rim, which the tcp cannot enter
    errors = np.array([[msg.data[k] for k in "xyz"] for msg in iter_messages(log, "/control/error")])
    assert np.max(np.abs(errors[:, 1:])) < 0.005
    assert abs(errors[0, 0]) == pytest.approx(GRASP_PRELOAD_M, abs=1e-12)
    assert m["max_abs_position_error_m"] == pytest.approx(GRASP_PRELOAD_M, abs=1e-9)
    assert np.max(np.abs(errors[5:, 0])) < GRASP_PRELOAD_M  # then the admittance relieves the squeeze
    # bounded: 3 N of squeeze and the disturbance through the compliant grasp (3.1 N in this run; the paper's
    # T3 bound is 2 N over the turn, docs/experiments.md)
    assert m["max_force_n"] < 4.0
    texts = [e["text"] for e in m["events"]]
    assert texts[0].startswith("first contact") and any(t.startswith("optimiser") for t in texts)
    # the optimiser's offset is a structured field; the text carries it rounded to 0.1 mm
    (plan,) = [e for e in m["events"] if "offset_world_m" in e]
    in_text = [float(v) for v in plan["text"].split("[")[1].split("]")[0].split(",")]
    np.testing.assert_allclose(plan["offset_world_m"], in_text, rtol=0, atol=5e-5)

    info = log_info(log)
    topics = {c["topic"] for c in info["channels"]}
    expected = {"/tf", "/vehicle/pose", "/platform/pose", "/tcp/pose", "/tcp/reference", "/tag/pose",
                "/ft/wrench", "/contact/wrench", "/vehicle/arm_wrench", "/arm/joints", "/arm/command",
                "/control/error", "/control/integral", "/base_motion", "/disturbance",
                "/events"}  # fmt: skip
    assert expected <= topics
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    assert counts["/tcp/pose"] == 375  # 125 Hz over [0, 3 s)
    assert counts["/control/integral"] == 375
    # the valve task's PI axes are x, y (and yaw); z is force-controlled (no integrator: null in the log)
    last = list(iter_messages(log, "/control/integral"))[-1].data
    assert last["z"] is None
    assert math.isfinite(last["x"]) and math.isfinite(last["y"]) and (last["x"], last["y"]) != (0.0, 0.0)

    assert counts["/vehicle/pose"] == 99  # 33 Hz: ticks 0..98 in [0, 3 s)
    # /engine/timing: one message per component per 1 s window; the counts add up to the exact tick counts
    ticks: dict[str, int] = {}
    for msg in iter_messages(log, "/engine/timing"):
        ticks[msg.data["component"]] = ticks.get(msg.data["component"], 0) + msg.data["count"]
    assert ticks["arm"] == ticks["ft"] == 375 and ticks["world"] == 3000 and ticks["vehicle"] == 99
    assert counts["/engine/timing"] == 3 * len(ticks)
    assert "result" in info["metadata"] and info["metadata"]["scenario"]["name"] == "valve-uvms-disturbed"


def test_same_seed_gives_identical_log_payloads(tmp_path):
    overrides = {"duration_s": 0.6, "optimise.dims": 0}
    payloads = []
    for i in range(2):
        log = tmp_path / f"run{i}.mcap"
        run_scenario(load_scenario("valve-uvms-disturbed", overrides), log_path=log)
        # /engine/timing carries wall-clock step times: the one channel that differs between runs
        messages = [m for m in iter_messages(log) if m.topic != "/engine/timing"]
        payloads.append([(m.topic, m.log_time_ns, repr(m.data)) for m in messages])
    assert len(payloads[0]) > 500
    assert payloads[0] == payloads[1]


def test_chicken_head_holds_the_contact_while_the_base_heaves():
    sc = load_scenario("chicken-head", {"duration_s": 3.0})
    system, handles = build_system(sc)
    Scheduler(system).run(sc.duration_ns)
    errors = np.array(handles.monitor.errors)
    heave = np.array([sc.disturbance.offset(k / 125.0)[2] for k in range(len(errors))])
    assert np.max(np.abs(heave)) > 0.17  # the base heaved by up to 0.18 m (0.18 sin t, t < 3 s)
    # after the start-up transient (the base starts at 0.18 m/s, the filter at rest) the contact point stays
    # within 15 mm of its world reference: a PI of kp = 20 1/s lags 0.18 m/s by 9 mm (docs/control.md), plus
    # the camera's noise through the filter; unheld, the point would move with the base by up to 0.18 m
    assert np.max(np.linalg.norm(errors[63:], axis=1)) < 0.015
    assert handles.monitor.o_total is None  # no trajectory in the hold task


def test_valve_ground_runs_on_the_omnidirectional_ground_vehicle():
    from vehicle_models.ground import OmniGroundVehicle

    sc = load_scenario("valve-ground", {"duration_s": 0.3})
    system, handles = build_system(sc)
    assert isinstance(handles.vehicle.vehicle, OmniGroundVehicle)  # inside the fault-injection wrapper
    for comp in system.components.values():
        comp.close()
    result = run_scenario(sc)
    assert result.sim_time_s == pytest.approx(0.3) and result.metrics["safety_stop"] is None
    # the ground base holds its start pose until the plan arrives (2 s): the contact stays within 1 cm
    assert result.metrics["max_abs_position_error_m"] < 0.01


def test_pendulum_push_starts_at_contact_and_holds_the_bob_through_the_stiff_push_contact():
    sc = load_scenario("pendulum", {"duration_s": 2.0, "task.move_s": 1.0, "optimise.dims": 0})
    system, handles = build_system(sc)
    # with a planner the push waits for the vehicle at the optimum, as the valve turn does
    planned, _ = build_system(load_scenario("pendulum"))
    sources = {(c.dest, c.input): (c.source, c.output) for c in planned.connections}
    assert sources[("task", "start")] == ("path", "arrived")
    for comp in planned.components.values():
        comp.close()
    Scheduler(system).run(sc.duration_ns)
    # the 0.6 mm press (3 N through 5000 N/m) is the first contact at the first arm tick; the push starts then
    assert handles.components["task"].t_start_ns == 8_000_000
    # held 1 s after the 1 s push: the bob's horizontal displacement l sin(angle) balances the contact spring
    # against gravity's restoring m g / l x (small angle): k (0.05 + 0.0006 - x) = (m g / l) x, so
    # x = 5000 * 0.0506 / (5000 + 8 * 9.81 / 0.26) = 47.72 mm (not 27 mm as through the gripper's 400 N/m)
    x = 0.26 * math.sin(handles.world.obj.state.angle)
    assert abs(x) == pytest.approx(5000 * 0.0506 / (5000 + 8 * 9.81 / 0.26), abs=1.5e-3)


def test_a_build_that_fails_half_way_closes_what_it_opened(monkeypatch):
    """The vehicle is made after the platform's CAN buses and the F/T link are open: when it fails (here: a
    user's FMU that does not load), the buses are shut down and the components closed again, before the
    error reaches the user. python-can's virtual interface keeps a channel while a bus is open on it."""
    from can.interfaces import virtual

    import hil.system.build as build
    from hil.errors import BadInputError

    def no_vehicle(*args, **kwargs):
        raise BadInputError("vehicle: the FMU does not load")

    monkeypatch.setattr(build, "make_vehicle", no_vehicle)
    before = {name for name in virtual.channels if str(name).startswith("hil-system-")}
    with pytest.raises(BadInputError, match="does not load"):
        build_system(load_scenario("valve-uvms"))
    left = {name for name in virtual.channels if str(name).startswith("hil-system-")} - before
    assert left == set()


def test_platform_clipping_is_one_event_per_change_not_one_per_cycle(tmp_path):
    """A 13.5 kg BlueROV2 under the 11 kg arm pitches out of the platform's workspace in half a second, and
    the cueing clips pitch on every 33 Hz cycle from then on: the run's events say so once."""
    path = tmp_path / "blue.toml"
    path.write_text(
        'name = "blue"\nduration_s = 1.2\nseed = 1\n[vehicle]\nkind = "auv"\nparams = "bluerov2_heavy"\n'
        '[task]\nkind = "valve"\n[optimise]\ndims = 0\n[safety]\ncontinue_on_fault = true\n'
    )
    result = run_scenario(load_scenario(path), log_path=None, progress=False)
    texts = [e["text"] for e in result.metrics["events"] if e["text"].startswith("platform cueing")]
    assert texts and texts[0] == "platform cueing clips pitch"
    assert all(a != b for a, b in zip(texts, texts[1:], strict=False))  # a new event only on a change


def test_run_scenario_builds_and_runs_on_one_blas_thread(monkeypatch):
    """The build and the loop run with every OpenBLAS on one thread (hil.engine.blas), left so after."""
    from hil.engine.blas import blas_threads, use_blas_threads
    from hil.system import run as run_module

    before = blas_threads()
    if not before:
        pytest.skip("no OpenBLAS in this process")
    use_blas_threads(2)
    seen = []
    build = run_module.build_system

    def recording_build(*args, **kwargs):
        seen.append(blas_threads())
        return build(*args, **kwargs)

    monkeypatch.setattr(run_module, "build_system", recording_build)
    try:
        run_module.run_scenario(load_scenario("chicken-head", {"duration_s": 0.05}))
        assert seen == [[1] * len(before)]
        assert blas_threads() == [1] * len(before)
    finally:
        use_blas_threads(max(before))
