"""Disturbance-aware constraint tightening of the base placement (hil.planning.robust).

The feasibility of a disturbed placement is checked here independently of the planner's fast path: every
trajectory point's IK solution is verified with Pinocchio (rig.arm.model.ArmModel: the tcp placement it
reaches, the joint limits, sigma_min of its Jacobian by numpy's SVD) and the sphere by the vector norm.
"""

import itertools
import math

import numpy as np
import pytest

from hil.planning.ik import tcp_target_to_tool0, ur_ik
from hil.planning.optimize import build_problem, optimize_base
from hil.planning.placement import DEFAULT_BRANCH, SIGMA_FLOOR
from hil.planning.robust import DisturbanceEnvelope, envelope_feasible, tightened_radius
from hil.scenario.disturbance import sinusoid_offset
from hil.scenario.loader import load_scenario
from hil.system.build import planner_envelope
from rig.arm.model import DEFAULT_TOOL, ArmModel

RADIUS = 0.15
PAPER_ENVELOPE = DisturbanceEnvelope(np.full(3, 0.02))  # the paper's sinusoid, A = 0.02 m on each axis


@pytest.fixture(scope="module")
def valve():
    return build_problem("valve")


@pytest.fixture(scope="module")
def runs(valve):
    """Seed 0, 3-D: untightened and tightened by the paper's disturbance."""
    return {
        "plain": optimize_base("valve", 3, RADIUS, seed=0, problem=valve),
        "tight": optimize_base("valve", 3, RADIUS, seed=0, problem=valve, envelope=PAPER_ENVELOPE),
    }


def task_feasible_by_pinocchio(problem, offset: np.ndarray) -> bool:
    """Whether the valve task is feasible with the base displaced by ``offset``: at every trajectory point the
    kept branch's IK solution puts Pinocchio's tcp on the contact pose, lies within the UR3's joint limits,
    keeps elbow up (q3 > 0) and wrist + (sin q5 > 0), and has sigma_min(J) >= SIGMA_FLOOR (numpy SVD of
    Pinocchio's Jacobian)."""
    model = ArmModel.ur3()
    targets = problem.task.contact_poses.copy()
    targets[:, :3, 3] -= offset
    sol = ur_ik(tcp_target_to_tool0(targets, DEFAULT_TOOL.tcp), DEFAULT_BRANCH, model.q_min, model.q_max,
                q_ref=problem.q_contact)  # fmt: skip
    if not np.all(sol.feasible):
        return False
    for q, target in zip(sol.q, targets, strict=True):
        reached = model.placement(q, "tcp").matrix()
        assert np.allclose(reached, target, atol=1e-9)  # the IK's answer is a real solution
        if np.any(q < model.q_min) or np.any(q > model.q_max) or q[2] <= 0.0 or math.sin(q[4]) <= 0.0:
            return False
        if np.linalg.svd(model.jacobian(q, "tcp"), compute_uv=False)[-1] < SIGMA_FLOOR:
            return False
    return True


def box_corners(amplitude: np.ndarray) -> list[np.ndarray]:
    return [np.array(signs) * amplitude for signs in itertools.product((-1.0, 1.0), repeat=3)]


def test_tightened_optimum_keeps_every_envelope_corner_feasible(valve, runs):
    """All 8 corners p* + d, d in {-0.02, 0.02}^3: inside the sphere of r = 0.15 m and the whole task feasible
    (checked with Pinocchio, not the planner's fast path)."""
    best = np.array(runs["tight"].best_offset_m)
    for d in box_corners(PAPER_ENVELOPE.amplitude_m):
        assert np.linalg.norm(best + d) <= RADIUS
        assert task_feasible_by_pinocchio(valve, best + d)


def test_tightened_optimum_stays_feasible_along_the_paper_disturbance(valve, runs):
    """The scenario's sinusoid (A = 0.02 m, T = 3, 2.25, 4.5 s, psi = pi/2, 0, pi) over its 9 s period (every
    50 ms), in the arm base's axes (the nominal base is turned by pi about z: x, y flip sign), and a 5^3 grid
    filling the box: all feasible by the planner's own test; and the box's interior is what the corners
    sample."""
    best = np.array(runs["tight"].best_offset_m)
    t = np.arange(0.0, 9.0, 0.05)
    d = sinusoid_offset(t, [0.02] * 3, [3.0, 2.25, 4.5], [np.pi / 2, 0.0, np.pi]) * [-1.0, -1.0, 1.0]
    assert np.all(valve.feasible(best + d))
    axis = np.linspace(-0.02, 0.02, 5)
    grid = np.array(list(itertools.product(axis, axis, axis)))
    assert np.all(valve.feasible(best + grid))
    assert np.all(np.linalg.norm(best + grid, axis=-1) <= RADIUS)


def test_the_untightened_optimum_has_an_infeasible_corner(valve, runs):
    """Why the tightening is needed: the plain optimum sits on the sphere and at the sigma_min floor, so
    some corner of the disturbance box leaves the sphere and some makes the task infeasible."""
    best = np.array(runs["plain"].best_offset_m)
    corners = box_corners(PAPER_ENVELOPE.amplitude_m)
    assert any(np.linalg.norm(best + d) > RADIUS for d in corners)
    assert not all(task_feasible_by_pinocchio(valve, best + d) for d in corners)
    assert not envelope_feasible(valve, best[None, :], PAPER_ENVELOPE)[0]


def test_tightened_search_radius_and_result(runs):
    """r - |A| = 0.15 - 0.02 sqrt(3) = 0.115359 m (by hand); the optimum lies within it; the nominal index
    is lower than the untightened one (a smaller feasible set) but above the fixed base's."""
    tight, plain = runs["tight"], runs["plain"]
    assert tight.search_radius == pytest.approx(0.15 - 0.02 * math.sqrt(3.0), abs=1e-12)
    assert np.linalg.norm(tight.best_offset_m) <= tight.search_radius + 1e-12
    assert plain.o_total_fixed < tight.o_total < plain.o_total
    assert tight.envelope_m == [0.02, 0.02, 0.02] and plain.search_radius is None
    assert tight.pso.confirmations > 0 and plain.pso.confirmations == 0
    assert "tightened" in tight.summary() and "tightened" not in plain.summary()


def test_zero_amplitude_equals_the_untightened_optimum(valve, runs):
    """A zero envelope changes nothing: the same optimum, index and evaluations as without one."""
    zero = optimize_base("valve", 3, RADIUS, seed=0, problem=valve, envelope=DisturbanceEnvelope(np.zeros(3)))
    plain = runs["plain"]
    assert zero.best_offset_m == plain.best_offset_m
    assert zero.o_total == plain.o_total
    assert zero.evaluations == plain.evaluations and zero.search_radius is None


def test_envelope_corners_and_validation():
    """Distinct corners: 2^(non-zero axes); bad amplitudes and an envelope larger than the sphere raise."""
    corners = DisturbanceEnvelope(np.array([0.02, 0.0, 0.01])).corners()
    assert len(corners) == 4
    assert {tuple(c) for c in corners} == {(sx * 0.02, 0.0, sz * 0.01) for sx in (-1, 1) for sz in (-1, 1)}
    assert len(DisturbanceEnvelope(np.zeros(3)).corners()) == 1 and DisturbanceEnvelope(np.zeros(3)).is_zero
    for bad in ([0.02, -0.01, 0.0], [np.nan, 0.0, 0.0], [0.02, 0.02]):
        with pytest.raises(ValueError, match="amplitude_m"):
            DisturbanceEnvelope(np.array(bad))
    with pytest.raises(ValueError, match="does not fit"):
        tightened_radius(0.03, PAPER_ENVELOPE)  # |A| = 0.0346 m > 0.03 m


def test_scenario_envelope_is_the_declared_disturbance(tmp_path):
    """T3 (valve-uvms-disturbed) declares A = 0.02 m; T2 (valve-uvms) has none; optimise.tighten = false
    turns the tightening off; a replay's envelope is its largest offset per axis."""
    t3 = load_scenario("valve-uvms-disturbed")
    R = np.diag([-1.0, -1.0, 1.0])  # the nominal arm base in the world
    env = planner_envelope(t3, t3.disturbance.offset, R)
    assert env is not None and np.allclose(env.amplitude_m, 0.02)
    t2 = load_scenario("valve-uvms")
    assert planner_envelope(t2, t2.disturbance.offset, R) is None
    off = load_scenario("valve-uvms-disturbed", {"optimise.tighten": False})
    assert planner_envelope(off, off.disturbance.offset, R) is None
    log = tmp_path / "replayed.mcap"
    log.write_bytes(b"")  # the loader checks that the file exists; the offsets come from the callable below
    overrides = {"disturbance.kind": "replay", "disturbance.log": str(log)}
    replay = load_scenario("valve-uvms-disturbed", overrides)
    env = planner_envelope(replay, lambda t: np.array([0.01 * np.sin(t), -0.03, 0.0]), np.eye(3))
    assert env is not None and np.allclose(env.amplitude_m, [0.01, 0.03, 0.0], atol=1e-4)
