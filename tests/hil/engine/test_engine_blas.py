"""hil.engine.blas: every loaded OpenBLAS set to a thread count and read back through OpenBLAS's own
openblas_get_num_threads; the scoped form restores the counts (also after an exception)."""

import numpy as np
import pytest
import scipy.linalg

from hil.engine.blas import blas_threads, single_threaded_blas, use_blas_threads


@pytest.fixture
def counts():
    """The counts before the test (numpy's and scipy's OpenBLAS loaded), restored after it."""
    np.dot(np.ones((2, 2)), np.ones((2, 2)))
    scipy.linalg.expm(np.eye(3))
    before = blas_threads()
    if not before:
        pytest.skip("no OpenBLAS in this process (another BLAS): nothing to set")
    if len(set(before)) > 1:
        pytest.skip(f"the pools have different counts {before}: one count cannot restore them")
    yield before
    use_blas_threads(before[0])


def test_one_thread_inside_restored_after(counts):
    with single_threaded_blas():
        assert blas_threads() == [1] * len(counts)
        # the results of the small products the loop does are the same bits on one thread
        a = np.arange(36.0).reshape(6, 6) / 7.0
        assert np.array_equal(scipy.linalg.expm(a / 50.0), scipy.linalg.expm(a / 50.0))
    assert blas_threads() == counts


def test_restored_after_an_exception(counts):
    with pytest.raises(RuntimeError), single_threaded_blas():
        raise RuntimeError("boom")
    assert blas_threads() == counts


def test_use_blas_threads_sets_and_returns_the_previous_counts(counts):
    assert use_blas_threads(1) == counts
    assert blas_threads() == [1] * len(counts)
    assert use_blas_threads(2) == [1] * len(counts)
    assert blas_threads() == [2] * len(counts)
    with pytest.raises(ValueError, match="count"):
        use_blas_threads(0)
