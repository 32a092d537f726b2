"""The run log's derived channels (hil.system.run): /tf and /planner/index computed where the file is written
from the tick's joint angles and moving frames. Checked against independent computations: the frame tree's
chain against Pinocchio's placement of tool0 (forwardKinematics + updateFramePlacement, not the
framesForwardKinematics + actInv of the edges), the index against directional_index and numpy's SVD."""

import math

import numpy as np
import pytest

from hil.frames import Pose
from hil.log import FRAME_PARENT
from hil.planning.manipulability import directional_index
from hil.scenario import load_scenario
from hil.system.build import build_system
from hil.system.components import MonitorSample
from hil.system.run import _frame_tree, _planner_index, _tree_arguments


@pytest.fixture(scope="module")
def handles():
    system, handles = build_system(load_scenario("valve-uvms-disturbed"))
    yield handles
    for component in system.components.values():
        component.close()


def matrix(transform) -> np.ndarray:
    if isinstance(transform, Pose):
        return transform.matrix()
    return np.vstack([np.asarray(transform, dtype=float)[:3, :4], [0.0, 0.0, 0.0, 1.0]])


def test_the_frame_tree_from_the_shipped_numbers_is_the_kinematics_of_the_tick(handles):
    world, model = handles.world, handles.model
    q = np.array([0.3, -1.2, 1.4, -1.9, -1.5, 0.4])
    vehicle = Pose.from_rpy([1.0, -2.0, -0.5], [0.02, -0.03, 0.4])
    tcp = Pose()
    sample = MonitorSample(0, vehicle, tcp, tcp, (0.0, 0.0, 0.0))
    numbers = _tree_arguments(handles, sample, q)
    assert len(numbers) == 6 + 3 * 12 and all(type(v) is float for v in numbers)  # plain floats to pickle
    edges = _frame_tree(handles)(*numbers)
    frames = {child: (parent, matrix(t)) for parent, child, t in edges}
    for child, (parent, _) in frames.items():
        assert FRAME_PARENT[child] == parent
    assert set(frames) == set(FRAME_PARENT) - {"tag"}  # the whole tree but the tag (the camera's, not /tf's)

    def in_world(frame: str) -> np.ndarray:
        T = np.eye(4)
        while frame != "world":
            parent, M = frames[frame]
            T, frame = M @ T, parent
        return T

    # world -> platform -> mount -> tool0 by Pinocchio's own placement of the frame
    expected = handles.platform_now() @ world.arm_mount @ model.placement(q, "tool0")
    np.testing.assert_allclose(in_world("tool0"), expected.matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(in_world("vehicle"), vehicle.matrix(), rtol=0, atol=0)
    np.testing.assert_allclose(in_world("valve"), world.obj.hinge_pose().matrix(), rtol=0, atol=0)


def test_the_planner_index_is_eq_8_at_the_shipped_joints_and_absent_where_not_finite(handles):
    # expected: hil.planning.manipulability.directional_index of the tcp Jacobian and rotation, and numpy's
    # SVD; at q = 0 the UR3 is stretched out with its wrist aligned (singular): an infinite velocity term
    model, weights = handles.model, handles.monitor.weights
    q = [0.3, -1.2, 1.4, -1.9, -1.5, 0.4]
    J = model.jacobian(np.array(q), "tcp")
    o = float(directional_index(J, model.placement(np.array(q), "tcp").rotation, weights))
    body = _planner_index(handles)(12.5, *q)
    assert body == {"o": o, "o_total": 12.5, "sigma_min": float(np.linalg.svd(J, compute_uv=False)[-1])}
    singular = [0.0] * 6
    assert not math.isfinite(handles.monitor.index(np.array(singular))[0])
    assert _planner_index(handles)(12.5, *singular) is None
