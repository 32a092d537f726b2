"""The safety component's joints adapter (hil.system.safety.add_safety) gives the tcp speed signal as
J_v(q) qd of the arm model: the same floats as `model.jacobian(q)[:3] @ qd` (the product it used to write),
on random joint states; the expected values are Pinocchio's Jacobian through rig.arm.model.ArmModel."""

import math

import numpy as np
import pytest

from hil.scenario import load_scenario
from hil.system.build import build_system


@pytest.fixture(scope="module")
def joints_adapter():
    system, handles = build_system(load_scenario("valve-uvms-disturbed"))
    yield system.components["safety"].adapters["joints"], handles.model
    for comp in system.components.values():
        comp.close()


def test_the_tcp_speed_signal_is_the_jacobians_product_to_the_bit(joints_adapter):
    adapt, model = joints_adapter
    rng = np.random.default_rng(9)
    for _ in range(500):
        q = rng.uniform(-2 * math.pi, 2 * math.pi, 6)
        qd = rng.normal(size=6) * rng.choice([0.05, 0.5, 3.0])
        signals = adapt((q, qd))
        assert signals["q"] is q and signals["qd"] is qd
        assert signals["tcp_speed"].tobytes() == (model.jacobian(q)[:3] @ qd).tobytes()
