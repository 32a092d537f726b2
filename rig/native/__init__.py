"""The compiled core of the simulated world's 1 kHz step (arm_core.c), and its ctypes binding.

`Chain` is a serial chain of revolute joints read from a Pinocchio model (its joint placements, axes and
inertias; the C code knows no robot), with Featherstone's RNEA, CRBA and forward dynamics (CRBA, RNEA's bias
forces and a Cholesky solve, with a joint armature and external forces) and a frame's pose and velocity.
`servoj_update` is servoJ's reference (rig.arm.sim.ServoJTracker) and `ArmCore` one step of the simulated
arm (rig.arm.sim.SimulatedArm.step) on state arrays its owner holds.

The library is compiled at first use with the system C compiler (``$CC``, default ``gcc``; -O2, no fused
multiply-adds) into the user cache directory (``platformdirs.user_cache_dir("vms-hil")/native``, or
``$VMS_HIL_NATIVE_DIR``), named by the digest of its source, so a changed source is rebuilt and a fresh
install needs no build step (as fmus.build does for the AUV FMU). No compiler: one BadInputError line.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hil.errors import BadInputError

NATIVE_DIR_ENV = "VMS_HIL_NATIVE_DIR"
SOURCE = Path(__file__).with_name("arm_core.c")
MAX_DOF = 12  # arm_core.c's MAX_DOF
TRACKER_MISC = 3  # servoj_update's state after q_r, qd_r, start, goal: elapsed, stopping, deceleration
# arm_new's flags
LOOP_ENABLED, LOOP_INTEGRAL, LOOP_FEEDFORWARD = 1, 2, 4

Vec = NDArray[np.float64]
_P = ctypes.c_void_p
_D = ctypes.c_double
_I = ctypes.c_int
_SIGNATURES: dict[str, tuple[type | None, list[type]]] = {
    "chain_new": (_P, [_I, _P, _P, _P, _P, _P, _P, _P]),
    "chain_free": (None, [_P]),
    "chain_rnea": (None, [_P, _P, _P, _P, _P, _P, _P]),
    "chain_crba": (None, [_P, _P, _P]),
    "chain_forward_dynamics": (_I, [_P, _P, _P, _P, _P, _P, _P, _P]),
    "chain_frame_motion": (None, [_P, _P, _P, _I, _P, _P, _P]),
    "servoj_update": (None, [_I, _P, _P, _P, _D]),
    "arm_new": (_P, [_P, _P, _I, _P, _P, _P, _P, _I, _P]),
    "arm_free": (None, [_P]),
    "arm_bind": (None, [_P, _P, _P, _P, _P, _P, _P, _P]),
    "arm_step": (None, [_P, _D, _P]),
    "arm_tcp_motion": (None, [_P, _P]),
}
_library: ctypes.CDLL | None = None


def build_dir() -> Path:
    """Where the compiled core goes: ``$VMS_HIL_NATIVE_DIR``, else the user cache dir's ``native`` folder."""
    override = os.environ.get(NATIVE_DIR_ENV)
    return Path(override) if override else Path(_cache_dir()) / "native"


def _cache_dir() -> str:
    import platformdirs

    return platformdirs.user_cache_dir("vms-hil")


def source_digest() -> str:
    """A digest of the C source and of this builder (their change rebuilds the library)."""
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:12]


def _compile_command(cc: str, output: Path) -> list[str]:
    return [
        cc, "-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra",
        str(SOURCE), "-o", str(output), "-lm",
    ]  # fmt: skip


def ensure_built() -> Path:
    """The path of the compiled core, compiled first if there is none for the current source."""
    library = build_dir() / f"arm_core-{source_digest()}.so"
    if library.is_file():
        return library
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BadInputError(
            f"no C compiler found: '{cc}' is not on PATH. The simulated world's core (rig/native/arm_core.c) "
            "is compiled at first use: install gcc (e.g. `apt-get install gcc`), or set CC to a C compiler."
        )
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="arm_core-", dir=library.parent) as tmp:
        built = Path(tmp) / library.name
        result = subprocess.run(_compile_command(cc, built), capture_output=True, text=True, timeout=120)
        if result.returncode != 0:
            raise BadInputError(f"compiling {SOURCE.name} failed:\n{result.stderr.strip()}")
        built.replace(library)  # atomic: a concurrent process never loads a half-written library
    return library


def library() -> ctypes.CDLL:
    """The loaded core (built at first use), its functions' signatures declared."""
    global _library
    if _library is None:
        lib = ctypes.CDLL(str(ensure_built()))
        for name, (restype, argtypes) in _SIGNATURES.items():
            function = getattr(lib, name)
            function.restype, function.argtypes = restype, argtypes
        _library = lib
    return _library


def _pointer(array: Vec) -> int:
    """The data address of a C-contiguous float64 (or int32) array the caller keeps alive."""
    return array.ctypes.data


def _doubles(x: object, shape: tuple[int, ...] | None = None) -> Vec:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise ValueError(f"expected an array of shape {shape}, got {a.shape}")
    return a


class Chain:
    """A serial chain of revolute joints in C, read from a Pinocchio model (every joint revolute: RX, RY, RZ
    or RevoluteUnaligned, one degree of freedom each). Gravity is an argument of each call (base axes)."""

    def __init__(self, model: pin.Model) -> None:
        n = model.njoints - 1
        if not 1 <= n <= MAX_DOF or model.nq != n or model.nv != n:
            raise ValueError(f"model must be a chain of 1..{MAX_DOF} revolute joints, got nq = {model.nq}")
        axes = np.empty((n, 3))
        for i in range(n):
            joint = model.joints[i + 1]
            kind = joint.shortname()
            if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
                axes[i] = np.eye(3)["XYZ".index(kind[-1])]
            elif kind == "JointModelRevoluteUnaligned":
                axes[i] = joint.extract().axis
            else:
                raise ValueError(f"model joint {model.names[i + 1]!r} is a {kind}: only revolute joints")
        self.n = n
        self.parents = np.array([p - 1 for p in model.parents[1:]], dtype=np.int32)  # the universe -> -1
        placements = [model.jointPlacements[i] for i in range(1, n + 1)]
        inertias = [model.inertias[i] for i in range(1, n + 1)]
        arrays = (
            self.parents,
            _doubles([m.rotation for m in placements]),
            _doubles([m.translation for m in placements]),
            _doubles(axes),
            _doubles([body.mass for body in inertias]),
            _doubles([body.lever for body in inertias]),
            _doubles([body.inertia for body in inertias]),
        )
        self._lib = library()
        handle = self._lib.chain_new(n, *(_pointer(a) for a in arrays))
        if not handle:
            raise ValueError("the model's joint tree is not a chain with parents before children")
        self.handle = handle

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self._lib.chain_free(handle)
            self.handle = None

    def _vector(self, x: Vec, name: str) -> Vec:
        a = np.ascontiguousarray(x, dtype=np.float64)
        if a.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},), got {a.shape}")
        return a

    def _fext(self, fext: Vec | None) -> int | None:
        return None if fext is None else _pointer(_doubles(fext, (self.n, 6)))

    def rnea(self, q: Vec, qd: Vec, qdd: Vec, gravity: Vec, fext: Vec | None = None) -> Vec:
        """tau = M(q) qdd + C(q, qd) qd + g(q) - sum J_i^T fext_i (fext: n x 6, each joint's local frame)."""
        tau = np.empty(self.n)
        arrays = (
            self._vector(q, "q"),
            self._vector(qd, "qd"),
            self._vector(qdd, "qdd"),
            _doubles(gravity, (3,)),
        )
        fx = None if fext is None else _doubles(fext, (self.n, 6))
        self._lib.chain_rnea(
            self.handle, *map(_pointer, arrays), None if fx is None else _pointer(fx), _pointer(tau)
        )
        return tau

    def gravity(self, q: Vec, gravity: Vec) -> Vec:
        """The generalised gravity g(q) (RNEA at rest)."""
        zero = np.zeros(self.n)
        return self.rnea(q, zero, zero, gravity)

    def mass_matrix(self, q: Vec) -> Vec:
        """M(q), n x n, full (CRBA)."""
        M = np.empty((self.n, self.n))
        self._lib.chain_crba(self.handle, _pointer(self._vector(q, "q")), _pointer(M))
        return M

    def forward_dynamics(
        self, q: Vec, qd: Vec, tau: Vec, gravity: Vec, fext: Vec | None = None, armature: Vec | None = None
    ) -> Vec:
        """qdd = (M(q) + diag(armature))^-1 (tau - b(q, qd, fext)). FloatingPointError if the matrix is not
        positive definite (e.g. a NaN state)."""
        qdd = np.empty(self.n)
        arrays = (
            self._vector(q, "q"),
            self._vector(qd, "qd"),
            self._vector(tau, "tau"),
            _doubles(gravity, (3,)),
        )
        fx = None if fext is None else _doubles(fext, (self.n, 6))
        arm = None if armature is None else self._vector(armature, "armature")
        status = self._lib.chain_forward_dynamics(
            self.handle, *map(_pointer, arrays), None if fx is None else _pointer(fx),
            None if arm is None else _pointer(arm), _pointer(qdd),
        )  # fmt: skip
        if status != 0:
            raise FloatingPointError("the mass matrix is not positive definite")
        return qdd

    def frame_motion(self, q: Vec, qd: Vec, joint: int, placement: pin.SE3) -> tuple[Vec, Vec, Vec, Vec]:
        """(p, R, v, w) of a frame fixed to joint ``joint`` (0-based) at ``placement``: its pose in the base
        and its velocity in base axes at its origin (Pinocchio's LOCAL_WORLD_ALIGNED)."""
        if not 0 <= joint < self.n:
            raise ValueError(f"joint must be in [0, {self.n}), got {joint}")
        out = np.empty(18)
        R, p = _doubles(placement.rotation), _doubles(placement.translation)
        q, qd = self._vector(q, "q"), self._vector(qd, "qd")
        self._lib.chain_frame_motion(
            self.handle, _pointer(q), _pointer(qd), joint, _pointer(R), _pointer(p), _pointer(out)
        )
        return out[:3], out[3:12].reshape(3, 3), out[12:15], out[15:]


def servoj_update(servo: Vec, qd_max: Vec, state: Vec, h: float) -> None:
    """Advance servoJ's reference by h seconds in place. servo: (time, gain, lookahead); state: q_r, qd_r,
    start, goal (n each), elapsed, stopping (0/1), deceleration (rig.arm.sim.ServoJTracker's layout)."""
    n = qd_max.shape[0]
    if state.shape != (4 * n + TRACKER_MISC,) or servo.shape != (3,) or not state.flags.c_contiguous:
        raise ValueError(f"state must have shape ({4 * n + TRACKER_MISC},) and servo (3,)")
    library().servoj_update(n, _pointer(servo), _pointer(qd_max), _pointer(state), h)


class ArmCore:
    """One step of the simulated arm (rig.arm.sim.SimulatedArm.step) in C, on state arrays the owner holds
    and keeps alive: q, qd, qdd, tau, integral (n each), the tracker's state (`servoj_update`'s layout) and
    the plant's effective gravity (3, base axes), all float64 C-contiguous and never replaced (the core
    holds their addresses)."""

    def __init__(
        self,
        plant: Chain,
        controller: Chain,
        flags: int,
        gains: tuple[Vec, Vec, Vec],
        limits: tuple[Vec, Vec, Vec, Vec, Vec],
        servo: tuple[float, float, float],
        controller_gravity: Vec,
        tcp_joint: int,
        tcp: pin.SE3,
        state: tuple[Vec, Vec, Vec, Vec, Vec, Vec, Vec],
    ) -> None:
        n = plant.n
        if controller.n != n or not 0 <= tcp_joint < n:
            raise ValueError("plant and controller must have the same joints, and tcp_joint be one of them")
        self._lib = plant._lib
        self._chains = (plant, controller)  # the core points at them
        sizes = (n, n, n, n, n, 4 * n + TRACKER_MISC, 3)
        for array, size in zip(state, sizes, strict=True):
            if array.dtype != np.float64 or array.shape != (size,) or not array.flags.c_contiguous:
                raise ValueError("state arrays must be C-contiguous float64 of the documented sizes")
        self._state = state
        tcp_floats = np.concatenate([np.asarray(tcp.rotation).ravel(), tcp.translation])
        handle = self._lib.arm_new(
            plant.handle, controller.handle, flags,
            _pointer(_doubles(np.concatenate(gains))), _pointer(_doubles(np.concatenate(limits))),
            _pointer(_doubles(servo)), _pointer(_doubles(controller_gravity, (3,))), tcp_joint,
            _pointer(_doubles(tcp_floats)),
        )  # fmt: skip
        if not handle:
            raise ValueError("arm_new refused the arm's description")
        self.handle = handle
        self._lib.arm_bind(handle, *(_pointer(a) for a in state))
        self._step = self._lib.arm_step
        self._tcp_motion = self._lib.arm_tcp_motion
        self._motion = np.empty(18)
        self._motion_ptr = _pointer(self._motion)

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self._lib.arm_free(handle)
            self.handle = None

    def step(self, h: float, wrench: int | None) -> None:
        """One step of h seconds; wrench: the address of a [f; tau] float64 array (base axes at the tcp)
        the caller keeps alive, or None. A non-finite state stays non-finite (the owner checks)."""
        self._step(self.handle, h, wrench)

    def tcp_motion(self) -> Vec:
        """The tcp's p (3), R (9, row-major), v (3), w (3) in the base now: a view refilled by each call."""
        self._tcp_motion(self.handle, self._motion_ptr)
        return self._motion
