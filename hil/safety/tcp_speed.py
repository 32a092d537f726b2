"""An upper bound of the TCP's linear speed |J_v(q) qd| from the joint speeds alone, without the Jacobian.

The safety supervisor checks the TCP speed every arm tick; its exact value J_v(q) qd needs the frame
Jacobian (a Pinocchio kinematics pass), the largest single cost of a supervisor tick. Most ticks are far
below the limit, and a bound that needs only qd proves it: the exact speed is then computed only for the
ticks the bound cannot clear (hil.system.safety), so the check trips exactly as before.

The bound, for a serial chain of revolute joints with unit axes a_i through the joint origins o_i and the
TCP at p: v = sum_i qd_i a_i x (p - o_i). Consecutive joints whose axes are parallel in every configuration
(joint i+1's placement maps its axis onto joint i's: the UR's shoulder, elbow and wrist 1) share one axis
a, and with the partial sums S_l = qd_g1 + ... + qd_gl of such a group g1..gm,

    sum_j qd_gj a x (p - o_gj) = a x (S_m (p - o_gm) + sum_{l<m} S_l (o_g(l+1) - o_gl)),

so its contribution is at most |S_m| r_gm + sum_{l<m} |S_l| d_l, where d_l is the distance between the
consecutive axes (the part of joint g(l+1)'s placement translation across the axis, which the rotations
about a leave as it is) and r_i bounds the distance of the TCP from axis i: the part of joint i+1's
translation across a_i plus the lengths of every translation after it, up to the TCP (the triangle
inequality; rotations keep lengths). Counter-rotating parallel joints, which hold the tool still, thus do
not add up. The bound holds in exact arithmetic for the model's placements; the margin of
:meth:`TcpSpeedBound.proves_below` covers the rounding of the bound and of the Jacobian's product.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import accumulate
from operator import itemgetter, mul, sub
from typing import Any

import numpy as np
import pinocchio as pin

#: The unit axis of Pinocchio's revolute joint models about a principal axis, in the joint's frame.
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
#: Slack of the bound, relative to the largest reach times the sum of |qd|, plus 1 m/s: the rounding of the
#: bound's sums, of the Jacobian's entries, of J_v(q) qd and of its norm is some 1e-15 of that scale.
RELATIVE_SLACK = 1e-9


def _across(axis: tuple[float, float, float], t: np.ndarray) -> float:
    """|t - (t . axis) axis|: the length of t across a unit axis."""
    along = float(np.dot(t, axis))
    return float(np.linalg.norm(t - along * np.asarray(axis)))


class TcpSpeedBound:
    """|J_v(q) qd| <= :meth:`bound` (qd) for every q, of a serial chain of revolute joints (see the module).

    ``groups``: per run of parallel-axis joints, the joint indices and the coefficients of the partial sums'
    magnitudes (the distances d_l, then r of the group's last joint); ``reach``: r_i of each joint alone
    (the bound without the grouping, the scale of the rounding slack).
    """

    def __init__(self, groups: list[tuple[tuple[int, ...], tuple[float, ...]]], reach: tuple[float, ...]):
        if sorted(i for indices, _ in groups for i in indices) != list(range(len(reach))):
            raise ValueError("groups must cover every joint once")
        for indices, coefficients in groups:
            if len(indices) != len(coefficients) or not all(
                c >= 0 and math.isfinite(c) for c in coefficients
            ):
                raise ValueError("each group needs one finite coefficient >= 0 per joint")
        self.groups = groups
        self.reach = reach
        self.n = len(reach)
        # the bound as sum_k c_k |prefix[end_k] - prefix[start_k]|, prefix[j] = qd_0 + ... + qd_(j-1): each
        # term's partial sum S_l of its group (terms with c = 0 left out)
        terms = [
            (c, indices[0], i + 1) for indices, cs in groups for i, c in zip(indices, cs, strict=True) if c
        ]
        self._coefficients = tuple(c for c, _, _ in terms)
        self._starts = _getter([start for _, start, _ in terms])
        self._ends = _getter([end for _, _, end in terms])
        self._max_reach = max(reach, default=0.0)

    @classmethod
    def of_model(cls, model: pin.Model, frame_id: int) -> TcpSpeedBound:
        """The bound of a Pinocchio model whose joints 1..n are a chain of revolute joints about a principal
        axis (RX, RY, RZ) and whose frame ``frame_id`` (the TCP) hangs from joint n; ValueError otherwise."""
        n = model.njoints - 1
        if model.nq != n or model.nv != n or n < 1:
            raise ValueError("the model must have one revolute degree of freedom per joint")
        axes = []
        for i in range(1, n + 1):
            name = model.joints[i].shortname()
            if name not in _AXES or model.parents[i] != i - 1:
                raise ValueError(f"joint {i} is {name} with parent {model.parents[i]}: not a revolute chain")
            axes.append(_AXES[name])
        frame = model.frames[frame_id]
        if frame.parentJoint != n:
            raise ValueError(f"frame {frame.name!r} does not hang from the last joint")
        # translations[k]: joint k+1's placement translation, in joint k's frame (k = 1..n-1; index 0 is
        # joint 1 in the base, unused), then the TCP's in joint n's frame
        translations = [model.jointPlacements[i].translation.copy() for i in range(1, n + 1)]
        translations.append(frame.placement.translation.copy())
        lengths = [float(np.linalg.norm(t)) for t in translations]
        # r_i: across a_i of the next translation, plus the lengths of all after it (0-based joint i)
        reach = tuple(_across(axes[i], translations[i + 1]) + sum(lengths[i + 2 :]) for i in range(n))
        parallel = [  # joint i+1's axis, mapped into joint i's frame by its placement, is joint i's
            tuple((model.jointPlacements[i + 2].rotation @ np.asarray(axes[i + 1])).tolist()) == axes[i]
            for i in range(n - 1)
        ]
        groups: list[tuple[tuple[int, ...], tuple[float, ...]]] = []
        start = 0
        for i in range(n):
            if i < n - 1 and parallel[i]:
                continue
            indices = tuple(range(start, i + 1))
            # d_l: joint g(l+1)'s translation across the shared axis; then r of the group's last joint
            gaps = [_across(axes[g], translations[g + 1]) for g in indices[:-1]]
            groups.append((indices, (*gaps, reach[i])))
            start = i + 1
        return cls(groups, reach)

    def bound(self, qd: list[float]) -> float:
        """The bound on |J_v(q) qd|, m/s, for joint speeds ``qd`` (rad/s) as floats."""
        prefix = [0.0, *accumulate(qd)]
        partial_sums = map(sub, self._ends(prefix), self._starts(prefix))
        return sum(map(mul, self._coefficients, map(abs, partial_sums)))

    def proves_below(self, q: Any, qd: Any, limit: float) -> bool:
        """True if q is finite (the Jacobian is then finite) and qd's bound, with its rounding slack, is
        below ``limit``: |J_v(q) qd| < limit without computing it. False (compute it) for anything else:
        another size or kind, NaN or inf, a bound at or above the limit."""
        try:
            q_values, qd_values = q.tolist(), qd.tolist()
            if len(q_values) != self.n or len(qd_values) != self.n or not math.isfinite(sum(q_values)):
                return False
            speed = self.bound(qd_values)
            # the rounding of the bound, of the Jacobian and of its product are some 1e-15 of this scale
            slack = RELATIVE_SLACK * (self._max_reach * sum(map(abs, qd_values)) + 1.0)
        except (AttributeError, TypeError):  # not an array, nested lists, complex entries
            return False
        return speed + slack < limit


def _getter(indices: list[int]) -> Callable[[list[float]], tuple[float, ...]]:
    """The entries at ``indices`` as a tuple, in one call (itemgetter returns a bare value for one)."""
    if len(indices) > 1:
        return itemgetter(*indices)
    return lambda values: tuple(values[i] for i in indices)
