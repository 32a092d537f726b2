"""TcpSpeedBound: |J_v(q) qd| <= bound(qd) for every q, and the safety wiring computes the exact speed
whenever the bound does not prove it below the limit. The exact speeds are Pinocchio's frame Jacobian
(rig.arm.model.ArmModel.jacobian); the coefficients are the UR3's link lengths (rig/arm/ur3.urdf) and the
paper's tool (tcp 0.3572 m beyond tool0), added up by hand below."""

import math

import numpy as np
import pinocchio as pin
import pytest

from hil.safety.tcp_speed import TcpSpeedBound
from hil.scenario import load_scenario
from hil.system.build import build_system
from rig.arm.model import ArmModel

MODEL = ArmModel.ur3()
BOUND = TcpSpeedBound.of_model(MODEL.pin_model, MODEL.frame_id("tcp"))
UPPER_ARM, FOREARM, WRIST_1, WRIST_2, TOOL = 0.24365, 0.21325, 0.11235, 0.08535, 0.3572


def exact_speed(q: np.ndarray, qd: np.ndarray) -> float:
    return float(np.linalg.norm(MODEL.jacobian(q)[:3] @ qd))


def test_the_ur3_coefficients_are_its_link_lengths():
    """Base alone: every length after the shoulder (its 0.1519 m offset is along the base axis); shoulder,
    elbow and wrist 1 share an axis: the upper arm, the forearm, then wrist 1's reach (its 0.11235 m lies
    along its own axis); wrist 2 reaches the tcp only through the tool; the tcp is on wrist 3's axis."""
    (base, (g_base,)), (group, coefficients), (wrist_2, (r_5,)), (wrist_3, (r_6,)) = [
        (indices, c) for indices, c in BOUND.groups
    ]
    assert (base, group, wrist_2, wrist_3) == ((0,), (1, 2, 3), (4,), (5,))
    assert g_base == pytest.approx(UPPER_ARM + FOREARM + WRIST_1 + WRIST_2 + TOOL, abs=1e-12)
    assert coefficients == pytest.approx((UPPER_ARM, FOREARM, WRIST_2 + TOOL), abs=1e-12)
    assert r_5 == pytest.approx(TOOL, abs=1e-12) and r_6 == 0.0


def test_the_bound_holds_for_random_configurations_and_speeds():
    """20000 random q (the whole joint range) and qd (slow to 3 rad/s, a third with the shoulder, elbow and
    wrist 1 nearly counter-rotating, where the grouping matters): never below the exact speed, and within
    a factor 2 of it somewhere (not a vacuous bound)."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(20000):
        q = rng.uniform(-2 * math.pi, 2 * math.pi, 6)
        qd = rng.normal(size=6) * rng.choice([0.01, 0.3, 3.0])
        if rng.random() < 0.3:
            qd[1:4] = qd[1] * np.array([1.0, -1.0, 1.0]) + rng.normal(size=3) * 1e-3
        exact = exact_speed(q, qd)
        assert exact <= BOUND.bound(qd.tolist())
        worst = max(worst, exact / BOUND.bound(qd.tolist()))
    assert worst > 0.5


def test_the_bound_is_the_speed_where_it_is_attained():
    """Shoulder and elbow at +-w: the forearm and the tool translate with the elbow, at w times the upper
    arm (0.24365 m); wrist 3 alone spins the tcp on its own axis: speed 0."""
    q = np.array([0.3, -1.1, 1.4, -0.9, 1.2, 0.4])
    qd = np.array([0.0, 0.7, -0.7, 0.0, 0.0, 0.0])
    assert BOUND.bound(qd.tolist()) == pytest.approx(0.7 * UPPER_ARM, rel=1e-12)
    assert exact_speed(q, qd) == pytest.approx(0.7 * UPPER_ARM, rel=1e-12)
    spin = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
    assert BOUND.bound(spin.tolist()) == 0.0 and exact_speed(q, spin) < 1e-15


def test_proves_below_only_for_finite_joints_and_a_bound_under_the_limit():
    # 0.05 rad/s each: 0.05 (1.0118 + 0.24365 + 2 x 0.21325 + 3 x 0.44255 + 0.3572) = 0.168 m/s
    q, slow = np.zeros(6), np.full(6, 0.05)
    assert BOUND.bound(slow.tolist()) == pytest.approx(0.168, abs=1e-3)
    assert BOUND.proves_below(q, slow, 0.5)
    assert not BOUND.proves_below(q, np.full(6, 1.0), 0.5)  # 3.37 m/s
    assert not BOUND.proves_below(np.array([0, math.nan, 0, 0, 0, 0]), slow, 0.5)  # J(q) is NaN
    assert not BOUND.proves_below(q, np.array([0, 0, math.inf, 0, 0, 0]), 0.5)
    assert not BOUND.proves_below(np.zeros(5), slow, 0.5)  # the Jacobian's own size error
    assert not BOUND.proves_below(q, np.zeros((6, 1)), 0.5)
    assert not BOUND.proves_below([0.0] * 6, slow, 0.5)  # not an array
    limit = BOUND.bound(slow.tolist())
    assert not BOUND.proves_below(q, slow, limit)  # at the bound: not proven below it


def test_a_model_that_is_not_a_revolute_chain_is_refused():
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    model.addFrame(pin.Frame("tcp", joint, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ValueError, match="not a revolute chain"):
        TcpSpeedBound.of_model(model, model.getFrameId("tcp"))


@pytest.fixture(scope="module")
def joints_adapter():
    system, handles = build_system(load_scenario("valve-uvms-disturbed"))
    yield system.components["safety"].adapters["joints"], handles.model
    for comp in system.components.values():
        comp.close()


def test_the_joints_adapter_computes_the_exact_speed_unless_the_bound_proves_it(joints_adapter):
    """Random joint states: no tcp_speed signal exactly when the bound proves |J_v qd| < 0.5 m/s (and then
    the exact speed is below it), else J_v(q) qd, to the bit as `model.jacobian(q)[:3] @ qd`."""
    adapt, model = joints_adapter
    rng = np.random.default_rng(9)
    omitted = computed = 0
    for _ in range(400):
        q = rng.uniform(-math.pi, math.pi, 6)
        qd = rng.normal(size=6) * rng.choice([0.05, 0.2, 1.0])
        signals = adapt((q, qd))
        expected = model.jacobian(q)[:3] @ qd
        if "tcp_speed" in signals:
            computed += 1
            assert signals["tcp_speed"].tobytes() == expected.tobytes()
        else:
            omitted += 1
            assert BOUND.proves_below(q, qd, 0.5) and np.linalg.norm(expected) < 0.5
    assert omitted > 50 and computed > 50
