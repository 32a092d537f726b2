"""Optimal vehicle (base) placement for a task: the library behind ``hil optimize``.

``optimize_base`` runs the constrained PSO (Algorithm 1) over the sphere of eq. (11) around the position at
first contact (the nominal, benchmark base position), in 2-D (x, y: a ground vehicle; z stays at the
first-contact height) or 3-D (x, y, z: underwater or aerial), and reports o_total at the optimum beside
o_total at the fixed base. Under a disturbance the search is tightened by its envelope (hil.planning.robust,
our addition). ``plot_search`` draws the index over the sphere, the particles' personal bests
and the optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hil.errors import BadInputError
from hil.planning.manipulability import VALVE_WEIGHTS, DirectionalWeights, trajectory_cost
from hil.planning.placement import SIGMA_FLOOR, BasePlacementProblem, first_contact_configuration
from hil.planning.pso import TABLE1_PSO, Problem, PsoParams, PsoResult, constrained_pso, sphere_constraint
from hil.planning.robust import DisturbanceEnvelope, envelope_feasible, tightened_radius
from hil.planning.spline import QuarticSplinePath
from hil.planning.tasks import TASKS
from rig.arm.model import DEFAULT_TOOL, ArmModel, ToolSpec

Vec = NDArray[np.float64]

DEFAULT_RADIUS = 0.15
"""Radius (m) of the vehicle's allowed workspace during the interaction, eq. (11) (docs/planning.md)."""


@lru_cache(maxsize=1)
def _ur3_limits() -> tuple[Vec, Vec]:
    model = ArmModel.ur3()
    return model.q_min.copy(), model.q_max.copy()


def build_problem(
    task: str = "valve",
    n_points: int = 19,
    weights: DirectionalWeights = VALVE_WEIGHTS,
    tool: ToolSpec = DEFAULT_TOOL,
    sigma_floor: float = SIGMA_FLOOR,
) -> BasePlacementProblem:
    """The base-placement problem of a named task ("valve" or "pendulum") for the UR3 with ``tool``."""
    if task not in TASKS:
        raise BadInputError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    trajectory = TASKS[task](n_points=n_points, weights=weights)
    q_min, q_max = _ur3_limits()
    q0 = first_contact_configuration(trajectory, tool.tcp, q_min, q_max)
    return BasePlacementProblem(trajectory, q0, tool.tcp, q_min, q_max, sigma_floor=sigma_floor)


def offsets_from_search(P: Vec, dims: int) -> Vec:
    """Search positions (n, dims) -> vehicle displacements (n, 3); in 2-D z stays at first-contact height."""
    P = np.asarray(P, dtype=float)
    if dims == 3:
        return P
    return np.column_stack([P, np.zeros((len(P), 3 - dims))])


def placement_objective(problem: BasePlacementProblem, dims: int) -> Problem:
    """The PSO problem of a placement: cost f_o = 1 / o_total (eq. (9)); constraint: infeasible share.

    Where some trajectory points are infeasible the cost is 1 / (sum over the feasible ones) (inf if none);
    the constraint value (> 0) makes the candidate infeasible, so eq. (12) penalises it.
    """

    def evaluate(P: Vec) -> tuple[Vec, Vec]:
        ev = problem.evaluate(offsets_from_search(P, dims))
        return trajectory_cost(ev.o_points), ev.infeasible_fraction[:, None]

    return evaluate


@dataclass
class OptimizationResult:
    """The outcome of ``optimize_base``; ``to_dict`` gives the fields of ``hil optimize --json``."""

    task: str
    dims: int
    best_offset_m: list[float]
    o_total: float
    o_total_fixed: float
    evaluations: int
    wall_time_s: float
    radius: float
    seed: int
    pso: PsoResult = field(repr=False)
    problem: BasePlacementProblem = field(repr=False)
    envelope_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    search_radius: float | None = None  # the tightened radius r - |A| the PSO searched (None: r)

    def to_dict(self) -> dict[str, Any]:
        """The fields of ``hil optimize --json``."""
        return {
            "task": self.task,
            "dims": self.dims,
            "best_offset_m": [round(float(v), 6) for v in self.best_offset_m],
            "o_total": float(self.o_total),
            "o_total_fixed": float(self.o_total_fixed),
            "evaluations": int(self.evaluations),
            "wall_time_s": float(self.wall_time_s),
        }

    def vehicle_path(
        self, start: Vec, speed_limit: float, acceleration_limit: float | None = None
    ) -> QuarticSplinePath:
        """The vehicle's path from ``start`` (its world position at first contact) to start + best offset."""
        start = np.asarray(start, dtype=float)
        return QuarticSplinePath(
            start, start + np.asarray(self.best_offset_m), speed_limit, acceleration_limit
        )

    def summary(self) -> str:
        """A readable summary for the CLI."""
        gain = 100.0 * (self.o_total / self.o_total_fixed - 1.0)
        dx, dy, dz = self.best_offset_m
        tightened = ""
        if self.search_radius is not None:
            ax, ay, az = self.envelope_m
            tightened = (
                f"  tightened for a disturbance of +-({ax:.3f}, {ay:.3f}, {az:.3f}) m: radius "
                f"{self.search_radius:.4f} m, the task feasible at every corner of the envelope\n"
            )
        return (
            f"task {self.task}, {self.dims}-D search in a sphere of r = {self.radius} m (seed {self.seed})\n"
            f"{tightened}"
            f"  best offset from first contact: x {dx:+.4f} m, y {dy:+.4f} m, z {dz:+.4f} m\n"
            f"  o_total {self.o_total:.2f} vs {self.o_total_fixed:.2f} at the fixed base ({gain:+.1f} %)\n"
            f"  {self.evaluations} evaluations, {self.pso.iterations} iterations, {self.wall_time_s:.3f} s"
        )


def optimize_base(
    task: str = "valve",
    dims: int = 3,
    radius: float = DEFAULT_RADIUS,
    seed: int = 0,
    params: PsoParams = TABLE1_PSO,
    problem: BasePlacementProblem | None = None,
    envelope: DisturbanceEnvelope | None = None,
) -> OptimizationResult:
    """Optimal vehicle displacement from first contact for ``task`` (Algorithm 1 on eq. (9), Table 1).

    dims 2: x, y (ground vehicle); dims 3: x, y, z (underwater/aerial). ``radius`` bounds the displacement
    (eq. (11)); ``seed`` makes the run reproducible. ``envelope``: the disturbance the vehicle will be under
    at the optimum; when non-zero the feasible set is tightened by it (hil.planning.robust: radius
    r - |A|, the task feasible from every corner of the envelope). The wall time covers the search only (not
    building the problem). Raises BadInputError on a bad task, dims, radius or seed, ValueError when the
    envelope does not fit in the radius.
    """
    if dims not in (2, 3):
        raise BadInputError(f"dims must be 2 or 3, got {dims!r}")
    if not (isinstance(radius, int | float) and np.isfinite(radius) and radius > 0.0):
        raise BadInputError(f"radius must be a positive number of metres, got {radius!r}")
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise BadInputError(f"seed must be a non-negative integer, got {seed!r}")
    if problem is None:
        problem = build_problem(task)
    elif problem.task.name != task:
        raise ValueError(f"problem is for task {problem.task.name!r}, not {task!r}")
    objective = placement_objective(problem, dims)
    fixed = problem.evaluate(np.zeros((1, 3)))
    tightening = envelope is not None and not envelope.is_zero
    if tightening:
        assert envelope is not None
        robust = envelope

        def confirm(P: Vec) -> NDArray[np.bool_]:
            return envelope_feasible(problem, offsets_from_search(P, dims), robust)

        search_radius = tightened_radius(float(radius), envelope)
    start = time.perf_counter()
    result = constrained_pso(
        objective,
        np.zeros(dims),
        search_radius if tightening else float(radius),
        params,
        np.random.default_rng(seed),
        confirm=confirm if tightening else None,
    )
    wall = time.perf_counter() - start
    if result.feasible:
        best = offsets_from_search(result.best_position[None, :], dims)[0]
        o_best = 1.0 / result.best_cost
    else:  # no feasible candidate at all: the fixed base stays (it is feasible by construction)
        best, o_best = np.zeros(3), float(fixed.o_total[0])
    return OptimizationResult(
        task=task,
        dims=dims,
        best_offset_m=[float(v) for v in best],
        o_total=float(o_best),
        o_total_fixed=float(fixed.o_total[0]),
        evaluations=result.evaluations,
        wall_time_s=wall,
        radius=float(radius),
        seed=int(seed),
        pso=result,
        problem=problem,
        envelope_m=[0.0, 0.0, 0.0] if envelope is None else [float(a) for a in envelope.amplitude_m],
        search_radius=search_radius if tightening else None,
    )


def grid_search(problem: BasePlacementProblem, dims: int, radius: float, step: float) -> tuple[Vec, float]:
    """Best feasible displacement (3,) and its o_total on a regular grid (spacing ``step``) in the sphere."""
    axis = np.arange(-radius, radius + 0.5 * step, step)
    grids = np.meshgrid(*([axis] * dims), indexing="ij")
    P = np.column_stack([g.ravel() for g in grids])
    P = P[sphere_constraint(P, np.zeros(dims), radius) <= 0.0]
    offsets = offsets_from_search(P, dims)
    o = problem.o_total(offsets)
    k = int(np.nanargmax(o))
    return offsets[k], float(o[k])


def plot_search(result: OptimizationResult, path: str, step: float | None = None) -> None:
    """Picture of the search: o_total over the sphere, the particles' personal bests and the optimum.

    2-D: the disk in x-y. 3-D: two slices through the optimum (x-y at its z, x-z at its y), with the bests
    projected onto them. Infeasible displacements are left blank. Written with matplotlib's Agg backend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = result.radius
    step = step if step is not None else r / 40.0
    axis = np.arange(-r, r + 0.5 * step, step)
    A, B = np.meshgrid(axis, axis, indexing="xy")
    best = np.asarray(result.best_offset_m)
    bests = result.pso.pbest_positions
    bests = bests[np.all(np.isfinite(bests), axis=-1)]
    bests3 = offsets_from_search(bests, result.dims) if len(bests) else np.zeros((0, 3))
    # (abscissa index, ordinate index, fixed index) of each panel
    panels = [(0, 1, 2)] if result.dims == 2 else [(0, 1, 2), (0, 2, 1)]
    names = "xyz"
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.8), squeeze=False)
    for ax, (i, j, k) in zip(axes[0], panels, strict=True):
        offsets = np.zeros((A.size, 3))
        offsets[:, i], offsets[:, j] = A.ravel(), B.ravel()
        offsets[:, k] = best[k]
        inside = sphere_constraint(offsets, np.zeros(3), r) <= 0.0
        o = np.full(A.size, np.nan)
        o[inside] = result.problem.o_total(offsets[inside])
        mesh = ax.pcolormesh(A, B, o.reshape(A.shape), shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="o_total")
        ring = np.sqrt(max(r**2 - best[k] ** 2, 0.0))
        t = np.linspace(0.0, 2.0 * np.pi, 200)
        ax.plot(ring * np.cos(t), ring * np.sin(t), "k--", lw=1, label="sphere g(p) = 0")
        ax.scatter(bests3[:, i], bests3[:, j], s=12, c="w", edgecolors="k", lw=0.5, label="personal bests")
        ax.plot(0.0, 0.0, "r+", ms=12, mew=2, label=f"fixed base ({result.o_total_fixed:.1f})")
        ax.plot(best[i], best[j], "r*", ms=14, mec="k", label=f"optimum ({result.o_total:.1f})")
        ax.set_xlabel(f"{names[i]} offset (m)")
        ax.set_ylabel(f"{names[j]} offset (m)")
        ax.set_title(f"{result.task}: {names[i]}-{names[j]} at {names[k]} = {best[k]:+.3f} m")
        ax.set_aspect("equal")
    axes[0][0].legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
