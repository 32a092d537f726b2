"""The world's sub-steps in the compiled core (rig.native.WorldCore) against a reference in Python.

rig.world.World runs its sub-steps in C for a fixed or followed platform and a valve or pendulum (or no
object); any other object goes through the objects' interfaces (GraspCoupling.wrench, the object's
grasp_pose / grasp_twist / step) with the arm stepped alone. The reference here is that path with an object
and a coupling written in this file: `ReferenceHinge` and `ReferenceCoupling`, the Python float code that
rig.objects carried before its arithmetic moved into the core (the explicit Rz / Ry grasp frames of
Valve/Pendulum.grasp_local, _HingedBody.step_floats / _axial_torque, Pendulum.gravity_torque,
GraspCoupling.wrench_floats; rig.objects now calls world_core.c's functions), kept as the reference formula.
Both worlds then integrate the same model by independent code, and must agree to round-off over a second of
a valve turn on a moving platform (1e-9; the two differ in the order of a few operations).
"""

import math

import numpy as np
import pytest

from hil.frames import Pose
from rig import vec3
from rig.arm.sim import UR3_HOME
from rig.objects import (
    CouplingWrench,
    GraspCoupling,
    HingeState,
    Pendulum,
    PendulumParams,
    Valve,
    ValveParams,
)
from rig.world import NOMINAL_PLATFORM_POSE, FixedPlatform, FollowedPlatform, World, valve_at_tcp

H_NS = 1_000_000


class ReferenceHinge:
    """A valve or a pendulum (its pose and parameters taken from ``obj``) as rig.objects integrated it in
    Python (the module docstring's model): the grasp frame from the hinge frame and the explicit per-object
    rotation, J theta'' = a . (tau + r x f) + a . (r x m g) - b theta' - tau_c sign(theta') by the
    semi-implicit step, on Python floats. A WorldObject only (the world's path for other objects)."""

    def __init__(self, obj: Valve | Pendulum) -> None:
        self.obj = obj
        self.state = obj.state
        hinge = obj.hinge_pose()
        self.p_h, self.R_h = vec3.vec(hinge.position), vec3.mat(hinge.rotation)
        self.axis = vec3.mv(self.R_h, obj.hinge_axis_local.tolist())
        p = obj.params
        self.weight = vec3.scale(p.mass, p.gravity.tolist()) if isinstance(obj, Pendulum) else (0.0, 0.0, 0.0)

    def local(self, angle: float) -> tuple[vec3.V3, vec3.M3]:
        """hinge frame -> grasp frame: the valve frame turned about z, out by the radius along its x; the
        pivot frame turned about y, the bob at -l along the turned z."""
        c, s = math.cos(angle), math.sin(angle)
        if isinstance(self.obj, Valve):
            radius = self.obj.params.grasp_radius
            return (radius * c, radius * s, 0.0), (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
        length = self.obj.params.length
        return (-length * s, 0.0, -length * c), (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)

    def frame(self) -> tuple[vec3.V3, vec3.M3, vec3.V3]:
        p_l, R_l = self.local(self.state.angle)
        r = vec3.mv(self.R_h, p_l)
        return vec3.add(self.p_h, r), vec3.mm(self.R_h, R_l), r

    def grasp_pose(self) -> Pose:
        p, R, _ = self.frame()
        return vec3.pose(p, R)

    def grasp_twist(self) -> np.ndarray:
        w = vec3.scale(self.state.rate, self.axis)
        return np.array(vec3.cross(w, self.frame()[2]) + w)

    def step(self, dt: float, wrench: np.ndarray) -> HingeState:
        o, w, a = self.obj, wrench.tolist(), self.axis
        theta, omega, J = self.state.angle, self.state.rate, o.inertia
        r = self.frame()[2]
        rf = vec3.cross(r, w[:3])
        torque = a[0] * (w[3] + rf[0]) + a[1] * (w[4] + rf[1]) + a[2] * (w[5] + rf[2])
        torque += vec3.dot(a, vec3.cross(r, self.weight))
        implicit = 1.0 + dt * o.viscous / J
        omega_free = (omega + dt * torque / J) / implicit
        friction_limit = dt * o.coulomb / J / implicit
        stuck = abs(omega_free) <= friction_limit
        omega_new = 0.0 if stuck else omega_free - math.copysign(friction_limit, omega_free)
        theta_new = theta + dt * omega_new
        if o.limits is not None and not o.limits[0] <= theta_new <= o.limits[1]:
            theta_new, omega_new = min(max(theta_new, o.limits[0]), o.limits[1]), 0.0
        self.state = HingeState(theta_new, omega_new, stuck)
        return self.state


class ReferenceCoupling(GraspCoupling):
    """GraspCoupling's spring-damper law on Python floats, as rig.objects computed it before the core did:
    a = grasp @ rest, f = k_lin (p_tcp - p_a) + d_lin (v_tcp - v_a), tau = k_rot log(R_tcp R_a^T) +
    d_rot (w_tcp - w_grasp); on the object [f; tau + lever x f], on the tcp -[f; tau]."""

    def wrench(
        self, tcp: Pose, tcp_twist: np.ndarray, grasp: Pose, grasp_twist: np.ndarray
    ) -> CouplingWrench:
        tw, gw = tcp_twist.tolist(), grasp_twist.tolist()
        p_t, R_t, p_g, R_g = *vec3.pose_floats(tcp), *vec3.pose_floats(grasp)
        p_rest, R_rest = vec3.pose_floats(self.rest)
        lever = vec3.mv(R_g, p_rest)
        p_a, R_a = vec3.add(p_g, lever), vec3.mm(R_g, R_rest)
        v_a = vec3.add(gw[:3], vec3.cross(gw[3:], lever))
        k, d = self.k_lin, self.d_lin
        f = tuple(k * (p_t[i] - p_a[i]) + d * (tw[i] - v_a[i]) for i in range(3))
        e = vec3.rotation_vector(vec3.mmt(R_t, R_a))
        tau = tuple(self.k_rot * e[i] + self.d_rot * (tw[3 + i] - gw[3 + i]) for i in range(3))
        on_object = np.array(f + vec3.add(tau, vec3.cross(lever, f)))
        return CouplingWrench(on_object=on_object, on_tcp=-np.array(f + tau))


def platform_target(t: float) -> tuple[vec3.V3, vec3.M3]:
    """A platform set point moving in all six directions (a few cm and degrees, periods 0.3-0.5 s)."""
    p = (
        0.02 * math.sin(2 * math.pi * t / 0.5),
        0.01 * math.cos(2 * math.pi * t / 0.3),
        1.196 + 0.02 * math.sin(2 * math.pi * t / 0.4),
    )
    return p, vec3.exp3(
        (0.05 * math.sin(2 * math.pi * t / 0.45), 0.03 * math.sin(2 * math.pi * t / 0.35), 0.04)
    )


def make_world(kind: str, platform: str, python_path: bool) -> World:
    motion = FollowedPlatform(NOMINAL_PLATFORM_POSE) if platform == "followed" else FixedPlatform()
    world = World(platform=motion)
    if kind == "none":
        return world
    if kind == "valve":
        obj: Valve | Pendulum = valve_at_tcp(world)
    else:
        tcp, _ = world.tcp_in_world()
        obj = Pendulum(
            Pose(tcp.position + np.array([0.0, 0.0, 0.26]), np.eye(3)), PendulumParams(mass=2.0), 0.1
        )
    grasped = kind != "ungrasped valve"
    if not python_path:
        return World(arm=world.arm, platform=motion, obj=obj, grasped=grasped)
    reference = ReferenceHinge(obj)
    tcp, _ = world.tcp_in_world()
    grasp = ReferenceCoupling(rest=reference.grasp_pose().inverse() @ tcp)  # GraspCoupling.attach's rest
    return World(arm=world.arm, platform=motion, obj=reference, grasp=grasp, grasped=grasped)


def trajectory(world: World, seconds: float, span_ns: int) -> np.ndarray:
    """A 125 Hz joint ramp turning the wrist (and the valve), the platform's target moved every step."""
    rows = []
    v = np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.8])
    for k in range(round(seconds * 1e9 / span_ns)):
        t = world.t
        if k * span_ns % 8_000_000 < span_ns:
            world.arm.servo(UR3_HOME + v * t, v)
        if isinstance(world.platform, FollowedPlatform):
            world.platform.set_target_floats(*platform_target(t))
        world.advance_to(world.t_ns + span_ns)
        state = world.state()
        obj = world.obj.state if world.obj is not None else HingeState(0.0, 0.0)
        rows.append(
            np.concatenate(
                [
                    state.q,
                    state.qd,
                    state.tau,
                    state.wrench_tcp,
                    state.wrench_ft,
                    state.base_wrench,
                    state.tcp.position,
                    state.tcp.rotation.ravel(),
                    state.arm_base.position,
                    world.base_velocity,
                    [obj.angle, obj.rate],
                    world.platform_pose(world.t_ns).position,
                ]
            )  # fmt: skip
        )
    return np.array(rows)


@pytest.mark.parametrize(
    ("kind", "platform", "span_ns"),
    [
        ("valve", "followed", H_NS),  # the valve task's world: one sub-step per engine tick
        ("valve", "fixed", 4 * H_NS),  # several sub-steps in one call
        ("pendulum", "followed", 4 * H_NS),
        ("ungrasped valve", "followed", H_NS),
    ],
)
def test_the_core_equals_the_python_path(kind, platform, span_ns):
    native = make_world(kind, platform, python_path=False)
    python = make_world(kind, platform, python_path=True)
    assert native._native_ready() and not python._native_ready()
    got, expected = trajectory(native, 1.0, span_ns), trajectory(python, 1.0, span_ns)
    scale = np.maximum(np.abs(expected).max(axis=0), 1e-3)
    assert np.max(np.abs(got - expected) / scale) < 1e-9
    if kind == "valve":
        assert expected[-1, -5] > 0.3  # the valve turned (rad) ...
        assert np.abs(expected[:, 18:21]).max() > 1.0  # ... against the grasp's force (N)


def test_the_core_without_an_object_equals_the_python_path_with_a_free_one():
    """No object (the core) and an ungrasped object on the Python path: the same arm and platform."""
    native = make_world("none", "followed", python_path=False)
    python = make_world("ungrasped valve", "followed", python_path=True)
    got, expected = trajectory(native, 0.5, H_NS), trajectory(python, 0.5, H_NS)
    np.testing.assert_allclose(got[:, :24], expected[:, :24], rtol=0, atol=1e-9)


def test_a_new_grasp_reaches_the_core():
    """detach / attach between spans: the core follows the world's grasp (no wrench once detached; after the
    new grasp, the reference law's wrench (ReferenceCoupling) at the step's start state, in arm_base axes)."""
    world = make_world("valve", "fixed", python_path=False)
    world.arm.servo(UR3_HOME + 0.05, np.zeros(6))
    world.step(0.05)
    assert np.linalg.norm(world.arm.wrench_tcp) > 0.1
    world.detach()
    world.step(0.01)
    np.testing.assert_array_equal(world.arm.wrench_tcp, np.zeros(6))
    world.attach()
    tcp, twist = world.tcp_in_world()
    reference = ReferenceCoupling(rest=world.grasp.rest)
    coupling = reference.wrench(tcp, twist, world.obj.grasp_pose(), world.obj.grasp_twist())
    R = world.base_pose.rotation
    expected = np.concatenate([R.T @ coupling.on_tcp[:3], R.T @ coupling.on_tcp[3:]])
    world.step(0.001)
    assert np.linalg.norm(expected) > 0.1  # the arm still moves: the damper acts
    np.testing.assert_allclose(world.arm.wrench_tcp, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.3, 2.0, math.pi - 1e-3, math.pi - 1e-7, math.pi])
def test_the_core_so3_maps_equal_rig_vec3(angle):
    """The core's log and exp (used by the followed platform and the grasp) against rig.vec3's (the Python
    path's), over their branches: the small-angle series, the generic formula, the half-turn branch."""
    from rig import native

    rng = np.random.default_rng(5)
    for _ in range(5):
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        R = np.array(vec3.exp3(tuple(w)))
        np.testing.assert_array_equal(native.so3_exp(w).ravel(), R)
        np.testing.assert_allclose(
            native.so3_log(R.reshape(3, 3)), vec3.rotation_vector(tuple(R)), rtol=0, atol=1e-15
        )


class ReferenceHold:
    """The set-point ramp as hil.system's FirstOrderHold computed it in Python before it moved into the core
    (one evaluation per 1 ms tick, handed to the platform with set_target_floats): the reference of
    FollowedPlatform.ramp_to."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.a: tuple[vec3.V3, vec3.M3] | None = None
        self.b: tuple[vec3.V3, vec3.M3] | None = None
        self.t0 = 0
        self.w: vec3.V3 = (0.0, 0.0, 0.0)

    def push(self, t_ns: int, p: vec3.V3, R: vec3.M3) -> None:
        self.a = self.at(t_ns) if self.b is not None else (p, R)
        self.b, self.t0 = (p, R), t_ns
        self.w = vec3.rotation_vector(vec3.mmt(R, self.a[1]))

    def at(self, t_ns: int) -> tuple[vec3.V3, vec3.M3]:
        assert self.a is not None and self.b is not None
        s = (t_ns - self.t0) / self.period_ns
        if s >= 1.0:
            return self.b
        s = max(s, 0.0)
        (pa, Ra), pb, w = self.a, self.b[0], self.w
        p = (pa[0] + s * (pb[0] - pa[0]), pa[1] + s * (pb[1] - pa[1]), pa[2] + s * (pb[2] - pa[2]))
        return p, vec3.mm(vec3.exp3((s * w[0], s * w[1], s * w[2])), Ra)


@pytest.mark.parametrize("python_path", [False, True])
def test_the_core_s_set_point_ramp_equals_a_hold_evaluated_every_tick(python_path):
    """FollowedPlatform.ramp_to (the ramp evaluated by the core at each filter step's start) against the
    same first-order hold evaluated in Python at every 1 ms tick and set as the target (ReferenceHold, the
    code the ramp replaced): 0.6 s of a valve turn with 33 Hz set points arriving off the ms grid (applied at
    the next tick, as WorldComponent does), in the core and on the Python path. Identical to the last bit
    (the same operations in the same order)."""
    period_ns = round(1e9 / 33)
    worlds = [make_world("valve", "followed", python_path) for _ in range(2)]
    ramped, reference = worlds
    hold = ReferenceHold(period_ns)
    v = np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.8])
    rows: list[list[np.ndarray]] = [[], []]
    next_set_point = 1
    for k in range(1, 601):
        t_ns = k * H_NS
        for world, out in zip(worlds, rows, strict=True):
            world.advance_to(t_ns)
            if k % 8 == 0:
                world.arm.servo(UR3_HOME + v * world.t, v)
            out.append(np.concatenate([world.arm.q, world.arm.qd, world.base_velocity, world.arm.g_base]))
        if t_ns >= round(next_set_point * 1e9 / 33) + H_NS:  # the CAN latency: applied at the next tick
            p, R = platform_target(next_set_point / 33)
            ramped.platform.ramp_to(vec3.pose(p, R), t_ns, period_ns)
            hold.push(t_ns, p, R)
            next_set_point += 1
        if hold.b is not None:
            reference.platform.set_target_floats(*hold.at(t_ns))
            held = ramped.platform.held_target(t_ns)
            np.testing.assert_array_equal(held.position, hold.at(t_ns)[0])
            np.testing.assert_array_equal(held.rotation.ravel(), hold.at(t_ns)[1])
    assert next_set_point > 15
    got, expected = np.array(rows[0]), np.array(rows[1])
    assert np.abs(expected[:, 12:18]).max() > 0.05  # the base moves (m/s, rad/s)
    np.testing.assert_array_equal(got, expected)


def test_the_ramp_s_set_point_and_its_end():
    """held_target: the first set point taken at once; a second one reached linearly in position and along
    the geodesic in rotation (hand formula: exp(s log(R_b R_a^T)) R_a with Pinocchio), then held; set_target
    ends the ramp; a period <= 0 is refused."""
    import pinocchio as pin

    a = Pose(np.array([0.0, 0.0, 1.0]), pin.exp3(np.array([0.1, 0.0, 0.0])))
    b = Pose(np.array([0.03, -0.02, 1.01]), pin.exp3(np.array([0.1, 0.05, -0.02])))
    platform = FollowedPlatform(NOMINAL_PLATFORM_POSE)
    platform.ramp_to(a, 0, 30_000_000)
    np.testing.assert_array_equal(platform.held_target(10_000_000).position, a.position)
    platform.ramp_to(b, 30_000_000, 30_000_000)
    half = platform.held_target(45_000_000)
    np.testing.assert_allclose(half.position, 0.5 * (a.position + b.position), atol=1e-15)
    expected = pin.exp3(0.5 * pin.log3(b.rotation @ a.rotation.T)) @ a.rotation
    np.testing.assert_allclose(half.rotation, expected, atol=1e-14)
    np.testing.assert_array_equal(platform.held_target(29_000_000).position, a.position)  # before: from
    np.testing.assert_array_equal(platform.held_target(60_000_000).rotation, b.rotation)
    platform.sample(0.045)  # the state's time 45 ms: its target is the ramp's there
    np.testing.assert_allclose(platform.target.position, half.position, atol=1e-15)
    platform.set_target(a)
    assert platform.held_target(45_000_000) is a and platform.target is a
    with pytest.raises(ValueError, match="period_ns"):
        platform.ramp_to(b, 0, 0)


def test_the_core_s_platform_pose_is_the_nearest_recorded():
    """World.platform_pose (a search of the core's ring) against numpy's argmin over the recorded history
    (the oldest of equally near rows), inside and at the edges of the window; ValueError outside it."""
    world = make_world("valve", "followed", python_path=False)
    for k in range(300):  # more than the ring holds (256)
        world.platform.set_target_floats(*platform_target(k * 1e-3))
        world.step(1e-3)
    history = world._core.history()
    times = history[:, 0]
    assert times.shape[0] == 256 and times[-1] == pytest.approx(0.3)
    for t_ns in (45_000_000, 100_400_000, 100_500_000, 250_700_000, 299_999_999, 300_000_000, 309_000_000):
        row = history[int(np.argmin(np.abs(times - t_ns * 1e-9)))]
        got = world.platform_pose(t_ns)
        np.testing.assert_array_equal(got.position, row[1:4])
        np.testing.assert_array_equal(got.rotation.ravel(), row[4:13])
    for t_ns in (44_000_000 - 2, 311_000_000):
        with pytest.raises(ValueError, match="outside the recorded"):
            world.platform_pose(t_ns)


def test_the_core_s_accessors_return_arrays_of_their_own():
    """WorldCore.tcp and World.platform_pose fill one buffer each, bound once: what a caller got must not
    change when the world moves on and is read again (a Pose keeps the slices it was given). Each earlier
    result is compared with a copy taken at once, and must differ from the later one (the platform and the
    arm move: the target is not the start pose)."""
    world = make_world("valve", "followed", python_path=False)
    world.platform.set_target_floats(*platform_target(0.05))
    world.step(1e-3)
    tcp, _ = world.tcp_in_world()
    platform = world.platform_pose(world.t_ns)
    kept = (tcp.position.copy(), tcp.rotation.copy(), platform.position.copy(), platform.rotation.copy())
    for _ in range(20):
        world.step(1e-3)
    tcp_later, _ = world.tcp_in_world()
    platform_later = world.platform_pose(world.t_ns)
    earlier = (tcp.position, tcp.rotation, platform.position, platform.rotation)
    for got, saved in zip(earlier, kept, strict=True):
        np.testing.assert_array_equal(got, saved)
    assert not np.array_equal(platform_later.position, kept[2])
    assert not np.array_equal(tcp_later.position, kept[0])


def test_the_core_s_f_t_truth_equals_pinocchio_s_frames():
    """World.ft_wrench (rig.native.FtWrench) against the wrench transfer by hand with Pinocchio's frame
    placements (ArmModel.placement): f = f_c + m g, tau = tau_c + (p_t - p_s) x f_c + (c - p_s) x m g in
    arm_base axes, then rotated into the sensor's (R_s^T); in contact and without."""
    world = make_world("valve", "fixed", python_path=False)
    world.arm.servo(UR3_HOME + 0.05, np.zeros(6))
    arm, load = world.arm, world.ft_load
    for k in range(40):
        if k == 30:
            world.detach()
        world.step(1e-3)
        q = arm.q
        sensor, tcp = arm.model.placement(q, "ft_sensor"), arm.model.placement(q, "tcp")
        contact = arm.wrench_tcp
        weight = load.mass * arm.g_base
        com = sensor.rotation @ load.com + sensor.position
        force = contact[:3] + weight
        moment = (
            contact[3:]
            + np.cross(tcp.position - sensor.position, contact[:3])
            + np.cross(com - sensor.position, weight)
        )
        expected = np.concatenate([sensor.rotation.T @ force, sensor.rotation.T @ moment])
        np.testing.assert_allclose(world.ft_wrench(), expected, rtol=0, atol=1e-12)
    assert not arm.in_contact and np.linalg.norm(expected) > 1.0  # the gripper's weight alone


def test_the_object_bindings_check_their_descriptions():
    """rig.native.HingeCore / GraspCore take HINGE_DESCRIPTION / GRASP_DESCRIPTION floats and nothing else;
    a valve's description read back is the one it was made from (its pose, axis z, the grasp point at angle
    0, no weight, its parameters, no end stops)."""
    from rig import native

    with pytest.raises(ValueError, match="shape"):
        native.HingeCore(np.zeros(native.HINGE_DESCRIPTION - 1))
    with pytest.raises(ValueError, match="grasp description"):
        native.GraspCore(bytes(8 * native.GRASP_DESCRIPTION + 8))
    pose = Pose(np.array([0.1, 0.2, 0.3]))
    valve = Valve(pose, ValveParams(grasp_radius=0.04))
    axis, grasp0, weight = [0, 0, 1], [0.04, 0, 0], [0, 0, 0]
    expected = np.r_[pose.position, np.eye(3).ravel(), axis, grasp0, weight, 5e-4, 0.05, 0.02, 0, 0, 0]
    np.testing.assert_array_equal(valve.hinge_description(), expected)
