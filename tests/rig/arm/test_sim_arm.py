"""The simulated UR3 (rig/arm/sim.py): servoJ tracking, holding under gravity, static contact, energy."""

import numpy as np
import pinocchio as pin
import pytest
from scipy import signal

from rig.arm.interface import Arm, ServoJParams
from rig.arm.sim import UR3_HOME, JointLoopParams, ServoJTracker, SimulatedArm

H = 0.001  # world step (s)
T = 0.008  # servoJ time on a CB3
G = np.array([0.0, 0.0, -9.81])


def settle(arm: SimulatedArm, seconds: float, wrench: np.ndarray | None = None) -> None:
    for _ in range(int(round(seconds / H))):
        arm.step(H, wrench)


def test_simulated_arm_is_an_arm():
    arm = SimulatedArm()
    assert isinstance(arm, Arm) and arm.is_connected
    # read: at t = 0 the arm stands at its start configuration, at rest
    state = arm.read()
    assert state.t == 0.0 and np.array_equal(state.q, UR3_HOME) and not np.any(state.qd)
    # servo: a set point 0.02 rad away on the base joint, streamed every 8 ms for ~0.5 s, is reached (servoJ
    # follows positions; the settling time of its reference is a few lookahead times, 0.05 s)
    target = UR3_HOME + np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(63):
        arm.servo(target, np.zeros(6))
        settle(arm, T)
    state = arm.read()
    assert state.t == pytest.approx(63 * T)
    np.testing.assert_allclose(state.q, target, atol=5e-5)
    # stop: moving at speed v towards a far set point, servoStop decelerates at stop_deceleration (3 rad/s^2)
    # to rest: it comes to rest having run about v^2 / (2 a) further (the joint loop's lag adds a few %)
    for _ in range(10):
        arm.servo(UR3_HOME + np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(6))
        settle(arm, T)
    moving = arm.read()
    arm.stop()
    settle(arm, 2.0)
    stopped = arm.read()
    assert np.all(np.abs(stopped.qd) < 1e-3)
    v = moving.qd[0]
    assert stopped.q[0] - moving.q[0] == pytest.approx(v * v / (2 * arm.stop_deceleration), rel=0.1)


def test_tracker_step_response_matches_the_second_order_filter():
    """servoJ reference = G / (s^2 + G L s + G) applied to the linearly interpolated set point (module doc).
    Expected: scipy.signal.lsim of that transfer function, on the same interpolated input."""
    params = ServoJParams(time=T, lookahead=0.1, gain=300.0)
    tracker = ServoJTracker(np.zeros(6), params, qd_max=np.full(6, 10.0))
    step = 0.05  # rad, small enough for the speed clamp never to act
    tracker.command(np.full(6, step))
    n = 600
    t = np.arange(1, n + 1) * H
    got = np.empty(n)
    for k in range(n):
        tracker.update(H)
        got[k] = tracker.q_r[0]
    u = step * np.minimum(t / T, 1.0)
    system = signal.lti([params.gain], [1.0, params.gain * params.lookahead, params.gain])
    _, expected, _ = signal.lsim(system, u, t, interp=True)
    assert np.max(np.abs(got - expected)) < 0.01 * step  # 1 % of the step: the h = 1 ms discretisation
    # damping ratio L sqrt(G) / 2 = 0.87: overshoot exp(-pi z / sqrt(1 - z^2)) = 0.5 %
    assert got.max() == pytest.approx(step * 1.005, abs=0.002 * step)


def test_arm_tracks_a_ramp_with_the_lag_of_lookahead_plus_servo_time():
    """A ramp streamed at 125 Hz: the interpolation lags one servo time T, the filter's velocity-error
    constant is the lookahead L (1 - H(s) = s (s + G L) / (s^2 + G L s + G) -> e = v L); so the arm lags
    T + L = 0.108 s for UR's documented defaults (L = 0.1 s, gain 300), to the 1 ms discretisation."""
    arm = SimulatedArm(servo=ServoJParams(lookahead=0.1, gain=300.0))
    v = np.array([0.2, -0.2, 0.2, 0.3, -0.3, 0.5])
    steps = 2000
    for k in range(steps):
        if k % 8 == 0:
            arm.servo(UR3_HOME + v * k * H, v)
        arm.step(H)
    lag = (UR3_HOME + v * arm.t - arm.q) / v
    assert lag == pytest.approx(np.full(6, T + 0.1), abs=3 * H)
    # the joint loop follows its reference tightly: within 1 ms of travel
    assert np.all(np.abs(arm.q - arm.tracker.q_r) < np.abs(v) * H * 1.5)


def test_pd_servo_without_feedforward_sags_by_kp_inverse_g():
    """PD joint loop, no gravity feed-forward: the static balance Kp (q_r - q) = g(q) is exact and the sag
    is ~ Kp^-1 g(q0) (first order, the model's gravity at the start)."""
    arm = SimulatedArm(joint_loop=JointLoopParams(gravity_feedforward=False, integral_hz=0.0))
    settle(arm, 3.0)
    np.testing.assert_allclose(arm.kp * (UR3_HOME - arm.q), arm.model.gravity(arm.q), atol=1e-6)
    sag = arm.q - UR3_HOME
    np.testing.assert_allclose(sag, -arm.model.gravity(UR3_HOME) / arm.kp, rtol=0.05, atol=1e-6)
    assert np.max(np.abs(sag)) > 1e-4  # the sag is there (the shoulder carries ~11 N m)
    assert np.max(np.abs(arm.qd)) < 1e-6


def test_servo_holds_position_under_gravity_without_feedforward():
    """The default PID joint loop without the gravity feed-forward: the integral (corner 0.75 Hz) takes up
    g(q0) and the arm returns to its commanded position; the servo torque is then the gravity torque g(q0)."""
    arm = SimulatedArm(joint_loop=JointLoopParams(gravity_feedforward=False))
    settle(arm, 0.05)
    assert np.max(np.abs(arm.q - UR3_HOME)) > 1e-4  # it first sags ...
    settle(arm, 3.0)
    np.testing.assert_allclose(arm.q, UR3_HOME, atol=1e-7)  # ... then holds
    np.testing.assert_allclose(arm.read().tau, arm.model.gravity(UR3_HOME), atol=1e-5)


def test_static_contact_gives_jt_f_and_the_base_wrench_balances():
    """A constant wrench of the environment on the tcp, arm held by its servo. At rest:
    joint torques tau = g(q) - J^T w (virtual work), and the base carries the arm's weight and the wrench:
    f_b = [M g + f; c x M g + p_tcp x f + tau_w] with M = sum of the link masses (UR3 data: 2.0 + 3.42 +
    1.26 + 0.8 + 0.8 + 0.35 kg) + the tool, c the centre of mass from the link placements."""
    arm = SimulatedArm()
    w = np.array([5.0, -3.0, 8.0, 0.2, -0.1, 0.3])
    settle(arm, 3.0, w)
    state = arm.read()
    assert np.max(np.abs(state.qd)) < 1e-6
    J = arm.model.jacobian(state.q, "tcp")
    np.testing.assert_allclose(state.tau, arm.model.gravity(state.q) - J.T @ w, atol=1e-6)
    np.testing.assert_allclose(state.wrench_tcp, w)

    mass = 2.0 + 3.42 + 1.26 + 0.8 + 0.8 + 0.35 + arm.model.tool.mass
    pm, data = arm.model.pin_model, arm.model.pin_model.createData()
    pin.forwardKinematics(pm, data, state.q)
    links = range(1, pm.njoints)
    c = sum(pm.inertias[i].mass * data.oMi[i].act(pm.inertias[i].lever) for i in links) / mass
    p = arm.tcp_pose().position
    expected = np.concatenate([mass * G + w[:3], np.cross(c, mass * G) + np.cross(p, w[:3]) + w[3:]])
    np.testing.assert_allclose(arm.base_wrench(), expected, atol=1e-6)


def test_base_acceleration_enters_as_effective_gravity():
    """The base accelerating up at a: the arm at rest weighs M (g + a) on it (d'Alembert)."""
    arm = SimulatedArm()
    settle(arm, 1.0)
    a_up = 2.0
    arm.set_base_gravity(G - np.array([0.0, 0.0, a_up]))
    settle(arm, 3.0)
    mass = arm.model.total_mass
    assert arm.base_wrench()[2] == pytest.approx(-mass * (9.81 + a_up), rel=1e-6)


def test_torques_are_clipped_to_the_joint_limits():
    arm = SimulatedArm()
    settle(arm, 0.2, np.array([0.0, 0.0, 500.0, 0.0, 0.0, 0.0]))  # far beyond what a UR3 can hold
    assert np.all(np.abs(arm.read().tau) <= arm.model.tau_max + 1e-12)
    assert np.any(np.isclose(np.abs(arm.read().tau), arm.model.tau_max))


def test_stop_decelerates_to_rest():
    arm = SimulatedArm(stop_deceleration=3.0)
    v = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.6])
    for k in range(1000):
        if k % 8 == 0:
            arm.servo(UR3_HOME + v * k * H, v)
        arm.step(H)
    arm.stop()
    settle(arm, 0.2)  # 0.6 rad/s at 3 rad/s^2 stops the reference within 0.2 s
    assert arm.tracker.stopped
    settle(arm, 0.3)
    assert abs(arm.qd[5]) < 1e-3


def passive_energy_drift(h: float, seconds: float) -> tuple[float, float]:
    """Largest |E - E0| and largest kinetic energy of the limp arm swinging under gravity."""
    q0 = np.array([0.0, np.pi / 2, 0.0, 0.0, 0.0, 0.0]) + 0.2 * np.array([0.3, 0.4, -0.5, 0.6, 0.5, 0.2])
    arm = SimulatedArm(q0=q0, joint_loop=JointLoopParams(enabled=False))
    pm, data = arm.model.pin_model, arm.model.pin_model.createData()

    def energy() -> tuple[float, float]:
        kinetic = pin.computeKineticEnergy(pm, data, arm.q, arm.qd)
        return kinetic + pin.computePotentialEnergy(pm, data, arm.q), kinetic

    e0, _ = energy()
    drift, kinetic_max = 0.0, 0.0
    for _ in range(int(round(seconds / h))):
        arm.step(h)
        assert np.all((arm.q > arm.model.q_min) & (arm.q < arm.model.q_max))  # no hard stop
        e, kinetic = energy()
        drift, kinetic_max = max(drift, abs(e - e0)), max(kinetic_max, kinetic)
    return drift, kinetic_max


def test_passive_arm_energy_drift_is_bounded_and_first_order():
    """Limp joints, gravity, no input: E = T + V (Pinocchio's kinetic and potential energy, independent of
    ABA) stays within 5 % of the largest kinetic energy over 3 s at 1 kHz, and the drift halves with h
    (semi-implicit Euler is first order; a model error would not shrink)."""
    drift, kinetic_max = passive_energy_drift(H, 3.0)
    assert kinetic_max > 1.0  # it really swung
    assert drift < 0.05 * kinetic_max
    drift_half, _ = passive_energy_drift(H / 2, 3.0)
    assert drift_half < 0.65 * drift


@pytest.mark.parametrize(
    ("q_cmd", "qd_cmd", "message"),
    [
        (np.full(6, np.nan), np.zeros(6), "q_cmd must be finite"),
        (UR3_HOME, np.array([0.0, np.inf, 0, 0, 0, 0]), "qd_cmd must be finite"),
        (UR3_HOME, np.full(6, 10.0), "qd_cmd exceeds"),  # over the speed limits
        (np.full(5, 0.0), np.zeros(6), r"q_cmd must have shape \(6,\)"),
        (list(UR3_HOME), [0.0] * 5, r"qd_cmd must have shape \(6,\)"),
        (UR3_HOME + np.array([0.0, 0.0, 4.0, 0.0, 0.0, 0.0]), np.zeros(6), "outside the joint limits"),
    ],
)
def test_bad_commands_are_refused(q_cmd, qd_cmd, message):
    """The C call's checks (rig.native.servoj_command) refuse what the Python checks name, and leave the
    tracker as it was."""
    arm = SimulatedArm()
    before = arm.tracker.state.copy()
    with pytest.raises(ValueError, match=message):
        arm.servo(q_cmd, qd_cmd)
    np.testing.assert_array_equal(arm.tracker.state, before)
    settle(arm, 0.05)
    np.testing.assert_allclose(arm.tracker.q_r, UR3_HOME)


def test_a_command_restarts_the_interpolation_from_the_interpolated_target():
    """servoJ's command (rig.native.servoj_command): start = start + min(elapsed / time, 1) (goal - start)
    (numpy, by hand), goal = the command, elapsed 0, not stopping; a list command is accepted as an array."""
    arm = SimulatedArm()
    tracker = arm.tracker
    first, second = UR3_HOME + 0.01, UR3_HOME - 0.02
    arm.servo(first, np.zeros(6))
    for _ in range(3):
        arm.step(1e-3)
    n = 6
    start, goal, elapsed = tracker.state[2 * n : 3 * n].copy(), tracker.state[3 * n : 4 * n].copy(), 3e-3
    assert tracker.state[4 * n] == pytest.approx(elapsed)
    expected_start = start + min(tracker.state[4 * n] / arm.servo_params.time, 1.0) * (goal - start)
    arm.servo(list(second), [0.0] * 6)
    np.testing.assert_array_equal(tracker.state[2 * n : 3 * n], expected_start)
    np.testing.assert_array_equal(tracker.state[3 * n : 4 * n], second)
    assert tracker.state[4 * n] == 0.0 and tracker.state[4 * n + 1] == 0.0
    np.testing.assert_array_equal(arm.qd_cmd, np.zeros(6))


@pytest.mark.parametrize(("kwargs", "name"), [({"lookahead": 0.01}, "lookahead"), ({"gain": 50.0}, "gain")])
def test_servo_parameters_are_checked(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ServoJParams(**kwargs)


def test_a_command_clamped_at_the_speed_limit_is_accepted():
    """A controller clamping qd to the limits hands over values within round-off of them."""
    arm = SimulatedArm()
    arm.servo(UR3_HOME, -arm.model.qd_max * (1.0 + 1e-12))
    np.testing.assert_allclose(arm.qd_cmd, -arm.model.qd_max)


class PinocchioReferenceArm:
    """The simulated arm's step (module doc of rig.arm.sim) written out on numpy with Pinocchio's ABA: the
    independent reference of the compiled core. servoJ's filter, the PID + gravity feed-forward joint loop,
    the implicit damping as Pinocchio's armature, semi-implicit Euler."""

    def __init__(self, arm: SimulatedArm) -> None:
        self.model, self.data = arm.model.pin_model, arm.model.pin_model.createData()
        self.cmodel, self.cdata = arm.controller_model.pin_model, arm.controller_model.pin_model.createData()
        self.tcp_frame = self.model.frames[arm.model.frame_id("tcp")]
        self.kp, self.kd, self.ki = arm.kp, arm.kd, arm.ki
        self.tau_max, self.q_min, self.q_max = arm.model.tau_max, arm.model.q_min, arm.model.q_max
        self.qd_max, self.servo = arm.model.qd_max, arm.servo_params
        self.q, self.qd, self.e = arm.q, np.zeros(6), np.zeros(6)
        self.q_r, self.qd_r, self.start, self.goal, self.elapsed = arm.q, np.zeros(6), arm.q, arm.q, T

    def command(self, q_cmd: np.ndarray) -> None:
        s = min(self.elapsed / self.servo.time, 1.0)
        self.start, self.goal, self.elapsed = self.start + s * (self.goal - self.start), q_cmd.copy(), 0.0

    def step(self, h: float, wrench: np.ndarray) -> None:
        p = self.servo
        self.elapsed += h
        q_i = self.start + min(self.elapsed / p.time, 1.0) * (self.goal - self.start)
        qd_r = self.qd_r + h * p.gain * (q_i - (self.q_r + p.lookahead * self.qd_r))
        self.qd_r = np.clip(qd_r, -self.qd_max, self.qd_max)
        self.q_r = self.q_r + h * self.qd_r
        bound = self.tau_max / self.ki
        self.e = np.clip(self.e + h * (self.q_r - self.q), -bound, bound)
        g = pin.computeGeneralizedGravity(self.cmodel, self.cdata, self.q)
        tau = self.kp * (self.q_r - self.q) + self.kd * (self.qd_r - self.qd) + self.ki * self.e + g
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        self.model.armature = np.where(np.abs(tau) >= self.tau_max, 0.0, h * self.kd)
        pin.forwardKinematics(self.model, self.data, self.q)
        j = self.tcp_frame.parentJoint
        R = self.data.oMi[j].rotation
        fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            fext.append(pin.Force.Zero())
        # [f; tau] at the tcp in arm_base axes -> the tcp joint's axes, the moment moved to its origin
        fext[j] = pin.SE3(R.T, self.tcp_frame.placement.translation).act(pin.Force(wrench))
        qdd = pin.aba(self.model, self.data, self.q, self.qd, tau, fext)
        self.qd = self.qd + h * qdd
        self.q = self.q + h * self.qd
        stopped = (self.q < self.q_min) | (self.q > self.q_max)
        self.q, self.qd = np.clip(self.q, self.q_min, self.q_max), np.where(stopped, 0.0, self.qd)


def test_a_second_of_valve_turning_matches_the_pinocchio_reference():
    """The arm grasping the valve at its rim in the world while a 125 Hz ramp turns the wrist: the valve's
    contact wrench of every step is recorded, then a fresh SimulatedArm (the compiled core) and
    `PinocchioReferenceArm` (Pinocchio's ABA) are stepped 1 s with the same commands and wrenches: their
    joint trajectories agree to 1e-9 (they differ by round-off only)."""
    from rig.world import World, valve_at_tcp

    world = World(obj=valve_at_tcp(World()))
    v = np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.8])
    commands, wrenches = {}, []
    for k in range(1000):
        if k % 8 == 0:
            commands[k] = UR3_HOME + v * k * H
            world.arm.servo(commands[k], v)
        world.step(H)
        wrenches.append(world.arm.wrench_tcp.copy())
    assert np.max(np.abs(np.array(wrenches)[:, :3])) > 1.0  # the valve pushed back (N)
    assert world.obj.state.angle > 0.3  # and turned (rad)

    arm = SimulatedArm()
    reference = PinocchioReferenceArm(arm)
    worst = 0.0
    for k, wrench in enumerate(wrenches):
        if k in commands:
            arm.servo(commands[k], v)
            reference.command(commands[k])
        arm.step(H, wrench)
        reference.step(H, wrench)
        worst = max(worst, np.max(np.abs(arm.q - reference.q)), np.max(np.abs(arm.qd - reference.qd)) * H)
    assert worst < 1e-9
    np.testing.assert_allclose(arm.q, world.arm.q, atol=1e-12)  # the world's closed loop was the same arm
