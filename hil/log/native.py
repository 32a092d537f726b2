"""The log's compiled numbers (rig/native/log_core.c): the text ``float.__repr__`` gives, a row at a time,
and a transform's translation and quaternion as that text.

The log's JSON text is mostly numbers: a 12 s run writes ~290 000 of them, and ``float.__repr__`` (David
Gay's dtoa, on arbitrary-precision integers) costs ~1 us each on this machine, most of the log writer's CPU
once the rest was made cheap. log_core.c writes the same characters with Ryu's shortest-digit algorithm on
64- and 128-bit integers (``texts``, ``join``), and runs hil.log.schemas.quaternion's floating-point
operations in their order, libm's pow and sqrt as Python calls them (``transform_texts``; None where the
Python code would raise or give a non-finite number: the caller then runs it). Without a C compiler or
Python's headers, or if the module's results differ from the Python code's on the sample checked at load
(``sample``, ``sample_transforms``: a RuntimeWarning then), the Python code answers (``functions``).

log_core.c is a CPython extension module, not a ctypes library like the rest of rig/native: a message's
row is a few numbers, and a ctypes call with its argument conversions costs ~4 us, more than the reprs it
saves. It is compiled at first use like rig.native's core (``$CC``, default gcc) into rig.native's build
directory, named by the digest of its source and this module and by the interpreter's ABI tag: -O2,
-ffp-contract=off (no fused multiply-adds) and -fno-builtin (pow and sqrt are libm's calls, as in CPython;
gcc would otherwise fold pow(x, 2.0) into x * x). Ryu's power-of-5 tables are computed here exactly with
Python integers and handed to the module once.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import math
import subprocess
import sys
import sysconfig
import threading
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

import rig.native
from hil.errors import BadInputError

SOURCE = Path(rig.native.__file__).parent / "log_core.c"
FLAGS = ("-O2", "-ffp-contract=off", "-fno-builtin")
POW5_INV_TABLE_SIZE, POW5_TABLE_SIZE, POW5_BITS = 342, 326, 125  # log_core.c's
_MASK64 = (1 << 64) - 1


class NonFiniteError(ValueError):
    """A NaN or an infinity where JSON has no number (re-exported as hil.log.json_text.NonFiniteError)."""


def pow5_tables() -> tuple[bytes, bytes]:
    """Ryu's 125-bit tables as native uint64 (low, high) pairs: floor(2^(bits(5^q) - 1 + 125) / 5^q) + 1 for
    q < 342, and 5^i scaled to its top 125 bits for i < 326 (bits(n): n's bit length)."""
    inv: list[int] = []
    for q in range(POW5_INV_TABLE_SIZE):
        p = 5**q
        value = (1 << (p.bit_length() - 1 + POW5_BITS)) // p + 1
        inv += (value & _MASK64, value >> 64)
    pos: list[int] = []
    for i in range(POW5_TABLE_SIZE):
        p = 5**i
        shift = p.bit_length() - POW5_BITS
        value = p >> shift if shift >= 0 else p << -shift
        pos += (value & _MASK64, value >> 64)
    return np.array(inv, dtype=np.uint64).tobytes(), np.array(pos, dtype=np.uint64).tobytes()


def sample() -> list[float]:
    """The numbers the module is checked on at load: signed zeros, the smallest subnormal and normal, the
    largest double, powers of 2 and 10 across the exponent range (where the rounding interval is lopsided or
    the layout changes: decpt -4/-3 and 16/17), integers near 2^53 and 1e16, and 1000 doubles of random bit
    patterns (seeded), each also negated."""
    values = [0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 0.3, 1 / 3, 2 / 3]
    values += [2.0**e for e in range(-1074, 1024, 7)] + [10.0**e for e in range(-300, 300, 3)]
    values += [1e-5, 1e-4, 9.999999999999999e-5, 1e15, 1e16, 1e17, 9007199254740993.0, 1234567890123456.0]
    values += [9999999999999998.0, 1.5e16, 123456.789e-9, 2.5e-17, 3.25e-5]
    bits = np.random.default_rng(20261213).integers(0, 1 << 63, size=1000, dtype=np.uint64)
    values += [v for v in bits.view(np.float64).tolist() if math.isfinite(v)]
    return values + [-v for v in values]


def python_texts(values: Sequence[float]) -> tuple[str, ...] | None:
    """``tuple(map(float.__repr__, values))``, or None if one is not finite: what the module computes."""
    if not all(map(math.isfinite, values)):
        return None
    return tuple(map(float.__repr__, values))


def python_join(values: Sequence[float]) -> str | None:
    """``",".join(map(float.__repr__, values))``, or None if one is not finite."""
    if not all(map(math.isfinite, values)):
        return None
    return ",".join(map(float.__repr__, values))


def sample_transforms() -> list[list[float]]:
    """Transforms (12 numbers, hil.log.schemas.TransformNumbers) the module is checked on at load: random
    rotations (each of Shepperd's four branches), half turns, the identity with signed zeros, and random
    non-orthogonal matrices (seeded)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(20261214)
    rotations = [*Rotation.random(64, random_state=3).as_matrix()]
    rotations += [*Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix(), -np.diag([1.0, -1.0, 1.0])]
    rotations += [*rng.normal(size=(32, 3, 3))]
    out = []
    for R in rotations:
        T = np.c_[R, rng.normal(size=3)]
        out.append(T.ravel().tolist())
    out.append([1.0, -0.0, 0.0, -0.0, 0.0, 1.0, -0.0, 0.0, -0.0, 0.0, 1.0, -0.0])
    return out


def python_transform_texts(numbers: Sequence[float]) -> tuple[str, ...] | None:
    """The texts of (x, y, z, quaternion) of a transform's 12 numbers by hil.log.schemas.quaternion and
    ``python_texts``: what ``transform_texts`` computes where it answers."""
    from hil.log.schemas import quaternion

    m00, m01, m02, x, m10, m11, m12, y, m20, m21, m22, z = map(float, numbers)
    return python_texts((x, y, z, *quaternion(m00, m01, m02, m10, m11, m12, m20, m21, m22)))


def _no_transform_texts(numbers: Sequence[float]) -> None:
    """Without the module: None (the Python code answers)."""
    return None


_lock = threading.Lock()
_module: ModuleType | None = None
_loaded = False


def _build() -> ModuleType | None:
    """The extension module (compiled first if there is none for this source and interpreter), its tables
    set, checked on ``sample``; or None."""
    include = sysconfig.get_paths().get("include")
    if not include or not (Path(include) / "Python.h").is_file():
        return None
    tag = sys.implementation.cache_tag or "python"
    stem = f"log-core-{tag}"
    digest = rig.native.digest((SOURCE, Path(__file__)))
    try:
        path = rig.native.compile_shared(stem, (SOURCE,), (*FLAGS, f"-I{include}"), digest)
        loader = importlib.machinery.ExtensionFileLoader("log_core", str(path))
        spec = importlib.util.spec_from_file_location("log_core", str(path), loader=loader)
        if spec is None:
            return None
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except (BadInputError, ImportError, OSError, subprocess.SubprocessError):  # no compiler, a broken build
        return None
    module.init(*pow5_tables())
    values = sample()
    transforms = sample_transforms()
    if (
        module.texts(values) != python_texts(values)
        or module.join(values) != python_join(values)
        or [module.transform_texts(t) or python_transform_texts(t) for t in transforms]
        != [python_transform_texts(t) for t in transforms]
    ):
        warnings.warn(
            f"{SOURCE.name}: the compiled repr differs from float.__repr__ on its check sample; the log "
            "writes its numbers with float.__repr__ instead",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return module


def load() -> ModuleType | None:
    """The checked extension module of this process (built and loaded at the first call), or None."""
    global _module, _loaded
    if not _loaded:
        with _lock:
            if not _loaded:
                _module = _build()
                _loaded = True
    return _module


Texts = Callable[[Sequence[float]], tuple[str, ...] | None]


def functions() -> tuple[Texts, Callable[[Sequence[float]], str | None], Texts]:
    """(texts, join, transform_texts) of this process: the module's, or ``python_texts``, ``python_join`` and
    a ``transform_texts`` that always leaves the answer to the Python code (None)."""
    module = load()
    if module is None:
        return python_texts, python_join, _no_transform_texts
    return module.texts, module.join, module.transform_texts
