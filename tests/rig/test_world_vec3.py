"""rig.vec3 (the world's float arithmetic) against numpy and Pinocchio, and the world's float paths against
their Pose-based forms."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from hil.frames import Pose, rotation_vector
from rig import vec3
from rig.objects import GraspCoupling, Valve, ValveParams
from rig.world import FollowedPlatform

RNG = np.random.default_rng(7)


def _rotation(w: np.ndarray) -> np.ndarray:
    return pin.exp3(w)


def test_products_match_numpy() -> None:
    """mv, mtv, mm, mtm, mmt, cross, dot: the same products as numpy's @, .T and np.cross."""
    for _ in range(20):
        A, B = RNG.normal(size=(3, 3)), RNG.normal(size=(3, 3))
        a, b = RNG.normal(size=3), RNG.normal(size=3)
        At, Bt, at, bt = vec3.mat(A), vec3.mat(B), vec3.vec(a), vec3.vec(b)
        np.testing.assert_allclose(vec3.mv(At, at), A @ a, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(vec3.mtv(At, at), A.T @ a, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.reshape(vec3.mm(At, Bt), (3, 3)), A @ B, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.reshape(vec3.mtm(At, Bt), (3, 3)), A.T @ B, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.reshape(vec3.mmt(At, Bt), (3, 3)), A @ B.T, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(vec3.cross(at, bt), np.cross(a, b), rtol=1e-14, atol=1e-14)
        assert vec3.dot(at, bt) == pytest.approx(float(a @ b), rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, 2.0, np.pi - 1e-3, np.pi - 1e-8])
def test_exp3_matches_pinocchio_and_rotation_vector_inverts_it(angle: float) -> None:
    """exp3 equals Pinocchio's exp3 (Rodrigues and its series), and rotation_vector gives w back at every
    branch (the series, the generic formula, the symmetric-part axis beyond a quarter turn)."""
    axis = RNG.normal(size=3)
    w = angle * axis / np.linalg.norm(axis)
    R = np.reshape(vec3.exp3(vec3.vec(w)), (3, 3))
    np.testing.assert_allclose(R, pin.exp3(w), atol=1e-15)
    np.testing.assert_allclose(vec3.rotation_vector(vec3.mat(R)), w, atol=1e-12)


def test_pose_floats_and_pose_are_inverse_boundaries() -> None:
    """pose_floats gives the position and the row-major rotation (numpy's ravel order); pose rebuilds it."""
    P = Pose(RNG.normal(size=3), _rotation(RNG.normal(size=3)))
    p, R = vec3.pose_floats(P)
    assert p == tuple(P.position) and R == tuple(P.rotation[i, j] for i in range(3) for j in range(3))
    back = vec3.pose(p, R)
    np.testing.assert_array_equal(back.position, P.position)
    np.testing.assert_array_equal(back.rotation, P.rotation)


# every branch of vec3.rotation_vector: the series below 1e-4, the antisymmetric part up to a quarter turn,
# the symmetric part beyond it (by its largest diagonal element k = 0, 1, 2), down to 1e-12 of a half turn
ANGLES = [0.0, 1e-12, 1e-9, 5e-5, 1e-4, 2e-4, 0.3, 1.5, np.pi / 2 - 1e-9, np.pi / 2 + 1e-9, 2.5, 3.0]
ANGLES += [np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9, np.pi - 1e-12]
AXES = [np.array([1.0, 0.2, -0.3]), np.array([0.1, -1.0, 0.2]), np.array([-0.2, 0.3, 1.0])]


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_vector_equals_scipy_rotvec(angle: float) -> None:
    """rotation_vector against scipy's as_rotvec of the same matrix (an independent route: Shepperd's
    quaternion of the matrix, then 2 atan2(|v|, w)), to a few ulps of pi at every angle (an acos form
    is off by ~1e-14 at 3 rad and up to ~1e-4 within 1e-6 of a half turn). Axes dominated by x, y
    and z (each diagonal branch of the half turn) and random ones."""
    rng = np.random.default_rng(11)
    for axis in [*AXES, *(-a for a in AXES), *rng.normal(size=(20, 3))]:
        R = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
        expected = Rotation.from_matrix(R).as_rotvec()
        np.testing.assert_allclose(vec3.rotation_vector(vec3.mat(R)), expected, rtol=0, atol=4e-15)


@pytest.mark.parametrize("angle", [1e-9, 0.3, 1.5, 2.5])
def test_rotation_vector_inverts_exp3_and_equals_pinocchio_log3(angle: float) -> None:
    """rotation_vector(exp3(w)) = w, and equals pin.log3 where Pinocchio's acos form is accurate (up to
    2.5 rad: ~1e-15 there)."""
    for axis in AXES:
        w = angle * axis / np.linalg.norm(axis)
        R = vec3.exp3(vec3.vec(w))
        got = vec3.rotation_vector(R)
        np.testing.assert_allclose(got, w, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(got, pin.log3(np.reshape(R, (3, 3))), rtol=0, atol=2e-15)


def test_rotation_vector_at_an_exact_half_turn() -> None:
    """At a half turn the antisymmetric part is zero and the rotation vector is +-pi n: hand-made
    R = 2 n n^T - I about x and about (1, 1, 0) / sqrt 2; the result has length pi, lies along n, and
    Pinocchio's exp3 of it gives R back."""
    for n in (np.array([1.0, 0.0, 0.0]), np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)):
        R = 2.0 * np.outer(n, n) - np.eye(3)
        got = np.array(vec3.rotation_vector(vec3.mat(R)))
        assert np.linalg.norm(got) == pytest.approx(np.pi, rel=1e-15)
        np.testing.assert_allclose(np.abs(got @ n), np.pi, rtol=1e-15)
        np.testing.assert_allclose(pin.exp3(got), R, atol=1e-15)


def test_grasp_wrench_equals_the_law_written_out() -> None:
    """GraspCoupling.wrench (Poses; world_core.c's grasp_wrench, the law the world's sub-step runs) against
    the spring-damper law written out with numpy (f = k dp + d dv, tau = k_rot log(R_t R_a^T) + d_rot dw)."""
    rest = Pose(RNG.normal(size=3) * 0.01, _rotation(RNG.normal(size=3) * 0.1))
    g = GraspCoupling(rest=rest)
    tcp = Pose(RNG.normal(size=3), _rotation(RNG.normal(size=3)))
    grasp = Pose(RNG.normal(size=3), _rotation(RNG.normal(size=3)))
    tw, gw = RNG.normal(size=6), RNG.normal(size=6)
    got = g.wrench(tcp, tw, grasp, gw)
    a = grasp @ rest
    lever = a.position - grasp.position
    f = g.k_lin * (tcp.position - a.position) + g.d_lin * (tw[:3] - (gw[:3] + np.cross(gw[3:], lever)))
    tau = g.k_rot * rotation_vector(tcp.rotation @ a.rotation.T) + g.d_rot * (tw[3:] - gw[3:])
    np.testing.assert_allclose(got.on_tcp, -np.concatenate([f, tau]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.on_object, np.concatenate([f, tau + np.cross(lever, f)]), atol=1e-12)


def test_valve_grasp_frame_is_hinge_at_angle() -> None:
    """The valve's grasp frame from floats: the valve pose turned by the angle about z, out by the radius
    (the hand-written Rz(angle) and radius * [cos, sin, 0])."""
    pose = Pose(np.array([0.4, -0.1, 1.2]), _rotation(np.array([0.2, -0.4, 0.9])))
    valve = Valve(pose, ValveParams(grasp_radius=0.05), angle=0.7, rate=0.3)
    c, s = np.cos(0.7), np.sin(0.7)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    got = valve.grasp_pose()
    np.testing.assert_allclose(got.rotation, pose.rotation @ Rz, atol=1e-15)
    np.testing.assert_allclose(got.position, pose.apply(0.05 * np.array([c, s, 0.0])), atol=1e-15)
    axis = pose.rotation[:, 2]
    v = np.cross(0.3 * axis, got.position - pose.position)
    np.testing.assert_allclose(valve.grasp_twist(), np.concatenate([v, 0.3 * axis]), atol=1e-15)


def test_followed_platform_float_path_is_the_filter() -> None:
    """FollowedPlatform.sample (its float state) against the critically damped filter written with numpy
    and Pinocchio (a = wn^2 e - 2 wn v, semi-implicit Euler, R advanced with exp3), 50 steps of 1 ms."""
    start = Pose(np.array([0.0, 0.0, 1.196]))
    target = Pose(np.array([0.02, -0.01, 1.21]), _rotation(np.array([0.03, -0.02, 0.05])))
    platform = FollowedPlatform(start, bandwidth_hz=20.0)
    platform.sample(0.0)
    platform.set_target(target)
    wn = 2.0 * np.pi * 20.0
    p, R, v, w = start.position.copy(), start.rotation.copy(), np.zeros(3), np.zeros(3)
    for k in range(1, 51):
        got = platform.sample(k * 1e-3)
        a = wn * wn * (target.position - p) - 2.0 * wn * v
        alpha = wn * wn * pin.log3(target.rotation @ R.T) - 2.0 * wn * w
        v, w = v + 1e-3 * a, w + 1e-3 * alpha
        p, R = p + 1e-3 * v, pin.exp3(1e-3 * w) @ R
    np.testing.assert_allclose(got.pose.position, p, atol=1e-13)
    np.testing.assert_allclose(got.pose.rotation, R, atol=1e-13)
    np.testing.assert_allclose(got.twist, np.concatenate([v, w]), atol=1e-10)
    np.testing.assert_allclose(got.acceleration, np.concatenate([a, alpha]), atol=1e-8)
    assert platform.target is not None and np.allclose(platform.target.position, target.position)
