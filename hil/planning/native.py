"""The compiled evaluation of base-placement candidates (rig/native/pso_core.c), bit for bit the numpy path.

``BasePlacementProblem.evaluate`` and ``feasible`` run the closed-form IK, the Jacobian, the sigma_min screen
and the directional index of eq. (8) on (candidates x trajectory points) small arrays: in numpy that is a few
hundred operations of ~1 us overhead each per call, on batches of a few hundred points. ``PlacementKernel``
runs the same expressions point by point in C (one call per batch). The C code repeats the numpy expressions
operation for operation (IEEE double, no fused multiply-adds, the libm functions numpy calls, the sums in
the order numpy accumulates them), so its results are the numpy path's to the bit; the problem confirms it
on a sample before it uses the kernel (``BasePlacementProblem``), and falls back to numpy where it differs
or where no C compiler is found.

The library is compiled at first use like rig.native's core (``$CC``, default gcc) into rig.native's build
directory, named by the digest of its source and this module: -ffp-contract=off (no fused multiply-adds),
-fno-builtin (sin, cos, acos, atan2 and hypot are libm's calls, as in numpy), and -O3, whose vectoriser
runs the matrix work's independent lanes side by side (IEEE operations lane by lane: the same bits as -O2,
~20 % faster).
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import rig.native
from hil.errors import BadInputError

Vec = NDArray[np.float64]
BoolVec = NDArray[np.bool_]

SOURCE = Path(rig.native.__file__).parent / "pso_core.c"
N_PARAMS = 50  # pso_core.c's N_PARAMS
N_POINT = 24  # pso_core.c's N_POINT
_P, _I = ctypes.c_void_p, ctypes.c_int
_lock = threading.Lock()
_library: ctypes.CDLL | None = None
_unavailable = False


FLAGS = ("-O3", "-ffp-contract=off", "-fno-builtin", "-fno-math-errno")
"""pso_core.c's flags (the module docstring says why each)."""


def library() -> ctypes.CDLL | None:
    """The loaded kernel library (compiled at first use by rig.native.compile_shared, named by the digest of
    its source and this module), or None when it cannot be built (no compiler: the numpy path answers)."""
    global _library, _unavailable
    if _library is not None:
        return _library
    with _lock:
        if _library is None and not _unavailable:
            digest = rig.native.digest((SOURCE, Path(__file__)))
            try:
                path = rig.native.compile_shared("pso-core", (SOURCE,), FLAGS, digest)
            except BadInputError:
                _unavailable = True
                return None
            lib = ctypes.CDLL(str(path))
            lib.placement_batch.restype = _I
            lib.placement_batch.argtypes = [_I, _I, _P, _P, _P, _I, _P, _P, _P, _P]
            _library = lib
    return _library


class PlacementKernel:
    """One problem's constants for pso_core.c's ``placement_batch``: ``points`` (m, 24) per trajectory
    point, ``params`` (50,) (the layouts of pso_core.c). Picklable (it holds arrays only; the library is
    loaded in whichever process calls it)."""

    def __init__(self, points: Vec, params: Vec) -> None:
        self.points = np.ascontiguousarray(points, dtype=float)
        self.params = np.ascontiguousarray(params, dtype=float)
        if self.points.ndim != 2 or self.points.shape[1] != N_POINT or self.params.shape != (N_PARAMS,):
            raise ValueError(f"points must be (m, {N_POINT}) and params ({N_PARAMS},)")
        self._points_at, self._params_at = self.points.ctypes.data, self.params.ctypes.data

    def __getstate__(self) -> dict[str, Vec]:
        return {"points": self.points, "params": self.params}  # the addresses are the process's own

    def __setstate__(self, state: dict[str, Vec]) -> None:
        self.__init__(state["points"], state["params"])  # type: ignore[misc]

    def _call(self, offsets: Vec, mode: int) -> tuple[int, Vec, BoolVec, Vec, BoolVec] | None:
        lib = library()
        if lib is None:
            return None
        offsets = np.ascontiguousarray(offsets, dtype=float)
        n, m = len(offsets), len(self.points)
        if mode == 0:
            o, ok, q = np.empty((n, m)), np.empty((n, m), dtype=np.bool_), np.empty((n, m, 6))
            feasible = None
            out = (o.ctypes.data, ok.ctypes.data, q.ctypes.data, None)
        else:
            o = ok = q = None
            feasible = np.empty(n, dtype=np.bool_)
            out = (None, None, None, feasible.ctypes.data)
        count = lib.placement_batch(n, m, offsets.ctypes.data, self._points_at, self._params_at, mode, *out)
        return count, o, ok, q, feasible  # type: ignore[return-value]

    def evaluate(self, offsets: Vec) -> tuple[Vec, BoolVec, Vec] | None:
        """(o (n, m), point feasible (n, m), q (n, m, 6)) of displacements (n, 3); None where the numpy path
        must answer: no library, or a single IK-feasible point in the batch (numpy's einsum then sums a
        1-column batch in another order)."""
        out = self._call(offsets, 0)
        if out is None or out[0] == 1:
            return None
        return out[1], out[2], out[3]

    def feasible(self, offsets: Vec) -> BoolVec | None:
        """Whether each displacement (n, 3) is feasible along the whole task (n,); None as in evaluate."""
        out = self._call(offsets, 1)
        if out is None or out[0] == 1:
            return None
        return out[4]
