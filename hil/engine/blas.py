"""One BLAS thread while a loop runs: the loop's linear algebra is on 3- to 12-vectors and matrices.

numpy and scipy each load their own OpenBLAS, and each starts a pool of worker threads (one per core).
On matrices this small a pool never helps, but it costs: the caller and the workers hand each call over
and spin, and on a loaded machine every hand-off waits for a core. Measured on the 2-core development
machine at load 3.8: ``scipy.linalg.expm`` of a 3x3 matrix 8 ms of CPU with the pools, 0.04 ms with one
thread; the built-in 12 s scenario spends 30-50 ms of its process CPU in the pools' threads.

``single_threaded_blas()`` sets every OpenBLAS loaded in this process to one thread for the duration of a
``with`` block and restores the counts after, through OpenBLAS's own ``openblas_set_num_threads`` (as
threadpoolctl does; the symbols carry the ``scipy_`` prefix and the ``64_`` suffix in the wheels' builds).
A process that forks inside the block (the engine's process workers) hands the setting to the child. A
fork shuts the pools down and restoring the count starts them again, and a new pool's threads spin
before they sleep: ~100 ms of CPU (on another core, after the block) measured after a run with the
planner's worker. ``OPENBLAS_NUM_THREADS=1`` in the environment before numpy loads avoids the pools
altogether (then there is nothing to set or restore).
Where no OpenBLAS is found (another BLAS, or not Linux) it does nothing. The libraries are looked up once
per process (numpy's and scipy's are loaded when they are imported, before any run).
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


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Every loaded OpenBLAS on one thread inside the block; the previous counts restored after."""
    saved = []
    for path in _loaded_openblas():
        controls = _thread_controls(path)
        if controls is not None:
            get, set_ = controls
            count = get()
            if count != 1:  # a set (re)starts a pool that a fork shut down: only where it changes
                saved.append((set_, count))
                set_(1)
    try:
        yield
    finally:
        for set_, count in saved:
            set_(count)
