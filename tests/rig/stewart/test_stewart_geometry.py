"""Geometry, IK/FK, Jacobian and workspace of the Stewart platform."""

import numpy as np
import pytest

from hil.frames import Pose
from rig.stewart.geometry import (
    DEFAULT_GEOMETRY,
    ForwardKinematicsError,
    StewartGeometry,
    displace,
    forward_kinematics,
    in_workspace,
    inverse_kinematics,
    leg_jacobian,
    pose_from_displacement,
    workspace_violations,
)

G = DEFAULT_GEOMETRY


def random_poses(n: int, seed: int = 0) -> list[Pose]:
    rng = np.random.default_rng(seed)
    return [pose_from_displacement(G, rng.uniform(0.8 * G.pose_min, 0.8 * G.pose_max)) for _ in range(n)]


def test_home_leg_length_matches_law_of_cosines():
    # Leg 2 joins base anchor at 10 deg (r 0.25) to platform anchor at 50 deg (r 0.15): the horizontal
    # distance^2 is 0.25^2 + 0.15^2 - 2 0.25 0.15 cos 40 deg; plus the 0.30 m height.
    expected = np.sqrt(0.30**2 + 0.25**2 + 0.15**2 - 2 * 0.25 * 0.15 * np.cos(np.radians(40.0)))
    assert expected == pytest.approx(0.34285, abs=1e-5)
    np.testing.assert_allclose(G.home_leg_lengths(), expected, rtol=1e-12)


def test_pure_heave_is_pythagoras():
    horizontal = np.sqrt(G.home_leg_lengths()[0] ** 2 - G.home_height**2)
    pose = Pose(np.array([0.0, 0.0, 0.33]), np.eye(3))
    np.testing.assert_allclose(inverse_kinematics(G, pose), np.hypot(horizontal, 0.33), rtol=1e-12)


def test_fk_inverts_ik_over_random_poses():
    for pose in random_poses(25):
        found = forward_kinematics(G, inverse_kinematics(G, pose))
        np.testing.assert_allclose(found.position, pose.position, atol=1e-10)
        np.testing.assert_allclose(found.rotation, pose.rotation, atol=1e-10)


def test_fk_raises_on_unreachable_lengths():
    # |leg6 - leg5| can be at most |B6 - B5| + |P6 - P5| < 0.5 + 0.3 m: 2.0 vs 0.25 m cannot be assembled.
    with pytest.raises(ForwardKinematicsError):
        forward_kinematics(G, np.array([0.3, 0.3, 0.3, 0.3, 0.25, 2.0]))
    with pytest.raises(ValueError, match="leg_lengths"):
        forward_kinematics(G, np.array([0.3, 0.3, np.nan, 0.3, 0.3, 0.3]))


def fd_jacobian(pose: Pose, h: float = 1e-6) -> np.ndarray:
    columns = []
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        columns.append(
            (inverse_kinematics(G, displace(pose, step)) - inverse_kinematics(G, displace(pose, -step)))
            / (2 * h)
        )
    return np.column_stack(columns)


def test_jacobian_matches_central_differences_of_ik():
    for pose in [G.home_pose(), *random_poses(10, seed=1)]:
        np.testing.assert_allclose(leg_jacobian(G, pose), fd_jacobian(pose), atol=1e-8)


def test_condition_number_at_home_is_sane():
    # The design notes quote 12.5 for this geometry (J in m and rad); computed here from the finite-difference
    # Jacobian, which does not use leg_jacobian.
    cond_fd = np.linalg.cond(fd_jacobian(G.home_pose()))
    assert cond_fd == pytest.approx(12.45, abs=0.01)
    assert np.linalg.cond(leg_jacobian(G, G.home_pose())) == pytest.approx(cond_fd, rel=1e-6)


def test_wrong_anchor_pairing_is_detected():
    # Pairing each base anchor with the platform anchor of the other neighbour (rows shifted by one) makes all
    # legs lean the same way round: the platform can twist about z at home, J is singular.
    with pytest.raises(ValueError, match="platform_anchors"):
        StewartGeometry(
            base_anchors=G.base_anchors,
            platform_anchors=np.roll(G.platform_anchors, 1, axis=0),
            home_height=G.home_height,
            leg_min=0.2,
            leg_max=0.5,
        )


def test_invalid_parameters_name_themselves():
    with pytest.raises(ValueError, match="base_anchors"):
        StewartGeometry(np.zeros((5, 3)), G.platform_anchors, 0.3, 0.25, 0.45)
    with pytest.raises(ValueError, match="leg_min/leg_max"):
        StewartGeometry.symmetric(leg_min=0.35)
    with pytest.raises(ValueError, match="base_radius"):
        StewartGeometry.symmetric(base_radius=-1.0)


def test_workspace_checks_pose_box_and_leg_stroke():
    assert in_workspace(G, G.home_pose())
    # 0.06 m surge is beyond the 0.05 m box.
    names = [
        v.name for v in workspace_violations(G, pose_from_displacement(G, np.array([0.06, 0, 0, 0, 0, 0])))
    ]
    assert names == ["x"]
    # On the box's edge on every axis, but this corner (found by scanning the 64 corners) stretches leg 1
    # past 0.45 m.
    corner = pose_from_displacement(G, np.array([-0.05, -0.05, 0.05, *np.radians([-8, -8, -10])]))
    lengths = inverse_kinematics(G, corner)
    assert lengths.max() > G.leg_max
    assert {v.name for v in workspace_violations(G, corner)} == {
        f"leg{i + 1}" for i in np.flatnonzero((lengths > G.leg_max) | (lengths < G.leg_min))
    }


def test_scaled_geometry_scales_legs():
    big = G.scaled(2.0)
    np.testing.assert_allclose(big.home_leg_lengths(), 2.0 * G.home_leg_lengths())
    assert big.pose_max[2] == pytest.approx(0.1) and big.pose_max[5] == pytest.approx(G.pose_max[5])


def test_fast_rotation_helpers_match_hil_frames_and_scipy():
    from scipy.spatial.transform import Rotation

    from rig.stewart.geometry import matrix_to_rpy, rotation_from_rotvec, rpy_to_matrix

    rng = np.random.default_rng(5)
    for rpy in [*rng.uniform(-1.5, 1.5, (20, 3)), np.array([0.3, np.pi / 2, -0.2])]:
        R = Pose.from_rpy(np.zeros(3), rpy).rotation
        np.testing.assert_allclose(rpy_to_matrix(rpy), R, atol=1e-12)
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-9)
    for theta in [*rng.normal(0, 0.5, (10, 3)), np.array([1e-14, 0.0, 0.0])]:
        np.testing.assert_allclose(
            rotation_from_rotvec(theta), Rotation.from_rotvec(theta).as_matrix(), atol=1e-12
        )


def test_leg_lengths_from_the_pose_cache_equal_a_fresh_computation():
    # A fresh geometry (its own cache): the legs of 20 poses, computed, then asked again (cache hits for the
    # last LEGS_CACHE_SIZE), are the same floats; both agree with numpy's || p + R P_i - B_i || to 1e-15 m.
    from rig import vec3
    from rig.stewart.geometry import LEGS_CACHE_SIZE, leg_lengths_floats

    g = StewartGeometry.symmetric()
    poses = [(vec3.vec(p.position), vec3.mat(p.rotation)) for p in random_poses(20, seed=5)]
    first = [leg_lengths_floats(g, p, R) for p, R in poses]
    again = [leg_lengths_floats(g, p, R) for p, R in poses[-LEGS_CACHE_SIZE:]]
    assert again == first[-LEGS_CACHE_SIZE:]
    assert len(g._legs_cache) <= LEGS_CACHE_SIZE
    for (p, R), legs in zip(poses, first, strict=True):
        Rm = np.array(R).reshape(3, 3)
        expected = np.linalg.norm(np.array(p) + g.platform_anchors @ Rm.T - g.base_anchors, axis=1)
        np.testing.assert_allclose(legs, expected, rtol=0, atol=1e-15)
    # a pose differing only in the sign of a zero is its own key (the cache compares bits)
    before = len(g._legs_cache)
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    leg_lengths_floats(g, (0.0, 0.0, 0.3), eye)
    leg_lengths_floats(g, (-0.0, 0.0, 0.3), eye)
    assert len(g._legs_cache) == min(before + 2, LEGS_CACHE_SIZE)
    newest = list(g._legs_cache)[-2:]  # the two poses just asked, both kept
    assert len(newest) == 2 and newest[0] != newest[1]
