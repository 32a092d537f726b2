"""The compiled candidate evaluation (rig/native/pso_core.c via hil.planning.native) against the numpy path.

The expected values are the numpy path's own (BasePlacementProblem.evaluate_numpy / feasible_numpy, the
implementation tests/hil/planning checks against Pinocchio, brute force and pyswarms): the kernel must give
them to the bit, and so must a whole search.
"""

import pickle

import numpy as np
import pytest

from hil.planning.manipulability import DirectionalWeights
from hil.planning.native import PlacementKernel, library
from hil.planning.optimize import _ur3_limits, build_problem, optimize_base
from hil.planning.placement import BasePlacementProblem, _same_bits, first_contact_configuration
from hil.planning.pso import PsoParams
from hil.planning.robust import DisturbanceEnvelope
from hil.planning.tasks import TaskTrajectory, valve_task
from rig.arm.model import DEFAULT_TOOL

needs_compiler = pytest.mark.skipif(library() is None, reason="no C compiler: the numpy path runs alone")


@pytest.fixture(scope="module")
def problems():
    return {
        "valve": build_problem("valve"),
        "pendulum": build_problem("pendulum"),
        "valve weighted, L = 0.5 m": build_problem(
            "valve", weights=DirectionalWeights(f_w=0.3, v_w=2.0, length_scale=0.5)
        ),
    }


def _batches(rng: np.random.Generator) -> list[np.ndarray]:
    """Displacements of every kind: none, one, a few, a swarm; feasible near the nominal base, out of
    reach, past the joint limits or the sigma_min floor farther out; and non-finite rows."""
    batches = [np.zeros((0, 3)), np.zeros((1, 3))]
    for n in (1, 2, 3, 5, 27, 50, 200):
        for radius in (0.05, 0.15, 0.4, 1.0):
            batches.append(rng.uniform(-radius, radius, (n, 3)))
    batches.append(rng.uniform(-0.15, 0.15, (600, 3)))  # 11400 points: more than numpy's iterator buffer
    with_nan = rng.uniform(-0.1, 0.1, (6, 3))
    with_nan[1, 0], with_nan[3, 2], with_nan[4, 1] = np.nan, np.inf, -np.inf
    batches.append(with_nan)
    return batches


@needs_compiler
@pytest.mark.parametrize("name", ["valve", "pendulum", "valve weighted, L = 0.5 m"])
def test_kernel_gives_the_numpy_bits(problems, name):
    """o, the point feasibility and q of evaluate, and feasible, equal the numpy path bit for bit."""
    problem = problems[name]
    assert problem.native
    for offsets in _batches(np.random.default_rng(7)):
        ours, theirs = problem.evaluate(offsets), problem.evaluate_numpy(offsets)
        assert _same_bits(ours.o_points, theirs.o_points)
        assert _same_bits(ours.point_feasible, theirs.point_feasible)
        assert _same_bits(ours.q, np.ascontiguousarray(theirs.q))
        assert _same_bits(problem.feasible(offsets), problem.feasible_numpy(offsets))
    # the batches exercise feasible, unreachable and screened-out points alike
    far = problem.evaluate(np.random.default_rng(1).uniform(-0.4, 0.4, (200, 3)))
    assert 0 < far.point_feasible.sum() < far.point_feasible.size
    assert np.any(np.isnan(far.q[..., 0])) and np.any(~far.point_feasible & ~np.isnan(far.q[..., 0]))


@needs_compiler
def test_single_feasible_point_falls_back_to_numpy():
    """With one IK-feasible point in a batch numpy's einsum sums in another order: the kernel declines
    (None) and the problem answers on the numpy path."""
    task = valve_task()
    one_point = TaskTrajectory("valve", task.contact_poses[:1], task.weights, "the first contact only")
    q_min, q_max = _ur3_limits()
    q0 = first_contact_configuration(one_point, DEFAULT_TOOL.tcp, q_min, q_max)
    problem = BasePlacementProblem(one_point, q0, DEFAULT_TOOL.tcp, q_min, q_max)
    offsets = np.array([[0.01, -0.02, 0.005]])
    assert problem._kernel is not None and problem._kernel.evaluate(offsets) is None
    ours, theirs = problem.evaluate(offsets), problem.evaluate_numpy(offsets)
    assert _same_bits(ours.o_points, theirs.o_points) and ours.o_points[0, 0] > 0.0
    assert _same_bits(problem.feasible(offsets), problem.feasible_numpy(offsets))


@needs_compiler
def test_numpy_only_problem_and_pickling(problems):
    """native=False keeps the numpy path; a pickled problem (the planner's work crosses to a worker process
    so) keeps its kernel and its results."""
    task = valve_task()
    problem = problems["valve"]
    numpy_only = BasePlacementProblem(
        task, problem.q_contact, DEFAULT_TOOL.tcp, problem.q_min, problem.q_max, native=False
    )
    assert not numpy_only.native
    clone = pickle.loads(pickle.dumps(problem))
    assert clone.native
    offsets = np.random.default_rng(3).uniform(-0.15, 0.15, (40, 3))
    assert _same_bits(clone.evaluate(offsets).o_points, numpy_only.evaluate(offsets).o_points)


def test_without_the_library_the_problem_runs_numpy(problems, monkeypatch, recwarn):
    """No compiler (the library cannot be built): the problem keeps the numpy path, and its results, with
    no warning (there is nothing wrong to say, unlike a kernel that disagrees)."""
    monkeypatch.setattr("hil.planning.native.library", lambda: None)
    task, problem = valve_task(), problems["valve"]
    fallback = BasePlacementProblem(task, problem.q_contact, DEFAULT_TOOL.tcp, problem.q_min, problem.q_max)
    assert not fallback.native
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
    offsets = np.random.default_rng(5).uniform(-0.15, 0.15, (30, 3))
    assert _same_bits(fallback.evaluate(offsets).o_points, problem.evaluate(offsets).o_points)
    assert _same_bits(fallback.feasible(offsets), problem.feasible(offsets))


def test_kernel_rejects_bad_layouts():
    with pytest.raises(ValueError, match="points must be"):
        PlacementKernel(np.zeros((19, 23)), np.zeros(50))
    with pytest.raises(ValueError, match="params"):
        PlacementKernel(np.zeros((19, 24)), np.zeros(49))


@needs_compiler
@pytest.mark.parametrize(
    ("dims", "envelope"), [(3, None), (2, None), (3, DisturbanceEnvelope(np.full(3, 0.02)))]
)
def test_search_is_the_numpy_search(problems, dims, envelope):
    """A whole search (the disturbed scenario's tightened one among them) on the kernel and on numpy:
    the same optimum, costs, personal bests and history, to the bit."""
    problem = problems["valve"]
    numpy_only = BasePlacementProblem(
        problem.task, problem.q_contact, DEFAULT_TOOL.tcp, problem.q_min, problem.q_max, native=False
    )
    params = PsoParams(l_max=15)
    ours = optimize_base("valve", dims, 0.15, 1, params, problem=problem, envelope=envelope)
    theirs = optimize_base("valve", dims, 0.15, 1, params, problem=numpy_only, envelope=envelope)
    assert ours.best_offset_m == theirs.best_offset_m and ours.o_total == theirs.o_total
    assert ours.o_total_fixed == theirs.o_total_fixed
    assert _same_bits(ours.pso.pbest_positions, theirs.pso.pbest_positions)
    assert _same_bits(ours.pso.pbest_costs, theirs.pso.pbest_costs)
    assert ours.pso.history == theirs.pso.history
    assert (ours.evaluations, ours.pso.confirmations) == (theirs.evaluations, theirs.pso.confirmations)


@needs_compiler
def test_a_kernel_that_disagrees_is_not_used_and_says_so(problems, monkeypatch):
    """The library is there but its sample check fails (another libm, say): numpy runs, with a warning."""
    monkeypatch.setattr("hil.planning.placement._kernel_agrees", lambda problem, kernel: False)
    task, problem = valve_task(), problems["valve"]
    with pytest.warns(RuntimeWarning, match="planner runs numpy"):
        fallback = BasePlacementProblem(
            task, problem.q_contact, DEFAULT_TOOL.tcp, problem.q_min, problem.q_max
        )
    assert not fallback.native
