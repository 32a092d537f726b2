"""`hil bench fdc`: the cost of one ForwardDynamicsController step (paper eq. (5)-(6)) at 125 Hz, against the
Pinocchio/numpy implementation it replaced.

Realistic inputs: the UR3 with its tool pointing down at the valve pose of `hil bench control`, in closed loop
with a kinematic plant (the arm reaches each command), tracking a tcp target that circles 0.02 m at 0.5 Hz
and wobbles 0.05 rad. Only the step is timed (time.perf_counter_ns around each call, wall and thread CPU
time); targets are generated outside. Two controllers run the same loop in the same process, one after the
other: ``ForwardDynamicsController`` (the cycle in C, rig/native/fdc_core.c) and the named baseline
``PinocchioFdc``, the controller's former implementation (Pinocchio's computeFrameJacobian, Jlog3,
computeMinverse with the armature and computeCoriolisMatrix, LAPACK's dsyrk/dpotrf/dgesvd, numpy for the
linear map and its power by squaring, the limits on Python floats). ``PinocchioFdc`` is also the reference of
tests/hil/control/test_fdc_native.py, which proves the two equal to 1e-10; no controller uses it. The 1-minute
load average is reported with the figures, because this machine's two cores are shared.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.blas import dsyrk
from scipy.linalg.lapack import dpotrf
from scipy.spatial.transform import Rotation

from hil.control.fdc import NEGLIGIBLE_DAMPING, FdcParams, ForwardDynamicsController, nominal_model
from hil.frames import Pose
from rig.arm.model import ArmModel, smallest_singular_value
from rig.native import singularity_damping

Vec = NDArray[np.float64]
DT = 1.0 / 125.0
Q_VALVE = np.array([0.0, -1.2, 1.5, -1.9, -1.5708, 0.0])


def _clamped_pose_error(
    p: Vec, p_target: Vec, R_err: Vec, max_position: float, max_angle: float
) -> list[float]:
    """`pose_error` from the error rotation R_err = R_t R^T (already formed by the caller), as a list:
    scalar math on Python floats, cheaper than numpy calls on 3-vectors."""
    (tx, ty, tz), (px, py, pz) = p_target.tolist(), p.tolist()
    ex, ey, ez = tx - px, ty - py, tz - pz
    rx, ry, rz = pin.log3(R_err).tolist()
    n = math.sqrt(ex * ex + ey * ey + ez * ez)
    if n > max_position:
        s = max_position / n
        ex, ey, ez = s * ex, s * ey, s * ez
    n = math.sqrt(rx * rx + ry * ry + rz * rz)
    if n > max_angle:
        s = max_angle / n
        rx, ry, rz = s * rx, s * ry, s * rz
    return [ex, ey, ez, rx, ry, rz]


def apply_power(A: Vec, k: int, x: Vec) -> Vec:
    """A^k x by repeated squaring: about log2(k) matrix products plus popcount(k) matrix-vector products
    instead of k of them (k = 10: 5 numpy calls instead of 10). np.dot rather than the @ ufunc: on 13x13
    it has a third less fixed cost per call (measured 8.0 vs 12.7 us for k = 10)."""
    dot = np.dot
    while True:
        if k & 1:
            x = dot(A, x)
        k >>= 1
        if not k:
            return x
        A = dot(A, A)


class PinocchioFdc:
    """The baseline: the FDC cycle (paper eq. (5), eq. (6)'s damping, the limits) on Pinocchio and numpy, as
    hil.control.fdc ran it before the cycle moved to C. The interface of ForwardDynamicsController's
    ``reset``, ``frame_pose`` and ``step_unchecked``, without input checks."""

    def __init__(self, model: ArmModel, params: FdcParams | None = None) -> None:
        self.params = FdcParams() if params is None else params
        p = self.params
        self.arm = model
        self.nominal = nominal_model(model, p)
        self._data = self.nominal.createData()
        self._fid = self.nominal.getFrameId(p.frame)
        self._oMf = self._data.oMf[self._fid]  # a reference into the data, updated by its kinematics passes
        self._K = np.array([p.kp] * 3 + [p.ko] * 3)
        self._D = np.array([p.dp] * 3 + [p.do] * 3)
        self._q_min, self._q_max = model.q_min.copy(), model.q_max.copy()
        self._qd_limit = p.speed_scale * model.qd_max
        self._rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        # sigma_min above sqrt(this): b < NEGLIGIBLE_DAMPING (module doc, Negligible damping)
        ratio = p.b_max / NEGLIGIBLE_DAMPING
        self._sigma_negligible_sq = p.a * p.a * math.log(ratio) if ratio > 1.0 else 0.0
        self._eye = np.eye(model.nq)
        self.nq = n = model.nq
        # [K J_e, D J, K e] = KDK_rows * [J_e, J, e]: Phi's middle rows from one product (see step)
        K_col, D_col = self._K[:, None], self._D[:, None]
        self._KDK_rows = np.concatenate((np.tile(K_col, n), np.tile(D_col, n), K_col), axis=1)
        ch = p.velocity_damping * p.internal_dt
        self._minus_ch = -ch
        # Phi's middle rows are -c h M^-1 G + [0, c I, 0]: the sign of the last column folded into the gains
        self._KDK_rows[:, 2 * n] *= -1.0
        self._G = np.empty((n, 2 * n + 1))
        self._G_mid = self._G[:, n : 2 * n]  # a view: J^T D J + C + b I
        self._row_base = np.zeros((n, 2 * n + 1))
        self._row_base[:, n : 2 * n] = p.velocity_damping * np.eye(n)
        self._armature_b = -math.inf  # the b whose h b is in the nominal model's armature
        self._Phi = np.eye(2 * n + 1)
        self._Phi[:n, n : 2 * n] = p.internal_dt * np.eye(n)
        self._Phi_rows = self._Phi[n : 2 * n]  # a view: the middle rows, rewritten every cycle
        self._x0 = np.zeros(2 * n + 1)
        self._x0[2 * n] = 1.0
        self._qd_sim = np.zeros(model.nq)
        self._qd_limit_list = self._qd_limit.tolist()
        self._q_min_list, self._q_max_list = self._q_min.tolist(), self._q_max.tolist()
        self._qd_limit_min = float(self._qd_limit.min())
        self._bound_from_set_point = p.speed_bound_from == "set_point"
        self._q_bound_min, self._q_bound_max = float(self._q_min.max()), float(self._q_max.min())
        self._B = np.empty((n, 2 * n + 1))  # [J_e, J, e], see step_unchecked
        self._B_JJ = self._B[:, : 2 * n].reshape(n, 2, n)  # a view: its [J_e, J] blocks
        self._J: Vec | None = None
        self._J_q: Vec | None = None  # the q array whose Jacobian frame_pose left in self._J
        self._q_cmd_list: list[float] = []
        self._q_cmd: Vec | None = None
        self._qd_cmd = np.zeros(model.nq)
        self.damping = 0.0  # b of eq. (6) in the last step
        self.saturated = False  # whether the last step had to scale speeds down to the limits

    def step(self, q_meas: Vec, target: Pose, dt: float) -> tuple[Vec, Vec]:
        """One cycle to the target (no checks; the first step starts from rest at q_meas)."""
        if self._q_cmd is None:
            self.reset(q_meas)
        q_cmd, qd_cmd = self.step_unchecked(q_meas, target.position, target.rotation, dt)
        return q_cmd.copy(), qd_cmd.copy()

    def reset(self, q: Vec) -> None:
        """Start from rest at the measured configuration q (the command holds q)."""
        q = np.asarray(q, dtype=float)
        self._qd_sim[:] = 0.0
        self._q_cmd = q.copy()
        self._q_cmd_list = q.tolist()
        self._qd_cmd = np.zeros(self.arm.nq)

    def frame_pose(self, q: Vec) -> tuple[Vec, Vec]:
        """The controlled frame's (position, rotation) in arm_base at q, from the nominal model (the arm's
        kinematics). Its Jacobian and the returned arrays are kept for a `step_unchecked` at the same q
        array, so that a caller who needs the pose too (the ArmController) pays for one kinematics pass a
        tick: do not modify them."""
        self._J = pin.computeFrameJacobian(self.nominal, self._data, q, self._fid, self._rf)
        self._J_q = q
        H = self._oMf.homogeneous  # a copy (4, 4): position and rotation as two views of one array
        self._frame_p, self._frame_R = H[:3, 3], H[:3, :3]
        return self._frame_p, self._frame_R

    def step_unchecked(self, q_meas: Vec, p_t: Vec, R_t: Vec, dt: float) -> tuple[Vec, Vec]:
        """The cycle (rig/native/fdc_core.c's fdc_step, on Pinocchio and numpy). Returns arrays it keeps."""
        p = self.params
        model, data, h, n = self.nominal, self._data, p.internal_dt, self.nq
        dot = np.dot  # np.dot: less fixed cost per call than the @ ufunc on these small matrices
        # The real q is copied in (FZI); the sim keeps its velocity.
        q = q_meas
        qd = self._qd_sim
        if self._J_q is q:  # frame_pose(q) computed the Jacobian and the frame's placement already
            J, p_frame, R = self._J, self._frame_p, self._frame_R
        else:
            J = pin.computeFrameJacobian(model, data, q, self._fid, self._rf)  # also updates data.oMf[fid]
            p_frame, R = self._oMf.translation, self._oMf.rotation
        self._J_q = None
        R_err = dot(R_t, R.T)
        # d e / d dq = -[I, 0; 0, Jlog3(R_t R^T)] J: the log map's own Jacobian, so that the linearised error
        # e(dq) = e - J_e dq follows the exact one for large orientation errors too. [J_e, J, e] is kept in
        # one buffer, scaled in place by [K, D, K] row-wise.
        B = self._B
        self._B_JJ[:] = J[:, None, :]  # J into both [J_e, J] blocks in one copy; J_e's angular rows next
        B[3:, :n] = dot(pin.Jlog3(R_err), J[3:])
        B[:, 2 * n] = _clamped_pose_error(p_frame, p_t, R_err, p.max_position_error, p.max_orientation_error)
        # J^T J - sigma_n^2 I positive definite (the Cholesky succeeds) iff sigma_min > sigma_n: b negligible
        jtj_shifted = dsyrk(1.0, J, beta=-self._sigma_negligible_sq, c=self._eye, trans=1)
        if dpotrf(jtj_shifted, overwrite_a=1)[1] == 0:
            b = 0.0
        else:
            b = singularity_damping(smallest_singular_value(J), p.b_max, p.a)
        self.damping = b
        # Eq. (5) over the cycle, coefficients frozen at q (module doc), G_m - g_m = 0:
        #   H qdd + c = tau_c = J^T (K e(dq) + D edot) - b qd,  e(dq) = e - J_e dq,  edot = -J qd;
        # B qd implicit: qd+ = qd + h (H + h b I)^-1 (tau_c - c), i.e. H with armature h b.
        if abs(b - self._armature_b) > 1e-12:  # b ~ 0 away from singularities: skip the update there
            model.armature = np.full(n, h * b)
            self._armature_b = b
        M_inv = pin.computeMinverse(model, data, q)  # (H + diag(armature))^-1, full and symmetric in pin 4
        # Coriolis/centrifugal c_m = C(q, qd) qd, linear in the simulated qd with C frozen at the cycle start
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        # FZI's explicit Euler, q += h qd, qd = c (qd + h qdd), as one linear map of x = [dq; qd; 1]:
        #   Phi = [[I, h I, 0],
        #          [-c h M^-1 J^T K J_e, c I - c h M^-1 (J^T D J + C + b I), c h M^-1 J^T K e],
        #          [0, 0, 1]],
        # its middle rows from one product M^-1 [J^T K J_e, J^T D J + C + b I, J^T K e].
        # (the factor -c h and the sign of the last column are folded into KDK_rows: G is -c h [...])
        B *= self._KDK_rows
        G = self._G
        dot(J.T, B, out=G)
        self._G_mid += C
        if b > 1e-12:  # + b I, the explicit part of B qd (the armature's tolerance: negligible below it)
            G.flat[n :: 2 * n + 2] += b
        M_inv *= self._minus_ch
        dot(M_inv, G, out=self._Phi_rows)
        self._Phi_rows += self._row_base
        x0 = self._x0
        x0[n : 2 * n] = qd
        x_array = apply_power(self._Phi, p.iterations, x0)  # Phi^iterations x0 by squaring
        x = x_array.tolist()
        # The rest on Python floats (6-vectors). The nominal arm moves no faster than the real one may (its
        # speed limits, in simulated time): the velocity it carries into the next cycle is scaled down to
        # them, which keeps the simulation from winding up while the arm is held back (a far target, a
        # blocked or speed-limited arm).
        limit = self._qd_limit_list
        qd_sim = x[n : 2 * n]
        if max(map(abs, qd_sim)) > self._qd_limit_min:  # else no joint is beyond its own limit
            ratio = max([abs(v) / lim for v, lim in zip(qd_sim, limit, strict=True)])
            if ratio > 1.0:
                qd_sim = [v / ratio for v in qd_sim]
        self._qd_sim = np.array(qd_sim)
        # The speed bound, qd_max dt per cycle, against the measured q or the previous set point (module doc)
        q_prev = self._q_cmd_list if self._bound_from_set_point else q_meas.tolist()
        goal = (q_meas + x_array[:n]).tolist()
        if min(goal) < self._q_bound_min or max(goal) > self._q_bound_max:  # else all inside their limits
            goal = [
                min(max(g, lo), hi)
                for g, lo, hi in zip(goal, self._q_min_list, self._q_max_list, strict=True)
            ]
        step = [g - qp for g, qp in zip(goal, q_prev, strict=True)]
        ratio = 0.0
        if max(map(abs, step)) > self._qd_limit_min * dt:  # else no joint is beyond its own limit
            ratio = max([abs(s) / lim for s, lim in zip(step, limit, strict=True)]) / dt
        self.saturated = ratio > 1.0
        if self.saturated:  # keeping the direction; the margin absorbs the rounding of / dt
            scale = (1.0 - 1e-12) / ratio
            step = [s * scale for s in step]
        q_cmd_list = [qp + s for qp, s in zip(q_prev, step, strict=True)]
        self._q_cmd_list = q_cmd_list
        self._q_cmd = q_cmd = np.array(q_cmd_list)
        self._qd_cmd = qd_cmd = np.array(step) / dt
        return q_cmd, qd_cmd


def _targets(model: ArmModel, count: int) -> list[Pose]:
    """The tcp target: 0.02 m circles at 0.5 Hz with a 0.05 rad wobble about the valve pose."""
    start_pose = model.placement(Q_VALVE, "tcp")
    t = np.arange(count) * DT
    phase = 2 * np.pi * 0.5 * t
    offsets = 0.02 * np.stack([np.cos(phase) - 1.0, np.sin(phase), np.zeros_like(t)], axis=1)
    wobble = Rotation.from_rotvec(
        0.05 * np.stack([np.sin(phase), np.zeros_like(t), np.cos(phase) - 1], axis=1)
    )
    return [
        Pose(start_pose.position + offsets[k], wobble[k].as_matrix() @ start_pose.rotation)
        for k in range(count)
    ]


def _closed_loop(
    fdc: ForwardDynamicsController | PinocchioFdc, targets: list[Pose], warmup: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], Vec, float]:
    """Step ``fdc`` through the targets with an ideal servo: wall and thread CPU ns per timed step, the
    commanded q of every step, and the process CPU time of the whole loop (s)."""
    steps = len(targets) - warmup
    fdc.reset(Q_VALVE)
    q = Q_VALVE.copy()
    wall, cpu = np.empty(steps, dtype=np.int64), np.empty(steps, dtype=np.int64)
    qs = np.empty((len(targets), Q_VALVE.size))
    process_start = time.process_time()
    for k, target in enumerate(targets):
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        q, _ = fdc.step(q, target, DT)
        elapsed, elapsed_cpu = time.perf_counter_ns() - start, time.thread_time_ns() - start_cpu
        if k >= warmup:
            wall[k - warmup], cpu[k - warmup] = elapsed, elapsed_cpu
        qs[k] = q
    return wall, cpu, qs, time.process_time() - process_start


def _stats(ns: NDArray[np.int64]) -> dict[str, float]:
    us = ns / 1e3
    return {
        "median": round(float(np.median(us)), 1),
        "p99": round(float(np.percentile(us, 99)), 1),
        "max": round(float(us.max()), 1),
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Time ``steps`` FDC steps (10,000; 500 when quick) after 100 warm-up steps, of the C cycle and then of
    the Pinocchio baseline on the same targets; ``speedup`` is the baseline's median over the C cycle's."""
    steps = 500 if quick else 10_000
    warmup = 100
    model = ArmModel.ur3()
    params = FdcParams()
    targets = _targets(model, steps + warmup)
    wall, cpu, qs, process = _closed_loop(ForwardDynamicsController(model, params), targets, warmup)
    base_wall, base_cpu, base_qs, base_process = _closed_loop(PinocchioFdc(model, params), targets, warmup)
    errors = [
        np.linalg.norm(model.placement(q, "tcp").position - t.position)
        for q, t in zip(qs, targets, strict=True)
    ]
    errors_mm = np.array(errors[warmup:]) * 1e3
    return {
        "name": "fdc",
        "steps": steps,
        "iterations": params.iterations,
        "step_us": _stats(wall),
        # thread CPU time per step: what the step costs when it is not preempted by other processes
        "step_cpu_us": _stats(cpu),
        "baseline": "PinocchioFdc (the former Pinocchio/numpy cycle), same targets, same process",
        "baseline_step_us": _stats(base_wall),
        "baseline_step_cpu_us": _stats(base_cpu),
        "speedup_median": round(float(np.median(base_wall) / np.median(wall)), 2),
        "speedup_cpu_median": round(float(np.median(base_cpu) / np.median(cpu)), 2),
        "loop_process_cpu_s": {"c": round(process, 3), "baseline": round(base_process, 3)},
        # the two closed loops' commands (the C cycle's round-off against the baseline's, accumulated)
        "max_q_difference_rad": float(np.abs(qs - base_qs).max()),
        "tracking_error_mm": {
            "median": round(float(np.median(errors_mm)), 3),
            "max": round(float(errors_mm.max()), 3),
        },
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
