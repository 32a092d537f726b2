"""Paper eq. (14): the arm's base wrench mapped into the vehicle frame."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from vehicle_models.coupling import wrench_transform


def test_hand_computed_case():
    # arm_base 1 m above the vehicle origin, turned 90 deg about z; the arm pushes along its base x with 1 N
    mount = Pose(np.array([0.0, 0.0, 1.0]), Rotation.from_euler("z", 90, degrees=True).as_matrix())
    tau_d = wrench_transform(mount) @ np.array([1.0, 0, 0, 0, 0, 0])
    # force along vehicle y; moment r x f = (0, 0, 1) x (0, 1, 0) = (-1, 0, 0)
    assert tau_d == pytest.approx([0, 1, 0, -1, 0, 0], abs=1e-15)


def test_power_is_the_same_in_both_frames():
    """Duality check (independent of eq. (14)'s form): for any vehicle twist xi_v, the arm_base moves with
    xi_b = [R^T (v + w x r); R^T w] and f_b . xi_b must equal tau_d . xi_v."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        R = Rotation.random(random_state=rng).as_matrix()
        r = rng.normal(size=3)
        f_b, v, w = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
        xi_b = np.concatenate((R.T @ (v + np.cross(w, r)), R.T @ w))
        tau_d = wrench_transform(Pose(r, R)) @ f_b
        assert f_b @ xi_b == pytest.approx(tau_d @ np.concatenate((v, w)), rel=1e-12)


def test_a_non_finite_mount_is_rejected():
    with pytest.raises(ValueError, match="p_ab"):
        wrench_transform(Pose(np.array([0.0, np.inf, 0.0])))
