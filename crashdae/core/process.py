"""How a process that runs crashdae's computations is set up.

* **One BLAS thread.**  numpy's OpenBLAS starts a thread per core, and after each
  call its threads spin waiting for the next one.  crashdae's matrix products are
  small (the CFC filter's 256-sample blocks, analysis/filters.py; 3-point fits), so
  the threads gain nothing, and while they spin they take the cores that a sweep's
  other worker, a compiler or the solver needs: a 2-worker sweep of crash runs on 2
  cores ran at 4.5-5.6 runs/s with them and 7.9-8.2 runs/s without, and the warm
  paper study took 13.4 s against 11.1 s (docs/performance.md).  Each command,
  sweep row, optimiser load case and study pool runs inside ``one_blas_thread()``;
  forked workers inherit the limit, and the caller's own limit is restored on leaving.
* **glibc's adaptive allocation on a Dask worker.**  A Dask nanny starts its worker
  with ``MALLOC_TRIM_THRESHOLD_`` set, which also fixes glibc's mmap threshold at
  128 kB: every numpy array of more than 16,000 numbers (a signal on the 25,001-point
  output grid) is then mapped and unmapped, page by page, each time.  The summary's
  array work ran 2-6x slower there and a crash sweep's row 13% slower than in a
  local process.  ``adaptive_allocation()`` sets the two thresholds to the values
  glibc's own adaptation reaches (mmap above 32 MB, trim above 64 MB); a Dask task of
  crashdae's calls it first.  Elsewhere (no glibc) it does nothing.
"""
from __future__ import annotations

import ctypes
from functools import lru_cache

from threadpoolctl import threadpool_limits

#: glibc's mallopt parameters and the values set (its dynamic mmap threshold's maximum
#: on 64-bit, and twice that for the trim threshold, as its adaptation does)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024


def one_blas_thread() -> threadpool_limits:
    """A context in which BLAS libraries (numpy's and scipy's) use one thread."""
    return threadpool_limits(limits=1, user_api="blas")


@lru_cache(maxsize=1)
def adaptive_allocation() -> bool:
    """Large numpy arrays from the heap again (a Dask worker's fixed thresholds undone),
    once per process; False where the C library has no ``mallopt`` (not glibc)."""
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)      # the process's own libc
    if mallopt is None:
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
                and mallopt(M_TRIM_THRESHOLD, 2 * MMAP_THRESHOLD_BYTES))
