"""The log's float encoders: quaternions from rotation matrices (array or rows of floats), frame tree edges
given as Poses or as homogeneous matrices, vectors of any dtype as JSON floats."""

import json

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from hil.log import schemas
from hil.log.schemas import frame_transform_msg, quat_xyzw, wrench_msg


def rotations_with_half_turns() -> np.ndarray:
    """500 random rotations, and turns by pi, pi - 1e-9, pi - 1e-6, pi - 1e-3 about random axes (w ~ 0:
    Shepperd's method takes its x, y or z branch)."""
    rng = np.random.default_rng(11)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    axes = np.vstack([axes, np.eye(3), -np.eye(3)])
    angles = np.array([np.pi, np.pi - 1e-9, np.pi - 1e-6, np.pi - 1e-3])
    half = Rotation.from_rotvec((axes[:, None, :] * angles[None, :, None]).reshape(-1, 3))
    return np.concatenate([Rotation.random(500, random_state=7).as_matrix(), half.as_matrix()])


def test_quaternion_of_rows_equals_quaternion_of_array_and_scipy():
    for R in rotations_with_half_turns():
        q = quat_xyzw(R)
        # the rows form (ndarray.tolist, or a 4x4 homogeneous matrix's rows) is the same arithmetic: bit-equal
        T = np.eye(4)
        T[:3, :3] = R
        assert quat_xyzw(R.tolist()) == q
        assert quat_xyzw(T.tolist()) == q
        # scipy's quaternion (an independent implementation) up to the sign; ours keeps w >= 0
        ref = Rotation.from_matrix(R).as_quat()
        assert min(np.abs(np.array(q) - ref).max(), np.abs(np.array(q) + ref).max()) < 1e-12
        assert q[3] >= 0.0
        assert all(type(x) is float for x in q)


def test_frame_edge_as_pinocchio_matrix_equals_pose_composition():
    """A link in its parent link: Pinocchio's SE3.actInv as homogeneous rows (how hil.system.run encodes the
    arm's links) against hil.frames' Pose algebra (parent.inverse() @ child), to rounding."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        R1, R2 = Rotation.random(2, random_state=int(rng.integers(1 << 30))).as_matrix()
        p1, p2 = rng.normal(size=3), rng.normal(size=3)
        M1, M2 = pin.SE3(R1, p1), pin.SE3(R2, p2)
        from_pin = frame_transform_msg(0, "a", "b", M1.actInv(M2).homogeneous.tolist())
        from_pose = frame_transform_msg(0, "a", "b", Pose(p1, R1).inverse() @ Pose(p2, R2))
        assert from_pin.keys() == from_pose.keys()
        for part in ("translation", "rotation"):
            assert from_pin[part].keys() == from_pose[part].keys()
            for k, v in from_pin[part].items():
                assert abs(v - from_pose[part][k]) < 1e-12


def test_shared_stamp_and_float_fields():
    stamp = schemas.time_msg(1_500_000_123)
    assert stamp == {"sec": 1, "nsec": 500_000_123}
    msg = frame_transform_msg(1_500_000_123, "world", "vehicle", Pose(), stamp)
    assert msg["timestamp"] is stamp and msg["rotation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    # an integer (or float32) vector is written as JSON floats, as float() of each element would
    text = json.dumps(wrench_msg(0, "ft_sensor", np.arange(6)))
    assert '"force": {"x": 0.0, "y": 1.0, "z": 2.0}' in text
    w32 = np.array([0.1, 0, 0, 0, 0, 0], dtype=np.float32)
    assert wrench_msg(0, "ft_sensor", w32)["force"]["x"] == float(np.float32(0.1))
