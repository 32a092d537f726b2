"""ArmController: the 125 Hz composition of reset PI, admittance and FDC, in closed loop with a kinematic
plant.

The plant: the arm follows its command exactly one tick later (q_(k+1) = q_cmd,k), the arm base is
carried by a moving vehicle, and the F/T sensor reads the gripper's weight (+ a contact force, + noise).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.control.arm_controller import (
    ArmCommand,
    ArmController,
    ArmControlParams,
    ArmInputs,
)
from hil.control.fdc import FdcParams
from hil.frames import Pose, tool_weight_wrench
from rig.arm.model import ArmModel

DT = 1.0 / 125.0
Q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.5708, 0.0])  # tcp pointing down, 0.4 m in front of the base


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel.ur3()


def _run(
    model: ArmModel,
    params: ArmControlParams,
    n: int,
    base_path,  # t -> (6,) base motion [xyz; rpy]: the pose of the moving arm_base in the world
    *,
    feed_base_motion: bool = True,
    contact=None,  # (tcp_position_in_world) -> force on the tool along tcp z [N]
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[ArmCommand]]:
    """Closed loop for n ticks: world tcp positions (n, 3), rotations (n, 3, 3), start position, commands."""
    rng = np.random.default_rng(seed)
    ctrl = ArmController(model, params)
    tcp0 = model.placement(Q0, "tcp")
    ctrl.reset(Q0, tcp0)
    ft_in_tcp = model.tool.tcp.inverse() @ model.tool.ft_sensor
    q = Q0.copy()
    world_tcp = np.zeros((n, 3))
    world_rot = np.zeros((n, 3, 3))
    commands = []
    for k in range(n):
        t = k * DT
        base = base_path(t)
        base_pose = Pose.from_rpy(base[:3], base[3:])  # world (= nominal arm_base) <- current arm_base
        tcp = model.placement(q, "tcp")
        world = base_pose @ tcp
        world_tcp[k], world_rot[k] = world.position, world.rotation
        R_ws = world.rotation @ ft_in_tcp.rotation
        wrench = _weight(params, R_ws) + rng.normal(scale=[0.05] * 3 + [0.002] * 3)
        if contact is not None:
            wrench[2] += contact(world_tcp[k])  # along the sensor z = tcp z (coaxial tool)
        measured_base = base if feed_base_motion else np.zeros(6)
        cmd = ctrl.step(ArmInputs(t, q.copy(), np.zeros(6), wrench, measured_base))
        commands.append(cmd)
        q = cmd.q.copy()  # the kinematic plant
    return world_tcp, world_rot, tcp0.position, commands


def _disturbance(t: float) -> np.ndarray:
    """The paper's base disturbance (§3): A = 0.02 m, T = (3, 2.25, 4.5) s, psi = (pi/2, 0, pi)."""
    T = np.array([3.0, 2.25, 4.5])
    psi = np.array([np.pi / 2, 0.0, np.pi])
    xyz = 0.02 * (np.sin(2 * np.pi * t / T + psi) - np.sin(psi))  # starts at 0
    return np.concatenate([xyz, np.zeros(3)])


def test_contact_point_held_better_with_base_motion_embedded(model):
    params = ArmControlParams.for_task("hold")
    n = 750  # 6 s
    with_ff, _, p0, cmds = _run(model, params, n, _disturbance)
    without, _, _, _ = _run(model, params, n, _disturbance, feed_base_motion=False)
    assert all(c.fault is None for c in cmds)
    err_with = np.linalg.norm(with_ff - p0, axis=1)
    err_without = np.linalg.norm(without - p0, axis=1)
    # Without the measured base motion the arm holds the tcp still in its own (moving) frame, so in the world
    # it follows the base: about the disturbance amplitude (0.02 m per axis, hand computation) ...
    assert err_without.max() > 0.025
    # ... with it, the PI (kp = 20 1/s) keeps it within a few millimetres: error ~ |v_base| / kp
    # (|v_base| <= 2 pi 0.02 / 2.25 = 0.056 m/s per axis -> ~3 mm per axis, ~5 mm in norm).
    assert err_with[125:].max() < 0.007
    assert np.sqrt(np.mean(err_with**2)) < 0.25 * np.sqrt(np.mean(err_without**2))


def test_rotating_base_is_compensated_in_position_and_orientation(model):
    # The base also rolls (0.03 rad, T = 6 s) and yaws (0.05 rad, T = 8 s). Without the embedding the tcp
    # turns with the base (world orientation error ~ the base rotation, 0.057 rad peak) and, 0.4 m from the
    # base, moves by centimetres. With it, the position is held to millimetres; the orientation is limited by
    # Table 1's orientation PI (ko = 2, io = 1), whose loop with the kinematic plant 1/s has the sensitivity
    # 1 / |1 + (2 + 1/(jw)) / (jw)|: 0.38 at the yaw's w = 0.785 and 0.52 at the roll's w = 1.047 rad/s
    # (hand computation), so about 0.019 + 0.016 rad at most.
    def path(t: float) -> np.ndarray:
        motion = _disturbance(t)
        motion[3] = 0.03 * np.sin(2 * np.pi * t / 6.0)
        motion[5] = 0.05 * np.sin(2 * np.pi * t / 8.0)
        return motion

    params = ArmControlParams.for_task("hold")
    R0 = model.placement(Q0, "tcp").rotation
    errs = {}
    for feed in (True, False):
        world, rotations, p0, cmds = _run(model, params, 1000, path, feed_base_motion=feed)
        assert all(c.fault is None for c in cmds)
        angle = [np.linalg.norm(Rotation.from_matrix(R @ R0.T).as_rotvec()) for R in rotations]
        errs[feed] = (np.linalg.norm(world - p0, axis=1)[125:].max(), max(angle[125:]))
    assert errs[False][0] > 0.03 and errs[False][1] > 0.05
    assert errs[True][0] < 0.006
    assert errs[True][1] < 0.035 and errs[True][1] < 0.4 * errs[False][1]


@pytest.mark.parametrize("displacement", ["measured", "tracked"])
def test_valve_axes_admittance_reaches_reference_wrench_offset(model, displacement):
    # Free space, f_r = 5 N along the task z, f_m = 0: eq. (4) settles where K_a (-p_o) = f_r, i.e. the tool
    # ends f_zr / k_p = 5 / 250 = 0.02 m past the reference along the tcp z (hand computation), through the
    # slow admittance pole -0.717 1/s (8 s: e^(-5.7) = 0.3 % left). x, y, yaw are held by the reset PI.
    params = ArmControlParams(
        reference_wrench=(0.0, 0.0, 5.0, 0.0, 0.0, 0.0), admittance_displacement=displacement
    )
    world, _, p0, cmds = _run(model, params, 1000, lambda t: np.zeros(6))
    z_tcp = model.placement(Q0, "tcp").rotation[:, 2]
    offset = world[-1] - p0
    assert offset @ z_tcp == pytest.approx(0.02, abs=5e-4)
    assert np.linalg.norm(offset - (offset @ z_tcp) * z_tcp) < 5e-4  # nothing sideways


@pytest.mark.parametrize("displacement", ["measured", "tracked"])
def test_valve_axes_contact_force_settles_at_hand_computed_value(model, displacement):
    # A wall 1 mm beyond the reference along the tcp z, stiffness k_env = 2000 N/m, pushes back on the tool;
    # f_r = 4 N. At rest f_r - f_m + K p_o = 0 with f_m = k_env pen and p_o = -(1 mm + pen):
    # pen = (f_r - K 1e-3) / (k_env + K) = (4 - 0.25) / 2250 = 1.667 mm, f_m = 3.333 N (hand computation).
    k_env, gap = 2000.0, 1e-3
    tcp0 = model.placement(Q0, "tcp")
    z_tcp = tcp0.rotation[:, 2]

    def contact(p_world: np.ndarray) -> float:
        pen = (p_world - tcp0.position) @ z_tcp - gap
        return -k_env * max(pen, 0.0)  # the environment pushes the tool back along -z

    params = ArmControlParams(
        reference_wrench=(0.0, 0.0, 4.0, 0.0, 0.0, 0.0), admittance_displacement=displacement
    )
    world, _, p0, _ = _run(model, params, 1000, lambda t: np.zeros(6), contact=contact)
    pen = (world[-1] - p0) @ z_tcp - gap
    assert pen == pytest.approx(3.75 / 2250.0, abs=2e-5)
    assert k_env * pen == pytest.approx(3.333, abs=0.05)


def test_measured_wrench_equals_the_section_2_1_chain():
    # f_m of a tick against hil.frames' functions applied one after the other, with every frame read from
    # the model's own placements: a sensor turned 30 deg about z and offset from the tcp, a bias, a tilted
    # nominal base, a rolled/pitched current base.
    from hil.frames import compensate_ft, wrench_on_environment, wrench_to_task_frame
    from rig.arm.model import ToolSpec

    tool = ToolSpec(
        mass=1.2,
        com=np.array([0.0, 0.0, 0.09]),
        ft_sensor=Pose(np.array([0.0, 0.01, 0.04]), Rotation.from_euler("z", 30, degrees=True).as_matrix()),
        tcp=Pose(np.array([0.02, 0.0, 0.26])),
    )
    arm = ArmModel.ur3(tool)
    params = ArmControlParams(
        ft_bias=(0.3, -0.2, 0.5, 0.01, -0.02, 0.005),
        ft_load_mass=0.9,
        ft_load_com=(0.001, -0.002, 0.07),
        nominal_base_rpy=(0.05, -0.03, 0.4),
    )
    ctrl = ArmController(arm, params)
    q = Q0 + np.array([0.1, -0.05, 0.08, 0.2, -0.1, 0.3])
    ctrl.reset(q, arm.placement(q, "tcp"))
    raw = np.array([1.5, -2.0, 7.0, 0.2, -0.1, 0.05])
    base = np.array([0.01, 0.0, -0.02, 0.03, -0.02, 0.1])
    ctrl.step(ArmInputs(0.0, q, np.zeros(6), raw, base))

    tcp, sensor = arm.placement(q, "tcp"), arm.placement(q, "ft_sensor")
    R_world_base = (
        Pose.from_rpy(np.zeros(3), params.nominal_base_rpy).rotation
        @ Pose.from_rpy(np.zeros(3), base[3:]).rotation
    )
    f_s = compensate_ft(
        raw, np.array(params.ft_bias), params.ft_load_mass, np.array(params.ft_load_com),
        R_world_base @ sensor.rotation,
    )  # fmt: skip
    R_te = tcp.rotation.T @ sensor.rotation
    p_ts = tcp.rotation.T @ (sensor.position - tcp.position)
    expected = wrench_to_task_frame(wrench_on_environment(f_s), R_te, p_ts)
    np.testing.assert_allclose(ctrl.f_m, expected, atol=1e-12)


def test_target_does_not_run_away_from_a_blocked_arm(model):
    # The arm is blocked (q never changes) and the reference is 0.2 m away: the PI keeps commanding
    # 0.25 m/s, but the target stays within max_target_lead = 0.05 m of the measured tcp.
    ctrl = ArmController(model, ArmControlParams.for_task("hold"))
    tcp0 = model.placement(Q0, "tcp")
    ctrl.reset(Q0, Pose(tcp0.position + np.array([0.2, 0.0, 0.0]), tcp0.rotation))
    load = _weight(ctrl.params, model.placement(Q0, "ft_sensor").rotation)
    for k in range(250):
        cmd = ctrl.step(ArmInputs(k * DT, Q0.copy(), np.zeros(6), load, np.zeros(6)))
    lead = np.linalg.norm(ctrl.target.position - tcp0.position)
    assert lead == pytest.approx(0.05, rel=1e-9)
    assert cmd.fault is None and np.isfinite(cmd.q).all()


def test_nan_or_inf_reading_holds_the_last_safe_command(model):
    ctrl = ArmController(model)
    ctrl.reset(Q0, model.placement(Q0, "tcp"))
    params = ctrl.params
    R_ws = model.placement(Q0, "ft_sensor").rotation
    good = _weight(params, R_ws)
    first = ctrl.step(ArmInputs(0.0, Q0.copy(), np.zeros(6), good, np.array([0.0, 0.005, 0, 0, 0, 0])))
    assert first.fault is None
    assert not np.allclose(first.q, Q0)  # the base moved 5 mm: the controller commanded a correction
    for bad_name, value in (("wrench_ft", np.nan), ("q", np.inf), ("base_motion", -np.inf), ("qd", np.nan)):
        inputs = ArmInputs(DT, first.q.copy(), np.zeros(6), good.copy(), np.zeros(6))
        getattr(inputs, bad_name)[1] = value
        held = ctrl.step(inputs)
        assert held.fault is not None and bad_name in held.fault
        np.testing.assert_array_equal(held.q, first.q)
        np.testing.assert_array_equal(held.qd, np.zeros(6))
    assert ctrl.fault_count == 4
    bad_ref = Pose(np.array([np.nan, 0.0, 0.0]))
    held = ctrl.step(ArmInputs(DT, first.q.copy(), np.zeros(6), good, np.zeros(6), reference=bad_ref))
    assert held.fault is not None and "reference" in held.fault
    after = ctrl.step(ArmInputs(2 * DT, first.q.copy(), np.zeros(6), good, np.zeros(6)))
    assert after.fault is None and np.isfinite(after.q).all()


def test_opposite_infinities_in_two_readings_hold_instead_of_raising(model):
    # +inf in q and -inf in the wrench: their sum is NaN, a fault (math.fsum, the guard's former sum, raised
    # ValueError "-inf + inf in fsum" here instead of holding)
    ctrl = ArmController(model)
    ctrl.reset(Q0, model.placement(Q0, "tcp"))
    q, wrench = Q0.copy(), np.zeros(6)
    q[0], wrench[2] = np.inf, -np.inf
    held = ctrl.step(ArmInputs(0.0, q, np.zeros(6), wrench, np.zeros(6)))
    assert held.fault is not None and "q" in held.fault and "wrench_ft" in held.fault
    np.testing.assert_array_equal(held.q, Q0)
    np.testing.assert_array_equal(held.qd, np.zeros(6))


def test_target_is_the_tracked_pose_as_a_fresh_pose(model):
    ctrl = ArmController(model)
    assert ctrl.target is None  # before reset
    tcp0 = model.placement(Q0, "tcp")
    ctrl.reset(Q0, tcp0)
    # after reset the target is the tcp at q (the same kinematics, so equal to the last bit)
    np.testing.assert_array_equal(ctrl.target.position, tcp0.position)
    np.testing.assert_array_equal(ctrl.target.rotation, tcp0.rotation)
    assert ctrl.target is not ctrl.target  # built on each access: a caller cannot alias the tick's state
    first = ctrl.target
    first.position[0] += 1.0  # modifying a returned Pose leaves the controller's target alone
    np.testing.assert_array_equal(ctrl.target.position, tcp0.position)
    # one tick with the base 5 mm along +y of the nominal frame: the world-fixed reference is 5 mm along -y
    # in the current arm_base, and the target starts towards it (the PI's speed limit, 0.25 m/s: 2 mm a tick)
    ctrl.step(ArmInputs(0.0, Q0.copy(), np.zeros(6), np.zeros(6), np.array([0.0, 0.005, 0, 0, 0, 0])))
    dy = ctrl.target.position[1] - tcp0.position[1]
    assert -0.25 * DT - 1e-12 <= dy < 0.0


def test_step_before_reset_and_wrong_shapes(model):
    ctrl = ArmController(model)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(ArmInputs(0.0, Q0.copy(), np.zeros(6), np.zeros(6), np.zeros(6)))
    ctrl.reset(Q0, model.placement(Q0, "tcp"))
    with pytest.raises(ValueError, match="shape"):
        ctrl.step(ArmInputs(0.0, Q0.copy(), np.zeros(6), np.zeros(3), np.zeros(6)))
    with pytest.raises(ValueError, match="q"):
        ctrl.reset(np.zeros(5), Pose())


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"pi_kp_position": -20.0}, "pi_kp_position"),
        ({"adm_mass_position": float("nan")}, "adm_mass_position"),
        ({"adm_mass_orientation": 0.0}, "adm_mass_orientation"),
        ({"adm_damping_position": float("inf")}, "adm_damping_position"),
        ({"reset_ratio": 1.5}, "reset_ratio"),
        ({"reset_ratio": -0.1}, "reset_ratio"),
        ({"reset_band_gamma": 0.0}, "reset_band_gamma"),
        ({"dt": 0.0}, "dt"),
        ({"force_axes": (0, 0, 1, 1, 1)}, "force_axes"),
        ({"force_axes": (0, 0, 2, 1, 1, 0)}, "force_axes"),
        ({"velocity_axes": (1, 1, 1, 0, 0, 1)}, "overlap"),
        ({"ft_load_com": (0.0, 0.0)}, "ft_load_com"),
        ({"reference_wrench": (0, 0, float("nan"), 0, 0, 0)}, "reference_wrench"),
        ({"fdc": None}, "fdc"),
        ({"fdc": FdcParams(frame="tool0")}, "fdc.frame"),
        ({"reset_rule": "sometimes"}, "reset_rule"),
        ({"max_target_lead": 0.0}, "max_target_lead"),
        ({"embed_base_motion_in_target": 1}, "embed_base_motion_in_target"),
    ],
)
def test_bad_parameters_name_themselves(overrides, name):
    with pytest.raises(ValueError, match=name):
        ArmControlParams(**overrides)


def test_task_axes_presets():
    valve = ArmControlParams()
    assert valve.force_axes == (0, 0, 1, 1, 1, 0) and valve.velocity_axes == (1, 1, 0, 0, 0, 1)
    hold = ArmControlParams.for_task("hold", pi_kp_position=10.0)
    assert hold.force_axes == (0,) * 6 and hold.velocity_axes == (1,) * 6 and hold.pi_kp_position == 10.0
    with pytest.raises(ValueError, match="task"):
        ArmControlParams.for_task("juggle")


def _weight(params: ArmControlParams, R_world_sensor: np.ndarray) -> np.ndarray:
    """The F/T reading of the gripper alone (hil.frames.tool_weight_wrench with the controller's load)."""
    return tool_weight_wrench(params.ft_load_mass, params.ft_load_com, R_world_sensor, params.gravity)
