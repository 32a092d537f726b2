"""Paper eq. (7)-(9): manipulability, directional index, trajectory cost (hil.planning.manipulability)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.planning.ik import geometric_jacobian
from hil.planning.manipulability import (
    DirectionalWeights,
    directional_index,
    index_total,
    manipulability,
    trajectory_cost,
)
from rig.arm.model import DEFAULT_TOOL, ArmModel

J_DIAG = np.diag([0.2, 0.3, 0.4, 1.0, 2.0, 3.0])
# Contact frame rotated +90 deg about base y: contact x = -base z, contact y = base y, contact z = base x.
R_Y90 = Rotation.from_euler("y", 90, degrees=True).as_matrix()


def test_directional_index_hand_computation():
    """Diagonal J, contact z = base x: hand computation.

    In contact axes the diagonal of J J^T is (j3^2, j2^2, j1^2 | j6^2, j5^2, j4^2)
    for (x, y, z | roll, pitch, yaw).
    Force axes z, roll, pitch: j1^2 + j6^2 + j5^2 = 0.04 + 9 + 4 = 13.04.
    Velocity axes x, y, yaw: 1/j3^2 + 1/j2^2 + 1/j4^2 = 6.25 + 11.111... + 1 = 18.3611...
    o = 2 * 13.04 + 0.5 * 18.3611 = 35.26056 (f_w = 2, v_w = 0.5).
    """
    weights = DirectionalWeights(f_w=2.0, v_w=0.5)
    o = directional_index(J_DIAG, R_Y90, weights)
    assert o == pytest.approx(2.0 * 13.04 + 0.5 * (6.25 + 1.0 / 0.09 + 1.0), rel=1e-12)


def test_length_scale_divides_the_linear_rows():
    """L = 0.5 m doubles the linear entries: force 0.16 + 9 + 4, velocity 1/0.64 + 1/0.36 + 1 (by hand)."""
    weights = DirectionalWeights(f_w=2.0, v_w=0.5, length_scale=0.5)
    o = directional_index(J_DIAG, R_Y90, weights)
    assert o == pytest.approx(2.0 * 13.16 + 0.5 * (1 / 0.64 + 1 / 0.36 + 1.0), rel=1e-12)


def test_directional_index_matches_chiu_ratios_on_the_ur3():
    """At UR3 configurations: o = sum_F beta_k^-2 + sum_V alpha_k^-2 with Chiu's transmission ratios along
    u_k = blockdiag(R, R) e_k, computed one direction at a time with an explicit matrix inverse."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (4, 6))
    R = Rotation.random(4, random_state=1).as_matrix()
    J = geometric_jacobian(q, DEFAULT_TOOL.tcp)
    o = directional_index(J, R)
    for k in range(4):
        A = J[k] @ J[k].T
        A_inv = np.linalg.inv(A)
        block = np.zeros((6, 6))
        block[:3, :3] = block[3:, 3:] = R[k]
        expected = 0.0
        for axis in range(6):
            u = block @ np.eye(6)[axis]
            if axis in (2, 3, 4):  # force: z, roll, pitch
                beta = (u @ A @ u) ** -0.5
                expected += beta**-2
            else:  # velocity: x, y, yaw
                alpha = (u @ A_inv @ u) ** -0.5
                expected += alpha**-2
        assert o[k] == pytest.approx(expected, rel=1e-9)


def test_index_is_invariant_to_a_turn_about_the_contact_z_axis():
    """x, y are velocity axes, roll, pitch force axes: turning the contact about z changes nothing."""
    q = np.array([0.3, -1.2, 1.4, -0.9, 0.8, 0.4])
    J = geometric_jacobian(q, DEFAULT_TOOL.tcp)
    R = Rotation.from_euler("xyz", [0.3, -0.4, 0.2]).as_matrix()
    turned = R @ Rotation.from_euler("z", 1.1).as_matrix()
    assert directional_index(J, turned) == pytest.approx(directional_index(J, R), rel=1e-10)


def test_singular_jacobian_gives_inf_not_an_error():
    J = J_DIAG.copy()
    J[2, 2] = 0.0  # linear z row lost; contact x = -base z is a velocity axis
    assert np.isinf(directional_index(J, R_Y90))


def test_manipulability_is_the_product_of_singular_values():
    """mu = |det J| for square J (diag: 0.2*0.3*0.4*1*2*3 = 0.144), and prod(svd) at UR3 configurations."""
    assert manipulability(J_DIAG) == pytest.approx(0.144, rel=1e-12)
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, (5, 6))
    J = geometric_jacobian(q, DEFAULT_TOOL.tcp)
    assert np.allclose(manipulability(J), np.prod(np.linalg.svd(J, compute_uv=False), axis=-1), rtol=1e-9)


def test_index_total_sums_the_last_axis():
    # Sums by hand (the values are exact in binary): 1 + 2 + 3 = 6, 0.5 + 0.25 + 0.125 = 0.875; no points: 0.
    np.testing.assert_array_equal(index_total([[1.0, 2.0, 3.0], [0.5, 0.25, 0.125]]), [6.0, 0.875])
    assert index_total([1.0, 2.0, 3.0]) == 6.0
    assert index_total(np.zeros((2, 0))).tolist() == [0.0, 0.0]


def test_trajectory_cost_is_the_inverse_sum():
    assert trajectory_cost(np.array([1.0, 2.0, 3.0])) == pytest.approx(1 / 6)
    assert np.allclose(trajectory_cost(np.array([[1.0, 1.0], [2.0, 2.0]])), [0.5, 0.25])
    assert np.isinf(trajectory_cost(np.zeros(3)))


def test_bad_weights_raise():
    with pytest.raises(ValueError, match="f_w"):
        DirectionalWeights(f_w=0.0)
    with pytest.raises(ValueError, match="force_axes"):
        DirectionalWeights(force_axes=(0, 0, 2, 1, 1, 0))
    with pytest.raises(ValueError, match="length_scale"):
        DirectionalWeights(length_scale=-1.0)


def test_one_configuration_equals_the_batched_path():
    """The single-configuration path (LAPACK) and the batched one (our Cholesky) are two ways to the same
    eq. (8): equal to rounding on random UR3 postures, and a singular posture is as huge (or inf) in both, the
    docstring's contract (rounding decides whether the last pivot of a singular J J^T is 0 or ~1e-17)."""
    model = ArmModel.ur3()
    rng = np.random.default_rng(11)
    qs = rng.uniform(-np.pi, np.pi, (40, 6))
    J = np.stack([model.jacobian(q, "tcp") for q in qs])
    R = np.stack([model.placement(q, "tcp").rotation for q in qs])
    batched = directional_index(J, R)  # (40,): the batched path
    one_by_one = np.array([directional_index(J[i], R[i]) for i in range(len(qs))])
    # random postures include ill-conditioned ones (cond(J J^T) ~1e5), where rounding differs by ~1e-10
    np.testing.assert_allclose(one_by_one, batched, rtol=1e-9)
    singular = J[0].copy()
    singular[:, 5] = 0.0  # a joint that moves nothing: J J^T is singular
    assert directional_index(singular, R[0]) > 1e12
    assert directional_index(singular[None], R[0][None])[0] > 1e12
