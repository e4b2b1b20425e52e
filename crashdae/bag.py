"""The single-bag case (AIRBAGSIM, paper Figs 1-3) as a public entry point.

>>> case = load_case("models/airbags/design1.toml", ["bag.stretch_m2_per_N=0"])
>>> simulate(case).summary()["peak_force_N"]

The case kind lives in ``crashdae/cases/bag/``; runs in ``crashdae/workflows/run.py``.
"""
from __future__ import annotations

from crashdae.cases.bag import (BagCase, BagRun, FIG3_EVENTS, HISTORY_COLUMNS, SCHEMA,  # noqa: F401
                                SUMMARY_RULES, bag_model, load_case, plan, relations)
from crashdae.workflows import run as _run


def simulate(case: BagCase, rtol: float | None = None, atol: float | None = None,
             solver: str = "idas", dt: float = 1e-5) -> BagRun:
    """Solve the case (backend ``solver``: idas, ida, native or fixed with step ``dt``);
    Fig 3 criteria end the run."""
    return _run.simulate(case, solver, dt, rtol, atol)
