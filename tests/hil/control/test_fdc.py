"""ForwardDynamicsController (paper eq. (5)-(6)): convergence, singularities vs the pseudo-inverse IK of
eq. (1), eq. (6) values, the frozen-coefficient integration vs step-by-step integration, limits, bad input."""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation, Slerp

from hil.control.fdc import FdcParams, ForwardDynamicsController, pose_error, singularity_damping
from hil.frames import Pose
from rig.arm.model import ArmModel

DT = 0.008  # 125 Hz
Q0 = np.array([0.3, -1.2, 1.4, -0.5, 1.0, 0.7])


@pytest.fixture(scope="module")
def arm():
    return ArmModel.ur3()


def tcp_error(arm, q, target):
    """Position and rotation error, computed with scipy (independent of the controller's log map)."""
    P = arm.placement(q)
    angle = Rotation.from_matrix(target.rotation @ P.rotation.T).magnitude()
    return np.linalg.norm(target.position - P.position), angle


def run_fdc(arm, q0, targets, params=None):
    """Closed loop with an ideal servo (the arm reaches each q_cmd): returns q and qd_cmd per step."""
    fdc = ForwardDynamicsController(arm, params)
    fdc.reset(q0)
    q, qs, qds, saturated = q0.copy(), [], [], []
    for target in targets:
        q, qd = fdc.step(q, target, DT)
        qs.append(q)
        qds.append(qd)
        saturated.append(fdc.saturated)
    return np.array(qs), np.array(qds), np.array(saturated)


def run_pinv_ik(arm, q0, targets):
    """Paper eq. (1), qd = J^+ xdot, with xdot the twist to the next target over one cycle (closed loop)."""
    q, qds = q0.copy(), []
    for target in targets:
        P = arm.placement(q)
        twist = np.concatenate(
            [target.position - P.position, Rotation.from_matrix(target.rotation @ P.rotation.T).as_rotvec()]
        )
        qd = np.linalg.pinv(arm.jacobian(q)) @ (twist / DT)
        q = q + qd * DT
        qds.append(qd)
    return np.array(qds)


def test_reaches_reachable_target(arm):
    q1 = Q0 + np.array([0.2, -0.2, 0.2, 0.3, 0.3, -0.3])  # tcp 0.10 m and 0.31 rad away
    target = arm.placement(q1)
    qs, qds, _ = run_fdc(arm, Q0, [target] * 250)  # 2 s
    dp, angle = tcp_error(arm, qs[-1], target)
    assert dp < 1e-3 and angle < 0.01
    assert np.all(np.abs(qds) <= arm.qd_max * (1 + 1e-12))
    assert np.all(qs >= arm.q_min) and np.all(qs <= arm.q_max)


def straight_line(arm, qa, qb, duration):
    """Cartesian straight line (position lerp, orientation slerp) from FK(qa) to FK(qb) at 125 Hz."""
    Pa, Pb = arm.placement(qa), arm.placement(qb)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([Pa.rotation, Pb.rotation]))
    s = np.arange(1, round(duration / DT) + 1) / round(duration / DT)
    return [Pose(Pa.position + (Pb.position - Pa.position) * si, slerp(si).as_matrix()) for si in s]


def test_wrist_singularity_fdc_within_limits_where_pinv_exceeds(arm):
    # Straight line from q5 = +0.15 to q5 = -0.15 (other joints equal) in 2 s: the IK solution along it
    # crosses q5 = 0, where joints 4 and 6 align (wrist singularity).
    qa = np.array([0.3, -1.2, 1.4, -0.5, 0.15, 0.7])
    qb = np.array([0.3, -1.2, 1.4, -0.5, -0.15, 0.7])
    targets = straight_line(arm, qa, qb, 2.0)
    pinv_ratio = np.max(np.abs(run_pinv_ik(arm, qa, targets)) / arm.qd_max)
    qs, qds, saturated = run_fdc(arm, qa, targets)
    fdc_ratio = np.max(np.abs(qds) / arm.qd_max)
    assert pinv_ratio > 2.0  # the pseudo-inverse asks for several times the UR3 speed limit
    assert fdc_ratio < 0.5  # the FDC stays well inside it ...
    assert not saturated.any()  # ... by itself: its speed bound never had to act
    assert min(arm.sigma_min(q) for q in qs) < 0.02  # and it really passed by the singularity
    assert max(tcp_error(arm, q, target)[0] for q, target in zip(qs, targets, strict=True)) < 2e-3  # 0.83 mm
    assert tcp_error(arm, qs[-1], targets[-1])[0] < 1e-3  # and ends on the path


def test_elbow_singularity_fdc_within_limits_where_pinv_exceeds(arm):
    # From the stretched arm (q3 = 0) the target goes along the direction the arm cannot move in (the left
    # singular vector of sigma_min): inwards 0.03 m, out to the singular pose at t = 1 s, and back in.
    q_s = np.array([0.3, -1.2, 0.0, -0.5, 1.0, 0.7])
    P_s = arm.placement(q_s)
    u = np.linalg.svd(arm.jacobian(q_s))[0][:, -1]
    if u[:3] @ P_s.position > 0:  # orient u inwards (towards the base)
        u = -u
    t = np.arange(0.0, 2.0 + 1e-9, DT)
    s = 0.03 * (1.0 - np.abs(t - 1.0))
    targets = [
        Pose(P_s.position + si * u[:3], Rotation.from_rotvec(si * u[3:]).as_matrix() @ P_s.rotation)
        for si in s
    ]
    # The start configuration: the elbow-up solution of the first pose, by damped least squares.
    q0 = q_s + np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    for _ in range(200):
        P = arm.placement(q0)
        e = np.concatenate(
            [
                targets[0].position - P.position,
                Rotation.from_matrix(targets[0].rotation @ P.rotation.T).as_rotvec(),
            ]
        )
        J = arm.jacobian(q0)
        q0 = q0 + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
    assert tcp_error(arm, q0, targets[0])[0] < 1e-6
    pinv_ratio = np.max(np.abs(run_pinv_ik(arm, q0, targets[1:])) / arm.qd_max)
    qs, qds, saturated = run_fdc(arm, q0, targets[1:])
    fdc_ratio = np.max(np.abs(qds) / arm.qd_max)
    assert pinv_ratio > 1.5
    assert fdc_ratio < 0.8
    assert not saturated.any()
    assert min(arm.sigma_min(q) for q in qs) < 0.03
    # At the stretched pose J^T has no component along the lost direction: the FDC stalls there while the
    # target comes back (27 mm lag measured), but neither runs away nor stays: it ends on the path.
    assert max(tcp_error(arm, q, target)[0] for q, target in zip(qs, targets[1:], strict=True)) < 0.05
    assert tcp_error(arm, qs[-1], targets[-1])[0] < 1e-3


def test_singularity_damping_formula():
    # b = b_max exp(-sigma^2 / a^2): b_max at 0, b_max / e at sigma = a, b_max e^-4 at 2a (by hand).
    assert singularity_damping(0.0, 1.25, 0.02) == 1.25
    assert singularity_damping(0.02, 1.25, 0.02) == pytest.approx(1.25 / math.e, rel=1e-14)
    assert singularity_damping(-0.04, 1.25, 0.02) == pytest.approx(1.25 * math.exp(-4.0), rel=1e-14)
    assert singularity_damping(0.01, 1.25, 0.03) == pytest.approx(1.25 * math.exp(-1.0 / 9.0), rel=1e-14)


def test_controller_applies_eq6_with_sigma_min_of_the_tcp_jacobian(arm):
    for q in (Q0, np.array([0.3, -1.2, 1.4, -0.5, 0.01, 0.7])):
        fdc = ForwardDynamicsController(arm, FdcParams(a=0.03))
        fdc.step(q, arm.placement(q), DT)
        sigma = np.linalg.svd(arm.jacobian(q, "tcp"), compute_uv=False).min()
        assert fdc.damping == pytest.approx(1.25 * math.exp(-(sigma**2) / 0.03**2), rel=1e-9)


def test_negligible_damping_is_zero_exactly_outside_its_sigma_radius(arm):
    # b of eq. (6) is applied as 0 where it is below 1e-12, i.e. where sigma_min > a sqrt(ln(b_max / 1e-12))
    # (0.1056 for a = 0.02): compare with the SVD's sigma_min (numpy) at random configurations and along a
    # wrist sweep through the singularity q5 = 0, both sides of that radius.
    rng = np.random.default_rng(3)
    radius = 0.02 * math.sqrt(math.log(1.25 / 1e-12))
    sweep = [np.array([0.3, -1.2, 1.4, -0.5, q5, 0.7]) for q5 in np.linspace(-1.2, 1.2, 41)]
    qs = sweep + [rng.uniform(-np.pi, np.pi, 6) for _ in range(60)]
    inside = 0
    for q in qs:
        fdc = ForwardDynamicsController(arm, FdcParams())
        fdc.step(q, arm.placement(q), DT)
        sigma = np.linalg.svd(arm.jacobian(q, "tcp"), compute_uv=False).min()
        if abs(sigma - radius) < 1e-9:
            continue  # rounding decides there
        exact = 1.25 * math.exp(-(sigma**2) / 0.02**2)
        if sigma > radius:
            assert exact < 1e-12 and fdc.damping == 0.0
        else:
            inside += 1
            assert exact >= 1e-12 and fdc.damping == pytest.approx(exact, rel=1e-9)
    assert 5 < inside < len(qs) - 5  # both branches were exercised


def test_pose_error_log_map_and_clamp():
    R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    e = pose_error(np.zeros(3), np.eye(3), np.array([0.1, 0.0, 0.0]), R, 1.0, 1.0)
    np.testing.assert_allclose(e, [0.1, 0, 0, 0.1, -0.2, 0.3], atol=1e-12)
    e = pose_error(
        np.zeros(3),
        np.eye(3),
        np.array([3.0, 4.0, 0.0]),
        Rotation.from_rotvec([0, 0, 2.0]).as_matrix(),
        1.0,
        1.0,
    )
    np.testing.assert_allclose(e, [0.6, 0.8, 0, 0, 0, 1.0], atol=1e-12)


def test_one_cycle_matches_step_by_step_nonlinear_integration(arm):
    # Reference: FZI's loop written out, re-evaluating J, H, c and the exact pose error at every internal
    # step (implicit B as in the controller). The controller freezes them over the cycle.
    params = FdcParams()  # the shipped defaults (10 internal steps)
    fdc = ForwardDynamicsController(arm, params)
    target = arm.placement(Q0 + np.array([0.02, -0.03, 0.02, 0.04, -0.03, 0.05]))
    fdc.reset(Q0)
    q = Q0.copy()
    for _ in range(3):  # build up a simulated velocity
        q, _ = fdc.step(q, target, DT)
    qd = fdc.simulated_velocity
    q_cmd, _ = fdc.step(q, target, DT)
    model, data = fdc.nominal, fdc.nominal.createData()
    fid = model.getFrameId("tcp")
    h, b = params.internal_dt, fdc.damping
    K = np.array([params.kp] * 3 + [params.ko] * 3)
    D = np.array([params.dp] * 3 + [params.do] * 3)
    model.armature = np.zeros(6)
    q_ref = q.copy()
    for _ in range(params.iterations):
        J = pin.computeFrameJacobian(model, data, q_ref, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        P = data.oMf[fid]
        e = np.concatenate(
            [
                target.position - P.translation,
                Rotation.from_matrix(target.rotation @ P.rotation.T).as_rotvec(),
            ]
        )
        H = pin.crba(model, data, q_ref)
        c = pin.nonLinearEffects(model, data, q_ref, qd)
        qdd = np.linalg.solve(H + h * b * np.eye(6), J.T @ (K * e - D * (J @ qd)) - b * qd - c)
        q_ref = q_ref + h * qd
        qd = params.velocity_damping * (qd + h * qdd)
    step = np.abs(q_ref - q).max()
    assert step > 1e-3  # a real move
    # the frozen coefficients move by O(step) over the cycle: agreement to 1 % of the step (0.4 % measured)
    np.testing.assert_allclose(q_cmd, q_ref, atol=1e-2 * step)


def test_nominal_model_uses_the_virtual_masses(arm):
    fdc = ForwardDynamicsController(arm)
    masses = [fdc.nominal.inertias[j].mass for j in range(1, 7)]
    assert masses == [0.1] * 5 + [1.0]
    np.testing.assert_allclose(fdc.nominal.inertias[6].inertia, np.eye(3))
    np.testing.assert_allclose(fdc.nominal.gravity.linear, np.zeros(3))
    # the last link's mass sits at the tcp: its com in joint 6 is the tcp frame's placement
    tcp = fdc.nominal.frames[fdc.nominal.getFrameId("tcp")].placement.translation
    np.testing.assert_allclose(fdc.nominal.inertias[6].lever, tcp)


def test_far_target_speed_and_position_limits(arm):
    # A target 0.5 m away: the command saturates at the speed limit and never exceeds it.
    target = Pose(arm.placement(Q0).position + np.array([0.3, 0.3, 0.2]), arm.placement(Q0).rotation)
    _, qds, saturated = run_fdc(arm, Q0, [target] * 50)
    ratios = np.max(np.abs(qds) / arm.qd_max, axis=1)
    assert saturated.any() and ratios.max() == pytest.approx(1.0, abs=1e-9)
    assert np.all(ratios <= 1.0 + 1e-12)
    # A joint at its limit is held there: elbow at +pi with a target that needs it beyond.
    q_lim = np.array([0.3, -1.2, np.pi, -0.5, 1.0, 0.7])
    q_beyond = q_lim + np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    qs, _, _ = run_fdc(arm, q_lim, [arm.placement(q_beyond)] * 30)
    assert np.all(qs[:, 2] <= np.pi) and np.all(qs >= arm.q_min)
    assert qs[:, 2].max() == np.pi  # pinned at the limit: the target pulled it further


def test_non_finite_input_raises_and_keeps_the_last_command(arm):
    fdc = ForwardDynamicsController(arm)
    target = arm.placement(Q0 + 0.05)
    fdc.reset(Q0)
    fdc.step(Q0, target, DT)
    held = fdc.last_command
    bad_q = Q0.copy()
    bad_q[2] = np.nan
    with pytest.raises(ValueError, match="q_meas"):
        fdc.step(bad_q, target, DT)
    with pytest.raises(ValueError, match="target"):
        fdc.step(Q0, Pose(np.array([0.1, np.inf, 0.2]), np.eye(3)), DT)
    with pytest.raises(ValueError, match="dt"):
        fdc.step(Q0, target, float("nan"))
    with pytest.raises(ValueError, match="q_meas"):
        fdc.step(np.zeros(5), target, DT)
    np.testing.assert_array_equal(fdc.last_command[0], held[0])
    np.testing.assert_array_equal(fdc.last_command[1], held[1])


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("kp", -1.0),
        ("ko", float("nan")),
        ("dp", -0.1),
        ("do", float("inf")),
        ("b_max", -1.25),
        ("a", 0.0),
        ("internal_dt", -0.02),
        ("iterations", 0),
        ("link_mass", 0.0),
        ("last_link_inertia", -1.0),
        ("velocity_damping", 1.5),
        ("speed_scale", 0.0),
        ("speed_bound_from", "target"),
        ("max_position_error", float("nan")),
    ],
)
def test_bad_parameters_raise_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=name):
        FdcParams(**{name: value})


def test_unknown_frame_raises(arm):
    with pytest.raises(ValueError, match="frame"):
        ForwardDynamicsController(arm, FdcParams(frame="elbow"))


def test_converges_with_a_lagging_servo(arm):
    # The arm covers only 20 % of each commanded step (a slow servoJ): the measured q copied in every cycle
    # keeps the simulation with the arm, so it still converges, monotonically enough to never overshoot
    # by more than the final error, and without exceeding the speed limits.
    target = arm.placement(Q0 + np.array([0.2, -0.2, 0.2, 0.3, 0.3, -0.3]))
    fdc = ForwardDynamicsController(arm)
    fdc.reset(Q0)
    q, errors = Q0.copy(), []
    for _ in range(500):  # 4 s
        q_cmd, qd_cmd = fdc.step(q, target, DT)
        assert np.all(np.abs(qd_cmd) <= arm.qd_max * (1 + 1e-12))
        q = q + 0.2 * (q_cmd - q)
        errors.append(tcp_error(arm, q, target)[0])
    assert errors[-1] < 1e-5
    assert min(errors) >= errors[-1] - 1e-12


@pytest.mark.parametrize("bound_from", ["set_point", "measured"])
def test_set_point_rate_is_bounded_against_the_last_set_point_not_the_lagging_arm(arm, bound_from):
    # A servo that lags its set point (first order, tau = 0.1 s, like servoJ's lookahead): the arm is
    # q_cmd - qd * 0.1 s behind, several cycles of motion. The target climbs at 0.18 m/s (Exp. 1's speed).
    # The set-point stream must be able to run that far ahead of the measured q: the arm reaches the
    # target's speed, and the reported qd_cmd is the stream's own rate (q_cmd_k - q_cmd_(k-1)) / dt.
    tau, v = 0.1, 0.18
    fdc = ForwardDynamicsController(arm, FdcParams(speed_bound_from=bound_from))
    fdc.reset(Q0)
    start = arm.placement(Q0)
    q, q_prev_cmd, heights = Q0.copy(), Q0.copy(), []
    a = 1.0 - np.exp(-DT / tau)  # exact discretisation of the lag over one cycle
    for k in range(100):  # 0.8 s, 0.144 m, away from singularities
        target = Pose(start.position + np.array([0.0, 0.0, v * k * DT]), start.rotation)
        q_cmd, qd_cmd = fdc.step(q, target, DT)
        reference = q_prev_cmd if bound_from == "set_point" else q
        np.testing.assert_allclose(qd_cmd, (q_cmd - reference) / DT, atol=1e-9)
        assert np.all(np.abs(qd_cmd) <= arm.qd_max)
        q_prev_cmd = q_cmd
        q = q + a * (q_cmd - q)
        heights.append(arm.placement(q).position[2])
        assert fdc.damping < 1e-3
    speed = (heights[-1] - heights[-38]) / (37 * DT)  # over the last 0.3 s
    if bound_from == "set_point":
        assert speed == pytest.approx(v, rel=0.05)
    else:  # the lead over the lagging arm capped at qd_max dt: the arm cannot reach the target's speed
        assert speed < 0.8 * v
