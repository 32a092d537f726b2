"""Reset PI control with a variable reset band (paper §2.2, eq. (2)-(3); Villaverde et al. 2011, Baños &
Barreiro 2012), and the chicken-head stabilisation that embeds the measured base motion in its
reference.

One channel per axis (per-axis parameter arrays, one step for all channels). Each channel is a PI whose
integrator state is partially reset::

    x' = e + (u_sat - u) / (k_i T_t)      outside the band           (eq. (2), top; back-calculation term)
    x+ = (1 - d_r) x                      on entering the band B_h   (eq. (2), middle: A_p = diag(1 - d_r))
    u  = k_p e + k_i x                    then clipped to +-u_max    (eq. (2), bottom: C_r = k_i, D_r = k_p)

Reset rule (the choice eq. (2) leaves open in discrete time). By default (``reset_rule="entry"``) a
channel resets on the tick its band test sigma = h ė + e first holds (entry into B_h), and also on a
tick where sigma changed sign since the previous tick without a sample landing inside the band (the band
is only 2 gamma wide — 2e-3 in §2.2 — so at a finite sample rate sigma usually jumps across it; this is
the crossing the continuous-time system would see). It does not reset on every tick spent in the band:
near equilibrium (e, ė) stays in B_h for many ticks, and repeated partial resets would drain the
integrator geometrically ((1 - d_r)^n), i.e. remove the integral action exactly where it has to hold a
steady-state effort (a drifting base: tests/hil/control/test_reset.py shows the ramp error converging
with resets on entry and stalling with resets on every tick). ``reset_rule="every_tick"`` is eq. (2)
read literally (reset whenever (e, ė) is in B_h): in the §2.2 example it compounds d_r = 0.8 into a full
reset and removes the overshoot, as Fig. 3 shows; the entry rule leaves 2.2 % (from the PI's 10.9 %).
Since h ė + e ≈ e(t + h), the band test is a zero-crossing test of the error predicted h seconds ahead:
with h equal to the loop delay the integrator is cut as the output will reach the reference, which is
what removes the overshoot of an integrating process with dead time.

ė is estimated from the error samples by a filtered difference: a first-order low-pass (time constant
``derivative_tau``, exact discretisation a = exp(-dt / tau)) of (e_k - e_(k-1)) / dt, started at 0.

Anti-windup is back-calculation (Åström & Hägglund): while the output is clipped to ``u_max`` the
integrator is driven back with (u_sat - u) / (k_i T_t); the tracking time T_t defaults to the integral
time k_p / k_i.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hil.control._validate import per_axis, positive_scalar
from hil.frames import Pose
from rig import vec3

Vec = NDArray[np.float64]


RESET_RULES = ("entry", "every_tick")


def in_reset_band(sigma: Vec | float, gamma: Vec | float) -> NDArray[np.bool_] | bool:
    """Paper eq. (3): membership of (e, ė) in the variable reset band B_h = {|h ė + e| <= gamma}, given
    the band variable ``sigma`` = h ė + e (the caller forms it once: the reset rule also tests its sign).

    Elementwise on arrays, or on plain floats (builtin abs: no numpy call on the per-channel path).
    """
    return abs(sigma) <= gamma


class ResetPI:
    """Paper eq. (2): a PI with partial reset of its integrator in the variable reset band of eq. (3).

    Parameters are scalars (same for every axis) or (n_axes,) arrays:
    kp, ki >= 0; d_r in [0, 1] (0: plain PI, 1: full Clegg reset); h >= 0 [s] (h = 0 resets at the zero
    crossings of e); gamma > 0 (band half-width, units of e); u_max > 0 (output limit, inf: none);
    tracking_time > 0 [s] (back-calculation; default k_p / k_i, or 1 s when k_p = 0).
    dt > 0 [s] is the fixed sample time, derivative_tau >= 0 [s] the time constant of the ė filter.
    reset_rule: "entry" (default; see the module doc) or "every_tick" (eq. (2) read literally: reset on
    every sample inside B_h, plus band jumps; drains the integrator while (e, ė) stays in the band).
    """

    def __init__(
        self,
        kp: ArrayLike,
        ki: ArrayLike,
        d_r: ArrayLike,
        h: ArrayLike,
        gamma: ArrayLike,
        dt: float,
        *,
        n_axes: int | None = None,
        derivative_tau: float = 0.0,
        u_max: ArrayLike = np.inf,
        tracking_time: ArrayLike | None = None,
        reset_rule: str = "entry",
    ) -> None:
        if n_axes is None:
            n_axes = max((np.size(v) for v in (kp, ki, d_r, h, gamma, u_max)), default=1)
        if not isinstance(n_axes, int) or n_axes < 1:
            raise ValueError(f"n_axes must be a positive integer, got {n_axes!r}")
        self.n_axes = n_axes
        self.kp = per_axis("kp", kp, n_axes, minimum=0.0)
        self.ki = per_axis("ki", ki, n_axes, minimum=0.0)
        self.d_r = per_axis("d_r", d_r, n_axes, minimum=0.0, maximum=1.0)
        self.h = per_axis("h", h, n_axes, minimum=0.0)
        self.gamma = per_axis("gamma", gamma, n_axes, minimum=0.0, strict_minimum=True)
        self.u_max = per_axis("u_max", u_max, n_axes, minimum=0.0, strict_minimum=True, allow_inf=True)
        self.dt = positive_scalar("dt", dt)
        tau = float(derivative_tau)
        if not math.isfinite(tau) or tau < 0.0:
            raise ValueError(f"derivative_tau must be finite and >= 0, got {derivative_tau!r}")
        self.derivative_tau = tau
        if reset_rule not in RESET_RULES:
            raise ValueError(f"reset_rule must be one of {RESET_RULES}, got {reset_rule!r}")
        self.reset_rule = reset_rule
        self._every_tick = reset_rule == "every_tick"
        has_integral = self.ki > 0.0
        safe_ki = np.where(has_integral, self.ki, 1.0)
        if tracking_time is None:
            tracking_time = np.where(has_integral & (self.kp > 0.0), self.kp / safe_ki, 1.0)
        self.tracking_time = per_axis(
            "tracking_time", tracking_time, n_axes, minimum=0.0, strict_minimum=True
        )
        self._keep = 1.0 - self.d_r  # the diagonal of A_p
        self._filter_a = math.exp(-self.dt / tau) if tau > 0.0 else 0.0
        self._difference_gain = (1.0 - self._filter_a) / self.dt  # the ė filter's gain on the difference
        # back-calculation gain 1 / (k_i T_t); 0 where there is no integral action
        self._aw_gain = np.where(has_integral, 1.0 / (safe_ki * self.tracking_time), 0.0)
        # The per-sample update runs on Python floats, one channel at a time: for the 1-6 channels of a
        # controller this is several times faster than numpy, whose ~1 us per call dominates 3-vectors
        # (measured: 39 us -> ~8 us a step for 3 channels). The parameters are kept as arrays too.
        self._channels = [
            (float(a), float(b), float(c), float(d), float(f), float(g), float(k))
            for a, b, c, d, f, g, k in zip(
                self.kp, self.ki, self._keep, self.h, self.gamma, self.u_max, self._aw_gain, strict=True
            )
        ]
        self.clear()

    def clear(self) -> None:
        """Zero the integrator and the ė filter; the next step starts a fresh band history (no reset)."""
        n = self.n_axes
        self._x = [0.0] * n  # x of eq. (2)
        self._e_dot = [0.0] * n  # the filtered ė used by the band test
        self._e_prev: list[float] | None = None
        self._sigma_prev = [0.0] * n
        self._in_band_prev = [False] * n
        self._reset = [False] * n
        self._count = [0] * n

    @property
    def integral(self) -> Vec:
        """The integrator states x (n_axes,)."""
        return np.array(self._x)

    def integral_values(self) -> list[float]:
        """x (n_axes,) as the internal list (the tick's fast path; do not modify)."""
        return self._x

    @property
    def e_dot(self) -> Vec:
        """The filtered error derivatives ė (n_axes,) used by the last band test."""
        return np.array(self._e_dot)

    @property
    def reset_mask(self) -> NDArray[np.bool_]:
        """Which channels were reset on the last step."""
        return np.array(self._reset, dtype=bool)

    @property
    def reset_count(self) -> NDArray[np.int64]:
        """How many resets each channel has had since the last clear()."""
        return np.array(self._count, dtype=np.int64)

    def step(self, error: Vec) -> Vec:
        """One sample: the error e_k (n_axes,) in, the control output u_k (n_axes,) out."""
        e = np.asarray(error, dtype=np.float64)
        if e.shape != (self.n_axes,):
            raise ValueError(f"error must have shape ({self.n_axes},), got {e.shape}")
        return np.array(self.step_values(e.tolist()))

    def step_values(self, errors: Sequence[float]) -> list[float]:
        """``step`` on a sequence of n_axes floats, returning a list (the fast path of a 125 Hz tick)."""
        if len(errors) != self.n_axes:
            raise ValueError(f"error must have {self.n_axes} values, got {len(errors)}")
        e_prev = self._e_prev
        first = e_prev is None
        a, c, dt = self._filter_a, self._difference_gain, self.dt
        x, e_dot, sigma_prev, in_band_prev = self._x, self._e_dot, self._sigma_prev, self._in_band_prev
        every_tick, reset_flags, count = self._every_tick, self._reset, self._count
        u_out = []
        i = 0  # a counter, not enumerate(): one tuple fewer to build and unpack a channel
        for kp, ki, keep, h, gamma, u_max, aw_gain in self._channels:
            e = errors[i]
            if first:
                ed = e_dot[i]
            else:
                e_dot[i] = ed = a * e_dot[i] + c * (e - e_prev[i])  # filtered difference
            sigma = h * ed + e  # eq. (3)'s band variable, ~ e(t + h)
            in_band = in_reset_band(sigma, gamma)  # eq. (3)
            if first:
                reset = False
            elif in_band_prev[i]:  # was in the band: no entry and no jump across it
                reset = in_band and every_tick
            else:  # entered the band, or jumped across it between two samples
                reset = in_band or sigma * sigma_prev[i] < 0.0
            sigma_prev[i] = sigma
            in_band_prev[i] = in_band
            reset_flags[i] = reset
            xi = x[i]
            if reset:
                xi *= keep  # x(t+) = A_p x(t), eq. (2)
                count[i] += 1
            u = kp * e + ki * xi  # eq. (2), output
            u_sat = u_max if u > u_max else (-u_max if u < -u_max else u)  # clipped to +-u_max
            x[i] = xi + dt * (e + aw_gain * (u_sat - u))  # eq. (2), flow, with back-calculation
            u_out.append(u_sat)
            i += 1
        self._e_prev = list(errors)
        return u_out


def rpy_matrix(rpy: Vec | list[float]) -> Vec:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes, as Pose.from_rpy), without scipy's per-call overhead."""
    roll, pitch, yaw = rpy.tolist() if isinstance(rpy, np.ndarray) else rpy
    return np.array(vec3.rpy_rows(roll, pitch, yaw)).reshape(3, 3)


def base_stabilised_reference(reference: Pose, base_motion: Pose) -> Pose:
    """The chicken-head stabilisation of §2.2: the reference, embedded with the measured base motion p_v.

    ``reference`` is the contact-point pose wanted in the NOMINAL arm_base frame N (where the base was
    when the reference was set; world-fixed while the vehicle holds station). ``base_motion`` is the pose
    of the CURRENT arm_base frame B in N (p_v; ``ArmInputs.base_motion`` = [d; rpy] as
    Pose(d, rpy_matrix(rpy))). A point fixed in the world is fixed in N, so in B it must be at
    T_BN T_NC = T_NB^-1 T_NC; for small rotations its position is p_ref - d, i.e. the error fed to the
    reset PI is e = p_ref - p_v - p_meas: the base moving up by p_v must make the arm move down by p_v in
    its own frame. (`stabilised_reference_values` is the same on floats, for the tick.)
    """
    floats = (*vec3.pose_floats(reference), *vec3.pose_floats(base_motion))
    return vec3.pose(*stabilised_reference_values(*floats))


def stabilised_reference_values(
    p_ref: Sequence[float], R_ref: Sequence[float], d: Sequence[float], R_nb: Sequence[float]
) -> tuple[vec3.V3, vec3.M3]:
    """`base_stabilised_reference` on floats (rig.vec3's layout: rotations row-major 9-tuples):
    T_NB^-1 T_NC = (R_nb^T (p_ref - d), R_nb^T R_ref)."""
    return vec3.mtv(R_nb, (p_ref[0] - d[0], p_ref[1] - d[1], p_ref[2] - d[2])), vec3.mtm(R_nb, R_ref)


def follow_base_motion(pose: Pose, base_before: Pose, base_now: Pose) -> Pose:
    """A pose in the CURRENT arm_base frame carried along as the base moves from ``base_before`` to
    ``base_now`` (both poses of the arm_base in the nominal frame N, p_v of §2.2), so that it stays fixed
    in N: T_B'N T_NB pose. Applied to the target the FDC tracks, this embeds p_v in the tracked trajectory
    itself (the position-level chicken-head stabilisation, docs/control.md): the same change of frame as
    `base_stabilised_reference`, applied to the target's increment instead of the error.
    (`follow_base_motion_values` is the same on floats, for the tick.)
    """
    floats = (*vec3.pose_floats(pose), *vec3.pose_floats(base_before), *vec3.pose_floats(base_now))
    return vec3.pose(*follow_base_motion_values(*floats))


def follow_reference_motion(
    pose: Pose, reference_before: Pose, reference_now: Pose, base_motion: Pose
) -> Pose:
    """A pose in the CURRENT arm_base frame carried along as the contact reference (nominal frame N) moves
    from ``reference_before`` to ``reference_now``, with the base at ``base_motion`` (p_v, the arm_base in
    N): the pose keeps its offset from the base-stabilised reference S = T_NB^-1 T_NC, pose' = S' S^-1 pose.
    Applied to the target the FDC tracks, this embeds the reference *trajectory* of Fig. 4 (the valve's
    turn, the pendulum's push) in the tracked trajectory itself, as `follow_base_motion` embeds p_v: the
    PI and the admittance then correct what remains instead of producing the reference's motion from an
    error (docs/control.md). (`follow_reference_motion_values` is the same on floats, for the tick.)
    """
    floats = (*vec3.pose_floats(pose), *vec3.pose_floats(reference_before), *vec3.pose_floats(reference_now))
    return vec3.pose(*follow_reference_motion_values(*floats, *vec3.pose_floats(base_motion)))


def follow_reference_motion_values(
    p: Sequence[float],
    R: Sequence[float],
    p_before: Sequence[float],
    R_before: Sequence[float],
    p_now: Sequence[float],
    R_now: Sequence[float],
    d: Sequence[float],
    R_nb: Sequence[float],
) -> tuple[vec3.V3, vec3.M3]:
    """`follow_reference_motion` on floats: with S = stabilised_reference_values(reference, d, R_nb) before
    and now, dR = R_S' R_S^T, (dR (p - p_S) + p_S', dR R)."""
    p_s0, R_s0 = stabilised_reference_values(p_before, R_before, d, R_nb)
    p_s1, R_s1 = stabilised_reference_values(p_now, R_now, d, R_nb)
    dR = vec3.mmt(R_s1, R_s0)
    moved = vec3.mv(dR, (p[0] - p_s0[0], p[1] - p_s0[1], p[2] - p_s0[2]))
    return (moved[0] + p_s1[0], moved[1] + p_s1[1], moved[2] + p_s1[2]), vec3.mm(dR, R)


def follow_base_motion_values(
    p: Sequence[float],
    R: Sequence[float],
    d_before: Sequence[float],
    R_before: Sequence[float],
    d_now: Sequence[float],
    R_now: Sequence[float],
) -> tuple[vec3.V3, vec3.M3]:
    """`follow_base_motion` on floats: dR = R_now^T R_before, (dR p + R_now^T (d_before - d_now), dR R)."""
    shift = vec3.mtv(R_now, (d_before[0] - d_now[0], d_before[1] - d_now[1], d_before[2] - d_now[2]))
    if R_now == R_before:  # the base only translated (equal tuples: exact, no rounding)
        return (p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]), R
    dR = vec3.mtm(R_now, R_before)
    moved = vec3.mv(dR, p)
    return (moved[0] + shift[0], moved[1] + shift[1], moved[2] + shift[2]), vec3.mm(dR, R)
