"""EH101 crash runs (paper Section 3) as a public entry point.

>>> run = simulate(load("models/eh101.toml", test=1, airbags="design2", airbag_model="spring"))
>>> run.summary()["peaks_g"]

The case kind lives in ``crashdae/cases/eh101/``; runs in ``crashdae/workflows/run.py``.
"""
from __future__ import annotations

from crashdae.cases.eh101 import (CUT_SHIFT_S, OCCUPANTS, ROLES, CrashCase, CrashRun,  # noqa: F401
                                  crash_model,
                                  occupant_rules, occupant_signals, plan, recorded_outputs,
                                  summary_rules)
from crashdae.cases.eh101 import load_case as _load_case
from crashdae.workflows import run as _run


def load(aircraft_file="models/eh101.toml", test=1, airbags="none", airbag_model="gas",
         overrides=None, seats="rigid") -> CrashCase:
    """``test``: 1, 2, 3 or a scenario file; ``airbags``: none, designN or a file;
    ``seats``: rigid (the paper's) or stroking."""
    return _load_case(aircraft_file, test, airbags, airbag_model, overrides, seats=seats)


def simulate(case: CrashCase, solver: str = "idas", dt: float = 1e-5,
             rtol: float | None = None, atol: float | None = None) -> CrashRun:
    """From first contact (t = 0) to scenario.t_end_s with the chosen backend."""
    return _run.simulate(case, solver, dt, rtol, atol)
