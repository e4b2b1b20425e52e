"""Solver backends, interchangeable: every one takes the same Model and returns
the same Result (signals, events, statistics)."""
from __future__ import annotations
from crashdae.solve.idas import idas_solver
from crashdae.solve.ida import IdaSolver
from crashdae.solve.native import NativeSolver
from crashdae.solve.fixed import FixedStepSolver

BACKENDS = ("idas", "ida", "native", "fixed")


def make_solver(backend: str, model, *, rtol: float, atol: float, output_step_s: float,
                dt: float = 1e-5, record=None, keep_every: int = 1, max_step_s=None,
                chunk_points: int = 50, ordered: bool = True):
    """The named backend for ``model`` (IDAS and the fixed step are cached per model);
    ``ordered=False``: idas and the fixed step factor the iteration matrix in the model's
    order, not a fill-reducing one (solve/ordering.py; for ``crashdae bench``)."""
    if backend == "idas":
        return idas_solver(model, rtol, atol, max_step_s, chunk_points * output_step_s,
                           chunk_points, record=record, keep_every=keep_every,
                           ordered=ordered)
    if backend == "ida":
        return IdaSolver(model, rtol, atol, max_step_s, output_step_s, record=record,
                         keep_every=keep_every)
    if backend == "native":
        return NativeSolver(model, rtol, atol, max_step_s, output_step_s, record=record,
                            keep_every=keep_every)
    if backend == "fixed":
        return FixedStepSolver(model, dt, record=record,
                               keep_every=max(1, round(keep_every * output_step_s / dt)),
                               record_every=max(1, round(output_step_s / dt)), ordered=ordered)
    raise ValueError(f"unknown solver {backend!r} (expected one of {', '.join(BACKENDS)})")


def plan_solver(backend: str, model, plan, dt: float = 1e-5, ordered: bool = True):
    """The named backend with the settings of a RunPlan (``core/plan.py``)."""
    return make_solver(backend, model, rtol=plan.rtol, atol=plan.atol,
                       output_step_s=plan.output_step_s, dt=dt, record=plan.record,
                       keep_every=plan.keep_every, max_step_s=plan.max_step_s or None,
                       chunk_points=plan.chunk_points, ordered=ordered)
