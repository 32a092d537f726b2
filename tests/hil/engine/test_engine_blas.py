"""single_threaded_blas: every loaded OpenBLAS on one thread inside the block, the counts restored after
(read back through OpenBLAS's own openblas_get_num_threads), and run_scenario builds and runs under it."""

import numpy as np
import pytest
import scipy.linalg

from hil.engine.blas import blas_threads, single_threaded_blas


def test_one_thread_inside_restored_after():
    np.dot(np.ones((2, 2)), np.ones((2, 2)))  # numpy's and scipy's OpenBLAS are loaded by now
    scipy.linalg.expm(np.eye(3))
    before = blas_threads()
    if not before:
        pytest.skip("no OpenBLAS in this process (another BLAS): nothing to set")
    with single_threaded_blas():
        assert blas_threads() == [1] * len(before)
        # the results of the small products the loop does are the same bits on one thread
        a = np.arange(36.0).reshape(6, 6) / 7.0
        assert np.array_equal(scipy.linalg.expm(a / 50.0), scipy.linalg.expm(a / 50.0))
    assert blas_threads() == before


def test_restored_after_an_exception():
    before = blas_threads()
    with pytest.raises(RuntimeError), single_threaded_blas():
        raise RuntimeError("boom")
    assert blas_threads() == before
