"""Admittance control in the task space (paper §2.2, eq. (4)).

    f_r - f_m = M_a v̇_f + D_a v_f + K_a (-p_o)

per task axis i (diagonal M_a, D_a, K_a): with x = -p_o the displacement of the end effector from the
object (the object's position relative to the end effector is p_o, so x grows as the tool advances, ẋ =
v_f), each axis is the second-order system m ẍ + d ẋ + k x = u with u = (f_r - f_m)_i. The commanded
velocity is Σ v_f, Σ the task selection matrix (default diag(0, 0, 1, 1, 1, 0): force control on z,
roll, pitch at the valve).

Discretisation: exact zero-order hold (the wrench is sampled once per tick and held). With A = [[0, 1],
[-k/m, -d/m]] and B = [0, 1/m], [Φ Γ] = the top rows of expm([[A, B], [0, 0]] dt), and [x; v]_(k+1) = Φ
[x; v]_k + Γ u_k. The eigenvalues of Φ are exp(λ dt) for the continuous eigenvalues λ of A, so Φ is
stable for every m > 0, d > 0, k >= 0 at any dt (|exp(λ dt)| < 1 for Re λ < 0; k = 0 leaves the position
mode at exactly 1: the displacement of a pure damper integrates, its velocity decays). Table 1 at dt = 8
ms: position (2 kg, 350 N s/m, 250 N/m) λ = -0.72, -174.3 1/s -> eig Φ = 0.9943, 0.2480; orientation
(0.2, 7, 0) λ = 0, -35 -> 1, 0.7558. By contrast explicit Euler on the position axes has the eigenvalue
1 - dt d/m = -0.40 (oscillating sign each tick) and becomes unstable for d/m > 250 1/s, which is why it
is not used.

When the object's position relative to the end effector is measured (p_o, 3 linear components, task
axes), pass it to ``step`` and it replaces the internal displacement x[:3] = -p_o before the update;
otherwise x is the integral of the admittance's own velocity (the end effector is assumed to follow
v_f).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from hil.control._validate import per_axis, positive_scalar

Vec = NDArray[np.float64]

VALVE_SELECTION = (0.0, 0.0, 1.0, 1.0, 1.0, 0.0)  # Σ of §2.2: force control on z, roll, pitch


def zoh_second_order(m: Vec, d: Vec, k: Vec, dt: float) -> tuple[Vec, Vec]:
    """Exact ZOH discretisation of m ẍ + d ẋ + k x = u per axis: Φ (n, 2, 2) and Γ (n, 2)."""
    n = m.size
    phi = np.empty((n, 2, 2))
    gamma = np.empty((n, 2))
    for i in range(n):
        aug = np.zeros((3, 3))
        aug[0, 1] = 1.0
        aug[1, 0] = -k[i] / m[i]
        aug[1, 1] = -d[i] / m[i]
        aug[1, 2] = 1.0 / m[i]
        e = expm(aug * dt)
        phi[i] = e[:2, :2]
        gamma[i] = e[:2, 2]
    return phi, gamma


class Admittance:
    """Paper eq. (4): six decoupled task-space admittances, a reference wrench f_r and the selection Σ.

    mass, damping, stiffness: (6,) diagonals of M_a, D_a, K_a, [linear; angular] (mass > 0, damping > 0,
    stiffness >= 0); ``from_table1`` builds the paper's values. reference_wrench f_r (6,), default zero;
    selection: the diagonal of Σ (6,), entries in [0, 1]; dt > 0 [s] the fixed tick.
    """

    def __init__(
        self,
        mass: ArrayLike,
        damping: ArrayLike,
        stiffness: ArrayLike,
        dt: float,
        *,
        reference_wrench: ArrayLike | None = None,
        selection: ArrayLike = VALVE_SELECTION,
    ) -> None:
        self.mass = per_axis("mass", mass, 6, minimum=0.0, strict_minimum=True)
        self.damping = per_axis("damping", damping, 6, minimum=0.0, strict_minimum=True)
        self.stiffness = per_axis("stiffness", stiffness, 6, minimum=0.0)
        self.dt = positive_scalar("dt", dt)
        self.reference_wrench = np.zeros(6) if reference_wrench is None else reference_wrench
        self.selection = per_axis("selection", selection, 6, minimum=0.0, maximum=1.0)
        self.phi, self.gamma = zoh_second_order(self.mass, self.damping, self.stiffness, self.dt)
        # The per-tick update runs on Python floats, axis by axis: for six 2-state axes that is several
        # times faster than numpy calls on 6-vectors (~1-2 us each here). Coefficients per axis:
        # x' = a x + b v + c u, v' = d x + e v + f u (the rows of Φ and Γ), then the selection s.
        self._axes = [
            (*(float(c) for c in self.phi[i].ravel()), *(float(c) for c in self.gamma[i]), float(sel))
            for i, sel in enumerate(self.selection)
        ]
        self.clear()

    @property
    def reference_wrench(self) -> Vec:
        """f_r (6,), task frame."""
        return np.array(self._f_r)

    @reference_wrench.setter
    def reference_wrench(self, value: ArrayLike) -> None:
        """Set f_r, the wrench the admittance regulates to (6 numbers, [f; tau] task axes)."""
        self._f_r = per_axis("reference_wrench", value, 6).tolist()

    @classmethod
    def from_table1(
        cls,
        dt: float = 1.0 / 125.0,
        *,
        f_zr: float = 0.0,
        selection: ArrayLike = VALVE_SELECTION,
        mp: float = 2.0,
        dp: float = 350.0,
        kp: float = 250.0,
        mo: float = 0.2,
        do: float = 7.0,
        ko: float = 0.0,
    ) -> Admittance:
        """Table 1's admittance (mp 2 kg, dp 350 N s/m, kp 250 N/m; mo 0.2, do 7, ko 0).

        The reference wrench is f_r = [0, 0, f_zr, 0, 0, 0] (§2.2).
        """
        return cls(
            [mp] * 3 + [mo] * 3,
            [dp] * 3 + [do] * 3,
            [kp] * 3 + [ko] * 3,
            dt,
            reference_wrench=[0.0, 0.0, f_zr, 0.0, 0.0, 0.0],
            selection=selection,
        )

    def clear(self) -> None:
        """Zero the displacement x (= -p_o) and the velocity v_f."""
        self._x = [0.0] * 6
        self._v = [0.0] * 6

    @property
    def x(self) -> Vec:
        """The displacement x = -p_o of each axis (6,)."""
        return np.array(self._x)

    def displacement_values(self) -> list[float]:
        """x (6,) as the internal list (the tick's fast path; do not modify)."""
        return self._x

    @property
    def v(self) -> Vec:
        """The admittance velocity v_f of each axis (6,), before the selection Σ."""
        return np.array(self._v)

    def eigenvalues(self) -> Vec:
        """The eigenvalues of each axis' Φ, shape (6, 2): all |.| < 1 except 1 for a zero-stiffness axis."""
        return np.linalg.eigvals(self.phi)

    def step(self, f_m: Vec, p_o: Vec | None = None) -> Vec:
        """One tick: the measured wrench f_m (6, task frame) in, the commanded velocity Σ v_f (6,) out.

        ``p_o``: the measured position of the object relative to the end effector (3, task axes), optional.
        """
        if np.shape(f_m) != (6,):
            raise ValueError(f"f_m must have shape (6,), got {np.shape(f_m)}")
        if p_o is not None and np.shape(p_o) != (3,):
            raise ValueError(f"p_o must have shape (3,), got {np.shape(p_o)}")
        p_o_values = None if p_o is None else np.asarray(p_o, dtype=np.float64).tolist()
        return np.array(self.step_values(np.asarray(f_m, dtype=np.float64).tolist(), p_o_values))

    def step_values(self, f_m: list[float], p_o: list[float] | None = None) -> list[float]:
        """``step`` on lists of floats (6 and 3), returning a list (the fast path of a 125 Hz tick)."""
        x, v, f_r = self._x, self._v, self._f_r
        if p_o is not None:
            x[0], x[1], x[2] = -p_o[0], -p_o[1], -p_o[2]
        out = [0.0] * 6
        for i, (a, b, d, e, c, f, sel) in enumerate(self._axes):
            u = f_r[i] - f_m[i]  # f_r - f_m of eq. (4)
            xi, vi = x[i], v[i]
            x[i] = a * xi + b * vi + c * u
            v[i] = d * xi + e * vi + f * u
            out[i] = sel * v[i]  # Σ v_f
        return out
