"""Valve, pendulum, grasp coupling and contact detection against closed-form solutions."""

import numpy as np
import pytest

from hil.frames import Pose
from rig.objects import (
    CONTACT_THRESHOLD_N,
    ContactDetector,
    GraspCoupling,
    Pendulum,
    PendulumParams,
    Valve,
    ValveParams,
)

DT = 1e-3  # the world's 1 kHz step


def test_valve_turns_under_constant_torque_as_the_closed_form_says():
    # J w' = tau - tau_c - b w from rest (w > 0 throughout):
    # w(t) = (tau - tau_c)/b (1 - exp(-b t / J)),  theta(t) = (tau - tau_c)/b (t - J/b (1 - exp(-b t / J))).
    p = ValveParams()
    valve = Valve(Pose(), p)
    tau = 0.08
    wrench = np.r_[0, 0, 0, 0, 0, tau]
    for _ in range(500):
        state = valve.step(DT, wrench)
    t = 0.5
    w_inf = (tau - p.coulomb) / p.viscous
    tc = p.inertia / p.viscous
    np.testing.assert_allclose(state.rate, w_inf * (1 - np.exp(-t / tc)), rtol=2e-3)
    np.testing.assert_allclose(state.angle, w_inf * (t - tc * (1 - np.exp(-t / tc))), rtol=1e-2)


def test_valve_sticks_below_the_coulomb_torque_and_stops_where_friction_says():
    p = ValveParams()
    valve = Valve(Pose(), p)
    for _ in range(200):
        state = valve.step(DT, np.r_[0, 0, 0, 0, 0, 0.9 * p.coulomb])
    assert state.angle == 0.0 and state.rate == 0.0 and state.stuck
    # Spinning at w0 with no torque: w(t) = (w0 + tau_c/b) exp(-b t/J) - tau_c/b, zero at
    # t_s = J/b ln(1 + b w0 / tau_c); the angle then is (J/b) (w0 - tau_c/b ln(1 + b w0/tau_c)).
    # The stop takes 15 ms (0.6 J/b), so the first-order step is checked at dt = 0.1 ms here.
    w0, dt = 2.0, DT / 10
    valve = Valve(Pose(), p, rate=w0)
    steps = 0
    while valve.state.rate != 0.0 and steps < 10_000:
        valve.step(dt, np.zeros(6))
        steps += 1
    b, J, tc = p.viscous, p.inertia, p.coulomb
    t_stop = J / b * np.log(1 + b * w0 / tc)
    assert abs(steps * dt - t_stop) <= 2 * dt
    np.testing.assert_allclose(valve.state.angle, J / b * (w0 - tc / b * np.log(1 + b * w0 / tc)), rtol=2e-2)


def test_valve_grasp_geometry_and_rim_force():
    # A tilted valve (axis along world x) grasped on its rim: a tangential force f gives torque r f.
    axis_x = Pose(np.array([1.0, 0.0, 0.5]), np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    valve = Valve(axis_x, ValveParams(grasp_radius=0.05, coulomb=0.0), angle=np.pi / 2, rate=1.0)
    np.testing.assert_allclose(valve.axis(), [1.0, 0.0, 0.0], atol=1e-12)
    g = valve.grasp_pose()
    np.testing.assert_allclose(g.position, [1.0, 0.05, 0.5], atol=1e-12)  # valve x -> world -z, y -> world y
    np.testing.assert_allclose(valve.grasp_twist(), [0, 0, 0.05, 1.0, 0, 0], atol=1e-12)  # w x r
    assert np.isclose(valve.axial_torque(np.r_[0.0, 0.0, 2.0, 0, 0, 0]), 0.05 * 2.0)
    end_stop = Valve(Pose(), ValveParams(limits=(0.0, np.pi / 2)), angle=np.pi / 2 - 1e-4, rate=1.0)
    assert end_stop.step(DT, np.zeros(6)).angle == np.pi / 2


STIFF_GRASP = (1.0e4, 100.0)  # N/m, N s/m


def _hold_pendulum(x: float) -> tuple[float, object]:
    """Hold the bob with the grasp coupling at horizontal offset x; the settled coupling force magnitude."""
    p = PendulumParams()
    angle = -np.arcsin(x / p.length)  # +angle about +y moves the bob to -x
    pendulum = Pendulum(Pose(np.array([0.0, 0.0, 1.0])), p, angle=angle)
    tcp = pendulum.grasp_pose()
    # A stiff point grasp (no torque on the bob): this test is about the pendulum, and a stiff grasp keeps
    # the series sag small and settles within the 3 s (the compliant default, 400 N/m, settles in ~3 s).
    coupling = GraspCoupling(k_lin=STIFF_GRASP[0], d_lin=STIFF_GRASP[1], k_rot=0.0, d_rot=0.0)
    for _ in range(3000):
        w = coupling.wrench(tcp, np.zeros(6), pendulum.grasp_pose(), pendulum.grasp_twist())
        pendulum.step(DT, w.on_object)
    return float(np.linalg.norm(w.on_object[:3])), w


def test_pendulum_restoring_force_matches_m_g_x_over_l():
    # Holding the bob x = 0.05 m from equilibrium takes m g x / l to first order (paper Exp. 2: 8 kg,
    # 0.26 m -> 15.09 N): the pendulum is a spring of m g / l = 301.8 N/m along its path. The grasp spring
    # k sits in series with it and sags by F / k, so the held force is (m g x / l) / (1 + m g / (k l))
    # = 14.65 N; with a rigid grasp (k -> inf) it is m g x / l.
    m, g, l, k = 8.0, 9.81, 0.26, STIFF_GRASP[0]
    series = 1.0 / (1.0 + m * g / (k * l))
    force, w = _hold_pendulum(0.05)
    np.testing.assert_allclose(force, m * g * 0.05 / l * series, rtol=5e-3)
    np.testing.assert_allclose(force, m * g * 0.05 / l, rtol=0.04)
    assert w.on_object[0] > 0  # the bob sits at +x; gravity pulls it back, the gripper holds it out
    small, _ = _hold_pendulum(0.005)  # the slope at small x: m g / l (times the series factor)
    np.testing.assert_allclose(small / 0.005, m * g / l * series, rtol=2e-3)


def test_pendulum_small_oscillation_period():
    # T = 2 pi sqrt(l / g) for small swings, undamped.
    p = PendulumParams(damping=0.0)
    pendulum = Pendulum(Pose(), p, angle=0.02)
    crossings, previous = [], pendulum.state.angle
    for k in range(1, 3000):
        angle = pendulum.step(DT, np.zeros(6)).angle
        if previous > 0 >= angle:
            crossings.append(k * DT)
        previous = angle
    period = np.mean(np.diff(crossings))
    np.testing.assert_allclose(period, 2 * np.pi * np.sqrt(p.length / 9.81), rtol=5e-3)


def test_grasp_coupling_wrench_is_k_x_plus_d_v():
    # Offset x = (0.001, -0.002, 0.0005) m, relative velocity v = (0.01, 0, -0.02) m/s, rotation 0.01 rad
    # about z, relative rate 0.1 rad/s about x: f = k x + d v and tau = k_rot theta + d_rot w, by hand.
    c = GraspCoupling()
    grasp = Pose(np.array([0.3, 0.1, 0.2]))
    x = np.array([0.001, -0.002, 0.0005])
    v = np.array([0.01, 0.0, -0.02])
    tcp = Pose.from_rpy(grasp.position + x, np.array([0.0, 0.0, 0.01]))
    w = c.wrench(tcp, np.r_[v, 0.1, 0, 0], grasp, np.zeros(6))
    # the defaults: the gripper's compliance, 400 N/m and 20 N s/m (rig.objects.GraspCoupling)
    np.testing.assert_allclose(w.on_object[:3], 400.0 * x + 20.0 * v, rtol=1e-12)
    np.testing.assert_allclose(w.on_object[3:], [0.02 * 0.1, 0.0, 2.0 * 0.01], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(w.on_tcp, -w.on_object)
    # At the moment of grasping (attach), the coupling carries no wrench.
    attached = GraspCoupling.attach(tcp, grasp)
    rest = attached.wrench(tcp, np.zeros(6), grasp, np.zeros(6))
    np.testing.assert_allclose(rest.on_object, 0.0, atol=1e-12)


def test_valve_follows_a_turning_gripper_stably_at_1khz():
    # The tcp turns at 0.3 rad/s (pi/2 in ~5 s); the coupled valve follows with a lag set by friction
    # over the rotational stiffness ((tau_c + b w) / k_rot = 0.028 rad) and never blows up.
    valve = Valve(Pose())
    coupling = GraspCoupling()
    rate = 0.3
    for k in range(1, 5001):
        t = k * DT
        tcp = Pose.from_rpy(np.zeros(3), np.array([0.0, 0.0, rate * t]))
        w = coupling.wrench(tcp, np.r_[0, 0, 0, 0, 0, rate], valve.grasp_pose(), valve.grasp_twist())
        state = valve.step(DT, w.on_object)
    p = ValveParams()
    expected_lag = (p.coulomb + p.viscous * rate) / 2.0
    np.testing.assert_allclose(rate * 5.0 - state.angle, expected_lag, rtol=0.05)
    np.testing.assert_allclose(state.rate, rate, rtol=1e-2)


def test_contact_detector_uses_the_paper_threshold():
    assert CONTACT_THRESHOLD_N == 2.0
    detector = ContactDetector()
    assert not detector.update(np.r_[1.9, 0, 0, 0.5, 0, 0])
    assert detector.update(np.r_[0, 1.5, 1.5, 0, 0, 0])  # |f| = 2.12 N
    debounced = ContactDetector(samples=3)
    assert [debounced.update(np.r_[0, 0, 2.5]) for _ in range(3)] == [False, False, True]
    assert not debounced.update(np.zeros(3))


def test_invalid_parameters_raise_value_errors_naming_them():
    with pytest.raises(ValueError, match="inertia"):
        ValveParams(inertia=0.0)
    with pytest.raises(ValueError, match="mass"):
        PendulumParams(mass=-1.0)
    with pytest.raises(ValueError, match="k_lin"):
        GraspCoupling(k_lin=np.nan)
    with pytest.raises(ValueError, match="wrench"):
        Valve(Pose()).step(DT, np.r_[np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="dt"):
        Valve(Pose()).step(0.0, np.zeros(6))


def test_rotation_vector_matches_scipy():
    from scipy.spatial.transform import Rotation

    from hil.frames import rotation_vector

    rng = np.random.default_rng(2)
    for angle in [0.0, 1e-8, 1e-3, 0.5, 2.0, np.pi - 1e-3]:
        axis = rng.normal(size=3)
        rv = axis / np.linalg.norm(axis) * angle
        np.testing.assert_allclose(rotation_vector(Rotation.from_rotvec(rv).as_matrix()), rv, atol=1e-9)


def test_pendulum_grasp_frame_and_gravity_step_by_hand():
    # A tilted pivot frame; the grasp frame is the pivot frame turned by the angle about its y,
    # Ry = [[c, 0, s], [0, 1, 0], [-s, 0, c]], at the bob (-l s, 0, -l c); its twist is w x r with w = rate a.
    # One step from rate 0, no wrench, no damping: J w' = a . (r x m g) = -m g l sin(angle) for an upright
    # pivot, so w = -dt g sin(angle) / l and angle' = angle + dt w (the semi-implicit step).
    pivot = Pose.from_rpy(np.array([0.1, -0.2, 1.0]), np.array([0.3, 0.0, 0.0]))
    p = PendulumParams(damping=0.0)
    angle, rate = 0.4, 0.7
    pendulum = Pendulum(pivot, p, angle=angle, rate=rate)
    c, s = np.cos(angle), np.sin(angle)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    r = pivot.rotation @ np.array([-p.length * s, 0.0, -p.length * c])
    got = pendulum.grasp_pose()
    np.testing.assert_allclose(got.rotation, pivot.rotation @ Ry, atol=1e-15)
    np.testing.assert_allclose(got.position, pivot.position + r, atol=1e-15)
    axis = pivot.rotation[:, 1]
    np.testing.assert_allclose(pendulum.axis(), axis, atol=1e-15)
    twist = np.r_[np.cross(rate * axis, r), rate * axis]
    np.testing.assert_allclose(pendulum.grasp_twist(), twist, atol=1e-15)

    upright = Pendulum(Pose(np.array([0.0, 0.0, 1.0])), p, angle=angle)
    state = upright.step(DT, np.zeros(6))
    w = -DT * 9.81 * np.sin(angle) / p.length
    np.testing.assert_allclose([state.rate, state.angle], [w, angle + DT * w], rtol=1e-12)
    assert not state.stuck


def test_one_valve_step_by_hand_friction_and_end_stops():
    # The module docstring's step with viscous b implicit and the Coulomb impulse: from rate w under torque
    # tau, w_free = (w + dt tau / J) / (1 + dt b / J), the friction's largest change
    # dw_c = dt tau_c / J / (1 + dt b / J); w' = w_free - sign(w_free) dw_c unless |w_free| <= dw_c (stuck,
    # w' = 0); angle' = angle + dt w'. An end stop clamps the angle and zeroes the rate.
    p = ValveParams()
    J, b, tc = p.inertia, p.viscous, p.coulomb
    for w, tau in ((0.5, 0.08), (-0.5, 0.02), (0.0, 0.03)):
        valve = Valve(Pose(), p, angle=0.2, rate=w)
        state = valve.step(DT, np.r_[0, 0, 0, 0, 0, tau])
        implicit = 1 + DT * b / J
        free, dw = (w + DT * tau / J) / implicit, DT * tc / J / implicit
        expected = 0.0 if abs(free) <= dw else free - np.sign(free) * dw
        assert state.stuck == (abs(free) <= dw)
        np.testing.assert_allclose([state.rate, state.angle], [expected, 0.2 + DT * expected], rtol=1e-12)
    assert Valve(Pose(), p, angle=0.2).step(DT, np.r_[0, 0, 0, 0, 0, 0.03]).stuck  # 0.03 < tau_c: held
    low = Valve(Pose(), ValveParams(limits=(0.0, 1.0)), angle=1e-5, rate=-1.0).step(DT, np.zeros(6))
    assert low.angle == 0.0 and low.rate == 0.0
    # the torque of a rim force about the axis is the radius times its tangential part: a . (r x f)
    rim = Valve(Pose(), ValveParams(grasp_radius=0.05), angle=np.pi / 2)  # grasp point at (0, 0.05, 0)
    assert rim.axial_torque(np.r_[-3.0, 0.0, 0.0, 0, 0, 0.01]) == pytest.approx(0.05 * 3.0 + 0.01, rel=1e-15)


def test_objects_and_couplings_copy_and_follow_a_new_pose():
    # A copy (deepcopy, pickle) carries its own core, made again from the description: the same numbers.
    import copy
    import pickle

    valve = Valve(Pose(np.array([0.1, 0.0, 0.0])), ValveParams(grasp_radius=0.05), angle=0.3, rate=0.2)
    coupling = GraspCoupling(rest=Pose(np.array([0.0, 0.001, 0.0])))
    tcp = Pose(np.array([0.1, 0.05, 0.002]))
    wrench = coupling.wrench(tcp, np.zeros(6), valve.grasp_pose(), valve.grasp_twist())
    for make in (copy.deepcopy, lambda x: pickle.loads(pickle.dumps(x))):
        v, c = make(valve), make(coupling)
        w = c.wrench(tcp, np.zeros(6), v.grasp_pose(), v.grasp_twist())
        np.testing.assert_array_equal(w.on_object, wrench.on_object)
        assert v.step(DT, w.on_object) == copy.deepcopy(valve).step(DT, w.on_object)
    # a valve moved to a new pose: its grasp frame moves with it
    valve.pose = Pose(np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(valve.grasp_pose().position, [0.05 * np.cos(0.3), 1.0 + 0.05 * np.sin(0.3), 0])
    with pytest.raises(ValueError, match="twists"):
        coupling.wrench(tcp, np.zeros(5), valve.grasp_pose(), valve.grasp_twist())
    with pytest.raises(ValueError, match="wrench"):
        valve.axial_torque(np.zeros(3))
