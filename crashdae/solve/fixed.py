"""KRASH-like fixed-step integration (the paper: 1e-5 s), built in CasADi.

One step is variable-coefficient-free BDF2 on the model's implicit residual,

    F(t_{n+1}, y_{n+1}, (3 y_{n+1} - 4 y_n + y_{n-1}) / (2 dt), p) = 0,

solved by Newton iterations from the linear predictor 2 y_n - y_{n-1}, each
with the model's iteration matrix dF/dy + cj dF/dy'
(cj = 3 / (2 dt), ``Model.residual_jac_fn``) and a sparse LU (CSparse, on the
matrix permuted by ``fill_reducing_order``).  The
step is a CasADi Function (MX), so it can be code-generated; it is looped with
``mapaccum`` over CHUNK steps per call, not a Python loop per step.  The
first step starts from y_{-1} = y_0 - dt y'_0.  Second order, L-stable: the
stiff structural modes are damped, not rung.

The iteration count is fixed inside a compiled chunk (a CasADi Function has
no data-dependent loop worth its overhead): NEWTON_ITERS = 2, and a chunk in
which any step's scaled residual after them exceeds NEWTON_TOL is redone with
NEWTON_ITERS_MAX = 3 (the rejected attempt counts in the statistics).  If a
step still exceeds NEWTON_TOL, the run ends with a SolverError naming the
time.  Two iterations leave the same peaks as three to 4 digits on the bag
and crash cases; three are needed in a few chunks (e.g. gas bags venting in
test 3 at 0.128 s).  Events are evaluated at every step; their time is the
root of the cubic through the steps around the crossing (``events.py``).
"""
from __future__ import annotations

import time
from functools import lru_cache

import casadi as ca
import numpy as np

from crashdae.codegen.bdf2 import CHUNK, NEWTON_TOL, bdf2_functions
from crashdae.core.dae import Model
from crashdae.core.quiet import captured_c_output
from crashdae.core.result import RecordedSignals, Result, SolverError, StateTrajectory
from crashdae.solve.events import EventTracker, crossing_time, terminal_events
from crashdae.solve.ordering import fill_reducing_order

NEWTON_ITERS = 2
NEWTON_ITERS_MAX = 3


@lru_cache(maxsize=16)
def step_functions(model: Model, newton_iters: int, record: tuple, chunk: int,
                   ordered: bool = True):
    """The BDF2 step as a CasADi Function and its mapaccum over ``chunk`` steps
    (``ordered=False``: CSparse on the matrix as it is, for ``crashdae bench``)."""
    system, check = bdf2_functions(model, record)
    ny = model.nx + model.nz
    acc = ca.MX.sym("y_pair", 2 * ny)            # [y_n; y_{n-1}]
    t = ca.MX.sym("t_next")
    dt = ca.MX.sym("dt")
    p = ca.MX.sym("p", model.np)
    y_n, y_nm1 = acc[:ny], acc[ny:]
    y = 2 * y_n - y_nm1                          # linear predictor
    order, back = fill_reducing_order(model.iteration_pattern)
    for _ in range(newton_iters):
        r, J = system(y, y_n, y_nm1, t, dt, p)
        y = y - (ca.solve(J[order, order], r[order], "csparse")[back] if ordered
                 else ca.solve(J, r, "csparse"))
    res_norm, outs, ev = check(y, y_n, y_nm1, t, dt, p)
    step = ca.Function("bdf2_step", [acc, t, dt, p], [ca.vertcat(y, y_n), outs, ev, res_norm],
                       ["y_pair", "t_next", "dt", "p"], ["y_pair_next", "outputs", "events",
                                                          "residual_norm"])
    return step, step.mapaccum("bdf2_steps", chunk)


class FixedStepSolver:
    name = "fixed"

    def __init__(self, model: Model, dt: float = 1e-5, newton_iters: int = NEWTON_ITERS,
                 record: tuple[str, ...] | None = None, keep_every: int = 1, chunk: int = CHUNK,
                 record_every: int = 1,
                 newton_iters_max: int = NEWTON_ITERS_MAX, ordered: bool = True):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 (got {dt})")
        self.model, self.dt, self.chunk = model, dt, chunk
        self.newton_iters, self.newton_iters_max = newton_iters, max(newton_iters, newton_iters_max)
        self.record = tuple(model.output_names if record is None else record)
        # signals on every record_every-th step: steps finer than the output grid are
        # recorded on it, so that peaks are sampled as the adaptive backends sample them
        self.keep_every, self.record_every = keep_every, record_every
        self.step_function, self._steps = step_functions(model, newton_iters, self.record, chunk,
                                                         ordered)
        self._steps_more = step_functions(model, self.newton_iters_max, self.record, chunk,
                                          ordered)[1]

    def solve(self, p, t_end: float, terminal: set[str] | None = None, t0: float = 0.0) -> Result:
        m, dt = self.model, self.dt
        p = np.asarray(p, float)
        wall0 = time.perf_counter()
        x0, z0 = m.initial_state(p, t0)
        y0 = np.concatenate([x0, z0])
        yp0 = np.concatenate([np.array(m.dae_fn(t0, x0, z0, p)[0]).ravel(), np.zeros(m.nz)])
        pair = ca.DM(np.concatenate([y0, y0 - dt * yp0]))
        n_total = int(np.ceil((t_end - t0) / dt - 1e-9))
        T, REC = [np.array([t0])], [np.array(m.output_subset_fn(self.record)(t0, x0, z0, p)).reshape(1, -1)]
        TS, YS = [np.array([t0])], [y0[None]]
        ev_prev = np.array(m.event_fn(t0, x0, z0, p)).ravel()
        events = EventTracker(m.events, terminal_events(m, terminal), ev_prev)
        end_reason, done = "t_end", 0
        work = {"residual_evals": 0, "newton_iters": 0, "redone_chunks": 0}
        while done < n_total and end_reason == "t_end":
            tn = t0 + dt * (done + 1 + np.arange(self.chunk))
            n_use = min(self.chunk, n_total - done)
            try:
                pairs, recs, evs, norms, K = self._chunk(pair, tn, n_use, p, work)
                evs = np.array(evs).T.reshape(self.chunk, -1)
                cut, end_reason = self._events_in_chunk(events, tn, n_use, evs, ev_prev)
                self._check_newton(norms[:cut], pairs, tn, K)
            except SolverError as err:      # the run up to the last good chunk
                err.partial = self._finish(T, REC, TS, YS, p, events, "solver_failed", done,
                                           work, wall0)
                raise
            ev_prev = evs[n_use - 1]
            rec = [j for j in range(cut) if (done + j + 1) % self.record_every == 0 or j == cut - 1]
            T.append(tn[rec])
            REC.append(np.array(recs).T.reshape(self.chunk, -1)[rec])
            idx = [j for j in range(cut) if (done + j + 1) % self.keep_every == 0 or j == cut - 1]
            TS.append(tn[idx])
            YS.append(np.array(pairs[:m.nx + m.nz, idx]).T.reshape(len(idx), -1))
            pair = pairs[:, cut - 1]
            work["residual_evals"] += cut * (K + 1)     # steps past a terminal event: not counted
            work["newton_iters"] += cut * K
            done += cut
        return self._finish(T, REC, TS, YS, p, events, end_reason, done, work, wall0)

    def _finish(self, T, REC, TS, YS, p, events, end_reason, done, work, wall0) -> Result:
        """The Result of the chunks kept so far."""
        m = self.model
        T, REC = np.concatenate(T), np.concatenate(REC)
        TS, YS = np.concatenate(TS), np.concatenate(YS)
        states = StateTrajectory(m, TS, YS[:, :m.nx], YS[:, m.nx:], p)
        signals = RecordedSignals({n: REC[:, j] for j, n in enumerate(self.record)}, states,
                                  same_grid=self.keep_every == self.record_every == 1)
        stats = {"steps": done, **work, "jacobian_evals": work["newton_iters"],
                 "wall_s": time.perf_counter() - wall0}
        return Result(m.name, self.name, T, signals, events.hits_until(np.inf), end_reason,
                      stats, dict(zip(m.param_names, map(float, p))), states)

    def _chunk(self, pair, tn, n_use, p, work):
        """The next chunk of steps from ``pair``, with NEWTON_ITERS iterations per step,
        redone with NEWTON_ITERS_MAX if a step of it (of the first n_use) left
        |F| > NEWTON_TOL; returns pairs, outputs, events, |F| and the iterations."""
        m, dt = self.model, self.dt
        for K, steps in ((self.newton_iters, self._steps), (self.newton_iters_max, self._steps_more)):
            try:
                with captured_c_output():       # CasADi's own dump of a failing call
                    pairs, recs, evs, norms = steps(pair, ca.DM(tn).T, dt, p)
            except RuntimeError as exc:         # e.g. NaN in the step's sparse system
                y_start = np.array(pair[:m.nx + m.nz]).ravel()
                reason = str(exc).strip().splitlines()[-1]
                raise SolverError(self.name, float(tn[0] - dt),
                                  dict(zip(m.state_names + m.alg_names, y_start)),
                                  f"the step equations failed in the next {n_use} steps "
                                  f"({reason})") from None
            norms = np.array(norms).ravel()
            if np.all(norms[:n_use] <= NEWTON_TOL) or K == self.newton_iters_max:
                return pairs, recs, evs, norms, K
            work["redone_chunks"] += 1      # the rejected attempt's work counts
            work["residual_evals"] += n_use * (K + 1)
            work["newton_iters"] += n_use * K

    def _events_in_chunk(self, events, tn, n_use, evs, ev_prev):
        """Record the chunk's event hits (cubic crossing times); returns the steps to
        keep (up to a terminal event's step) and the end reason."""
        for k, fired in events.firings(evs[:n_use]):
            reason = None
            for i in fired:
                te = crossing_time(tn[:n_use], evs[:n_use, i], k, tn[0] - self.dt, ev_prev[i])
                hit = events.record(i, te)
                reason = reason or (hit.name if hit.terminal else None)   # the first terminal one
            if reason:
                return k + 1, reason
        return n_use, "t_end"

    def _check_newton(self, norms, pairs, tn, K):
        """A kept step whose Newton iteration did not converge ends the run."""
        bad = np.flatnonzero(~(norms <= NEWTON_TOL))
        if len(bad):
            m, k = self.model, bad[0]
            y_bad = np.array(pairs[:m.nx + m.nz, k]).ravel()
            raise SolverError(self.name, float(tn[k]), dict(zip(m.state_names + m.alg_names, y_bad)),
                              f"Newton ({K} iterations) left |F| = "
                              f"{norms[k]:.3g} > {NEWTON_TOL:g}: step dt = {self.dt:g} s too large")

