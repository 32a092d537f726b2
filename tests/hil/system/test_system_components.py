"""hil.system's adapters and task references against independent computations."""

import math

import numpy as np
import pytest

from hil.control.arm_controller import ArmController, ArmControlParams
from hil.frames import Pose
from hil.planning.tasks import TASK_POINT, pendulum_task, valve_task
from hil.system.build import AxisRotation, pendulum_reference, valve_reference
from hil.system.components import ArmControllerComponent, FtSensorComponent, WorldComponent
from rig.arm.model import ArmModel
from rig.world import FollowedPlatform, World, valve_at_tcp


def test_valve_reference_ends_at_the_planner_s_last_contact_pose():
    # hil.planning.tasks builds the rim poses from cos/sin of the angle; the reference turns the first pose
    # about the valve axis (Rodrigues): both must agree at every one of the 19 points
    task = valve_task(turn=math.pi / 2)
    at = valve_reference(task, TASK_POINT, math.pi / 2)
    for k, T in enumerate(task.contact_poses):
        np.testing.assert_allclose(at(k / 18).matrix(), T, atol=1e-12)


def test_pendulum_reference_follows_the_arc_of_the_planner_s_task():
    # tasks.pendulum_task spaces its points equally in horizontal displacement, as the reference's progress
    task = pendulum_task(length=0.26, displacement=0.05)
    at = pendulum_reference(0.26, 0.05, TASK_POINT)
    for k, T in enumerate(task.contact_poses):
        np.testing.assert_allclose(at(k / 18).matrix(), T, atol=1e-12)


def _rodrigues_numpy(axis: np.ndarray, angle: float) -> np.ndarray:
    """The references' rotation as the array expression it was written as (the numbers to keep)."""
    k = axis
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def test_axis_rotation_is_the_rodrigues_array_expression_to_the_bit_and_scipy_s_rotation():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    axes = [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]
    axes += [a / np.linalg.norm(a) for a in rng.standard_normal((20, 3))]
    for axis in axes:
        rotation = AxisRotation(axis)
        for angle in rng.uniform(-4.0, 4.0, 50).tolist():
            R = rotation(angle)
            np.testing.assert_array_equal(R, _rodrigues_numpy(axis, angle))
            np.testing.assert_allclose(R, Rotation.from_rotvec(angle * axis).as_matrix(), atol=1e-15)


def test_the_references_are_their_array_expressions_to_the_bit():
    # the poses the arm and the monitor read at every tick of the turn: the floats' rotation and the
    # precomputed lever arm give the numbers of R @ (first - centre) + centre and R @ R_first, R by numpy
    rng = np.random.default_rng(6)
    task = valve_task(turn=math.pi / 2)
    first = Pose.from_matrix(task.contact_poses[0])
    valve = valve_reference(task, TASK_POINT, math.pi / 2)
    pend_first = Pose.from_matrix(pendulum_task(n_points=2, length=0.26, displacement=0.05).contact_poses[0])
    pivot = TASK_POINT + np.array([0.0, 0.0, 0.26])
    pendulum = pendulum_reference(0.26, 0.05, TASK_POINT)
    for s in np.r_[rng.uniform(0.0, 1.0, 300), 0.0, 1.0].tolist():
        R = _rodrigues_numpy(np.array([1.0, 0.0, 0.0]), s * math.pi / 2)
        pose = valve(s)
        np.testing.assert_array_equal(pose.position, TASK_POINT + R @ (first.position - TASK_POINT))
        np.testing.assert_array_equal(pose.rotation, R @ first.rotation)
        R = _rodrigues_numpy(np.array([0.0, 1.0, 0.0]), -math.asin(s * 0.05 / 0.26))
        pose = pendulum(s)
        np.testing.assert_array_equal(pose.position, pivot + R @ (pend_first.position - pivot))
        np.testing.assert_array_equal(pose.rotation, R @ pend_first.rotation)


def test_the_world_component_ramps_the_platform_from_the_previous_set_point_over_one_period():
    # WorldComponent hands each new platform target to FollowedPlatform.ramp_to at its tick: half a period
    # after b arrived the set point is halfway (hand value) and turned by 45 deg of b's 90 deg about z
    a = Pose(np.array([0.0, 0.0, 1.0]))
    b = Pose(np.array([0.03, 0.0, 1.0]), np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    world = World(platform=FollowedPlatform(a))
    component = WorldComponent(world, 1000.0, platform_period_s=0.03)
    inputs = {"command": None, "platform": a, "stop_arm": False}
    for k in range(11):
        component.step(k * 1_000_000, inputs | {"platform": a if k < 10 else b})
    held = world.platform.held_target
    assert held(5_000_000).position == pytest.approx(a.position)
    half = held(25_000_000)
    assert half.position == pytest.approx([0.015, 0.0, 1.0])
    assert math.degrees(math.atan2(half.rotation[1, 0], half.rotation[0, 0])) == pytest.approx(45.0)
    assert held(40_000_000).position == pytest.approx(b.position)  # held at b after the period
    q, qd = component.step(11_000_000, inputs | {"platform": b})["joints"]
    np.testing.assert_array_equal(q, world.arm.q)  # the joints measured at the tick ...
    assert q is not world.arm._q and qd is not world.arm._qd  # ... as copies of the arm's state


def test_rdt_and_direct_f_t_paths_read_the_same_sensor():
    world = World(obj=valve_at_tcp(World()))
    rdt = FtSensorComponent(world, 125.0, "rdt", seed=7)
    direct = FtSensorComponent(world, 125.0, "direct", seed=7)
    try:
        lsb = rdt.sensor.calibration.si_per_count()  # one count in N and N m: the wire's quantisation
        for k in range(20):
            world.step(0.008)
            a = rdt.step(k * 8_000_000, {})["wrench"]
            b = direct.step(k * 8_000_000, {})["wrench"]
            np.testing.assert_allclose(a, b, atol=float(np.max(lsb)))
        assert rdt.driver.stats().received == 20 and rdt.driver.stats().lost == 0
    finally:
        rdt.close()
        direct.close()


@pytest.mark.parametrize(
    ("task", "expected"),
    [
        # valve: PI on x, y, yaw (hil.control TASK_AXES), the integrator states in that order; z is force
        ("valve", [0.1, 0.2, math.nan]),
        # hold: PI on all six axes, the first three are x, y, z
        ("hold", [0.1, 0.2, 0.3]),
    ],
)
def test_position_integral_picks_the_position_channels_of_the_reset_pi(task, expected):
    controller = ArmController(ArmModel.ur3(), ArmControlParams.for_task(task))
    n = len(controller.reset_pi.integral)
    controller.reset_pi._x = [0.1 * (i + 1) for i in range(n)]  # distinct values per integrator slot
    np.testing.assert_allclose(ArmControllerComponent(controller, 125.0).position_integral(), expected)


def test_estimator_s_arm_base_conversion_equals_rig_camera_s_displacement_in_frame():
    # the expected p_v is rig.camera.frames.displacement_in_frame (Pose algebra with scipy's rpy) of the same
    # displacement for the runner's arm mount; the component computes it on floats in closed form
    from hil.estimation.kalman import BaseMotionFilter
    from hil.system.components import EstimatorComponent
    from rig.camera.frames import displacement_in_frame
    from rig.world import DEFAULT_ARM_MOUNT

    component = EstimatorComponent(BaseMotionFilter(), 125.0, DEFAULT_ARM_MOUNT)
    rng = np.random.default_rng(5)
    for _ in range(50):
        d = np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.3, 0.3, 3)]
        np.testing.assert_allclose(
            component._in_arm_base(d), displacement_in_frame(d, DEFAULT_ARM_MOUNT), rtol=0, atol=1e-14
        )


def test_monitor_s_index_is_eq_8_at_the_sample_s_joints_and_sampled_at_the_trajectory_points():
    # The expected o and sigma_min are hil.planning.manipulability.directional_index and numpy's SVD of the
    # tcp Jacobian at the joint angles of the tick (the monitor computes them only when read); o_total
    # collects the index at progress k / 18: ticks at progress 0.3 and 0.6 reach points 0..5 and 6..10.
    from hil.planning.manipulability import DirectionalWeights, directional_index
    from hil.system.components import MonitorComponent

    world = World()
    weights = DirectionalWeights()
    monitor = MonitorComponent(world, Pose(), 125.0, weights, n_points=19)
    inputs = {"reference": Pose(), "f_m": np.zeros(6), "vehicle_pose": None}
    idle = monitor.step(0, dict(inputs, progress=0.0))["sample"]
    assert math.isnan(idle.o) and math.isnan(idle.sigma_min) and monitor.o_total is None
    q = world.arm.q.copy()
    sample = monitor.step(8_000_000, dict(inputs, progress=0.3))["sample"]
    model = world.arm.model
    J = model.jacobian(q, "tcp")
    expected_o = float(directional_index(J, model.placement(q, "tcp").rotation, weights))
    assert sample.o == pytest.approx(expected_o, rel=1e-12)
    assert sample.sigma_min == pytest.approx(np.linalg.svd(J, compute_uv=False)[-1], rel=1e-12)
    assert monitor.o_points == pytest.approx([expected_o] * 6, rel=1e-12)  # points 0..5 (5/18 <= 0.3)
    monitor.step(16_000_000, dict(inputs, progress=0.6))
    assert len(monitor.o_points) == 11  # points 6..10 (10/18 <= 0.6 < 11/18)
