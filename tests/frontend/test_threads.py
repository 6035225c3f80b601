"""The front end's BLAS limit: one thread inside the block, the old limits after it."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info

from flatlands.frontend.threads import single_threaded_blas


def blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_blas_runs_one_thread_inside_and_its_own_count_after():
    np.ones((4, 4)) @ np.ones((4, 4))  # NumPy's BLAS is loaded
    before = blas_threads()
    assert before, "NumPy's BLAS is not visible to threadpoolctl"
    with single_threaded_blas():
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before
