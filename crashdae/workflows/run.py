"""One run of any case (cases/base.py): its model, plan and backend, solved.

>>> from crashdae.cases import load
>>> run = simulate(load("models/eh101.toml", {"test": "1"}), solver="native")
>>> run.summary()
"""
from __future__ import annotations

from dataclasses import replace

from crashdae.analysis.summary import signals_read
from crashdae.cases.base import Case, Run
from crashdae.codegen import first_use
from crashdae.core.result import SolverError
from crashdae.solve import plan_solver


def simulate(case: Case, solver: str = "idas", dt: float = 1e-5, rtol: float | None = None,
             atol: float | None = None, only: list[str] | None = None) -> Run:
    """Solve ``case`` with backend ``solver`` (idas, ida, native, or fixed with step
    ``dt``) from t = 0 to its end time or a terminal event of its plan.  ``only``: the
    summary paths the caller reads with ``Run.values`` (a long sweep's columns): where
    rules alone place them, only the signals those rules read are recorded (for the
    native backend another compiled library, with fewer outputs to evaluate on every
    output point), and such a run has no whole summary or history."""
    model = case.model()
    run_plan = plan_of(case, model, rtol, atol, only)
    backend = plan_solver(solver, model, run_plan, dt)
    try:
        result = backend.solve(case.parameters(model), run_plan.t_end_s, set(run_plan.terminal))
    except SolverError as err:        # the run up to the failure, for its files
        if err.partial is not None:
            err.partial.failure = {"t_s": err.t, "cause": err.cause, "backend": err.backend}
            err.run = case.run(model, err.partial)
        raise
    return case.run(model, result)


def prepare(case: Case, solver: str = "native", rtol: float | None = None,
            only: list[str] | None = None) -> None:
    """Before many runs of ``case``'s structure (a sweep, a calibration): its model and
    backend built once in this process, and on the native backend its optimised
    library: a structure's first use starts its build at once and waits for it
    (codegen/first_use.py ``optimise``), not for other structures' builds, where the
    runs would otherwise start on the tcc build, about 3x slower."""
    model = case.model()
    backend = plan_solver(solver, model, plan_of(case, model, rtol, only=only))
    library = getattr(backend, "lib", None)          # the native backend's compiled model
    first_use.optimise(library.directory if library is not None else None)


def plan_of(case: Case, model, rtol: float | None = None, atol: float | None = None,
            only: list[str] | None = None):
    """The case's RunPlan; with ``only`` (``simulate``'s), recording only the signals
    the rules of those paths read, where rules alone place them."""
    run_plan = case.plan(model, rtol, atol)
    signals = None if only is None else signals_read(run_plan.summary_rules(), only)
    return run_plan if signals is None else replace(run_plan, record=signals, history={})
