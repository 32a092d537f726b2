"""The FDC's compiled cycle (rig/native/fdc_core.c) against Pinocchio, the reference implementation.

The model terms the cycle uses (the frame's LOCAL_WORLD_ALIGNED Jacobian, (H + h b I)^-1, the Coriolis matrix
as pin.computeCoriolisMatrix defines it, Jlog3) are compared with Pinocchio's at seeded random states of the
FDC's nominal UR3, of Pinocchio's sample manipulator and of a branched tree of RevoluteUnaligned joints;
sigma_min with numpy's SVD; and the whole cycle (eq. (5)-(6) and the limits) with hil.bench.fdc's
PinocchioFdc, the controller's former Pinocchio/numpy implementation, over random configurations, near the
wrist and elbow singularities (b of eq. (6) > 0) and in closed loop. The algorithms are exact, so only
round-off may differ: 1e-10.
"""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from hil.bench.fdc import PinocchioFdc, apply_power
from hil.control.fdc import FdcParams, ForwardDynamicsController, core_parameters, nominal_model
from hil.frames import Pose
from rig import native
from rig.arm.model import ArmModel
from tests.random_trees import branched_tree

DT = 0.008
H = 0.02  # the FDC's internal step, the armature's factor


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel.ur3()


def with_frame(model: pin.Model, joint: int, seed: int) -> tuple[pin.Model, int]:
    """The model with a frame "ctrl" fixed to ``joint`` (Pinocchio id) at a random placement."""
    rng = np.random.default_rng(seed)
    placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.2, 0.2, 3))
    fid = model.addFrame(pin.Frame("ctrl", joint, placement, pin.FrameType.OP_FRAME))
    return model, fid


def nominal_ur3(arm: ArmModel) -> tuple[pin.Model, int]:
    model = nominal_model(arm, FdcParams())
    return model, model.getFrameId("tcp")


MODELS = {
    "fdc nominal ur3": nominal_ur3,
    "pinocchio sample manipulator": lambda arm: with_frame(pin.buildSampleModelManipulator(), 6, 1),
    "branched tree, frame on joint 2": lambda arm: with_frame(branched_tree(5), 3, 2),
    "branched tree, frame on joint 4": lambda arm: with_frame(branched_tree(5), 5, 3),
}


@pytest.mark.parametrize("name", list(MODELS))
def test_the_model_terms_equal_pinocchio_s(arm, name):
    """J (LOCAL_WORLD_ALIGNED), (H + h b I)^-1 and C(q, qd) at 20 random states with b in [0, 1.25]."""
    model, fid = MODELS[name](arm)
    data = model.createData()
    frame = model.frames[fid]
    n = model.nv
    limits = (np.full(n, -10.0), np.full(n, 10.0), np.full(n, 3.0))
    params = core_parameters(FdcParams())
    core = native.FdcCore(native.Chain(model), frame.parentJoint - 1, frame.placement, params, limits)
    rng = np.random.default_rng(17)
    for _ in range(20):
        q, qd, b = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n), rng.uniform(0.0, 1.25)
        J, H_inv, C = core.terms(q, qd, b)
        J_pin = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        model.armature = np.full(n, H * b)
        H_inv_pin = pin.computeMinverse(model, data, q)  # the full symmetric inverse in Pinocchio 4
        model.armature = np.zeros(n)
        C_pin = pin.computeCoriolisMatrix(model, data, q, qd)
        np.testing.assert_allclose(J, J_pin, rtol=0, atol=1e-10)
        np.testing.assert_allclose(H_inv, H_inv_pin, rtol=1e-10, atol=1e-10 * np.abs(H_inv_pin).max())
        np.testing.assert_allclose(C, C_pin, rtol=0, atol=1e-10 * max(1.0, np.abs(C_pin).max()))
    if name.startswith("branched"):  # joints off the frame's path do not move it
        off_path = [j for j in range(n) if not np.any(J_pin[:, j])]
        assert off_path and np.all(J[:, off_path] == 0.0)


@pytest.mark.parametrize(
    "angle",
    [0.0, 1e-9, 1e-6, 1e-4, 1.2e-4, 1.3e-4, 1e-3, 0.01, 0.3, 1.0, 2.0, 3.0, math.pi - 1e-2, math.pi - 1e-4],
)
def test_the_log_map_jacobian_equals_pinocchio_s_jlog3(angle):
    """Both sides of Jlog3's Taylor branch (eps^(1/4) = 1.22e-4 rad), generic angles, near a half turn.

    Pinocchio's sin / (1 - cos) carries a round-off of eps / (1 - cos theta) (1.3e-8 at 1.3e-4 rad), which
    the core's half-angle cot(theta / 2) does not: against Pinocchio to 1e-10 plus that; below 0.01 rad
    also against the series of the exact Jlog3 (diag = (theta / 2) cot(theta / 2) = 1 - theta^2 / 12 -
    theta^4 / 720, alpha = (1 - diag) / theta^2 = 1/12 + theta^2 / 720; truncation < theta^6 / 30240) to
    1e-15. Within 1e-3 rad of a half turn the core's log map (world_core.c's so3_log, acos-based like
    rig.vec3.log3) loses digits, eps / sin(theta)^2 relative (1e-8 at pi - 1e-4; Pinocchio switches to its
    axis-from-the-diagonal branch there): the FDC clamps that error to 1 rad, only Jlog3 sees it."""
    rng = np.random.default_rng(int(angle * 1e6) % 1000)
    pin_round_off = 4 * np.finfo(float).eps / (1.0 - math.cos(angle)) if angle > 1.2e-4 else 0.0
    pin_round_off += 4 * np.finfo(float).eps / math.sin(angle) ** 2 if angle > 3.0 else 0.0
    for _ in range(5):
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        R = pin.exp3(w)
        J = native.so3_log_jacobian(R)
        np.testing.assert_allclose(J, pin.Jlog3(R), rtol=0, atol=1e-10 + pin_round_off)
        if angle < 0.01:
            diag = 1.0 - angle**2 / 12.0 - angle**4 / 720.0
            series = (1.0 / 12.0 + angle**2 / 720.0) * np.outer(w, w) + diag * np.eye(3) + 0.5 * pin.skew(w)
            np.testing.assert_allclose(J, series, rtol=0, atol=1e-15)


@pytest.mark.parametrize("shape", [(6, 6), (6, 4), (6, 8), (3, 5), (1, 1)])
def test_sigma_min_equals_numpy_s_svd(shape):
    """The one-sided Jacobi's sigma_min against LAPACK's, for full-rank, rank-deficient and nearly rank-
    deficient matrices (a singular value of 1e-9)."""
    rng = np.random.default_rng(shape[0] * 10 + shape[1])
    for kind in ("random", "rank deficient", "nearly"):
        A = rng.normal(size=shape)
        if kind != "random" and min(shape) > 1:
            U, s, Vt = np.linalg.svd(A, full_matrices=False)
            s[-1] = 0.0 if kind == "rank deficient" else 1e-9
            A = (U * s) @ Vt
        expected = np.linalg.svd(A, compute_uv=False).min()
        assert native.smallest_singular_value(A) == pytest.approx(expected, rel=1e-10, abs=1e-14)


def test_sigma_min_refuses_a_matrix_beyond_the_core_s_size():
    with pytest.raises(ValueError, match="A must be a matrix"):
        native.smallest_singular_value(np.ones((13, 6)))


def random_targets(arm: ArmModel, q: np.ndarray, rng: np.random.Generator, scale: float) -> Pose:
    """A target near the tcp at q: up to ``scale`` m and 2 scale rad away."""
    P = arm.placement(q, "tcp")
    turn = Rotation.from_rotvec(rng.normal(size=3) * 2.0 * scale).as_matrix()
    return Pose(P.position + rng.normal(size=3) * scale, turn @ P.rotation)


def compare_cycles(arm, params, q0, targets, closed_loop: bool) -> dict[str, float]:
    """Step the C cycle and the Pinocchio baseline through the targets from q0 (closed loop: each measures its
    own command; else both measure the same q0 + small random offsets); assert equality to 1e-10 at every
    step, return what the run exercised."""
    fdc, ref = ForwardDynamicsController(arm, params), PinocchioFdc(arm, params)
    fdc.reset(q0)
    ref.reset(q0)
    q_fdc, q_ref = q0.copy(), q0.copy()
    rng = np.random.default_rng(5)
    seen = {"max_damping": 0.0, "saturated": 0, "min_sigma": math.inf}
    for target in targets:
        if not closed_loop:
            q_fdc = q_ref = q0 + rng.normal(size=6) * 0.01
        cmd, qd_cmd = fdc.step(q_fdc, target, DT)
        cmd_ref, qd_cmd_ref = ref.step(q_ref, target, DT)
        np.testing.assert_allclose(cmd, cmd_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(qd_cmd, qd_cmd_ref, rtol=0, atol=1e-10 / DT)
        np.testing.assert_allclose(fdc.simulated_velocity, ref._qd_sim, rtol=0, atol=1e-10)
        assert fdc.damping == pytest.approx(ref.damping, rel=1e-10, abs=1e-12)
        assert fdc.saturated == ref.saturated
        seen["max_damping"] = max(seen["max_damping"], fdc.damping)
        seen["saturated"] += fdc.saturated
        seen["min_sigma"] = min(seen["min_sigma"], arm.sigma_min(q_fdc))
        if closed_loop:
            q_fdc, q_ref = cmd, cmd_ref
    return seen


@pytest.mark.parametrize("bound_from", ["measured", "set_point"])
def test_the_cycle_equals_the_pinocchio_baseline_at_random_configurations(arm, bound_from):
    """30 random configurations (5 cycles each, so that the simulated velocity and the Coriolis term are
    non-zero), targets up to 0.1 m / 0.2 rad away: commands, carried velocity, b and saturation."""
    rng = np.random.default_rng(11)
    params = FdcParams(speed_bound_from=bound_from)
    saturated = 0
    for _ in range(30):
        q0 = rng.uniform(arm.q_min / 2, arm.q_max / 2)
        targets = [random_targets(arm, q0, rng, 0.1)] * 5
        saturated += compare_cycles(arm, params, q0, targets, closed_loop=False)["saturated"]
    assert saturated > 0  # the speed bound acted in some cycles


@pytest.mark.parametrize(
    ("name", "q0"),
    [
        ("wrist, q5 = 0", np.array([0.3, -1.2, 1.4, -0.5, 0.0, 0.7])),
        ("wrist, q5 = 0.01", np.array([0.3, -1.2, 1.4, -0.5, 0.01, 0.7])),
        ("elbow stretched, q3 = 0", np.array([0.3, -1.2, 0.0, -0.5, 1.0, 0.7])),
        ("elbow and wrist", np.array([0.3, -1.2, 0.002, -0.5, -0.003, 0.7])),
    ],
)
def test_the_cycle_equals_the_pinocchio_baseline_near_singularities(arm, name, q0):
    """At and beside the UR3's singularities, where eq. (6)'s damping acts (b up to b_max), open loop and in
    closed loop (40 cycles towards a target 0.05 m away)."""
    rng = np.random.default_rng(3)
    params = FdcParams(a=0.03)
    open_loop = compare_cycles(arm, params, q0, [random_targets(arm, q0, rng, 0.02)] * 5, closed_loop=False)
    closed = compare_cycles(arm, params, q0, [random_targets(arm, q0, rng, 0.05)] * 40, closed_loop=True)
    assert max(open_loop["max_damping"], closed["max_damping"]) > 0.1  # b > 0: eq. (6) was exercised
    assert open_loop["min_sigma"] < 0.03


def test_a_closed_loop_run_equals_the_baseline(arm):
    """250 cycles (2 s) of the benchmark's circling target from the valve pose: the two loops' commands stay
    equal to 1e-10 (no accumulation of the round-off)."""
    from hil.bench.fdc import Q_VALVE, _targets

    compare_cycles(arm, FdcParams(), Q_VALVE, _targets(arm, 250), closed_loop=True)


def test_a_non_finite_configuration_leaves_the_state_unchanged(arm):
    """step_unchecked without step's checks at a NaN q: NaN command returned, the last command and the
    simulated velocity as they were (the ArmController then holds its last safe command)."""
    fdc = ForwardDynamicsController(arm)
    q0 = np.array([0.3, -1.2, 1.4, -0.5, 1.0, 0.7])
    target = arm.placement(q0 + 0.05)
    fdc.reset(q0)
    fdc.step(q0, target, DT)
    held, velocity = fdc.last_command, fdc.simulated_velocity
    bad = q0.copy()
    bad[1] = np.nan
    q_cmd, qd_cmd = fdc.step_unchecked(bad, target.position, target.rotation, DT)
    assert np.isnan(q_cmd).all() and np.isnan(qd_cmd).all()
    np.testing.assert_array_equal(fdc.last_command[0], held[0])
    np.testing.assert_array_equal(fdc.simulated_velocity, velocity)


def test_the_baseline_s_power_by_squaring_equals_repeated_products():
    rng = np.random.default_rng(11)
    A = np.eye(13) + 0.1 * rng.normal(size=(13, 13))
    x = rng.normal(size=13)
    for k in (1, 2, 3, 5, 10, 16):
        expected = x
        for _ in range(k):
            expected = A @ expected
        np.testing.assert_allclose(apply_power(A, k, x), expected, rtol=1e-12, atol=1e-12)


def test_pinocchio_minverse_with_armature_is_the_full_damped_inverse(arm):
    # The baseline (and this file's reference of (H + h b I)^-1) relies on computeMinverse returning the full
    # symmetric (H + diag(armature))^-1.
    model = nominal_model(arm, FdcParams())
    data = model.createData()
    q = np.array([0.3, -1.2, 0.05, -0.5, 0.02, 0.7])  # near the elbow and wrist singularities
    H_q = pin.crba(model, data, q).copy()
    H_q = np.triu(H_q) + np.triu(H_q, 1).T
    model.armature = np.full(6, 0.022)
    expected = np.linalg.inv(H_q + 0.022 * np.eye(6))
    np.testing.assert_allclose(pin.computeMinverse(model, data, q), expected, rtol=1e-9, atol=1e-9)


def test_a_frame_fixed_to_the_base_is_refused(arm):
    with pytest.raises(ValueError, match="frame .arm_base. is fixed to the base"):
        ForwardDynamicsController(arm, FdcParams(frame="arm_base"))


@pytest.mark.parametrize("speed", [0.05, 20.0], ids=["within the lead", "pulled back to the lead"])
def test_step_twist_moves_the_target_as_the_python_integration_to_the_bit(arm, speed):
    """fdc_step_twist against the integration written in Python on rig.vec3 (what the ArmController's tick
    did before it moved into the core): the target p + dt R v (pulled back to max_lead from the tcp when it
    leads by more) and exp(dt R w) R_t, then the cycle, which a second controller runs by step_unchecked on
    that target. 20 random (q, twist, target) each; at 20 m/s every target leads by more than 5 cm."""
    from rig import vec3

    rng = np.random.default_rng(7)
    q0 = np.array([0.3, -1.2, 1.4, -0.5, 1.0, 0.7])
    max_lead, pulled = 0.05, 0
    for _ in range(20):
        q = q0 + rng.uniform(-0.3, 0.3, 6)
        twist = np.concatenate([speed * rng.normal(size=3), rng.normal(size=3)]).tolist()
        target = arm.placement(q + rng.uniform(-0.02, 0.02, 6))
        p_t, R_t = target.position.tolist(), vec3.mat(target.rotation)
        fdc, reference = ForwardDynamicsController(arm), ForwardDynamicsController(arm)
        fdc.reset(q)
        reference.reset(q)
        p, R = (x.copy() for x in fdc.frame_pose(q))
        p_tcp, R_tcp = p.tolist(), R.ravel().tolist()
        v, w = vec3.mv(R_tcp, twist[:3]), vec3.mv(R_tcp, twist[3:])
        moved = [p_t[i] + DT * v[i] for i in range(3)]
        lead = [moved[i] - p_tcp[i] for i in range(3)]
        lead_norm = math.sqrt(lead[0] * lead[0] + lead[1] * lead[1] + lead[2] * lead[2])
        if lead_norm > max_lead:
            pulled += 1
            scale = max_lead / lead_norm
            moved = [p_tcp[i] + scale * lead[i] for i in range(3)]
        R_moved = vec3.mm(vec3.exp3((DT * w[0], DT * w[1], DT * w[2])), R_t)

        fdc.twist_buffer[:] = twist + p_t + list(R_t)
        q_cmd, qd_cmd = fdc.step_twist(DT, max_lead)
        assert fdc.target_buffer.tolist() == moved + list(R_moved)
        q_ref, qd_ref = reference.step_unchecked(q, np.array(moved), np.array(R_moved).reshape(3, 3), DT)
        assert q_cmd.tobytes() == q_ref.tobytes() and qd_cmd.tobytes() == qd_ref.tobytes()
    assert pulled == (20 if speed > 1.0 else 0)
