"""NumPy's BLAS held to one thread while the front end's geometry runs.

The geometry's matrix products are small (at most 8192 x 3 by 3 x 256, in RANSAC), so BLAS
threads buy nothing there; OpenBLAS's threads, spinning for a while after each call, take a
core from the outlier query's OpenMP threads and slow it by a third on a 2-core CPU
(``benchmarks/bench_latency.py``). Only NumPy's BLAS (found by ``threadpoolctl``) is
limited, and only inside the block: the depth and segmentation networks keep their threads.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

from threadpoolctl import ThreadpoolController

_CONTROLLER: ThreadpoolController | None = None


def single_threaded_blas() -> AbstractContextManager:
    """A context in which the BLAS libraries loaded so far run one thread each.

    The thread pools are looked up once per process (a few ms; NumPy's BLAS is loaded with
    NumPy); entering and leaving then costs microseconds, and leaving restores the limits.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
