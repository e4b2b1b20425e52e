"""One BLAS thread while crashdae computes.

numpy's OpenBLAS starts a thread per core, and after each call its threads spin
waiting for the next one.  crashdae's matrix products are small (the CFC filter's
256-sample blocks, analysis/filters.py; 3-point fits), so the threads gain nothing,
and while they spin they take the cores that a sweep's other worker, a compiler
or the solver needs: a 2-worker sweep of crash runs on 2 cores ran at 4.7 runs/s
with them and 7.6 runs/s without (docs/performance.md).  So each command, each
sweep row and each optimiser load case runs inside ``one_blas_thread()``; forked
workers inherit the limit, and a Dask worker sets it per task.  The caller's own
limit is restored on leaving.
"""
from __future__ import annotations

from threadpoolctl import threadpool_limits


def one_blas_thread() -> threadpool_limits:
    """A context in which BLAS libraries (numpy's and scipy's) use one thread."""
    return threadpool_limits(limits=1, user_api="blas")
