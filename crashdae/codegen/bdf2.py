"""The BDF2 fixed step (the KRASH-like 1e-5 s reference) as two CasADi Functions of the
model: its Newton system and its check.  The ``fixed`` backend (solve/fixed.py)
composes them with CSparse, the exported driver (codegen/c/driver.c) with KLU."""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from crashdae.core.dae import Model

#: max (|F_i| - rounding floor_i) / (1 + |y'_i|) after the Newton iterations: catches a
#: diverging or stalled Newton (smooth steps reach < 1e-8; kinks of contact and unloading
#: slow it)
NEWTON_TOL = 1e-4
#: the BDF2 difference quotient's rounding error is at most EPS (3|y| + 4|y_n| +
#: |y_n-1|) / (2 dt); the residual's own arithmetic is given a factor 10 on that
EPS, ROUNDING_MARGIN = float(np.finfo(float).eps), 10.0
CHUNK = 500


def bdf2_pair(residual: ca.Function, jacobian: ca.Function, outputs: ca.Function | None,
              events: ca.Function, nx: int, n_p: int, prefix: str = "", n_q: int | None = None):
    """The BDF2 step's two model-dependent parts, as CasADi Functions.

    ``bdf2_system(y, y_n, y_nm1, t, dt, p) -> (r, J)``: the residual at the BDF2
    difference quotient and its iteration matrix (cj = 3 / (2 dt)), the Newton
    system of one step; ``bdf2_check(...) -> (residual_norm, outputs, events)``
    at the accepted iterate.  The Python backend composes them with CSparse,
    the exported C driver (``crashdae export``) with KLU: one definition of the
    step for both.  They call the given model Functions (so that generated C
    holds each of those once); with ``n_q``, those take the derived
    parameters q as their last input (``codegen/generate.py``), and so do these.
    """
    ny = residual.size1_out(0)
    y, y_n, y_nm1 = (ca.MX.sym(n, ny) for n in ("y", "y_n", "y_nm1"))
    t, dt, p = ca.MX.sym("t_next"), ca.MX.sym("dt"), ca.MX.sym("p", n_p)
    q = [] if n_q is None else [ca.MX.sym("q", n_q)]
    yp = (3 * y - 4 * y_n + y_nm1) / (2 * dt)
    args = [y, y_n, y_nm1, t, dt, p, *q]
    names = ["y", "y_n", "y_nm1", "t_next", "dt", "p"] + ["q"] * len(q)
    r = residual(t, y, yp, p, *q)
    system = ca.Function(f"{prefix}bdf2_system", args,
                         [r, jacobian(t, y, yp, p, 3 / (2 * dt), *q)], names, ["r", "J"])
    # relative to the rates: an ODE row x' - f is an acceleration of up to 1e4 m/s^2;
    # less the rounding floor of the difference quotient (it matters for large states
    # at small dt: an energy integral of 6.5e5 J at 1e-6 s has a floor of 6e-4 W)
    floor = ROUNDING_MARGIN * EPS * (3 * ca.fabs(y) + 4 * ca.fabs(y_n) + ca.fabs(y_nm1)) / (2 * dt)
    res_norm = ca.mmax(ca.fmax(ca.fabs(r) - floor, 0) / (1 + ca.fabs(yp)))
    x, z = y[:nx], y[nx:]
    outs = outputs(t, x, z, p, *q) if outputs is not None else ca.MX(0, 1)
    check = ca.Function(f"{prefix}bdf2_check", args, [res_norm, outs, events(t, x, z, p, *q)],
                        names, ["residual_norm", "outputs", "events"])
    return system, check


@lru_cache(maxsize=16)
def bdf2_functions(model: Model, record: tuple):
    """``bdf2_pair`` of the model's own Functions, recording ``record``."""
    outputs = model.output_subset_fn(record) if record else None
    return bdf2_pair(model.residual_fn, model.residual_jac_fn, outputs, model.event_fn,
                     model.nx, model.np)


