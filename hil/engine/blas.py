"""One BLAS thread for the loop: its linear algebra is on 3- to 12-vectors and matrices.

numpy, scipy and OpenCV each load their own OpenBLAS, and each starts a pool of worker threads (one per
core). On matrices this small a pool never helps, but it costs: the caller and the workers hand each call
over and spin, and on a loaded machine every hand-off waits for a core. Measured on the 2-core development
machine at load 3.8: ``scipy.linalg.expm`` of a 3x3 matrix 8 ms of CPU with the pools, 0.04 ms with one
thread; the built-in 12 s scenario spent 30-50 ms of its process CPU in the pools' threads.

``use_blas_threads(count)`` sets every BLAS loaded in this process to ``count`` threads through
threadpoolctl (which knows OpenBLAS's symbol prefixes and suffixes in the numpy / scipy wheels' builds, MKL
and BLIS); ``single_threaded_blas()`` does it for a ``with`` block and restores the counts after. A process
that forks (the engine's process workers) hands the setting to the child. A fork shuts the pools down, and
setting a pool's count again starts it, and its new threads spin before they sleep: restoring the counts
after a run with the planner's worker costs 80-135 ms of CPU on another core, which is why
``hil.system.run.run_scenario`` sets one thread and leaves it. ``OPENBLAS_NUM_THREADS=1`` in the
environment before numpy loads avoids the pools altogether (the ``hil`` command sets it unless the user did).
The libraries are looked up once per process, at the first call (numpy's and scipy's are loaded when they
are imported, before any run); one loaded later is not seen.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from typing import Any

from threadpoolctl import ThreadpoolController


@functools.cache
def _blas_libraries() -> tuple[Any, ...]:
    """threadpoolctl's controllers of the BLAS libraries mapped into this process, found once (a scan of the
    loaded libraries, ~9 ms)."""
    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


def blas_threads() -> list[int]:
    """The number of threads of each BLAS loaded in this process (empty: none found)."""
    return [lib.get_num_threads() for lib in _blas_libraries()]


def use_blas_threads(count: int) -> list[int]:
    """Set every loaded BLAS to ``count`` threads (only those at another count: a set restarts a pool that a
    fork shut down); return their previous counts, in ``blas_threads()`` order."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    previous = []
    for lib in _blas_libraries():
        was = lib.get_num_threads()
        previous.append(was)
        if was != count:
            lib.set_num_threads(count)
    return previous


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Every loaded BLAS on one thread inside the block; the previous counts restored after."""
    previous = use_blas_threads(1)
    try:
        yield
    finally:
        for lib, count in zip(_blas_libraries(), previous, strict=True):
            if lib.get_num_threads() != count:
                lib.set_num_threads(count)
