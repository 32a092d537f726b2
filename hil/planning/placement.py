"""The base-placement problem: the directional index along a task for candidate vehicle positions.

For a candidate vehicle displacement p (world axes; the vehicle keeps its attitude) the task's contact poses
are seen from the displaced arm base, the arm configurations along the trajectory come from the closed-form IK
of the branch the arm holds the object with, and the directional index (paper eq. (8)) is summed along the
trajectory (o_total; the cost of eq. (9) is its inverse). A candidate is infeasible for the task when any
trajectory point is unreachable, violates a joint limit, or is near-singular (sigma_min of the SI Jacobian
below ``sigma_floor``): eq. (8)'s velocity term grows without bound at a singularity, so without this screen
the optimiser would seek singular postures, where the FDC's damping (eq. (6)) stops the arm anyway.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from hil.planning import native as compiled
from hil.planning.ik import (
    Branch,
    branch_of,
    check_ur_structure,
    jacobian_from_frames,
    nearest_turn_within_limits,
    tcp_target_to_tool0,
    ur_ik,
    ur_ik_components,
)
from hil.planning.manipulability import (
    directional_index_screened,
    index_axis_factors,
    index_total,
    sigma_min_at_least,
    velocity_last_order,
)
from hil.planning.native import N_PARAMS, PlacementKernel
from hil.planning.tasks import TaskTrajectory
from rig.arm.dh import UR3_DH, DHParams

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]

DEFAULT_BRANCH: Branch = (1, 1, 1)
"""The branch the arm grasps with: shoulder facing the object (the reach direction -x1 within ~25 deg of it),
elbow up (above the shoulder-wrist line), wrist +theta5 — the UR's usual working posture."""

SIGMA_FLOOR = 0.06
"""sigma_min (SI Jacobian) below which a posture counts as singular: 3 a with the FDC's delta-function width
a = 0.02 (Table 1 range 0.01-0.03), where b = b_max exp(-sigma^2/a^2) of eq. (6) starts to damp the arm."""


@dataclass(frozen=True)
class PlacementEvaluation:
    """Per-candidate results: o at every trajectory point (0 where infeasible) and the feasibility."""

    o_points: Vec  # (n, m)
    point_feasible: BoolVec  # (n, m)
    q: Vec  # (n, m, 6), NaN where IK failed

    @property
    def feasible(self) -> BoolVec:
        """A candidate is feasible when every trajectory point is."""
        return np.all(self.point_feasible, axis=-1)

    @property
    def o_total(self) -> Vec:
        """o_total = sum_i o_i over the trajectory (eq. (9)'s sum, Table 3's figure); the infeasible points
        count 0."""
        return index_total(self.o_points)

    @property
    def infeasible_fraction(self) -> Vec:
        """Share of trajectory points that are infeasible: the amount of the IK constraint's violation."""
        return 1.0 - np.count_nonzero(self.point_feasible, axis=-1) / self.point_feasible.shape[-1]


class BasePlacementProblem:
    """Directional manipulability of a task as a function of the vehicle's displacement from first contact.

    ``q_contact`` is the arm configuration at first contact at the nominal (zero-displacement) base: its IK
    branch is kept for every candidate and its joint angles pick the 2*pi-equivalents.
    """

    def __init__(
        self,
        task: TaskTrajectory,
        q_contact: Vec,
        tcp: Pose,
        q_min: Vec,
        q_max: Vec,
        sigma_floor: float = SIGMA_FLOOR,
        dh: DHParams = UR3_DH,
        native: bool = True,
    ) -> None:
        if not (np.isfinite(sigma_floor) and sigma_floor >= 0.0):
            raise ValueError(f"sigma_floor must be >= 0, got {sigma_floor!r}")
        self.task = task
        self.q_contact = np.asarray(q_contact, dtype=float)
        self.branch: Branch = branch_of(self.q_contact, dh)
        self.tcp = tcp
        self.q_min = np.asarray(q_min, dtype=float)
        self.q_max = np.asarray(q_max, dtype=float)
        self.sigma_floor = float(sigma_floor)
        self.dh = dh
        self._tool0_poses = tcp_target_to_tool0(task.contact_poses, tcp)
        self._R_contact = task.contact_poses[:, :3, :3]
        self._tcp_offset = np.asarray(tcp.position, dtype=float)
        # batch-last components of the tool0 targets (4, 3, 1, m): the axes x, y, z and the position
        columns = np.moveaxis(self._tool0_poses[:, :3, :], (0, 1, 2), (2, 1, 0))[:, :, None, :]
        self._axes06 = columns[:3]
        self._p06 = columns[3]
        self._q_ref = self.q_contact.reshape(6, 1, 1)
        # the tcp = tool0 origin + R06 tcp offset; R06 is the same for every candidate
        self._tcp_in_tool0_axes = np.einsum("ki...,k->i...", self._axes06, self._tcp_offset)
        self._R_contact_t = np.ascontiguousarray(np.moveaxis(self._R_contact, 0, -1))  # (3, 3, m)
        check_ur_structure(dh)
        if self.q_min.shape != (6,) or self.q_max.shape != (6,) or np.any(self.q_min >= self.q_max):
            raise ValueError("q_min and q_max must be shape (6,) with q_min < q_max")
        # the compiled path (hil.planning.native), kept only where it gives the numpy path's bits
        self._kernel: PlacementKernel | None = None
        if native:
            kernel = self._make_kernel()
            if _kernel_agrees(self, kernel):
                self._kernel = kernel
            elif compiled.library() is not None:  # built, yet not numpy's bits here: say so
                warnings.warn(
                    "the compiled candidate evaluation (rig/native/pso_core.c) does not give the numpy "
                    "path's results on this machine; the planner runs numpy (the same plan, ~3x slower)",
                    RuntimeWarning,
                    stacklevel=2,
                )

    @property
    def native(self) -> bool:
        """Whether evaluate and feasible run the compiled kernel (rig/native/pso_core.c) rather than numpy
        (the same results to the bit; numpy where no C compiler is found or the kernel's check failed)."""
        return self._kernel is not None

    def _make_kernel(self) -> PlacementKernel:
        """This problem's constants in pso_core.c's layouts (the values the numpy path computes with)."""
        m = self.task.n_points
        points = np.concatenate(
            [
                np.moveaxis(self._axes06[:, :, 0, :], -1, 0).reshape(m, 9),  # x6, y6, z6 per point
                self._p06[:, 0, :].T,
                self._tcp_in_tool0_axes[:, 0, :].T,
                self._R_contact.reshape(m, 9),  # R[b][a], row-major
            ],
            axis=1,
        )
        weights = self.task.weights
        force_factors, velocity_factors = index_axis_factors(weights)
        order, selected = velocity_last_order(weights)
        velocity_scale = np.zeros(6)
        velocity_scale[: len(velocity_factors)] = velocity_factors
        params = np.concatenate(
            [
                [self.dh.d[0], self.dh.a[1], self.dh.a[2], self.dh.d[3], self.dh.d[4], self.dh.d[5]],
                np.asarray(self.branch, dtype=float),
                [self.q_contact[5]],
                self.q_contact,
                self.q_min,
                self.q_max,
                [self.sigma_floor**2],
                force_factors,
                order.astype(float),
                [float(selected.sum())],
                velocity_scale,
                [weights.f_w, weights.v_w],
            ]
        )
        assert params.shape == (N_PARAMS,)
        return PlacementKernel(points, params)

    def _postures(self, offsets: Vec) -> tuple[Vec, BoolVec, Vec]:
        """IK along the task for displacements (n, 3) -> (q (6, n, m), IK-feasible (n, m), J (6, 6, k) at
        the k IK-feasible points, batch-last)."""
        offsets = _offsets(offsets)
        finite = np.all(np.isfinite(offsets), axis=-1)
        # A base shift by p shifts the targets by -p in the base frame; the tool0 axes stay (batch-last
        # components: positions (3, n, m), axes (3, 1, m)). Non-finite offsets: zero here, masked out below.
        p06 = self._p06 - np.where(finite[:, None], offsets, 0.0).T[:, :, None]
        # the tool0 axes materialised over the candidates: numpy is twice as slow on (n, m) x (1, m) operands
        axes = np.empty((3, 3) + p06.shape[1:])
        axes[...] = self._axes06
        q, reachable, frames = ur_ik_components(*axes, p06, self.branch, self.dh, self.q_contact[5])
        q, within = nearest_turn_within_limits(q, self._q_ref, self.q_min, self.q_max)
        ok = reachable & within & finite[:, None]
        q[:, ~ok] = np.nan
        # the Jacobian from the frames the IK built (a whole turn of a joint does not change them)
        with np.errstate(invalid="ignore"):  # unreachable targets carry NaN frames; dropped here
            J = jacobian_from_frames(frames, p06 + self._tcp_in_tool0_axes)
        return q, ok, J.reshape(6, 6, -1) if ok.all() else J[:, :, ok]

    def evaluate(self, offsets: Vec) -> PlacementEvaluation:
        """Evaluate vehicle displacements (n, 3) (world = nominal-base axes, m) -> PlacementEvaluation."""
        if self._kernel is not None:
            out = self._kernel.evaluate(_offsets(offsets))
            if out is not None:
                return PlacementEvaluation(o_points=out[0], point_feasible=out[1], q=out[2])
        return self.evaluate_numpy(offsets)

    def evaluate_numpy(self, offsets: Vec) -> PlacementEvaluation:
        """``evaluate`` on the numpy path (the reference the compiled kernel reproduces)."""
        q, ok, J = self._postures(offsets)
        o = np.zeros(ok.shape)
        if np.any(ok):
            R = np.take(self._R_contact_t, np.nonzero(ok)[1], axis=-1)
            o_ok, regular = directional_index_screened(J, R, self.task.weights, self.sigma_floor)
            o[ok] = o_ok
            ok[ok] = regular
        return PlacementEvaluation(o_points=o, point_feasible=ok, q=np.moveaxis(q, 0, -1))

    def feasible(self, offsets: Vec) -> BoolVec:
        """Whether the whole task is feasible (reach, joint limits, sigma_min floor at every point) from
        displacements (n, 3) -> (n,): ``evaluate(offsets).feasible`` without computing the index."""
        if self._kernel is not None:
            out = self._kernel.feasible(_offsets(offsets))
            if out is not None:
                return out
        return self.feasible_numpy(offsets)

    def feasible_numpy(self, offsets: Vec) -> BoolVec:
        """``feasible`` on the numpy path."""
        _, ok, J = self._postures(offsets)
        if np.any(ok):
            ok[ok] = sigma_min_at_least(J, self.sigma_floor)
        return np.all(ok, axis=-1)

    def o_total(self, offsets: Vec) -> Vec:
        """o_total for displacements (n, 3); NaN where the candidate is infeasible."""
        ev = self.evaluate(offsets)
        return np.where(ev.feasible, ev.o_total, np.nan)


def _offsets(offsets: Vec) -> Vec:
    """Displacements as a float array (n, 3); ValueError otherwise."""
    offsets = np.atleast_2d(np.asarray(offsets, dtype=float))
    if offsets.ndim != 2 or offsets.shape[-1] != 3:
        raise ValueError(f"offsets must have shape (n, 3), got {offsets.shape}")
    return offsets


def _same_bits(a: Vec, b: Vec) -> bool:
    """Equal shapes and equal bits (any NaN equal to any NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype != np.float64:
        return bool(np.array_equal(a, b))
    return bool(np.all((a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))))


def _kernel_agrees(problem: BasePlacementProblem, kernel: PlacementKernel) -> bool:
    """Whether the kernel gives the numpy path's bits on a sample of displacements: reachable and not,
    within the joint limits and not, near-singular, non-finite. Guards the premises of the equality
    (numpy calling the same libm as the C code, numpy's summation order) on the machine at hand."""
    rng = np.random.default_rng(20240607)
    direction = rng.standard_normal((61, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    sample = np.concatenate(
        [np.zeros((1, 3)), direction * (0.5 * rng.random(61) ** (1.0 / 3.0))[:, None], [[np.nan, 0.0, 0.0]]]
    )
    out = kernel.evaluate(sample)
    feasible = kernel.feasible(sample)
    if out is None or feasible is None:
        return False
    reference = problem.evaluate_numpy(sample)
    return (
        _same_bits(out[0], reference.o_points)
        and _same_bits(out[1], reference.point_feasible)
        and _same_bits(out[2], np.ascontiguousarray(reference.q))
        and _same_bits(feasible, problem.feasible_numpy(sample))
    )


def first_contact_configuration(
    task: TaskTrajectory,
    tcp: Pose,
    q_min: Vec,
    q_max: Vec,
    branch: Branch = DEFAULT_BRANCH,
    dh: DHParams = UR3_DH,
) -> Vec:
    """The arm configuration (6,) holding the task's first contact pose at the nominal base, in ``branch``.

    Raises ValueError if the nominal base cannot reach it: the benchmark pose must be able to (footnote 1).
    """
    sol = ur_ik(tcp_target_to_tool0(task.contact_poses[0], tcp), branch, q_min, q_max, dh=dh)
    if not bool(sol.feasible):
        raise ValueError(f"the {task.name} task's first contact is not reachable from the nominal base")
    return sol.q


def reachable_depth_interval(
    problem: BasePlacementProblem, half_range: float = 0.4, step: float = 0.005
) -> Vec:
    """[min, max] of the base displacements along x (the approach axis) at which the whole task is feasible.

    The rule that placed TASK_POINT: the benchmark pose is the middle of this interval (docs/planning.md).
    """
    x = np.arange(-half_range, half_range + 0.5 * step, step)
    ok = problem.evaluate(np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])).feasible
    if not np.any(ok):
        raise ValueError("the task is not feasible anywhere along the approach axis")
    return np.array([x[ok].min(), x[ok].max()])
