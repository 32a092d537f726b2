"""One BLAS thread for the loop: its linear algebra is on 3- to 12-vectors and matrices.

numpy, scipy and OpenCV each load their own OpenBLAS, and each starts a pool of worker threads (one per
core). On matrices this small a pool never helps, but it costs: the caller and the workers hand each call
over and spin, and on a loaded machine every hand-off waits for a core. Measured on the 2-core development
machine at load 3.8: ``scipy.linalg.expm`` of a 3x3 matrix 8 ms of CPU with the pools, 0.04 ms with one
thread; the built-in 12 s scenario spent 30-50 ms of its process CPU in the pools' threads.

``use_blas_threads(count)`` sets every OpenBLAS loaded in this process to ``count`` threads through
OpenBLAS's own ``openblas_set_num_threads`` (as threadpoolctl does; the symbols carry the ``scipy_`` prefix
and the ``64_`` suffix in the wheels' builds); ``single_threaded_blas()`` does it for a ``with`` block and
restores the counts after. A process that forks (the engine's process workers) hands the setting to the
child. A fork shuts the pools down, and setting a pool's count again starts it, and its new threads spin
before they sleep: restoring the counts after a run with the planner's worker costs 80-135 ms of CPU on
another core, which is why ``hil.system.run.run_scenario`` sets one thread and leaves it.
``OPENBLAS_NUM_THREADS=1`` in the environment before numpy loads avoids the pools altogether. Where no
OpenBLAS is found (another BLAS, or not Linux) nothing is set. The libraries are looked up once per
process (numpy's and scipy's are loaded when they are imported, before any run).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import re
from collections.abc import Callable, Iterator

_PREFIXES = ("", "scipy_")
_SUFFIXES = ("", "64_")


_OPENBLAS_PATH = re.compile(rb"(/[^\s]*openblas[^\s/]*)\s*$", re.MULTILINE | re.IGNORECASE)


@functools.cache
def _loaded_openblas() -> tuple[str, ...]:
    """The paths of the OpenBLAS libraries mapped into this process (Linux: /proc/self/maps), found once:
    numpy's and scipy's are loaded when they are imported, before any run."""
    try:
        with open("/proc/self/maps", "rb") as maps:
            data = maps.read()
    except OSError:
        return ()
    return tuple(dict.fromkeys(os.fsdecode(m) for m in _OPENBLAS_PATH.findall(data)))


@functools.cache
def _thread_controls(path: str) -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """(get, set) of the number of threads of the OpenBLAS at ``path`` (already loaded), or None."""
    try:
        lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
    except (OSError, AttributeError):
        return None
    for prefix in _PREFIXES:
        for suffix in _SUFFIXES:
            get = getattr(lib, f"{prefix}openblas_get_num_threads{suffix}", None)
            set_ = getattr(lib, f"{prefix}openblas_set_num_threads{suffix}", None)
            if get is not None and set_ is not None:
                get.restype, get.argtypes = ctypes.c_int, []
                set_.restype, set_.argtypes = None, [ctypes.c_int]
                return get, set_
    return None


def blas_threads() -> list[int]:
    """The number of threads of each OpenBLAS loaded in this process (empty: none found)."""
    return [controls[0]() for path in _loaded_openblas() if (controls := _thread_controls(path))]


def use_blas_threads(count: int) -> list[int]:
    """Set every loaded OpenBLAS to ``count`` threads (only those at another count: a set restarts a pool
    that a fork shut down); return their previous counts, in ``blas_threads()`` order."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    previous = []
    for path in _loaded_openblas():
        controls = _thread_controls(path)
        if controls is not None:
            get, set_ = controls
            was = get()
            previous.append(was)
            if was != count:
                set_(count)
    return previous


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Every loaded OpenBLAS on one thread inside the block; the previous counts restored after."""
    controls = [c for path in _loaded_openblas() if (c := _thread_controls(path)) is not None]
    previous = use_blas_threads(1)
    try:
        yield
    finally:
        for (get, set_), count in zip(controls, previous, strict=True):
            if get() != count:
                set_(count)
