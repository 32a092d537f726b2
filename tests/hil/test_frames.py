"""Paper §2.1 frame algebra: wrench transform, F/T compensation, contact point (by hand, vs Pinocchio)."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from hil.frames import (
    Pose,
    compensate_ft,
    wrench_on_environment,
    wrench_to_task_frame,
    wrench_transform,
)
from rig.arm.model import DEFAULT_TOOL, ArmModel

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_wrench_to_task_frame_hand_computed():
    # R = Rz(90 deg), sensor 0.2 m below the task origin. f_e = 1 N along e_x, 0.1 N m about e_z.
    # Rotated force: Rz(90) (1, 0, 0) = (0, 1, 0). Moment: R tau = (0, 0, 0.1) plus
    # p x f = (0, 0, -0.2) x (0, 1, 0) = (0*0 - (-0.2)*1, (-0.2)*0 - 0*0, 0*1 - 0*0) = (0.2, 0, 0).
    f_m = wrench_to_task_frame(np.array([1.0, 0, 0, 0, 0, 0.1]), RZ90, np.array([0.0, 0.0, -0.2]))
    np.testing.assert_allclose(f_m, [0.0, 1.0, 0.0, 0.2, 0.0, 0.1], atol=1e-15)
    # wrenches as columns (the arm controller's map): the same case, and its negative (f_m is linear)
    columns = np.array([[1.0, 0, 0, 0, 0, 0.1], [-1.0, 0, 0, 0, 0, -0.1]]).T
    f_m2 = wrench_to_task_frame(columns, RZ90, np.array([0.0, 0.0, -0.2]))
    np.testing.assert_allclose(
        f_m2.T, [[0.0, 1.0, 0.0, 0.2, 0.0, 0.1], [0.0, -1.0, 0.0, -0.2, 0.0, -0.1]], atol=1e-15
    )


def test_wrench_transform_equals_pinocchio_force_action():
    # Pinocchio's SE3.act on a Force is the same dual adjoint: an independent implementation.
    rng = np.random.default_rng(3)
    R = Rotation.random(random_state=4).as_matrix()
    p = rng.normal(size=3)
    w = rng.normal(size=6)
    np.testing.assert_allclose(wrench_transform(R, p) @ w, pin.SE3(R, p).act(pin.Force(w)).vector, atol=1e-12)


def test_wrench_transform_preserves_power():
    # The wrench transform is the inverse-transpose of the twist transform: the power w . v is frame-free.
    rng = np.random.default_rng(5)
    R = Rotation.random(random_state=6).as_matrix()
    p = rng.normal(size=3)
    w_b, v_b = rng.normal(size=6), rng.normal(size=6)
    twist = pin.SE3(R, p).act(pin.Motion(v_b)).vector
    assert wrench_transform(R, p) @ w_b @ twist == pytest.approx(w_b @ v_b, rel=1e-12)


def test_compensate_ft_removes_bias_and_tool_weight():
    # Tool 1 kg at com (0.01, 0, 0.1) in the sensor frame, sensor upright (R = I): weight (0, 0, -9.81) N,
    # its moment c x f = (0 * -9.81 - 0.1 * 0, 0.1 * 0 - 0.01 * -9.81, 0) = (0, 0.0981, 0) N m.
    bias = np.array([0.5, -0.2, 1.0, 0.01, 0.02, -0.03])
    contact = np.array([2.0, 0.0, -5.0, 0.0, 0.3, 0.0])
    weight = np.array([0.0, 0.0, -9.81, 0.0, 0.0981, 0.0])
    raw = bias + weight + contact
    out = compensate_ft(raw, bias, 1.0, np.array([0.01, 0.0, 0.1]), np.eye(3))
    np.testing.assert_allclose(out, contact, atol=1e-12)
    # Upside down (R = Rx(pi)): the weight reads +9.81 N along sensor z, moment (0, -0.0981, 0).
    Rx180 = np.diag([1.0, -1.0, -1.0])
    raw = bias + np.array([0.0, 0.0, 9.81, 0.0, -0.0981, 0.0]) + contact
    out = compensate_ft(raw, bias, 1.0, np.array([0.01, 0.0, 0.1]), Rx180)
    np.testing.assert_allclose(out, contact, atol=1e-12)
    np.testing.assert_allclose(wrench_on_environment(out), -contact)


def test_contact_point_in_the_base_is_pinocchio_s_tcp_frame():
    # Paper §2.1: p_bt = p_be + R_be p_et, by hand from tool0's pose and the tool's tcp offset: the run's
    # contact point is the tcp frame of the arm model (ArmModel.placement(q, "tcp"), Pinocchio's FK).
    arm = ArmModel.ur3()
    for q in np.random.default_rng(7).uniform(-np.pi, np.pi, size=(5, 6)):
        tool0 = arm.placement(q, "tool0")
        p_bt = tool0.position + tool0.rotation @ DEFAULT_TOOL.tcp.position
        np.testing.assert_allclose(arm.placement(q, "tcp").position, p_bt, atol=1e-12)


def test_contact_point_in_the_world_is_the_base_pose_applied_to_p_bt():
    # Paper §2.1: p_gt = p_gv + R_gv (r_vb + R_vb p_bt); the world's arm_base pose is the vehicle's
    # (the platform's) pose composed with the mount, so p_gt = p_gb + R_gb p_bt, by hand, against the run's
    # World.tcp_in_world (its compiled core), on a platform tilted, turned and shifted off its home.
    from rig.world import FixedPlatform, World

    platform = Pose.from_rpy(np.array([0.03, -0.02, 1.1]), np.array([0.1, -0.05, 0.4]))
    world = World(platform=FixedPlatform(platform))
    world.step(0.05)
    base = world.base_pose
    assert abs(base.rotation[2, 2]) < 0.999  # tilted: all three terms of the composition count
    p_bt = world.arm.model.placement(world.arm.q, "tcp").position
    tcp, _ = world.tcp_in_world()
    np.testing.assert_allclose(tcp.position, base.position + base.rotation @ p_bt, atol=1e-12)


def test_bad_inputs_raise_naming_the_parameter():
    with pytest.raises(ValueError, match="f_e"):
        wrench_to_task_frame(np.zeros(3), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="p_ab"):
        wrench_transform(np.eye(3), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="tool_mass"):
        compensate_ft(np.zeros(6), np.zeros(6), -1.0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="tool_com"):
        compensate_ft(np.zeros(6), np.zeros(6), 1.0, np.zeros(2), np.eye(3))
    with pytest.raises(ValueError, match="f_e"):
        wrench_to_task_frame(np.zeros((6, 2, 1)), np.eye(3), np.zeros(3))
