"""Motion cueing: vehicle pose (world) -> platform pose in the workspace, with every clip recorded."""

import numpy as np
import pytest

from hil.frames import Pose
from rig.stewart.cueing import MotionCueing
from rig.stewart.geometry import DEFAULT_GEOMETRY as G
from rig.stewart.geometry import in_workspace, inverse_kinematics

# The emulation origin: the vehicle at (10, 5, -3) m in the world, yawed +90 deg (its x axis is world y).
ORIGIN = Pose.from_rpy(np.array([10.0, 5.0, -3.0]), np.array([0.0, 0.0, np.pi / 2]))


def test_vehicle_at_origin_gives_home():
    result = MotionCueing(G, ORIGIN).cue(ORIGIN)
    np.testing.assert_allclose(result.pose.position, G.home_pose().position, atol=1e-12)
    np.testing.assert_allclose(result.pose.rotation, np.eye(3), atol=1e-12)
    assert not result.clipped


def test_displacement_is_expressed_in_the_origin_axes():
    # +0.01 m along world x is -0.01 m along the origin's y axis (origin yawed 90 deg); +0.02 m up stays up.
    vehicle = Pose(ORIGIN.position + np.array([0.01, 0.0, 0.02]), ORIGIN.rotation)
    result = MotionCueing(G, ORIGIN).cue(vehicle)
    np.testing.assert_allclose(result.pose.position, [0.0, -0.01, G.home_height + 0.02], atol=1e-12)
    assert not result.clipped


def test_scale_multiplies_the_displacement():
    vehicle = Pose(ORIGIN.position + np.array([0.0, 0.0, 0.08]), ORIGIN.rotation)
    result = MotionCueing(G, ORIGIN, scale=np.full(6, 0.5)).cue(vehicle)
    assert result.pose.position[2] == pytest.approx(G.home_height + 0.04, abs=1e-12)


def test_heave_beyond_the_box_is_clipped_and_recorded():
    cueing = MotionCueing(G, ORIGIN)
    vehicle = Pose(ORIGIN.position + np.array([0.0, 0.0, 0.18]), ORIGIN.rotation)  # Exp. 1's 0.18 m
    result = cueing.cue(vehicle, t=1.5)
    assert result.pose.position[2] == pytest.approx(G.home_height + G.pose_max[2])
    [clip] = result.clips
    assert (clip.t, clip.axis, clip.requested, clip.applied) == (1.5, "z", pytest.approx(0.18), G.pose_max[2])
    assert cueing.clips == [clip]


def test_leg_stroke_shrinks_the_displacement_towards_home():
    # Every axis at its box limit: legal for the box, but leg 1 then needs 0.461 m > 0.45 m.
    cueing = MotionCueing(G)
    request = Pose.from_rpy(np.array([-0.05, -0.05, 0.05]), np.radians([-8.0, -8.0, -10.0]))
    result = cueing.cue(request, t=2.0)
    assert [c.axis for c in result.clips] == ["legs"]
    shrink = result.clips[0].applied
    assert 0.0 < shrink < 1.0
    np.testing.assert_allclose(
        result.displacement, shrink * np.array([-0.05, -0.05, 0.05, *np.radians([-8, -8, -10])])
    )
    assert in_workspace(G, result.pose)
    # The bisection ends on the boundary: the longest leg is at the stroke end to within 1e-6 m.
    assert inverse_kinematics(G, result.pose).max() == pytest.approx(G.leg_max, abs=1e-6)


def test_bad_scale_and_nan_pose_are_rejected():
    with pytest.raises(ValueError, match="scale"):
        MotionCueing(G, scale=np.ones(5))
    with pytest.raises(ValueError, match="vehicle"):
        MotionCueing(G).cue(Pose(np.array([np.nan, 0.0, 0.0]), np.eye(3)))


def test_a_pose_clipped_to_the_limits_is_accepted_by_the_driver_check():
    # Roll, pitch and yaw far beyond the box: clipped exactly onto the limits, then re-derived from the
    # rotation matrix - it must still count as inside (the driver refuses poses outside).
    vehicle = Pose.from_rpy(np.zeros(3), np.array([0.5, -0.5, 0.9]))
    result = MotionCueing(G).cue(vehicle)
    assert {c.axis for c in result.clips} >= {"roll", "pitch", "yaw"}
    assert in_workspace(G, result.pose)


def test_cue_floats_is_cue_of_the_same_pose():
    vehicle = Pose.from_rpy(np.array([10.02, 5.01, -2.97]), np.array([0.02, -0.01, np.pi / 2 + 0.03]))
    by_pose = MotionCueing(G, ORIGIN).cue(vehicle, t=0.5)
    p, R = tuple(vehicle.position.tolist()), tuple(vehicle.rotation.ravel().tolist())
    by_floats = MotionCueing(G, ORIGIN).cue_floats(p, R, t=0.5)
    assert by_floats.displacement.tolist() == by_pose.displacement.tolist()
    assert by_floats.pose_floats == by_pose.pose_floats
    assert by_floats.pose_floats[0] == tuple(by_floats.pose.position.tolist())
    assert by_floats.pose_floats[1] == tuple(by_floats.pose.rotation.ravel().tolist())
    with pytest.raises(ValueError, match="vehicle"):
        MotionCueing(G).cue_floats((0.0, 0.0, np.inf), R)
