"""ArmModel (Pinocchio on ur3.urdf) against independent computations: the DH kinematics of rig.arm.dh, the
published UR3 numbers (Universal Robots' DH and dynamics parameters), finite differences and Newton-Euler
balances done by hand here."""

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from hil.frames import Pose
from rig.arm.dh import dh_forward, dh_forward_all
from rig.arm.model import DEFAULT_TOOL, URDF_PATH, ArmModel, ToolSpec

# UR3 (CB3): Universal Robots' published DH/dynamics parameters and technical specifications
MASSES = [2.0, 3.42, 1.26, 0.8, 0.8, 0.35]
COMS = [[0, -0.02, 0], [0.13, 0, 0.1157], [0.05, 0, 0.0238], [0, 0, 0.01], [0, 0, 0.01], [0, 0, -0.02]]
Q_LIMIT = np.deg2rad([360, 360, 180, 360, 360, 360])
QD_LIMIT = np.deg2rad([180, 180, 180, 360, 360, 360])
TAU_LIMIT = [56, 56, 28, 12, 12, 12]
G = 9.81

rng = np.random.default_rng(42)
Q_RANDOM = rng.uniform(-np.pi, np.pi, size=(20, 6))


@pytest.fixture(scope="module")
def arm():
    return ArmModel.ur3()


@pytest.fixture(scope="module")
def bare():
    return ArmModel.ur3(tool=None)


def point_masses(q, tool=DEFAULT_TOOL):
    """(mass, com in arm_base) of every link and of the tool, from the DH frames and UR's published data."""
    frames = dh_forward_all(q)
    out = [
        (m, frames[i, :3, :3] @ np.array(c) + frames[i, :3, 3])
        for i, (m, c) in enumerate(zip(MASSES, COMS, strict=True))
    ]
    if tool is not None:
        out.append((tool.mass, frames[5, :3, :3] @ tool.com + frames[5, :3, 3]))
    return out


def potential_energy(q, g_vec, tool=DEFAULT_TOOL):
    return -sum(m * g_vec @ c for m, c in point_masses(q, tool))


def test_tool0_matches_dh_forward_kinematics(bare, arm):
    for q in Q_RANDOM:
        T = dh_forward(q)
        for model in (bare, arm):
            pose = model.placement(q, "tool0")
            assert np.linalg.norm(pose.position - T[:3, 3]) < 1e-6
            np.testing.assert_allclose(pose.rotation, T[:3, :3], atol=1e-9)


def test_tool_frames_compose_with_tool0(arm, bare):
    q = Q_RANDOM[3]
    tool0 = arm.placement(q, "tool0")
    for frame, offset in (("tcp", DEFAULT_TOOL.tcp), ("ft_sensor", DEFAULT_TOOL.ft_sensor)):
        expected = tool0 @ offset
        got = arm.placement(q, frame)
        np.testing.assert_allclose(got.position, expected.position, atol=1e-12)
        np.testing.assert_allclose(got.rotation, expected.rotation, atol=1e-12)
    # without a tool the tcp is the flange
    np.testing.assert_allclose(bare.placement(q, "tcp").position, tool0.position, atol=1e-12)


def test_urdf_limits_and_inertials_equal_facts():
    # Parsed from the XML directly, not through Pinocchio.
    root = ET.parse(URDF_PATH).getroot()
    revolute = [j for j in root.findall("joint") if j.get("type") == "revolute"]
    assert len(revolute) == 6
    for i, joint in enumerate(revolute):
        limit = joint.find("limit")
        assert float(limit.get("upper")) == pytest.approx(Q_LIMIT[i], abs=1e-12)
        assert float(limit.get("lower")) == pytest.approx(-Q_LIMIT[i], abs=1e-12)
        assert float(limit.get("velocity")) == pytest.approx(QD_LIMIT[i], abs=1e-12)
        assert float(limit.get("effort")) == TAU_LIMIT[i]
    links = {link.get("name"): link for link in root.findall("link")}
    for i in range(6):
        inertial = links[f"dh_link_{i + 1}"].find("inertial")
        assert float(inertial.find("mass").get("value")) == MASSES[i]
        xyz = [float(v) for v in inertial.find("origin").get("xyz").split()]
        np.testing.assert_allclose(xyz, COMS[i], atol=0)
        # inertia: positive and satisfying the triangle inequality of a rigid body
        attrs = inertial.find("inertia").attrib
        principal = sorted(float(attrs[k]) for k in ("ixx", "iyy", "izz"))
        assert principal[0] > 0 and principal[0] + principal[1] >= principal[2]


def test_model_limits_equal_facts(arm):
    np.testing.assert_allclose(arm.q_max, Q_LIMIT)
    np.testing.assert_allclose(arm.q_min, -Q_LIMIT)
    np.testing.assert_allclose(arm.qd_max, QD_LIMIT)
    np.testing.assert_allclose(arm.tau_max, TAU_LIMIT)
    assert arm.total_mass == pytest.approx(sum(MASSES) + DEFAULT_TOOL.mass)


def test_jacobian_matches_finite_difference_of_dh(arm, bare):
    # Columns of J (arm_base axes at the frame origin) = d/dq_i of the DH position; angular part from
    # the rotation increment log(R(q + h e_i) R(q)^T) / h.
    h = 1e-6
    for model, offset in ((bare, np.zeros(3)), (arm, DEFAULT_TOOL.tcp.position)):
        q = Q_RANDOM[5]
        T0 = dh_forward(q)
        J = model.jacobian(q, "tcp")
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            T1 = dh_forward(q + dq)
            dp = (T1[:3, :3] @ offset + T1[:3, 3] - T0[:3, :3] @ offset - T0[:3, 3]) / h
            dw = Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec() / h
            np.testing.assert_allclose(J[:3, i], dp, atol=1e-5)
            np.testing.assert_allclose(J[3:, i], dw, atol=1e-5)


def test_local_jacobian_is_rotated_base_jacobian(arm):
    q = Q_RANDOM[7]
    R = arm.placement(q, "tcp").rotation
    J_base = arm.jacobian(q, "tcp")
    J_local = arm.jacobian(q, "tcp", reference="frame")
    np.testing.assert_allclose(J_local[:3], R.T @ J_base[:3], atol=1e-12)
    np.testing.assert_allclose(J_local[3:], R.T @ J_base[3:], atol=1e-12)


def test_mass_matrix_symmetric_positive_definite(arm):
    for q in Q_RANDOM[:10]:
        M = arm.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0


def test_mass_matrix_equals_rnea_columns(arm):
    # M e_i = rnea(q, 0, e_i) - g(q), column by column (crba vs rnea: two different Pinocchio algorithms).
    q = Q_RANDOM[2]
    M = arm.mass_matrix(q)
    g = arm.gravity(q)
    for i in range(6):
        np.testing.assert_allclose(M[:, i], arm.rnea(q, np.zeros(6), np.eye(6)[i]) - g, atol=1e-10)


def test_rnea_aba_consistency_with_tcp_wrench(arm):
    w = np.array([3.0, -2.0, 5.0, 0.4, -0.3, 0.2])
    for q in Q_RANDOM[:5]:
        qd = rng.uniform(-1, 1, 6)
        qdd = rng.uniform(-2, 2, 6)
        for wrench in (None, w):
            tau = arm.rnea(q, qd, qdd, wrench)
            np.testing.assert_allclose(arm.aba(q, qd, tau, wrench), qdd, atol=1e-8)


def test_tcp_wrench_enters_as_jacobian_transpose(arm):
    # Principle of virtual work: a wrench w applied by the environment at the tcp costs tau = -J^T w.
    q = Q_RANDOM[9]
    w = np.array([1.0, 2.0, -3.0, 0.1, 0.5, -0.2])
    tau = arm.rnea(q, np.zeros(6), np.zeros(6), w)
    np.testing.assert_allclose(tau, arm.gravity(q) - arm.jacobian(q, "tcp").T @ w, atol=1e-10)


def test_gravity_is_gradient_of_potential_energy(arm):
    # V(q) = -sum m_i g . c_i(q) from the DH frames and UR's published masses/coms; g(q) = dV/dq by central
    # differences. Also for a tilted gravity vector (set_gravity).
    h = 1e-6
    for g_vec in (np.array([0.0, 0.0, -G]), np.array([2.0, -1.0, -9.5])):
        model = ArmModel.ur3()
        model.set_gravity(g_vec)
        for q in Q_RANDOM[:5]:
            grad = np.array(
                [
                    (potential_energy(q + h * e, g_vec) - potential_energy(q - h * e, g_vec)) / (2 * h)
                    for e in np.eye(6)
                ]
            )
            np.testing.assert_allclose(model.gravity(q), grad, atol=1e-6)


def test_set_gravity_again_replaces_the_previous_vector():
    # set_gravity writes the model's gravity in place: a second call must leave exactly what one call on a
    # fresh model leaves (the same torques to the bit, no angular part)
    g1, g2 = np.array([2.0, -1.0, -9.5]), np.array([-0.3, 0.7, -9.7])
    moved, fresh = ArmModel.ur3(), ArmModel.ur3()
    moved.set_gravity(g1)
    moved.set_gravity(g2)
    fresh.set_gravity(g2)
    for q in Q_RANDOM[:3]:
        np.testing.assert_array_equal(moved.gravity(q), fresh.gravity(q))
    np.testing.assert_array_equal(moved.pin_model.gravity.linear, g2)
    np.testing.assert_array_equal(moved.pin_model.gravity.angular, np.zeros(3))


def test_static_base_wrench_is_weight_and_its_moment_plus_tcp_wrench(arm):
    w = np.array([4.0, -3.0, 10.0, 0.5, 0.2, -0.7])
    g_vec = np.array([0.0, 0.0, -G])
    for q in Q_RANDOM[:5]:
        masses = point_masses(q)
        weight = sum(m for m, _ in masses) * g_vec
        moment = sum(np.cross(c, m * g_vec) for m, c in masses)
        p_tcp = dh_forward(q)[:3, :3] @ DEFAULT_TOOL.tcp.position + dh_forward(q)[:3, 3]
        f_b = arm.base_wrench(q, np.zeros(6), np.zeros(6))
        np.testing.assert_allclose(f_b, np.concatenate([weight, moment]), atol=1e-9)
        f_b = arm.base_wrench(q, np.zeros(6), np.zeros(6), w)
        expected = np.concatenate([weight + w[:3], moment + np.cross(p_tcp, w[:3]) + w[3:]])
        np.testing.assert_allclose(f_b, expected, atol=1e-9)


def test_base_wrench_follows_each_call_to_the_bit():
    # base_wrench reads joint 1's placement and force through references into the model's data, taken once:
    # after calls at other states it must give exactly what a fresh model gives (the same RNEA, the same
    # floats), and each result must be its own array (not a view the next call overwrites)
    w = np.array([4.0, -3.0, 10.0, 0.5, 0.2, -0.7])
    used = ArmModel.ur3()
    first = used.base_wrench(Q_RANDOM[0], np.zeros(6), np.zeros(6), w)
    kept = first.copy()
    for q in Q_RANDOM[1:4]:
        qd, qdd = 0.3 * q, -0.2 * q
        fresh = ArmModel.ur3()
        np.testing.assert_array_equal(used.base_wrench(q, qd, qdd, w), fresh.base_wrench(q, qd, qdd, w))
        np.testing.assert_array_equal(used.base_wrench(q, qd, qdd), fresh.base_wrench(q, qd, qdd))
    np.testing.assert_array_equal(first, kept)


def test_rnea_with_a_tcp_wrench_equals_pinocchio_with_the_wrench_built_anew():
    # the model moves the tcp wrench into the last joint's frame with a scratch SE3 and Force written in
    # place; the expected torques come from Pinocchio directly on its own data, with the SE3(R^T, p_jt) and
    # the Force constructed for each call (the construction the model's doc describes): the same bits
    model = ArmModel.ur3()
    pm = model.pin_model
    data = pm.createData()
    j = pm.frames[pm.getFrameId("tool0")].parentJoint
    p_jt = (
        pm.frames[pm.getFrameId("tool0")].placement * pin.SE3(np.eye(3), DEFAULT_TOOL.tcp.position)
    ).translation
    for k, q in enumerate(Q_RANDOM[:4]):
        w = np.array([4.0, -3.0, 10.0, 0.5, 0.2, -0.7]) * (k + 1)
        qd, qdd = 0.3 * q, -0.2 * q
        pin.forwardKinematics(pm, data, q)
        fext = pin.StdVec_Force()
        for _ in range(pm.njoints):
            fext.append(pin.Force.Zero())
        fext[j] = pin.SE3(data.oMi[j].rotation.T, p_jt).act(pin.Force(w))
        expected = pin.rnea(pm, data, q, qd, qdd, fext).copy()
        np.testing.assert_array_equal(model.rnea(q, qd, qdd, w), expected)


def test_moving_base_force_is_weight_minus_momentum_rate(arm):
    # Newton for the whole arm: base force on the arm = m a_c - m g, so f_b = m g - m a_c. a_c from a
    # second finite difference of the DH centre of mass along q(t) = q0 + qd t + qdd t^2 / 2.
    q0, qd, qdd = Q_RANDOM[11], rng.uniform(-1, 1, 6), rng.uniform(-2, 2, 6)
    h = 1e-4

    def com(t):
        q = q0 + qd * t + 0.5 * qdd * t * t
        masses = point_masses(q)
        return sum(m * c for m, c in masses) / sum(m for m, _ in masses)

    a_c = (com(h) - 2 * com(0.0) + com(-h)) / h**2
    m = arm.total_mass
    f_b = arm.base_wrench(q0, qd, qdd)
    np.testing.assert_allclose(f_b[:3], m * np.array([0, 0, -G]) - m * a_c, atol=1e-4)


def urdf_link_inertias():
    """Rotational inertia about the com, in the DH link axes, of each link, parsed from the URDF."""
    root = ET.parse(URDF_PATH).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    out = []
    for i in range(6):
        a = links[f"dh_link_{i + 1}"].find("inertial/inertia").attrib
        v = {k: float(a[k]) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        out.append(
            np.array(
                [
                    [v["ixx"], v["ixy"], v["ixz"]],
                    [v["ixy"], v["iyy"], v["iyz"]],
                    [v["ixz"], v["iyz"], v["izz"]],
                ]
            )
        )
    return out


def test_moving_base_moment_is_gravity_moment_minus_angular_momentum_rate(arm):
    # Euler for the whole arm about the (inertial) base origin O: the base's moment on the arm is
    # dL_O/dt - sum c_i x m_i g, so the arm's moment on the base is sum c_i x m_i g - dL_O/dt, with
    # L_O = sum m_i c_i x cdot_i + R_i I_i R_i^T w_i from the DH frames, UR's published masses, the URDF's
    # inertias and the tool; velocities and dL/dt by central differences along q(t) = q0 + qd t + qdd t^2/2.
    q0, qd, qdd = Q_RANDOM[12], rng.uniform(-1, 1, 6), rng.uniform(-2, 2, 6)
    inertias = urdf_link_inertias() + [DEFAULT_TOOL.inertia]
    g_vec = np.array([0.0, 0.0, -G])

    def bodies(t):
        q = q0 + qd * t + 0.5 * qdd * t * t
        frames = dh_forward_all(q)
        R = [frames[i, :3, :3] for i in range(6)] + [frames[5, :3, :3]]
        return [(m, c, Ri) for (m, c), Ri in zip(point_masses(q), R, strict=True)]

    def angular_momentum(t, h=1e-5):
        before, now, after = bodies(t - h), bodies(t), bodies(t + h)
        L = np.zeros(3)
        for (m, c0, R0), (_, c, R), (_, c1, R1), inertia in zip(before, now, after, inertias, strict=True):
            w = Rotation.from_matrix(R1 @ R0.T).as_rotvec() / (2 * h)
            L += m * np.cross(c, (c1 - c0) / (2 * h)) + R @ inertia @ R.T @ w
        return L

    h = 1e-3
    L_rate = (angular_momentum(h) - angular_momentum(-h)) / (2 * h)
    gravity_moment = sum(np.cross(c, m * g_vec) for m, c, _ in bodies(0.0))
    f_b = arm.base_wrench(q0, qd, qdd)
    np.testing.assert_allclose(f_b[3:], gravity_moment - L_rate, atol=1e-4)


def test_sigma_min(arm):
    q = Q_RANDOM[0]
    assert arm.sigma_min(q) == pytest.approx(np.linalg.svd(arm.jacobian(q))[1].min(), rel=1e-12)
    # Wrist singularity: q5 = 0 aligns the axes of joints 4 and 6 -> rank loss.
    q_wrist = np.array([0.3, -1.2, 1.4, -0.5, 0.0, 0.7])
    assert arm.sigma_min(q_wrist) < 1e-9
    # Elbow singularity: q3 = 0 stretches the arm.
    q_elbow = np.array([0.3, -1.2, 0.0, -0.5, 1.0, 0.7])
    assert arm.sigma_min(q_elbow) < 1e-9
    assert arm.sigma_min(np.array([0.3, -1.2, 1.4, -0.5, 1.0, 0.7])) > 0.01


def test_bad_inputs_raise_naming_the_parameter(arm):
    with pytest.raises(ValueError, match="q"):
        arm.placement(np.zeros(5))
    with pytest.raises(ValueError, match="frame"):
        arm.placement(np.zeros(6), "elbow")
    with pytest.raises(ValueError, match="wrench_tcp"):
        arm.rnea(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(3))
    with pytest.raises(ValueError, match="g_base"):
        arm.set_gravity(np.array([0.0, np.nan, -9.81]))
    with pytest.raises(ValueError, match="g_base"):  # +inf and -inf together: their sum is NaN, still refused
        arm.set_gravity(np.array([np.inf, -np.inf, -9.81]))
    with pytest.raises(ValueError, match="g_base"):
        arm.set_gravity(np.array([0.0, 0.0, np.inf]))
    with pytest.raises(ValueError, match="mass"):
        ToolSpec(mass=-1.0, com=np.zeros(3))
    with pytest.raises(ValueError, match="com"):
        ToolSpec(mass=1.0, com=np.zeros(2))
    with pytest.raises(ValueError, match="tcp"):
        ToolSpec(mass=1.0, com=np.zeros(3), tcp=Pose(np.array([0.0, 0.0, np.inf])))
