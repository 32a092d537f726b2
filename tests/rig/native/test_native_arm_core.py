"""The compiled core's rigid-body algorithms (rig/native) against Pinocchio, the reference implementation.

Each quantity (M(q) from CRBA, RNEA with external forces, the generalised gravity, forward dynamics with an
armature, a frame's pose and LOCAL_WORLD_ALIGNED velocity) is computed by Pinocchio 3 on the same model at
seeded random states and compared to ~1e-10: the algorithms are exact, so only round-off may differ.
"""

import numpy as np
import pinocchio as pin
import pytest

from hil.errors import BadInputError
from rig import native
from rig.arm.model import ArmModel
from tests.random_trees import branched_tree, unaligned_chain

MODELS = {
    "ur3 with tool": lambda: ArmModel.ur3().pin_model,
    "pinocchio sample manipulator (RX/RY/RZ)": pin.buildSampleModelManipulator,
    "unaligned axes": lambda: unaligned_chain(3),
    "branched tree": lambda: branched_tree(4),
}


@pytest.fixture(params=list(MODELS), scope="module")
def model_and_chain(request: pytest.FixtureRequest) -> tuple[pin.Model, native.Chain]:
    model = MODELS[request.param]()
    return model, native.Chain(model)


def random_states(n: int, count: int = 20, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-10.0, 10.0, n),
            rng.normal(size=3) * 5.0,  # any gravity (a tilted, accelerating base)
            rng.normal(size=(n, 6)) * 4.0,  # an external force on every joint, local axes
        )


def pin_fext(fext: np.ndarray) -> pin.StdVec_Force:
    forces = pin.StdVec_Force()
    forces.append(pin.Force.Zero())  # the universe
    for f in fext:
        forces.append(pin.Force(f))
    return forces


def test_mass_matrix_is_pinocchio_crba(model_and_chain):
    model, chain = model_and_chain
    data = model.createData()
    for q, *_ in random_states(chain.n):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
        np.testing.assert_allclose(chain.mass_matrix(q), M, rtol=0, atol=1e-10 * np.abs(M).max())


def test_rnea_with_external_forces_is_pinocchio_rnea(model_and_chain):
    """Bias forces b(q, qd, fext) = rnea(q, qd, 0, fext) and the full inverse dynamics."""
    model, chain = model_and_chain
    data = model.createData()
    for q, qd, qdd, g, fext in random_states(chain.n):
        model.gravity = pin.Motion(g, np.zeros(3))
        zero = np.zeros(chain.n)
        expected_bias = pin.rnea(model, data, q, qd, zero, pin_fext(fext))
        expected_tau = pin.rnea(model, data, q, qd, qdd, pin_fext(fext))
        np.testing.assert_allclose(chain.rnea(q, qd, zero, g, fext), expected_bias, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(chain.rnea(q, qd, qdd, g, fext), expected_tau, rtol=1e-10, atol=1e-10)


def test_gravity_is_pinocchio_generalized_gravity(model_and_chain):
    model, chain = model_and_chain
    data = model.createData()
    for q, _, _, g, _ in random_states(chain.n):
        model.gravity = pin.Motion(g, np.zeros(3))
        expected = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(chain.gravity(q, g), expected, rtol=1e-10, atol=1e-10)


def test_forward_dynamics_is_pinocchio_aba_with_armature(model_and_chain):
    """(M + diag(armature)) qdd = tau - b: Pinocchio's ABA with model.armature set, external forces on."""
    model, chain = model_and_chain
    data = model.createData()
    rng = np.random.default_rng(11)
    for q, qd, _, g, fext in random_states(chain.n):
        armature = rng.uniform(0.0, 0.2, chain.n)
        tau = rng.normal(size=chain.n) * 10.0
        model.gravity = pin.Motion(g, np.zeros(3))
        model.armature = armature
        expected = pin.aba(model, data, q, qd, tau, pin_fext(fext))
        got = chain.forward_dynamics(q, qd, tau, g, fext, armature)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * max(1.0, np.abs(expected).max()))
    model.armature = np.zeros(chain.n)


def test_frame_motion_is_pinocchio_frame_placement_and_velocity(model_and_chain):
    model, chain = model_and_chain
    data = model.createData()
    placement = pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.5])), np.array([0.05, -0.02, 0.2]))
    frame = model.addFrame(pin.Frame("probe", model.njoints - 1, 0, placement, pin.FrameType.OP_FRAME))
    data = model.createData()
    for q, qd, *_ in random_states(chain.n):
        pin.forwardKinematics(model, data, q, qd)
        oMf = pin.updateFramePlacement(model, data, frame)
        v = pin.getFrameVelocity(model, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        p, R, lin, ang = chain.frame_motion(q, qd, chain.n - 1, placement)
        np.testing.assert_allclose(p, oMf.translation, atol=1e-12)
        np.testing.assert_allclose(R, oMf.rotation, atol=1e-12)
        np.testing.assert_allclose(np.concatenate([lin, ang]), v.vector, atol=1e-11)


def test_a_model_with_other_joints_is_refused():
    with pytest.raises(ValueError, match="revolute"):
        native.Chain(pin.buildSampleModelHumanoidRandom())


def test_a_missing_compiler_is_one_clear_error(monkeypatch, tmp_path):
    """A fresh cache and no compiler: one BadInputError naming the compiler, nothing half-built."""
    monkeypatch.setenv(native.NATIVE_DIR_ENV, str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler-vms-hil")
    with pytest.raises(BadInputError, match="no C compiler found: 'no-such-compiler-vms-hil'"):
        native.ensure_built()
    assert list(tmp_path.iterdir()) == []


def test_the_library_is_built_into_the_cache_named_by_its_source_digest(monkeypatch, tmp_path):
    """A fresh cache gets core-<id>.so compiled with gcc; a second call reuses it. The id is the sources'
    digest with the build command's flags: other flags (or another digest) are another library."""
    monkeypatch.setenv(native.NATIVE_DIR_ENV, str(tmp_path))
    path = native.ensure_built()
    assert path.parent == tmp_path and path.name.startswith("core-") and path.is_file()
    mtime = path.stat().st_mtime_ns
    assert native.ensure_built() == path and path.stat().st_mtime_ns == mtime
    digest = native.source_digest()
    assert native.compile_shared("core", native.SOURCES, native.CORE_FLAGS, digest) == path
    other_flags = native.compile_shared("core", native.SOURCES, ("-O1", "-ffp-contract=off"), digest)
    other_digest = native.compile_shared("core", native.SOURCES, native.CORE_FLAGS, "0" * 12)
    assert len({path, other_flags, other_digest}) == 3 and other_flags.is_file() and other_digest.is_file()


def test_the_core_state_is_not_copyable():
    """A copy would share the C object's pointers into the original's arrays: refused, not silently wrong."""
    import copy

    from rig.arm.sim import SimulatedArm

    with pytest.raises(TypeError, match="cannot be copied"):
        copy.deepcopy(SimulatedArm())


def test_the_arm_frames_are_pinocchio_placements():
    """SimulatedArm.frame_floats (the core's kinematics at the arm's q) against ArmModel.placement."""
    from rig.arm.sim import UR3_HOME, SimulatedArm

    arm = SimulatedArm()
    arm.servo(UR3_HOME + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5]), np.zeros(6))
    for _ in range(300):
        arm.step(1e-3)
    for frame in ("ft_sensor", "tcp"):
        p, R = arm.frame_floats(frame)
        expected = arm.model.placement(arm.q, frame)
        np.testing.assert_allclose(p, expected.position, rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.reshape(R, (3, 3)), expected.rotation, rtol=0, atol=1e-14)


def test_the_step_after_the_tcp_motion_is_the_step_without_it():
    """The step's RNEA reads the joint velocities the tcp's motion computed at the same state (the world asks
    for the tcp's motion before each grasped sub-step): two arms driven alike, one asked for its tcp motion
    before every step, stay equal to the bit; and that motion is chain_frame_motion's (its own kinematics
    and velocities) to the bit."""
    from rig.arm.sim import UR3_HOME, SimulatedArm

    lib = native.library()
    asked, plain = SimulatedArm(), SimulatedArm()
    tcp = asked.model.pin_model.frames[asked.model.frame_id("tcp")]
    chain = native.Chain(asked.model.pin_model)
    motion = np.empty(18)
    target = UR3_HOME + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])
    for arm in (asked, plain):
        arm.servo(target, np.zeros(6))
        arm.core.wrench[:] = [4.0, -2.0, 3.0, 0.2, -0.1, 0.3]
    for k in range(200):
        lib.arm_tcp_motion(asked.core.handle, motion.ctypes.data)
        if k % 50 == 0:
            p, R, v, w = chain.frame_motion(asked.q, asked.qd, tcp.parentJoint - 1, tcp.placement)
            assert motion.tobytes() == np.concatenate([p, R.ravel(), v, w]).tobytes()
        for arm in (asked, plain):
            arm.core.step(1e-3, True)
        assert asked.q.tobytes() == plain.q.tobytes() and asked.qd.tobytes() == plain.qd.tobytes()
    assert np.linalg.norm(asked.qd) > 0.1  # the arm moved: the velocities were not all zero
