"""A study's runs in a pool of forked processes, with one progress bar; a study's part
in a forked process of its own beside the rest."""
from __future__ import annotations

import multiprocessing as mp
from typing import Callable, Iterable

from tqdm import tqdm

from crashdae.core.process import one_blas_thread


def run_all(job: Callable, todo: Iterable, jobs: int, desc: str, progress: bool,
            describe: Callable[[object], str]) -> list:
    """``job`` on every item of ``todo`` in ``jobs`` forked processes (forked after the
    caller built its models, so they are not built again; one BLAS thread each,
    core/process.py); the results in the order they finish, each shown on the bar as
    ``describe(result)``."""
    todo = list(todo)
    done = []
    with one_blas_thread(), mp.get_context("fork").Pool(max(1, jobs)) as pool, \
            tqdm(total=len(todo), desc=desc, unit="run", disable=not progress) as bar:
        for result in pool.imap_unordered(job, todo):
            done.append(result)
            bar.set_postfix_str(describe(result), refresh=False)
            bar.update()
    return done


def beside(job: Callable, *args, **kwargs) -> Callable[[], object]:
    """``job(*args, **kwargs)`` started in a forked process of its own (one BLAS thread), to
    run beside the caller's next steps; returns the function that waits for its result (an
    error of the job is raised there)."""
    with one_blas_thread():
        pool = mp.get_context("fork").Pool(1)
    pending = pool.apply_async(job, args, kwargs)

    def result():
        try:
            return pending.get()
        finally:
            pool.close()
            pool.join()
    return result
