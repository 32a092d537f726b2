"""The compiled core: the simulated world's 1 kHz step (arm_core.c, world_core.c) and the forward dynamics
controller's cycle (fdc_core.c), and its ctypes binding.

`Chain` is a serial chain of revolute joints read from a Pinocchio model (its joint placements, axes and
inertias; the C code knows no robot), with Featherstone's RNEA, CRBA and forward dynamics (CRBA, RNEA's bias
forces and a Cholesky solve, with a joint armature and external forces) and a frame's pose and velocity.
`servoj_update` is servoJ's reference (rig.arm.sim.ServoJTracker) and `ArmCore` one step of the simulated
arm (rig.arm.sim.SimulatedArm.step) on state arrays its owner holds. `PlatformFilter` is the followed
platform's filter (rig.world.FollowedPlatform) and `WorldCore` the world's sub-steps (rig.world.World) for
a fixed or followed platform and a hinged object, grasped or not, or none. `FdcCore` is the forward
dynamics controller's cycle (hil.control.fdc, paper eq. (5)-(6); fdc_core.c) on a `Chain` of the FDC's
nominal arm.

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
import struct
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hil.errors import BadInputError

NATIVE_DIR_ENV = "VMS_HIL_NATIVE_DIR"
_HERE = Path(__file__).parent
SOURCES = (_HERE / "arm_core.c", _HERE / "world_core.c", _HERE / "fdc_core.c", _HERE / "stewart_core.c")
HEADERS = (_HERE / "core.h",)
MAX_DOF = 12  # arm_core.c's MAX_DOF
TRACKER_MISC = 3  # servoj_update's state after q_r, qd_r, start, goal: elapsed, stopping, deceleration
# arm_new's flags
LOOP_ENABLED, LOOP_INTEGRAL, LOOP_FEEDFORWARD = 1, 2, 4
# world_core.c's layouts: the platform's state (p, R, v, w, a, alpha, t, the target's p and R, t in ns, the
# set-point ramp), the base's state (p, R, v, w, moving), the hinge's description and a history row (t, the
# platform's p and R)
PLATFORM_STATE, PLATFORM_T, PLATFORM_TARGET, PLATFORM_T_NS, PLATFORM_RAMP_ACTIVE = 68, 24, 25, 37, 67
BASE_STATE = 19
HINGE_DESCRIPTION, GRASP_DESCRIPTION, HISTORY_ROW = 27, 16, 13
# ... and the outputs of its exported object functions: the grasp frame's motion (p, R, v, w, the lever from
# the hinge, the hinge axis) and the grasp's wrench (f, tau, lever, the object's torque at the grasp point)
HINGE_MOTION, GRASP_WRENCH = 24, 12
# fdc_core.c's layouts: its parameters (FdcCore's argument order) and its status (b, saturated, sigma_min)
FDC_PARAMS, FDC_STATUS = 13, 3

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
    "servoj_command": (_I, [_I, _P, _P, _P, _P, _P, _P, _P]),
    "arm_new": (_P, [_P, _P, _I, _P, _P, _P, _P, _I, _P]),
    "arm_free": (None, [_P]),
    "arm_bind": (None, [_P, _P, _P, _P, _P, _P, _P, _P]),
    "arm_step": (None, [_P, _D, _P]),
    "arm_frame": (None, [_P, _I, _P, _P]),
    "arm_tcp_motion": (None, [_P, _P]),
    "so3_log": (None, [_P, _P]),
    "so3_exp": (None, [_P, _P]),
    "platform_follow": (_I, [_P, _D, _D, ctypes.c_int64]),
    "platform_hold_at": (_I, [_P, _D, _P, _P]),
    "platform_ramp": (None, [_P, ctypes.c_int64, _P, _P, ctypes.c_int64]),
    "world_platform_pose": (_I, [_P, _D, _D, _P]),
    "world_new": (_P, [_P, _P, _P, _P, _P, _I, _D, _P, _P, _P, _P, _I]),
    "world_record": (ctypes.c_int64, [_P, _D]),
    "world_history_count": (ctypes.c_int64, [_P]),
    "world_free": (None, [_P]),
    "world_set_object": (None, [_P, _I, _P, _I, _P]),
    "world_tcp": (None, [_P, _P]),
    "world_ft_wrench": (None, [_P, _I, _P, _I, _P, _D, _P, _I, _P]),
    "world_base_motion": (None, [_P]),
    "world_advance": (_I, [_P, ctypes.c_int64, ctypes.c_int64, _I]),
    "hinge_grasp_motion": (None, [_P, _D, _D, _P]),
    "hinge_axial_torque": (_D, [_P, _D, _P]),
    "hinge_step_flat": (None, [_P, _P, _D, _P, _P]),
    "grasp_wrench_flat": (None, [_P, _P, _P, _P]),
    "fdc_new": (_P, [_P, _I, _P, _P, _P]),
    "fdc_free": (None, [_P]),
    "fdc_bind": (None, [_P, _P, _P, _P, _P, _P, _P, _P]),
    "fdc_frame_pose": (None, [_P]),
    "fdc_step": (_I, [_P, _D]),
    "fdc_step_twist": (_I, [_P, _P, _D, _D]),
    "fdc_terms": (_I, [_P, _P, _P, _D, _P, _P, _P]),
    "fdc_jlog3": (None, [_P, _P]),
    "fdc_sigma_min": (_D, [_I, _I, _P]),
    "fdc_singularity_damping": (_D, [_D, _D, _D]),
    "fdc_pose_error": (None, [_P, _P, _P, _P, _D, _D, _P]),
    "stewart_legs": (None, [_P, _P, _P, _P, _P, _P]),
    "stewart_forward_kinematics": (_I, [_P, _P, _P, _P, _D, _I, _P, _P]),
    "stewart_can_write": (_I, [_P, _I, _P, _I, _P]),
    "stewart_actuate": (_I, [_P, _P, _P, _I, _P, _P, _P, _D, _I, _P, _P]),
    "stewart_pose_legs": (None, [_P, _P, _P]),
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
    """A digest of the C sources and of this builder (their change rebuilds the library)."""
    return digest((*SOURCES, *HEADERS, Path(__file__)))


def digest(paths: Sequence[Path]) -> str:
    """The first 12 hex digits of the SHA-256 of the files' bytes, in order (a library's build name)."""
    h = hashlib.sha256()
    for path in paths:
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


CORE_FLAGS = ("-O2", "-ffp-contract=off")
"""The core's optimisation flags: no fused multiply-adds (the Python/Pinocchio references' bits)."""


def compile_shared(stem: str, sources: Sequence[Path], flags: Sequence[str], digest: str) -> Path:
    """The shared library ``build_dir()/<stem>-<id>.so`` of C99 ``sources``, compiled first with ``$CC``
    (default gcc), ``flags``, -fPIC -Wall -Wextra and libm if there is none for this id: the caller's
    ``digest`` of what the library is made of, with this builder's own file and ``flags`` added here (a
    change of the command rebuilds every library, whoever calls). Compiled in a temporary file and renamed:
    a concurrent process never loads a half-written library. Raises BadInputError without a compiler or
    when compiling fails."""
    build = hashlib.sha256(digest.encode())
    build.update(Path(__file__).read_bytes())
    build.update("\0".join(flags).encode())
    library = build_dir() / f"{stem}-{build.hexdigest()[:12]}.so"
    if library.is_file():
        return library
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BadInputError(
            f"no C compiler found: '{cc}' is not on PATH. The simulated world's core (rig/native/*.c) "
            "is compiled at first use: install gcc (e.g. `apt-get install gcc`), or set CC to a C compiler."
        )
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"{stem}-", dir=library.parent) as tmp:
        built = Path(tmp) / library.name
        command = [
            cc, "-std=c99", *flags, "-fPIC", "-shared", "-Wall", "-Wextra", *map(str, sources),
            "-o", str(built), "-lm",
        ]  # fmt: skip
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if result.returncode != 0:
            names = ", ".join(path.name for path in sources)
            raise BadInputError(f"compiling rig/native ({names}) failed:\n{result.stderr.strip()}")
        built.replace(library)
    return library


def ensure_built() -> Path:
    """The path of the compiled core, compiled first if there is none for the current source."""
    return compile_shared("core", SOURCES, CORE_FLAGS, source_digest())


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


class _CState:
    """A Python owner of C memory: not copyable or picklable (a copy would share the C object's pointers into
    the original's arrays)."""

    def __reduce_ex__(self, protocol: object) -> object:
        raise TypeError(f"{type(self).__name__} holds compiled-core state and cannot be copied or pickled")


class Chain(_CState):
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


def servoj_command(
    servo: Vec, state: Vec, q: Vec, qd: Vec | None = None, limits: tuple[Vec, Vec, Vec] | None = None
) -> int:
    """A new servoJ set point q into the tracker's state (`servoj_update`'s layout; servo: time, gain,
    lookahead) in place: the interpolation restarts from the interpolated target now. With ``limits``
    (q_min, q_max, qd_limit) and qd, checked first: 1 if q is not finite, 2 if qd is not, 3 if q is outside
    the limits, 4 if |qd| exceeds qd_limit, and nothing changes; else 0. All float64 C-contiguous (n,)."""
    n = q.shape[0]
    if state.shape != (4 * n + TRACKER_MISC,) or servo.shape != (3,) or not state.flags.c_contiguous:
        raise ValueError(f"state must have shape ({4 * n + TRACKER_MISC},) and servo (3,)")
    q = _doubles(q, (n,))
    if limits is None:
        lib = library()
        return lib.servoj_command(n, _pointer(servo), _pointer(state), _pointer(q), None, None, None, None)
    qd = _doubles(qd, (n,))
    low, high, speed = (_doubles(x, (n,)) for x in limits)
    return library().servoj_command(
        n, _pointer(servo), _pointer(state), _pointer(q), _pointer(qd), _pointer(low), _pointer(high),
        _pointer(speed),
    )  # fmt: skip


class ArmCore(_CState):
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
        self.gravity = state[6]
        self.wrench = np.zeros(6)  # the contact wrench of a step ([f; tau], base axes at the tcp)
        self.wrench_address = _pointer(self.wrench)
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
        self.n = n

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self._lib.arm_free(handle)
            self.handle = None

    def step(self, h: float, wrench: bool) -> None:
        """One step of h seconds under the contact wrench in `wrench` (if ``wrench``) or none. A non-finite
        state stays non-finite (the owner checks)."""
        self._step(self.handle, h, self.wrench_address if wrench else None)


class FramePose:
    """A frame fixed to one of an `ArmCore`'s joints (0-based) at ``placement``: its pose in the base at the
    arm's q now, from the kinematics the step and the tcp motion share (one C call). ``joint`` and
    ``placement`` (R (9) then p (3), float64) as the core takes them."""

    def __init__(self, arm: ArmCore, joint: int, placement: pin.SE3) -> None:
        if not 0 <= joint < arm.n:
            raise ValueError(f"joint must be in [0, {arm.n}), got {joint}")
        self._arm = arm  # the core points at it
        self.joint = joint
        self.placement = self._placement = _doubles(
            np.concatenate([np.asarray(placement.rotation).ravel(), placement.translation])
        )
        self._out = np.empty(12)
        self._frame = arm._lib.arm_frame
        self._args = (arm.handle, joint, _pointer(self._placement), _pointer(self._out))

    def pose(self) -> list[float]:
        """p (3) then R (9, row-major), as floats."""
        self._frame(*self._args)
        return self._out.tolist()


def so3_log(R: Vec) -> Vec:
    """The core's SO(3) log map (rig.vec3.rotation_vector) of a 3x3 rotation: the rotation vector."""
    out = np.empty(3)
    library().so3_log(_pointer(_doubles(R, (3, 3))), _pointer(out))
    return out


def so3_exp(w: Vec) -> Vec:
    """The core's SO(3) exp map (rig.vec3.exp3) of a rotation vector: a 3x3 rotation."""
    out = np.empty((3, 3))
    library().so3_exp(_pointer(_doubles(w, (3,))), _pointer(out))
    return out


def platform_state(position: Vec, rotation: Vec) -> Vec:
    """A platform state (world_core.c's layout) at rest at a pose, before its first sample (t = NaN), its
    target the same pose, no set-point ramp."""
    state = np.zeros(PLATFORM_STATE)
    state[0:3], state[3:12] = position, np.asarray(rotation).ravel()
    state[PLATFORM_T] = state[PLATFORM_T_NS] = np.nan
    target = state[PLATFORM_TARGET : PLATFORM_TARGET + 12]
    target[:3], target[3:] = state[0:3], state[3:12]
    return state


class PlatformFilter:
    """rig.world.FollowedPlatform's filter in C on a platform state array its owner keeps (`platform_state`):
    a critically damped second-order filter of natural frequency omega towards the state's target."""

    def __init__(self, state: Vec, omega: float) -> None:
        if state.dtype != np.float64 or state.shape != (PLATFORM_STATE,) or not state.flags.c_contiguous:
            raise ValueError(f"state must be a C-contiguous float64 array of {PLATFORM_STATE}")
        self.state, self.omega = state, float(omega)
        self._address = _pointer(state)
        lib = library()
        self._follow, self._hold_at, self._ramp = lib.platform_follow, lib.platform_hold_at, lib.platform_ramp
        self._held = np.empty(12)
        self._set_point = np.empty(12)  # ramp's argument: p (3), R (9); its addresses taken once
        self._set_point_addresses = (_pointer(self._set_point), _pointer(self._set_point[3:]))

    def advance(self, t: float, t_ns: int | None = None) -> bool:
        """Advance the state to time t (s; t_ns the same in integer ns, default round(t 1e9)); True if it
        moved (t after the state's time). The step follows the target, or the ramp's set point at the
        step's start while a ramp is active."""
        return bool(self._follow(self._address, self.omega, t, round(t * 1e9) if t_ns is None else t_ns))

    def ramp(self, t_ns: int, position: Vec, rotation: Vec, period_ns: int) -> None:
        """A new set point arriving at t_ns, ramped to over period_ns (> 0) from the set point held at t_ns:
        linear in position, along the geodesic in rotation (the first set point is taken at once)."""
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        p, R = _doubles(position, (3,)), _doubles(rotation, (3, 3))
        self._set_point[:3], self._set_point[3:] = p, R.ravel()
        self._ramp(self._address, t_ns, *self._set_point_addresses, period_ns)

    def held(self, t_ns: int) -> tuple[Vec, Vec] | None:
        """The ramp's set point at t_ns as (p, R 3x3) arrays, or None when no ramp is active."""
        out = self._held
        if not self._hold_at(self._address, float(t_ns), _pointer(out), _pointer(out[3:])):
            return None
        return out[:3].copy(), out[3:].reshape(3, 3).copy()


class WorldCore(_CState):
    """rig.world.World's sub-steps in C: the arm (`ArmCore`), the platform fixed or followed (its state
    array, `platform_state`'s layout), the arm's base (a BASE_STATE array) and a hinged object (its state:
    angle, rate, stuck), all arrays the owner keeps; and a ring of the last ``history`` platform poses (t, p,
    R) for the cameras."""

    def __init__(
        self,
        arm: ArmCore,
        mount: tuple[Vec, Vec],
        g_world: Vec,
        followed_omega: float | None,
        platform: Vec,
        base: Vec,
        hinge_state: Vec,
        history: int,
    ) -> None:
        if history < 1:
            raise ValueError(f"history must be >= 1 rows, got {history}")
        for array, size in ((platform, PLATFORM_STATE), (base, BASE_STATE), (hinge_state, 3)):
            if array.dtype != np.float64 or array.shape != (size,) or not array.flags.c_contiguous:
                raise ValueError("state arrays must be C-contiguous float64 of the documented sizes")
        self._lib = arm._lib
        self._ring = np.zeros((history, HISTORY_ROW))
        self._arrays = (arm, platform, base, hinge_state, self._ring)  # the core points at them
        mount_floats = _doubles(np.concatenate([mount[0], np.asarray(mount[1]).ravel()]))
        handle = self._lib.world_new(
            arm.handle, _pointer(arm.gravity), arm.wrench_address, _pointer(mount_floats),
            _pointer(_doubles(g_world, (3,))), followed_omega is not None,
            0.0 if followed_omega is None else followed_omega,
            _pointer(platform), _pointer(base), _pointer(hinge_state), _pointer(self._ring), history,
        )  # fmt: skip
        if not handle:
            raise MemoryError("world_new")
        self.handle = handle
        self._advance = self._lib.world_advance
        # the accessors' output buffers, their addresses taken once (``ndarray.ctypes`` costs ~2 us a call)
        self._tcp_out = np.empty(18)
        self._tcp_address = _pointer(self._tcp_out)
        self._pose_out = np.empty(HISTORY_ROW)
        self._pose_address = _pointer(self._pose_out)

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self._lib.world_free(handle)
            self.handle = None

    def set_object(self, hinge: Vec | None, grasp: Vec | None) -> None:
        """The object: a hinge description (HINGE_DESCRIPTION floats, see world_core.c's world_set_object) or
        None, held by a grasp (GRASP_DESCRIPTION floats) or not (None)."""
        h = None if hinge is None else _doubles(hinge, (HINGE_DESCRIPTION,))
        g = None if grasp is None else _doubles(grasp, (GRASP_DESCRIPTION,))
        self._lib.world_set_object(
            self.handle, h is not None, None if h is None else _pointer(h), g is not None,
            None if g is None else _pointer(g),
        )  # fmt: skip

    def base_motion(self) -> None:
        """The base's motion and the arm's effective gravity from the platform's state now."""
        self._lib.world_base_motion(self.handle)

    def tcp(self) -> Vec:
        """The tcp in the world now: p (3), R (9, row-major), v (3), w (3)."""
        self._lib.world_tcp(self.handle, self._tcp_address)
        return self._tcp_out.copy()

    def advance(self, t0_ns: int, span_ns: int, n: int) -> bool:
        """n sub-steps from t0_ns over span_ns, each end's platform pose recorded; True while the arm's state
        is finite."""
        return bool(self._advance(self.handle, t0_ns, span_ns, n))

    def record(self, t: float) -> None:
        """Record the platform's pose now, at time t (s)."""
        self._lib.world_record(self.handle, t)

    def platform_pose(self, t: float, lead: float) -> tuple[bool, Vec]:
        """(True, the recorded row (t, p (3), R (9)) nearest to t (s; the oldest of equally near ones)), or
        (False, [the oldest row's t, the newest's, ...]) if t is before the oldest row (less 1e-9 s) or more
        than ``lead`` s after the newest."""
        missing = self._lib.world_platform_pose(self.handle, t, lead, self._pose_address)
        return not missing, self._pose_out.copy()

    def history(self) -> Vec:
        """The recorded rows (t, p (3), R (9)), oldest first: a copy."""
        count = self._lib.world_history_count(self.handle)
        capacity = self._ring.shape[0]
        if count <= capacity:
            return self._ring[:count].copy()
        start = count % capacity
        return np.concatenate([self._ring[start:], self._ring[:start]])


def _description(x: object, size: int) -> bytes:
    """A flat description of ``size`` float64 as the immutable bytes the core reads."""
    return _doubles(x, (size,)).tobytes()


class HingeCore:
    """world_core.c's hinged object for one hinge description (HINGE_DESCRIPTION floats, world_set_object's
    layout): the grasp frame's motion (`hinge_grasp_motion`), the axial torque of a wrench at the grasp point
    (`hinge_axial_torque`) and the step (`hinge_step_flat`), on buffers allocated once. rig.objects' hinged
    bodies call it; a copy or a pickle rebuilds it from the description."""

    def __init__(self, description: Vec | bytes) -> None:
        self.description = (
            description if isinstance(description, bytes) else _description(description, HINGE_DESCRIPTION)
        )
        if len(self.description) != 8 * HINGE_DESCRIPTION:
            raise ValueError(f"a hinge description is {HINGE_DESCRIPTION} float64")
        lib = library()
        self._motion_call, self._torque_call = lib.hinge_grasp_motion, lib.hinge_axial_torque
        self._step_call = lib.hinge_step_flat
        self._motion = (ctypes.c_double * HINGE_MOTION)()
        self._stepped = (ctypes.c_double * (3 + HINGE_MOTION))()  # the state, then the motion after the step
        self._wrench = (ctypes.c_double * 6)()
        self._motion_address = ctypes.addressof(self._motion)
        self._state_address = ctypes.addressof(self._stepped)
        self._stepped_motion_address = self._state_address + 3 * ctypes.sizeof(ctypes.c_double)
        self._wrench_address = ctypes.addressof(self._wrench)

    def __reduce__(self) -> tuple[type, tuple[bytes]]:
        return HingeCore, (self.description,)

    def motion(self, angle: float, rate: float) -> list[float]:
        """The grasp frame at (angle, rate): p (3), R (9, row-major), v (3), w (3), the lever r from the hinge
        origin (3), the hinge axis (3), world axes (HINGE_MOTION floats)."""
        self._motion_call(self.description, angle, rate, self._motion_address)
        return self._motion[:]

    def axial_torque(self, angle: float, wrench: list[float] | tuple[float, ...]) -> float:
        """a . (tau + r x f) of the wrench [f; tau] (6 floats) at the grasp point at ``angle``."""
        self._wrench[:] = wrench
        return self._torque_call(self.description, angle, self._wrench_address)

    def step(
        self, angle: float, rate: float, h: float, wrench: list[float] | tuple[float, ...]
    ) -> list[float]:
        """One step of h seconds from (angle, rate) under the wrench [f; tau] (6 floats) at the grasp point:
        [angle, rate, stuck (0.0 / 1.0)] after it, then the grasp frame's `motion` there (27 floats)."""
        out = self._stepped
        out[0], out[1] = angle, rate
        self._wrench[:] = wrench
        self._step_call(
            self.description, self._state_address, h, self._wrench_address, self._stepped_motion_address
        )
        return out[:]


class GraspCore:
    """world_core.c's grasp spring-damper (`grasp_wrench_flat`) for one grasp description (GRASP_DESCRIPTION
    floats: k_lin, d_lin, k_rot, d_rot, the rest pose's p and R), on buffers allocated once; a copy or a
    pickle rebuilds it from the description."""

    def __init__(self, description: Vec | bytes) -> None:
        self.description = (
            description if isinstance(description, bytes) else _description(description, GRASP_DESCRIPTION)
        )
        if len(self.description) != 8 * GRASP_DESCRIPTION:
            raise ValueError(f"a grasp description is {GRASP_DESCRIPTION} float64")
        self._call = library().grasp_wrench_flat
        self._tcp, self._frame = (ctypes.c_double * 18)(), (ctypes.c_double * 18)()
        self._out = (ctypes.c_double * GRASP_WRENCH)()
        self._addresses = tuple(ctypes.addressof(a) for a in (self._tcp, self._frame, self._out))

    def __reduce__(self) -> tuple[type, tuple[bytes]]:
        return GraspCore, (self.description,)

    def wrench(self, tcp: list[float], frame: list[float]) -> list[float]:
        """The wrench for the tcp's and the grasp frame's motions (each p (3), R (9, row-major), v (3), w (3),
        world axes, 18 floats): f (3), tau (3), the lever grasp point -> attachment point (3) and the torque
        tau + lever x f on the object at its grasp point (3) (GRASP_WRENCH floats)."""
        self._tcp[:] = tcp
        self._frame[:] = frame
        self._call(self.description, *self._addresses)
        return self._out[:]


class FtWrench:
    """The ideal F/T reading of a `WorldCore`'s arm now (world_core.c's world_ft_wrench: the contact wrench
    plus the weight of the load beyond the sensor in the effective gravity, sensor axes at its origin), its
    arguments bound once: the sensor's and the tcp's frames, the load's mass and com (sensor frame)."""

    def __init__(self, world: WorldCore, sensor: FramePose, tcp: FramePose, mass: float, com: Vec) -> None:
        self._refs = (world, sensor, tcp)  # the call points at their arrays
        self._com = _doubles(np.array(com, dtype=np.float64), (3,))
        self._out = np.empty(6)
        self._call = world._lib.world_ft_wrench
        self._args = (
            world.handle, sensor.joint, _pointer(sensor.placement), tcp.joint, _pointer(tcp.placement),
            float(mass), _pointer(self._com),
        )  # fmt: skip
        self._out_address = _pointer(self._out)

    def __call__(self, contact: bool) -> Vec:
        """[f; tau] (6), with the arm's contact wrench (``contact``) or none."""
        self._call(*self._args, contact, self._out_address)
        return self._out.copy()


class FdcCore(_CState):
    """The forward dynamics controller's cycle (fdc_core.c's fdc_step, paper eq. (5)-(6)) on a `Chain` of the
    FDC's nominal arm, controlling a frame fixed to joint ``frame_joint`` (0-based) at ``frame``.

    ``params``: FDC_PARAMS floats in fdc_core.c's order (kp, ko, dp, do, b_max, a, iterations, internal_dt,
    velocity_damping, max_position_error, max_orientation_error, the negligible damping, 1 if the speed bound
    is from the previous set point); ``limits``: (q_min, q_max, qd_limit). The arrays the cycle reads and
    writes are allocated here, owned by this object and never replaced (the core holds their addresses):
    `q` (n), `target` (p (3) then R (9)), `qd_sim`, `q_cmd`, `qd_cmd` (n each), `status` (b of eq. (6),
    saturated 0/1, sigma_min or NaN when not needed), `pose` (the frame's p (3) then R (9)) and `twist`
    (`step_twist`'s input: a task twist [v; w], then the target's p (3) and R (9) it moves)."""

    def __init__(
        self, chain: Chain, frame_joint: int, frame: pin.SE3, params: Vec, limits: tuple[Vec, Vec, Vec]
    ) -> None:
        n = chain.n
        if not 0 <= frame_joint < n:
            raise ValueError(f"frame_joint must be in [0, {n}), got {frame_joint}")
        self._lib = chain._lib
        self._chain = chain  # the core points at it
        self.n = n
        frame_floats = _doubles(np.concatenate([np.asarray(frame.rotation).ravel(), frame.translation]))
        handle = self._lib.fdc_new(
            chain.handle, frame_joint, _pointer(frame_floats), _pointer(_doubles(params, (FDC_PARAMS,))),
            _pointer(_doubles(np.concatenate([_doubles(x, (n,)) for x in limits]))),
        )  # fmt: skip
        if not handle:
            raise MemoryError("fdc_new")
        self.handle = handle
        self.q, self.target = np.zeros(n), np.zeros(12)
        self.qd_sim, self.q_cmd, self.qd_cmd = np.zeros(n), np.zeros(n), np.zeros(n)
        self.status, self.pose = np.zeros(FDC_STATUS), np.zeros(12)
        arrays = (self.q, self.target, self.qd_sim, self.q_cmd, self.qd_cmd, self.status, self.pose)
        self._lib.fdc_bind(handle, *(_pointer(a) for a in arrays))
        self._step, self._frame_pose = self._lib.fdc_step, self._lib.fdc_frame_pose
        self.twist = np.zeros(18)
        self._step_twist, self._twist_at = self._lib.fdc_step_twist, _pointer(self.twist)

    def __del__(self) -> None:
        handle = getattr(self, "handle", None)
        if handle:
            self._lib.fdc_free(handle)
            self.handle = None

    def frame_pose(self) -> None:
        """The frame's pose at `q` into `pose` (the kinematics are kept for a `step` at the same q)."""
        self._frame_pose(self.handle)

    def step(self, dt: float) -> bool:
        """One control cycle of dt seconds from `q`, `target` and `qd_sim`; False if the nominal inertia was
        not positive definite (a non-finite q: q_cmd and qd_cmd NaN, qd_sim unchanged) or the command came
        out non-finite (`fdc_step` returns 1)."""
        return self._step(self.handle, dt) == 0

    def step_twist(self, dt: float, max_lead: float) -> bool:
        """`step` towards the target of `twist` moved by its twist over dt (fdc_step_twist: the twist into
        base axes by the frame's pose at the last `frame_pose`, the move pulled back to ``max_lead`` from the
        frame, exp(dt w) R); the moved target is in `target` afterwards. False as for `step`."""
        return self._step_twist(self.handle, self._twist_at, dt, max_lead) == 0

    def terms(self, q: Vec, qd: Vec, b: float) -> tuple[Vec, Vec, Vec]:
        """The model terms the cycle uses at (q, qd) with damping b: the frame's LOCAL_WORLD_ALIGNED Jacobian
        (6 x n), (H(q) + internal_dt b I)^-1 and the Coriolis matrix C(q, qd) (n x n each)."""
        n = self.n
        J, H_inv, C = np.empty((6, n)), np.empty((n, n)), np.empty((n, n))
        q, qd = _doubles(q, (n,)), _doubles(qd, (n,))
        status = self._lib.fdc_terms(
            self.handle, _pointer(q), _pointer(qd), b, _pointer(J), _pointer(H_inv), _pointer(C)
        )
        if status != 0:
            raise FloatingPointError("the nominal inertia is not positive definite")
        return J, H_inv, C


def so3_log_jacobian(R: Vec) -> Vec:
    """The Jacobian of the SO(3) log map at R (3x3; Pinocchio's Jlog3), from fdc_core.c."""
    out = np.empty((3, 3))
    library().fdc_jlog3(_pointer(_doubles(R, (3, 3))), _pointer(out))
    return out


def smallest_singular_value(A: Vec) -> float:
    """sigma_min of a matrix of at most MAX_DOF rows and columns (fdc_core.c's one-sided Jacobi)."""
    a = _doubles(A)
    if a.ndim != 2 or not (1 <= a.shape[0] <= MAX_DOF and 1 <= a.shape[1] <= MAX_DOF):
        raise ValueError(f"A must be a matrix of 1..{MAX_DOF} rows and columns, got shape {a.shape}")
    return float(library().fdc_sigma_min(a.shape[0], a.shape[1], _pointer(a)))


def singularity_damping(sigma_min: float, b_max: float, a: float) -> float:
    """Paper eq. (6), b = b_max exp(-sigma_min^2 / a^2) (fdc_core.c's fdc_singularity_damping)."""
    return float(library().fdc_singularity_damping(sigma_min, b_max, a))


def fdc_pose_error(
    p: Vec, R: Vec, p_target: Vec, R_target: Vec, max_position: float, max_angle: float
) -> Vec:
    """The FDC's pose error [p_t - p; log(R_t R^T)], each part clamped in norm (fdc_core.c)."""
    e = np.empty(6)
    arrays = (_doubles(p, (3,)), _doubles(R, (3, 3)), _doubles(p_target, (3,)), _doubles(R_target, (3, 3)))
    library().fdc_pose_error(*map(_pointer, arrays), max_position, max_angle, _pointer(e))
    return e


STEWART_ANCHORS = 36  # stewart_core.c's layout: per leg the platform anchor P_i, then the base anchor B_i
FK_CONVERGED, FK_NOT_CONVERGED, FK_SINGULAR = 0, 1, 2  # stewart_forward_kinematics' status


_ACTUATION, _ACTUATED = struct.Struct("28d"), struct.Struct("18d")  # StewartKinematics.actuate's buffer
# StewartKinematics.lengths / pose_lengths: a pose (12 or 6 floats) into its io buffer after the 6 target
# lengths, the 6 lengths out of its legs buffer after the 18 arms
_POSE, _SIX = struct.Struct("12d"), struct.Struct("6d")
_POSE_AT, _LENGTHS_AT = 6 * ctypes.sizeof(_D), 18 * ctypes.sizeof(_D)


class StewartKinematics:
    """A Stewart platform's legs and forward kinematics in the core (stewart_core.c), for the 33 Hz cycle.

    ``platform_anchors``/``base_anchors`` (6, 3) are rig.stewart.geometry's, paired by row. Poses are floats
    (position 3, row-major rotation 9; rig.vec3); the buffers are ctypes arrays allocated once, so a call is
    one ctypes call and a slice."""

    def __init__(self, platform_anchors: Vec, base_anchors: Vec) -> None:
        P, B = _doubles(platform_anchors, (6, 3)), _doubles(base_anchors, (6, 3))
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(B))):
            raise ValueError("platform_anchors and base_anchors must be finite")
        lib = library()
        self._anchors = (_D * STEWART_ANCHORS)(*np.hstack([P, B]).ravel().tolist())
        self._io = (_D * 18)()  # the target lengths (6), then the pose p (3), R (9), in and out
        self._legs = (_D * 24)()  # stewart_legs' output: arms (18), then the lengths (6)
        self._vectors = (_D * 18)()
        self._iterations, self._worst = _I(), _D()
        self._lock = threading.Lock()  # one set of buffers: a controller's thread and a caller may share it
        anchors, io = ctypes.addressof(self._anchors), ctypes.addressof(self._io)
        self._fk = lib.stewart_forward_kinematics
        self._fk_args = (
            anchors,
            io,
            io + 6 * ctypes.sizeof(_D),
            io + 9 * ctypes.sizeof(_D),
        )
        self._fk_out = (ctypes.addressof(self._iterations), ctypes.addressof(self._worst))
        # actuate's buffer: the legs (6), the pose p (3), R (9) (in and out), the targets (6), the limits (4)
        self._actuation = (_D * 28)()
        self._actuation_view = memoryview(self._actuation).cast("B")
        base = ctypes.addressof(self._actuation)
        self._actuate = lib.stewart_actuate
        self._actuate_args = (anchors, base, base + 18 * ctypes.sizeof(_D))
        self._actuate_pose = (
            base + 24 * ctypes.sizeof(_D),
            base + 6 * ctypes.sizeof(_D),
            base + 9 * ctypes.sizeof(_D),
        )
        self._pose_legs = lib.stewart_pose_legs
        self._leg_fn = lib.stewart_legs
        legs = ctypes.addressof(self._legs)
        self._leg_args = (
            legs,
            ctypes.addressof(self._vectors),
            legs + 18 * ctypes.sizeof(_D),
        )
        self._lengths_out = legs + 18 * ctypes.sizeof(_D)
        # the pose in and the lengths out through struct on byte views of the buffers (a ctypes slice
        # assignment of 12 floats and a slice read of 6 cost ~1.5 us more a call), and each call's arguments
        self._io_view = memoryview(self._io).cast("B")
        self._legs_view = memoryview(self._legs).cast("B")
        self._lengths_call = (anchors, *self._fk_args[2:], *self._leg_args)
        self._pose_legs_call = (anchors, self._fk_args[2], self._lengths_out)

    def forward_kinematics(
        self,
        lengths: list[float],
        p: tuple[float, ...],
        R: tuple[float, ...],
        tol: float,
        max_iterations: int,
    ) -> tuple[int, int, float, list[float]]:
        """Newton's method from the pose (p, R) to the leg ``lengths``: (status, iterations taken, the last
        residual max |l - IK| tested, the pose reached as 12 floats p then R). Status FK_CONVERGED,
        FK_NOT_CONVERGED, or FK_SINGULAR (J singular at the pose returned: no step taken there)."""
        with self._lock:
            io = self._io
            io[:] = (*lengths, *p, *R)
            status = self._fk(*self._fk_args, tol, max_iterations, *self._fk_out)
            return status, self._iterations.value, self._worst.value, io[6:18]

    def actuate(
        self,
        legs: list[float],
        targets: list[float],
        stuck: int,
        limits: tuple[float, float, float, float],
        p: tuple[float, ...],
        R: tuple[float, ...],
        tol: float,
        max_iterations: int,
    ) -> tuple[int, tuple[float, ...]]:
        """The simulated controller's actuators over one cycle, then the forward kinematics from the pose
        (p, R) (stewart_core.c ``stewart_actuate``): ``legs`` moved towards ``targets`` (limits: the lag's
        gain, the largest step, the stroke's shortest and longest leg; bit i of ``stuck``: leg i holds).
        Returns (FK status, the 18 floats: the new legs, then the pose reached, p then R)."""
        with self._lock:
            _ACTUATION.pack_into(self._actuation_view, 0, *legs, *p, *R, *targets, *limits)
            status = self._actuate(
                *self._actuate_args, stuck, *self._actuate_pose, tol, max_iterations, *self._fk_out
            )
            return status, _ACTUATED.unpack_from(self._actuation_view)

    def pose_lengths(self, pose: tuple[float, ...]) -> list[float]:
        """The six leg lengths of the pose [x, y, z, roll, pitch, yaw] (R = Rz(yaw) Ry(pitch) Rx(roll) as
        rig.vec3.rpy_rows makes it: those of :meth:`lengths` of that R)."""
        with self._lock:
            _SIX.pack_into(self._io_view, _POSE_AT, *pose)
            self._pose_legs(*self._pose_legs_call)
            return list(_SIX.unpack_from(self._legs_view, _LENGTHS_AT))

    def lengths(self, p: tuple[float, ...], R: tuple[float, ...]) -> list[float]:
        """The six leg lengths of the pose (p, R) (those of :meth:`legs`)."""
        with self._lock:
            _POSE.pack_into(self._io_view, _POSE_AT, *p, *R)
            self._leg_fn(*self._lengths_call)
            return list(_SIX.unpack_from(self._legs_view, _LENGTHS_AT))

    def legs(
        self, p: tuple[float, ...], R: tuple[float, ...]
    ) -> tuple[list[float], list[float], list[float]]:
        """Per leg (flat, leg after leg): the arms R P_i (18), the leg vectors p + R P_i - B_i (18) and the
        lengths (6) of the pose (p, R)."""
        with self._lock:
            self._io[6:18] = (*p, *R)
            anchors, pose = self._fk_args[0], self._fk_args[2:]
            self._leg_fn(anchors, *pose, *self._leg_args)
            return self._legs[0:18], self._vectors[:], self._legs[18:24]


#: stewart_core.c's plan of one signal: scale, offset, encode low, encode high, first bit, length, identity
STEWART_CAN_SIGNAL = 7


class StewartCanWriter:
    """Writes the payloads of a fixed sequence of the platform's CAN messages in one call of the core
    (stewart_core.c ``stewart_can_write``: rig.stewart.protocol.MessageLayout.write_values' arithmetic).

    ``messages``: per message its frame id's byte sum and, per value signal, (scale, offset, encode low,
    encode high, first bit, length, identity); the values of one call are the messages' value signals in that
    order. Buffers are allocated once (a lock guards them: one writer may serve two threads)."""

    def __init__(
        self, messages: list[tuple[int, list[tuple[float, float, float, float, int, int, bool]]]]
    ) -> None:
        plan: list[float] = []
        for id_sum, signals in messages:
            plan += (float(len(signals)), float(id_sum))
            for signal in signals:
                if len(signal) != STEWART_CAN_SIGNAL:
                    raise ValueError(f"messages: a signal is {STEWART_CAN_SIGNAL} numbers, got {signal!r}")
                plan += (float(v) for v in signal)
        self.count = len(messages)
        self.values = sum(len(signals) for _, signals in messages)
        self._plan = (_D * len(plan))(*plan)
        self._values = (_D * max(self.values, 1))()
        self._out = (ctypes.c_char * (8 * self.count))()
        self._pack = struct.Struct(f"{self.values}d").pack_into
        self._view = memoryview(self._values).cast("B")
        self._write = library().stewart_can_write
        self._args = (ctypes.addressof(self._plan), self.count)
        self._out_address = ctypes.addressof(self._out)
        self._values_address = ctypes.addressof(self._values)
        self._lock = threading.Lock()

    def write(self, values: tuple[float, ...] | list[float], counter: int) -> bytes | None:
        """The payloads (8 bytes per message, one after the other) of ``values`` with ``counter``; None if a
        value is outside its range or not a number (the caller encodes those messages itself)."""
        with self._lock:
            try:
                self._pack(self._view, 0, *values)
            except struct.error:  # not that many numbers
                return None
            if self._write(*self._args, self._values_address, counter, self._out_address):
                return None
            return self._out.raw
