"""The valve axes' controller against a compliant grasp (Exp. 3 T3's one-sided contact error, issue 8).

The plant: the arm follows its command one tick later (q_(k+1) = q_cmd,k); the grasp is the gripper's
compliance along the tcp z (the valve axis), a spring k = 400 N/m (rig.objects.GraspCoupling's default) at
rest at a world-fixed point. The controller runs the valve task (force control on z, roll, pitch; f_r = 0)
with the runner's settings (hil.system.build: the base motion and the reference embedded in the target,
the admittance's displacement tracked by the reset PI on the force axes).
"""

import numpy as np
import pytest

from hil.control.arm_controller import ArmController, ArmControlParams, ArmInputs
from hil.control.reset import follow_reference_motion, stabilised_reference_values
from hil.frames import Pose, tool_weight_wrench
from rig import vec3
from rig.arm.model import ArmModel
from rig.objects import GraspCoupling

DT = 1.0 / 125.0
Q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.5708, 0.0])  # tcp pointing down, 0.4 m in front of the base
K_GRASP = GraspCoupling().k_lin  # 400 N/m
PRELOAD = 0.0075  # the runner's GRASP_PRELOAD_M: 3 N of press, the first contact (> 2 N)

RUNNER = {
    "embed_base_motion_in_target": True,
    "embed_reference_motion_in_target": True,
    "admittance_displacement": "tracked",
}


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel.ur3()


def _settle(
    model: ArmModel,
    params: ArmControlParams,
    reference: Pose,
    rest: np.ndarray | None,
    n: int,
    base_path=None,
) -> tuple[np.ndarray, float, ArmController, list[float]]:
    """n ticks from Q0 with the grasp spring at rest at ``rest`` (None: no grasp, free space; world = the
    nominal arm_base; the base moves by base_path(t) -> (3,) if given). Returns the last tcp (world), the
    last grasp force along the tcp z (N, the tool pushing the valve positive), the controller and the
    target's offset from the stabilised reference along the tcp z at every tick."""
    ctrl = ArmController(model, params)
    ctrl.reset(Q0, reference)
    z = model.placement(Q0, "tcp").rotation[:, 2]
    q = Q0.copy()
    offsets = []
    for k in range(n):
        d = np.zeros(3) if base_path is None else base_path(k * DT)
        tcp = model.placement(q, "tcp")
        world = tcp.position + d
        push = 0.0 if rest is None else K_GRASP * (world - rest) @ z  # the valve pushes back along -z
        R_ws = tcp.rotation @ (model.tool.tcp.inverse() @ model.tool.ft_sensor).rotation
        wrench = _weight(params, R_ws)
        wrench[2] -= push  # the sensor's z is the tcp's (coaxial tool)
        cmd = ctrl.step(ArmInputs(k * DT, q.copy(), np.zeros(6), wrench, np.concatenate([d, np.zeros(3)])))
        assert cmd.fault is None
        p_des, _ = stabilised_reference_values(
            vec3.vec(reference.position), vec3.mat(reference.rotation), vec3.vec(d), vec3.mat(np.eye(3))
        )
        offsets.append(float((ctrl.target.position - np.array(p_des)) @ z))
        q = cmd.q.copy()
    world = model.placement(q, "tcp").position
    force = 0.0 if rest is None else K_GRASP * float((world - rest) @ z)
    return world, force, ctrl, offsets


@pytest.mark.parametrize("displacement", ["measured", "tracked"])
def test_grasp_at_rest_off_the_reference_holds_the_hand_computed_offset(model, displacement):
    # The runner's former geometry: the reference is the tcp at first contact, the grasp rests PRELOAD behind
    # it. With f_r = 0, eq. (4) at rest is K_a x + k (x + PRELOAD) = 0 (x = tcp - reference along z): the
    # admittance's spring pulls to the reference, the grasp to its rest, so x = -PRELOAD k / (K_a + k) =
    # -7.5 mm * 400 / 650 = -4.615 mm with k (x + PRELOAD) = 1.154 N (hand computation): the standing,
    # one-signed error of T3 (and its arm pulled 4.6 mm towards the folded elbow), for either p_o.
    params = ArmControlParams(**(RUNNER | {"admittance_displacement": displacement}))
    tcp0 = model.placement(Q0, "tcp")
    z = tcp0.rotation[:, 2]
    world, force, _, _ = _settle(model, params, tcp0, tcp0.position - PRELOAD * z, 1250)
    x = (world - tcp0.position) @ z
    kp = params.adm_stiffness_position
    assert x == pytest.approx(-PRELOAD * K_GRASP / (kp + K_GRASP), abs=2e-5)
    assert force == pytest.approx(PRELOAD * K_GRASP * kp / (kp + K_GRASP), abs=0.01)


def test_grasp_at_rest_at_the_reference_settles_on_it_free_of_force(model):
    # The runner's geometry now: the grasp rests at the contact reference and the tcp starts pressed PRELOAD
    # past it (3 N, the first contact). K_a x + k x = 0 -> x = 0, no force (hand computation), through the
    # slow pole -(K_a + k) / D_a = -1.86 1/s (10 s: e^-18.6 left).
    params = ArmControlParams(**RUNNER)
    tcp0 = model.placement(Q0, "tcp")
    z = tcp0.rotation[:, 2]
    reference = Pose(tcp0.position - PRELOAD * z, tcp0.rotation)
    world, force, _, _ = _settle(model, params, reference, reference.position, 1250)
    assert (world - reference.position) @ z == pytest.approx(0.0, abs=2e-5)
    assert force == pytest.approx(0.0, abs=0.01)


def test_tracked_force_axes_follow_the_base_as_the_velocity_axes_do(model):
    # The base moves (the paper's disturbance) and nothing touches the tool: the F/T reads exactly the
    # gripper's weight, so f_m = f_r = 0 and the admittance's x_a stays 0. With the displacement tracked,
    # the force axes (z, roll, pitch) then have the same reset-PI channel (Table 1's kp, ip on z; ko, io on
    # roll, pitch) on the same error as the velocity axes: the valve controller must command exactly what
    # the all-velocity "hold" controller commands, tick by tick. With "measured" the force axes follow the
    # base only through the target's embedding and the admittance's spring (K_a / D_a = 0.71 1/s), not the
    # PI: the servo's lag then reaches the contact uncorrected (Exp. 3 T3: e = 0.060 s x v_base along the
    # valve axis, R^2 = 0.91, against 0.005 s on the PI's axes; docs/control.md).
    def run(params: ArmControlParams) -> np.ndarray:
        ctrl = ArmController(model, params)
        ctrl.reset(Q0, model.placement(Q0, "tcp"))
        q, out = Q0.copy(), []
        for k in range(250):
            t = k * DT
            T = np.array([3.0, 2.25, 4.5])
            d = 0.02 * (np.sin(2 * np.pi * t / T + np.array([np.pi / 2, 0.0, np.pi])) - [1.0, 0.0, 0.0])
            R_ws = model.placement(q, "ft_sensor").rotation
            wrench = _weight(params, R_ws)
            cmd = ctrl.step(ArmInputs(t, q.copy(), np.zeros(6), wrench, np.concatenate([d, np.zeros(3)])))
            out.append(cmd.q)
            q = cmd.q.copy()
        return np.array(out)

    hold = ArmControlParams.for_task("hold", **RUNNER)
    tracked = run(ArmControlParams(**RUNNER))
    measured = run(ArmControlParams(**(RUNNER | {"admittance_displacement": "measured"})))
    reference = run(hold)
    assert np.abs(tracked - reference).max() < 1e-9
    assert np.abs(measured - reference).max() > 1e-4  # the force axes then move otherwise


def test_target_follows_the_reference_trajectory(model):
    # No axis controlled (velocity_axes = force_axes = 0): the twist is zero, so the target moves only by the
    # reference's increment: target' = S' S^-1 target (follow_reference_motion), exactly; without the
    # embedding it stays.
    tcp0 = model.placement(Q0, "tcp")
    axis = tcp0.rotation[:, 2]
    ref1 = Pose(tcp0.position + np.array([0.004, -0.002, 0.001]), _rot(axis, 0.05) @ tcp0.rotation)
    base = np.array([0.01, 0.0, -0.02, 0.0, 0.0, 0.03])
    for embed in (True, False):
        params = ArmControlParams(
            force_axes=(0.0,) * 6, velocity_axes=(0.0,) * 6, embed_reference_motion_in_target=embed
        )
        ctrl = ArmController(model, params)
        ctrl.reset(Q0, tcp0)
        load = _weight(params, model.placement(Q0, "ft_sensor").rotation)
        target0 = ctrl.target
        ctrl.step(ArmInputs(0.0, Q0.copy(), np.zeros(6), load, base, ref1))
        base_pose = Pose.from_rpy(base[:3], base[3:])
        expected = follow_reference_motion(target0, tcp0, ref1, base_pose) if embed else target0
        assert np.allclose(ctrl.target.position, expected.position, atol=1e-12)
        assert np.allclose(ctrl.target.rotation, expected.rotation, atol=1e-12)


def test_follow_reference_motion_keeps_the_offset_from_the_stabilised_reference():
    # The identity that defines it: S'^-1 pose' = S^-1 pose, with S = T_NB^-1 T_NC before and after.
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = Pose.from_rpy(rng.normal(size=3) * 0.3, rng.normal(size=3))
        ref0 = Pose.from_rpy(rng.normal(size=3) * 0.3, rng.normal(size=3))
        ref1 = Pose.from_rpy(rng.normal(size=3) * 0.3, rng.normal(size=3))
        base = Pose.from_rpy(rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.1)
        moved = follow_reference_motion(pose, ref0, ref1, base)
        S0, S1 = base.inverse() @ ref0, base.inverse() @ ref1
        lhs, rhs = S1.inverse() @ moved, S0.inverse() @ pose
        assert np.allclose(lhs.position, rhs.position, atol=1e-12)
        assert np.allclose(lhs.rotation, rhs.rotation, atol=1e-12)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def _weight(params: ArmControlParams, R_world_sensor: np.ndarray) -> np.ndarray:
    """The F/T reading of the gripper alone (hil.frames.tool_weight_wrench with the controller's load)."""
    return tool_weight_wrench(params.ft_load_mass, params.ft_load_com, R_world_sensor, params.gravity)
