"""Adaptive SUNDIALS IDA through scikits-odes, on the system SUNDIALS.

The residual F(t, y, y', p) and its iteration matrix dF/dy + cj dF/dy' are the
model's CasADi Functions (``Model.residual_fn``, ``Model.residual_jac_fn``) in
the compiled model library that the ``native`` backend builds once per model
structure (``solve/native.py``), called on numpy buffers; nothing is written
or generated twice.  IDA's own root finding (``rootfn``) locates the model's events
on the fly.  The solver runs in one-step mode: every internal step (t, y, y')
is kept, which gives the step statistics scikits-odes does not expose and a
cubic Hermite dense output on the requested output grid.

Algebraic variables are declared to IDA; initial values come from
``Model.initial_state`` (consistent z) and y' from the semi-explicit right-hand
side, refined by IDACalcIC ('yp0').  No model event changes the equations
(crash elements are regularised), so a root only records the event or, if
terminal, ends the run.
"""
from __future__ import annotations

import ctypes
import time
from functools import lru_cache

import numpy as np
from scikits.odes import dae as odes_dae

from crashdae.core.dae import Model
from crashdae.core.plan import step_budget
from crashdae.codegen.ccode import LibraryFunction
from crashdae.core.result import RecordedSignals, Result, SolverError, StateTrajectory
from crashdae.solve.events import EventTracker, terminal_events
from crashdae.solve.idas import check_tolerances
from crashdae.solve.native import native_library

#: IDA stops on the root it located, where an event's function may be left a
#: rounding error above zero: up to this much of max(1, |g before|) counts as zero
IDA_ROOT_TOL = 1e-12


def compiled(model: Model, record: tuple):
    """Residual, iteration matrix (with its triplet pattern) and events of the model's
    compiled library (the native backend's, built once per structure and record; the
    optimised one once its first-use build is installed, codegen/first_use.py)."""
    library = native_library(model, record)
    library.refresh()
    return _bound(model, library.dll)


@lru_cache(maxsize=16)
def _bound(model: Model, dll):
    rows, cols = model.residual_jac_fn.sparsity_out(0).get_triplet()
    return (LibraryFunction(dll, "cd_residual"), LibraryFunction(dll, "cd_jacobian"),
            np.array(rows), np.array(cols), LibraryFunction(dll, "cd_events"),
            LibraryFunction(dll, "cd_derived"), dll)


class IdaSolver:
    name = "ida"

    def __init__(self, model: Model, rtol: float = 1e-8, atol: float = 1e-8,
                 max_step_s: float | None = None, output_step_s: float = 1e-4,
                 record: tuple[str, ...] | None = None, keep_every: int = 1):
        check_tolerances(rtol, atol)
        self.model, self.rtol, self.atol = model, rtol, atol
        self.max_step_s, self.output_step_s = max_step_s, output_step_s
        self.record = tuple(model.output_names if record is None else record)
        self.keep_every = keep_every
        (self._res, self._jac, self._rows, self._cols, self._ev, self._derived,
         self._dll) = compiled(model, self.record)

    def solve(self, p, t_end: float, terminal: set[str] | None = None, t0: float = 0.0) -> Result:
        m = self.model
        p = np.asarray(p, float)
        wall0 = time.perf_counter()
        counts = {"residual_evals": 0, "jacobian_evals": 0}
        q = self._derived(p)[0].copy()      # the parameter-only subexpressions, once
        events = EventTracker(m.events, terminal_events(m, terminal), root_tol=IDA_ROOT_TOL)
        budget = step_budget(t_end - t0, self.output_step_s)
        solver, y0 = self._start(p, q, t_end, t0, counts, events, budget)
        first = solver.init_step(t0, y0[0], y0[1])
        if first.flag < 0:
            raise SolverError(self.name, t0, self._state(y0[0]), f"SUNDIALS IDA {first.message}")
        y_now = np.array(first.values.y, float)
        T, Y, YP = [float(first.values.t)], [y_now], [np.array(first.values.ydot, float)]
        events.arm(self._ev(t0, y_now[:m.nx], y_now[m.nx:], p, q)[0])
        end_reason, steps = "t_end", 0
        while True:
            out = solver.step(t_end)
            steps += 1
            if out.flag < 0:
                t_err = out.errors.t if out.errors.t is not None else T[-1]
                raise self._failure(SolverError(self.name, float(t_err), self._state(Y[-1]),
                                                f"SUNDIALS IDA {out.message}", t_state=float(T[-1])),
                                    T, Y, YP, p, events)
            t, y, yp = float(out.values.t), np.array(out.values.y, float), np.array(out.values.ydot, float)
            if t > T[-1]:
                T.append(t), Y.append(y), YP.append(yp)
            stop = [i for i in events.fire(self._ev(t, y[:m.nx], y[m.nx:], p, q)[0])
                    if events.record(i, t).terminal]
            if stop:
                end_reason = m.events[stop[0]].name      # the first terminal one
                break
            if t >= t_end * (1 - 1e-14):
                break
            if steps >= budget:
                raise self._failure(SolverError(
                    self.name, t, self._state(y), f"{budget} internal steps before t_end = "
                    f"{t_end:g} s (the run's step budget: too much work, a stiff or singular "
                    "region)"), T, Y, YP, p, events)
        stats = {"steps": steps, **counts, "newton_iters": None, "wall_s": 0.0}
        # IDA's last step may pass t_end (its stop time is not always kept): the output
        # ends at t_end, on the step's interpolant
        t_last = min(T[-1], t_end) if end_reason == "t_end" else T[-1]
        result = self._dense_output(np.array(T), np.array(Y), np.array(YP), p,
                                    events.hits_until(t_last), end_reason, t_last)
        stats["wall_s"] = time.perf_counter() - wall0
        native_library(m, self.record).ran(stats["wall_s"])     # a quick library counts it
        result.stats = stats
        result.step_times = np.array(T)         # IDA's own steps (step-size studies)
        return result

    def _failure(self, err: SolverError, T, Y, YP, p, events) -> SolverError:
        """The error, with the run up to its last good step as ``err.partial``."""
        err.partial = (self._dense_output(np.array(T), np.array(Y), np.array(YP), p,
                                          events.hits_until(T[-1]), "solver_failed", T[-1])
                       if len(T) > 1 else None)
        return err

    def _start(self, p, q, t_end, t0, counts, events, max_steps):
        """scikits-odes' IDA on the compiled residual, iteration matrix and events;
        returns it with the consistent-in-x start (y0, y'0)."""
        m = self.model
        res_c, jac_c, rows, cols, ev_c = self._res, self._jac, self._rows, self._cols, self._ev

        def residual(t, y, yp, out):
            counts["residual_evals"] += 1
            out[:] = res_c(t, y, yp, p, q)[0]
            # not finite: recoverable, IDA retries a shorter step (as codegen/c/driver.c)
            return 0 if np.isfinite(out).all() else 1

        def jacobian(t, y, yp, r, cj, J):
            counts["jacobian_evals"] += 1
            J[:, :] = 0.0
            J[rows, cols] = jac_c(t, y, yp, p, cj, q)[0]
            return 0

        def roots(t, y, yp, g):
            # an event fires once; then its function is held at 1 for IDA (one that
            # hovers at zero would stop IDA's root search with IDA_ILL_INPUT), as
            # codegen/c/driver.c
            g[:] = np.where(events.fired_once, 1.0, ev_c(t, y[:m.nx], y[m.nx:], p, q)[0])
            return 0

        x0, z0 = m.initial_state(p, t0)
        f0 = np.array(m.dae_fn(t0, x0, z0, p)[0]).ravel()
        y0 = np.concatenate([x0, z0])
        yp0 = np.concatenate([f0, np.zeros(m.nz)])
        atol = self.atol * np.concatenate([m.x_scale, m.z_scale])
        opts = dict(rtol=self.rtol, atol=atol, jacfn=jacobian, old_api=False,
                    algebraic_vars_idx=list(range(m.nx, m.nx + m.nz)) or None,
                    compute_initcond="yp0" if m.nz else None,
                    compute_initcond_t0=min(1e-6, t_end / 10),
                    one_step_compute=True, max_steps=max_steps, tstop=t_end)
        if m.events:
            opts.update(rootfn=roots, nr_rootfns=len(m.events))
        if self.max_step_s:
            opts["max_step_size"] = self.max_step_s
        return odes_dae("ida", residual, **opts), (y0, yp0)

    def _evaluate_record(self, grid, X, Z, p) -> np.ndarray:
        """Recorded outputs at every grid point, in one call of the compiled library."""
        n = len(grid)
        Y = np.ascontiguousarray(np.hstack([X, Z]))
        out = np.zeros((n, len(self.record)))
        ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self._dll.cd_outputs_on(ptr(np.ascontiguousarray(p, float)), ctypes.c_long(n),
                                ptr(np.ascontiguousarray(grid, float)), ptr(Y), ptr(out))
        return out

    def _state(self, y):
        names = self.model.state_names + self.model.alg_names
        return dict(zip(names, np.asarray(y, float)))

    def _dense_output(self, T, Y, YP, p, hits, end_reason, t_end) -> Result:
        """Cubic Hermite interpolation of the steps onto the output grid to t_end."""
        m = self.model
        n = int(np.floor((t_end - T[0]) / self.output_step_s + 1e-9))
        grid = T[0] + self.output_step_s * np.arange(n + 1)
        grid = np.append(grid[grid < t_end - 1e-15], t_end)
        k = np.clip(np.searchsorted(T, grid, side="right") - 1, 0, len(T) - 2)
        h = T[k + 1] - T[k]
        s = ((grid - T[k]) / h)[:, None]
        h = h[:, None]
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        Yg = h00 * Y[k] + h10 * h * YP[k] + h01 * Y[k + 1] + h11 * h * YP[k + 1]
        Xg, Zg = Yg[:, :m.nx], Yg[:, m.nx:]
        states = StateTrajectory(m, grid[::self.keep_every], Xg[::self.keep_every],
                                 Zg[::self.keep_every], p)
        rec = self._evaluate_record(grid, Xg, Zg, p)
        signals = RecordedSignals({n_: rec[:, j] for j, n_ in enumerate(self.record)}, states,
                                  same_grid=self.keep_every == 1)
        return Result(m.name, self.name, grid, signals, hits, end_reason, {},
                      dict(zip(m.param_names, map(float, p))), states)
