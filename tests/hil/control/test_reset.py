"""ResetPI (paper eq. (2)-(3)), the §2.2 reset example, and the chicken-head reference."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import tf2ss
from scipy.spatial.transform import Rotation

from hil.control.reset import (
    ResetPI,
    base_stabilised_reference,
    follow_base_motion,
    in_reset_band,
    rpy_matrix,
)
from hil.control.reset_example import DELAY_S, KI, KP, H, settling_time, simulate_reset_example
from hil.frames import Pose

# ----------------------------------------------------------------------------------------------------
# Independent reference for the §2.2 example: a CONTINUOUS-time simulation (scipy solve_ivp, rtol 1e-9)
# of the same loop with the dead time replaced by its (5, 6) Padé approximant (closed-form coefficients;
# |Padé(jw) e^(jwT) - 1| < 2e-13 up to w = 5 rad/s, far above the ~1.4 rad/s crossover), the integrator
# reset at the exact zero crossings of sigma = h ė + e found by solve_ivp's event finder, with
# ė = -ẏ = -u(t - T) read from the Padé state. It shares no code with the sampled ResetPI (no band, no
# filtered difference, no ring buffer). Run once it gave: PI: overshoot 10.886 %, 2 % settling 10.068 s;
# d_r = 0.8: overshoot 2.239 %, settling 3.791 s; one reset each, at t = 1.2597 s.
# ----------------------------------------------------------------------------------------------------


def _pade_delay(T: float, m: int, n: int) -> tuple[list[float], list[float]]:
    f = math.factorial
    num = [f(m + n - k) * f(m) / (f(m + n) * f(k) * f(m - k)) * (-T) ** k for k in range(m + 1)]
    den = [f(m + n - k) * f(n) / (f(m + n) * f(k) * f(n - k)) * T**k for k in range(n + 1)]
    return num[::-1], den[::-1]


def _continuous_reset_loop(d_r: float, t_end: float = 15.0) -> tuple[np.ndarray, np.ndarray, list[float]]:
    Ad, Bd, Cd, _ = tf2ss(*_pade_delay(DELAY_S, 5, 6))  # strictly proper: no feed-through
    b, c = Bd[:, 0], Cd[0]

    def rhs(_t: float, s: np.ndarray) -> np.ndarray:
        e = 1.0 - s[0]
        u = KP * e + KI * s[1]
        return np.concatenate([[c @ s[2:], e], Ad @ s[2:] + b * u])

    def sigma(_t: float, s: np.ndarray) -> float:
        return H * (-(c @ s[2:])) + (1.0 - s[0])

    sigma.terminal = True
    state, t0, ts, ys, resets = np.zeros(2 + Ad.shape[0]), 0.0, [], [], []
    while t0 < t_end:
        sol = solve_ivp(rhs, (t0, t_end), state, events=sigma, max_step=0.01, rtol=1e-9, atol=1e-12)
        ts.append(sol.t)
        ys.append(sol.y[0])
        if sol.status != 1:
            break
        t0, state = sol.t_events[0][0], sol.y_events[0][0].copy()
        state[1] *= 1.0 - d_r
        resets.append(t0)
        step_off = solve_ivp(rhs, (t0, t0 + 1e-6), state, rtol=1e-9, atol=1e-12)  # leave the event surface
        t0, state = t0 + 1e-6, step_off.y[:, -1]
    return np.concatenate(ts), np.concatenate(ys), resets


@pytest.fixture(scope="module")
def continuous() -> dict[float, tuple[float, float, list[float]]]:
    out = {}
    for d_r in (0.0, 0.8):
        t, y, resets = _continuous_reset_loop(d_r)
        out[d_r] = (float(y.max() - 1.0), settling_time(t, y), resets)
    return out


@pytest.fixture(scope="module")
def sampled() -> dict:
    return {d_r: simulate_reset_example(d_r) for d_r in (0.0, 0.8)}


def test_plain_pi_matches_the_continuous_delay_loop(sampled, continuous):
    overshoot, t_settle, _ = continuous[0.0]
    assert overshoot == pytest.approx(0.10886, abs=2e-4)  # the independent numbers, pinned
    assert sampled[0.0].overshoot() == pytest.approx(overshoot, abs=5e-4)
    assert sampled[0.0].settling_time() == pytest.approx(t_settle, abs=0.05)
    assert t_settle == pytest.approx(10.07, abs=0.05)


def test_reset_08_matches_the_continuous_reset_loop(sampled, continuous):
    overshoot, t_settle, resets = continuous[0.8]
    assert overshoot == pytest.approx(0.02239, abs=2e-4)
    assert sampled[0.8].overshoot() == pytest.approx(overshoot, abs=5e-4)
    assert sampled[0.8].settling_time() == pytest.approx(t_settle, abs=0.05)
    # one reset in both. The sampled one fires on entry into |sigma| <= gamma, which comes gamma / |sigma'|
    # before the exact zero crossing the continuous event finds (|sigma'| ~ 0.2 1/s there: ~5 ms earlier).
    assert len(sampled[0.8].reset_times) == len(resets) == 1
    assert resets[0] - 8e-3 < sampled[0.8].reset_times[0] <= resets[0]


def test_reset_cuts_the_overshoot_and_the_settling_time(sampled):
    pi, reset = sampled[0.0], sampled[0.8]
    # Fig. 3 shows the overshoot gone; this implementation leaves ~2.2 % of the PI's ~10.9 % (-79 %):
    # d_r = 0.8 keeps 20 % of the integrator at the reset. A full reset (d_r = 1) removes it (below).
    assert reset.overshoot() < 0.25 * pi.overshoot()
    assert reset.settling_time() < 0.45 * pi.settling_time()
    full = simulate_reset_example(1.0)
    assert full.overshoot() < 1e-3
    # at the reset tick k the integrator became (1 - d_r) x_(k-1), then integrated that tick's error
    k = int(round(reset.reset_times[0] / 1e-3))
    expected = 0.2 * reset.integral[k - 1] + 1e-3 * (1.0 - reset.y[k])
    assert reset.integral[k] == pytest.approx(expected, rel=1e-12)


def test_every_tick_rule_removes_the_overshoot_as_in_fig3():
    # Eq. (2) read literally (reset on every sample in B_h) keeps cutting the integrator while (e, ė) stays in
    # the band, which compounds d_r = 0.8 into a full reset: the overshoot is gone, as in Fig. 3 (the
    # d_r = 1 entry-rule response, 0.011 %, is the same curve).
    every = simulate_reset_example(0.8, reset_rule="every_tick")
    assert every.overshoot() < 5e-4
    assert len(every.reset_times) > 1000  # it keeps resetting at rest, e = ė = 0 being inside the band
    np.testing.assert_allclose(every.y, simulate_reset_example(1.0).y, atol=2e-3)


def test_entry_rule_keeps_the_integral_action_on_a_ramp():
    # Why the entry rule is the default: an integrating plant (2 ticks of delay, 125 Hz) tracking a ramp
    # (a drifting base, 0.05 m/s) needs a steady integrator x = v / k_i. Table 1's position PI. Every sample
    # in the band drains it, so the ramp error stops converging; with resets on entry it keeps converging.
    def ramp_error(rule: str) -> float:
        pi = ResetPI(20.0, 2.0, 0.7, 0.016, 1e-4, 0.008, derivative_tau=0.02, reset_rule=rule)
        y, pipe, errors = 0.0, [0.0, 0.0], []
        for k in range(10_000):
            e = 0.05 * k * 0.008 - y
            pipe.append(pi.step(np.array([e]))[0])
            y += 0.008 * pipe.pop(0)
            errors.append(abs(e))
        return float(np.mean(errors[-500:]))

    entry, every = ramp_error("entry"), ramp_error("every_tick")
    assert entry < 0.7 * every


def test_band_test_hand_case():
    # h e_dot + e = 0.15 * (-0.066) + 0.01 = 1e-4 -> inside gamma = 1e-3; e_dot = 0 -> 0.01 outside
    e, e_dot, h = np.array([0.01, 0.01]), np.array([-0.066, 0.0]), 0.15
    inside = in_reset_band(h * e_dot + e, 1e-3)
    assert inside.tolist() == [True, False]
    assert in_reset_band(-9e-4, 1e-3) and not in_reset_band(-1.1e-3, 1e-3)  # |sigma|: both signs


def test_resets_once_on_entry_not_on_every_tick_in_the_band():
    dt = 0.01
    pi = ResetPI(kp=1.0, ki=1.0, d_r=0.5, h=0.0, gamma=1e-3, dt=dt)
    for _ in range(100):
        pi.step(np.array([1.0]))
    x_before = pi.integral[0]
    assert x_before == pytest.approx(1.0)  # 100 samples of e = 1 at dt = 0.01
    for _ in range(50):
        pi.step(np.array([0.0]))  # e = 0: inside the band from here on
    assert pi.reset_count[0] == 1
    assert pi.integral[0] == pytest.approx(0.5 * x_before)


def test_resets_when_sigma_jumps_across_the_band():
    pi = ResetPI(kp=1.0, ki=1.0, d_r=1.0, h=0.0, gamma=1e-3, dt=0.01)
    for _ in range(10):
        pi.step(np.array([0.5]))
    assert pi.integral[0] > 0.0
    pi.step(np.array([-0.5]))  # sigma: +0.5 -> -0.5, never inside |sigma| <= 1e-3
    assert pi.reset_count[0] == 1
    assert pi.integral[0] == pytest.approx(0.01 * -0.5)  # reset to 0, then one sample of e = -0.5


def test_back_calculation_limits_the_integrator():
    # e = 1 held, kp = ki = 1, u_max = 0.5, T_t = kp / ki = 1: the integrator settles where
    # x' = e + (u_sat - u) / (ki T_t) = 1 + (0.5 - (1 + x)) = 0, i.e. x = 0.5 (hand computation).
    pi = ResetPI(kp=1.0, ki=1.0, d_r=0.0, h=0.0, gamma=1e-3, dt=0.01, u_max=0.5)
    for _ in range(3000):
        u = pi.step(np.array([1.0]))
    assert u[0] == 0.5
    assert pi.integral[0] == pytest.approx(0.5, rel=1e-6)


def test_filtered_derivative_of_a_ramp():
    # e = 0.3 t: the filtered difference of a ramp converges to its slope 0.3 (time constant 0.05 s)
    dt = 0.008
    pi = ResetPI(kp=1.0, ki=0.0, d_r=0.0, h=0.1, gamma=1e-4, dt=dt, derivative_tau=0.05)
    for k in range(200):
        pi.step(np.array([0.3 * k * dt]))
    assert pi.e_dot[0] == pytest.approx(0.3, rel=1e-9)


def test_channels_are_independent():
    kp, ki, d_r = np.array([20.0, 20.0, 2.0]), np.array([2.0, 2.0, 1.0]), np.array([0.7, 0.0, 0.7])
    multi = ResetPI(kp, ki, d_r, h=0.05, gamma=1e-4, dt=0.008, derivative_tau=0.02)
    singles = [
        ResetPI(kp[i], ki[i], d_r[i], h=0.05, gamma=1e-4, dt=0.008, derivative_tau=0.02) for i in range(3)
    ]
    rng = np.random.default_rng(4)
    for k in range(300):
        e = np.sin(0.05 * k + np.arange(3)) * 0.01 + rng.normal(scale=1e-4, size=3)
        u = multi.step(e)
        for i in range(3):
            assert u[i] == pytest.approx(singles[i].step(e[i : i + 1])[0], rel=1e-12, abs=1e-15)
    assert multi.reset_count.sum() > 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kp": -1.0}, "kp"),
        ({"ki": float("nan")}, "ki"),
        ({"d_r": 1.5}, "d_r"),
        ({"d_r": -0.1}, "d_r"),
        ({"gamma": 0.0}, "gamma"),
        ({"h": float("inf")}, "h"),
        ({"dt": 0.0}, "dt"),
        ({"kp": np.ones(2), "n_axes": 3}, "kp"),
        ({"u_max": -1.0}, "u_max"),
        ({"reset_rule": "crossing"}, "reset_rule"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    args = {"kp": 1.0, "ki": 1.0, "d_r": 0.5, "h": 0.1, "gamma": 1e-3, "dt": 0.01} | kwargs
    with pytest.raises(ValueError, match=name):
        ResetPI(**args)


def test_wrong_error_shape():
    pi = ResetPI(1.0, 1.0, 0.5, 0.1, 1e-3, 0.01, n_axes=3)
    with pytest.raises(ValueError, match="error"):
        pi.step(np.zeros(2))


def test_rpy_matrix_matches_pose_from_rpy():
    rng = np.random.default_rng(5)
    for _ in range(20):
        rpy = rng.uniform(-3, 3, size=3)
        np.testing.assert_allclose(rpy_matrix(rpy), Pose.from_rpy(np.zeros(3), rpy).rotation, atol=1e-14)


def test_base_stabilised_reference():
    ref = Pose(np.array([0.3, -0.1, 0.2]), Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix())
    # base lifted by 0.05 m: the world-fixed contact sits 0.05 m lower in the moved base frame
    up = base_stabilised_reference(ref, Pose(np.array([0, 0, 0.05])))
    np.testing.assert_allclose(up.position, ref.position - [0, 0, 0.05], atol=1e-15)
    np.testing.assert_allclose(up.rotation, ref.rotation, atol=1e-15)
    # general motion: equals T_NB^-1 T_NC composed with the Pose algebra
    motion = np.array([0.01, -0.02, 0.03, 0.02, -0.01, 0.05])
    expected = Pose.from_rpy(motion[:3], motion[3:]).inverse() @ ref
    got = base_stabilised_reference(ref, Pose(motion[:3], rpy_matrix(motion[3:])))
    np.testing.assert_allclose(got.matrix(), expected.matrix(), atol=1e-14)


def test_follow_base_motion_keeps_the_pose_fixed_in_the_nominal_frame():
    # The carried pose, seen from N, must not move: T_NB' carried = T_NB pose (Pose algebra, independent).
    rng = np.random.default_rng(7)
    pose = Pose(np.array([-0.3, -0.1, 0.05]), Rotation.from_rotvec([3.0, 0.1, -0.2]).as_matrix())
    for rotate in (False, True):
        a, b = rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.05, 0.05, 6)
        if not rotate:
            a[3:], b[3:] = 0.01, 0.01  # a pure translation of the base: the fast path
        before, now = Pose(a[:3], rpy_matrix(a[3:])), Pose(b[:3], rpy_matrix(b[3:]))
        carried = follow_base_motion(pose, before, now)
        np.testing.assert_allclose((now @ carried).matrix(), (before @ pose).matrix(), atol=1e-15)
    # a base lifted by 0.05 m: the pose sits 0.05 m lower in the lifted base
    lifted = follow_base_motion(pose, Pose(), Pose(np.array([0.0, 0.0, 0.05])))
    np.testing.assert_allclose(lifted.position, pose.position - [0.0, 0.0, 0.05], atol=1e-15)
    np.testing.assert_array_equal(lifted.rotation, pose.rotation)


def test_integral_values_is_the_integrator_state_as_floats():
    # the fast accessor of the tick and the array property are the same state; by hand for one sample of
    # e = (0.1, -0.2) from rest (no reset on a first sample): x = dt e = (1e-3, -2e-3)
    pi = ResetPI(kp=1.0, ki=0.5, d_r=0.7, h=0.0, gamma=1e-3, dt=0.01, n_axes=2)
    pi.step_values([0.1, -0.2])
    assert pi.integral_values() == pytest.approx([1e-3, -2e-3], rel=1e-15)
    np.testing.assert_array_equal(pi.integral, np.array(pi.integral_values()))
