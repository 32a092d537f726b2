"""Motion cueing: the vehicle's pose in the world -> a platform pose inside the workspace.

The emulation origin is the world pose of the vehicle that the platform's home pose stands for. The vehicle's
displacement from it, D = origin^-1 * vehicle (in the origin's axes, [x, y, z, roll, pitch, yaw]), is scaled
per axis, clipped to the platform's pose limits, and, if a leg is still out of its stroke, shrunk towards home
along the same direction until every leg fits (home is always inside). Every clip is recorded, so the run can
log it; nothing is clipped silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import le, mul

import numpy as np
from numpy.typing import NDArray

from hil.frames import Pose
from rig import vec3
from rig.stewart.geometry import (
    POSE_AXES,
    WORKSPACE_TOLERANCE,
    StewartGeometry,
    leg_lengths_floats,
    pose_floats_from_displacement,
    rows_to_rpy,
)

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class ClipRecord:
    """One clip: ``axis`` is a pose axis ("x" .. "yaw") clipped to its limit, or "legs" for the shrink
    towards home that a leg stroke forced (then ``requested``/``applied`` are the shrink factor 1 -> s)."""

    t: float
    axis: str
    requested: float
    applied: float


@dataclass(frozen=True)
class CueResult:
    """The platform pose to command, the displacement it stands for, and the clips made to reach it."""

    pose: Pose
    displacement: Vec
    clips: tuple[ClipRecord, ...]
    #: ``pose`` as floats (position 3-tuple, row-major rotation 9-tuple; rig.vec3): the same numbers
    pose_floats: tuple[vec3.V3, vec3.M3] | None = None

    @property
    def clipped(self) -> bool:
        """Whether any axis was clipped to the workspace."""
        return bool(self.clips)


@dataclass
class MotionCueing:
    """Maps vehicle poses (world, z-up) to platform poses (platform in base) inside ``geometry``'s workspace.

    ``scale`` multiplies the displacement per axis [x, y, z, roll, pitch, yaw] before clipping (1: one to
    one; < 1 to fit a large vehicle motion into a small platform). ``clips`` accumulates every ClipRecord.
    """

    geometry: StewartGeometry
    origin: Pose = field(default_factory=Pose)
    scale: Vec = field(default_factory=lambda: np.ones(6))
    bisection_steps: int = 30
    clips: list[ClipRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        scale = np.asarray(self.scale, dtype=float)
        if scale.shape != (6,) or not np.all(np.isfinite(scale)) or np.any(scale < 0.0):
            raise ValueError("scale must be 6 finite non-negative factors [x, y, z, roll, pitch, yaw]")
        self.scale = scale
        # the origin and scale as floats, made again when either attribute is given a new object
        self._floats: tuple[Pose, Vec, vec3.V3, vec3.M3, list[float]] | None = None

    def displacement(self, vehicle: Pose) -> Vec:
        """The scaled, unclipped displacement of ``vehicle`` from the emulation origin."""
        return np.array(self._displacement(vec3.vec(vehicle.position), vec3.mat(vehicle.rotation)))

    def _displacement(self, p: vec3.V3, R: vec3.M3) -> list[float]:
        # origin^-1 * vehicle on floats (this runs every 33 Hz cycle: rig.vec3's reason)
        origin, scale = self.origin, self.scale
        if self._floats is None or self._floats[0] is not origin or self._floats[1] is not scale:
            R0 = vec3.mat(origin.rotation)
            R0t = (R0[0], R0[3], R0[6], R0[1], R0[4], R0[7], R0[2], R0[5], R0[8])
            self._floats = (origin, scale, vec3.vec(origin.position), R0t, scale.tolist())
        _, _, p0, R0t, factors = self._floats
        relative = (*vec3.mv(R0t, vec3.sub(p, p0)), *rows_to_rpy(vec3.mm(R0t, R)))
        return list(map(mul, factors, relative))  # (six of each: s * d per axis)

    def cue(self, vehicle: Pose, t: float = 0.0) -> CueResult:
        """The platform pose for ``vehicle`` at time ``t`` (s), clipped into the workspace."""
        return self.cue_floats(vec3.vec(vehicle.position), vec3.mat(vehicle.rotation), t)

    def cue_floats(self, p: vec3.V3, R: vec3.M3, t: float = 0.0) -> CueResult:
        """:meth:`cue` of the vehicle pose as floats (position 3-tuple, row-major rotation 9-tuple)."""
        if not math.isfinite(sum((*p, *R))):  # a NaN or an inf makes the sum non-finite (as would ~1e308 m)
            raise ValueError("vehicle pose must be finite")
        g = self.geometry
        requested = self._displacement(p, R)
        lows, highs = g._pose_limits  # type: ignore[attr-defined]
        clipped = requested
        clips = []
        outer_lows, outer_highs = g._outer_pose_limits  # type: ignore[attr-defined]
        if not (all(map(le, outer_lows, requested)) and all(map(le, requested, outer_highs))):
            clipped = list(requested)
            for i, (axis, r, lo, hi) in enumerate(zip(POSE_AXES, requested, lows, highs, strict=True)):
                # Beyond a limit by more than the workspace tolerance: clip (a round-off excess is no clip).
                if r < lo - WORKSPACE_TOLERANCE or r > hi + WORKSPACE_TOLERANCE:
                    clipped[i] = min(max(r, lo), hi)
                    clips.append(ClipRecord(t, axis, float(r), float(clipped[i])))
        pose = pose_floats_from_displacement(g, clipped)
        if not self._legs_fit(pose):
            lo, hi = 0.0, 1.0  # shrink factor: lo always fits (home), hi does not
            for _ in range(self.bisection_steps):
                mid = 0.5 * (lo + hi)
                shrunk = pose_floats_from_displacement(g, [mid * d for d in clipped])
                lo, hi = (mid, hi) if self._legs_fit(shrunk) else (lo, mid)
            clipped = [lo * d for d in clipped]
            clips.append(ClipRecord(t, "legs", 1.0, lo))
            pose = pose_floats_from_displacement(g, clipped)
        self.clips.extend(clips)
        # (pose_from_displacement(g, clipped): the floats the leg check had)
        return CueResult(vec3.pose(*pose), np.array(clipped), tuple(clips), pose)

    def _legs_fit(self, pose: tuple[vec3.V3, vec3.M3]) -> bool:
        g = self.geometry
        legs = leg_lengths_floats(g, *pose)  # (finite: the pose is; then min/max decide as all() would)
        return g.leg_min - WORKSPACE_TOLERANCE <= min(legs) and max(legs) <= g.leg_max + WORKSPACE_TOLERANCE
