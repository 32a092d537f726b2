"""The reference's feedforward lead (ArmControlParams.reference_lead_s): the target is carried with the
reference extrapolated the lead ahead. Two controllers see the same blocked arm (q fixed), the same wrench
and the same moving reference, one with the lead and one without: their PI and admittance inputs are then
identical, so their targets differ only by the carried lead, which is computed here by hand."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hil.control.arm_controller import ArmController, ArmControlParams, ArmInputs
from hil.frames import Pose
from rig.arm.model import ArmModel

DT = 1.0 / 125.0
Q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.5708, 0.0])
LEAD = 0.074


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel.ur3()


def _targets(model: ArmModel, lead: float, reference_at, n: int) -> Pose:
    params = ArmControlParams.for_task(
        "hold", embed_reference_motion_in_target=True, reference_lead_s=lead, max_target_lead=1.0
    )
    ctrl = ArmController(model, params)
    ctrl.reset(Q0, reference_at(0))
    for k in range(1, n + 1):
        ctrl.step(ArmInputs(k * DT, Q0.copy(), np.zeros(6), np.zeros(6), np.zeros(6), reference_at(k)))
    return ctrl.target


def test_translating_reference_is_led_by_velocity_times_lead(model):
    # reference moving at v = 0.03 m/s along x: after any number of ticks the led target is v * LEAD
    # ahead of the unled one (the first reference after reset has no velocity yet: the lead starts at
    # the second and then stays v * LEAD, since the carried increments are those of p + (LEAD / DT) dp)
    tcp0 = model.placement(Q0, "tcp")
    v = np.array([0.03, 0.0, 0.0])

    def reference_at(k: int) -> Pose:
        return Pose(tcp0.position + v * k * DT, tcp0.rotation)

    led, plain = _targets(model, LEAD, reference_at, 40), _targets(model, 0.0, reference_at, 40)
    np.testing.assert_allclose(led.position - plain.position, v * LEAD, atol=1e-12)
    np.testing.assert_allclose(led.rotation, plain.rotation, atol=1e-12)


def test_turning_reference_is_led_by_rate_times_lead(model):
    # reference turning at w = 0.5 rad/s about its own z (the valve's turn, grasp on the axis): the led
    # target is turned by w * LEAD more about the reference's z, about the reference's position
    tcp0 = model.placement(Q0, "tcp")
    w = 0.5

    def reference_at(k: int) -> Pose:
        turn = Rotation.from_rotvec([0.0, 0.0, w * k * DT]).as_matrix()
        return Pose(tcp0.position, tcp0.rotation @ turn)

    n = 40
    led, plain = _targets(model, LEAD, reference_at, n), _targets(model, 0.0, reference_at, n)
    extra = reference_at(n).rotation @ Rotation.from_rotvec([0.0, 0.0, w * LEAD]).as_matrix()
    extra = extra @ reference_at(n).rotation.T  # the extra turn in arm_base axes
    np.testing.assert_allclose(led.rotation, extra @ plain.rotation, atol=1e-9)
    p_ref = tcp0.position
    np.testing.assert_allclose(led.position - p_ref, extra @ (plain.position - p_ref), atol=1e-9)


def test_no_lead_without_motion_or_when_zero(model):
    tcp0 = model.placement(Q0, "tcp")
    still = _targets(model, LEAD, lambda k: tcp0, 20)
    np.testing.assert_allclose(still.position, _targets(model, 0.0, lambda k: tcp0, 20).position, atol=1e-15)
    with pytest.raises(ValueError, match="reference_lead_s"):
        ArmControlParams(reference_lead_s=-0.1)
