"""Adaptive SUNDIALS IDAS through CasADi's ``integrator('idas')``.

Events are not left to CasADi's experimental integrator events (reported to be
ignored by IDAS).  Instead (like PyBaMM's "safe" mode) the solution is advanced
in chunks with dense output, every event function is evaluated on the output
grid, and the first crossing is located to 1e-12 s by Brent's method on the
length of a restarted integration from the last grid point before it.

Both integrators are built once per (model, options) on the unit interval of a
scaled time tau, t = t0 + h tau, with t0 and h appended to the parameters:
chunks of any length and event searches reuse them, and solving with other
parameter values rebuilds nothing.  Their unknowns are the model's in a
fill-reducing order (``solve/ordering.py``): CasADi's CSparse factors the iteration
matrix as it is given, and in the model's order its fill made the LU half of a run.
"""
from __future__ import annotations

import re
import time
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from crashdae.core.dae import Model
from crashdae.core.evaluate import InPlace, compiled
from crashdae.core.quiet import captured_c_output
from crashdae.core.plan import step_budget
from crashdae.core.result import RecordedSignals, Result, SolverError, StateTrajectory
from crashdae.solve.events import EventTracker, crossing_time, terminal_events
from crashdae.solve.forward import StateSensitivities, sensitivity_system
from crashdae.solve.ordering import semi_explicit_order

#: Tolerances below these are not attainable in double precision (IDAS's
#: Newton iteration and error test then stall or loop in IDACalcIC).
MIN_RTOL, MIN_ATOL = 1e-14, 1e-20
LINEAR_SOLVER = "csparse"


def check_tolerances(rtol: float, atol: float) -> None:
    """Reject tolerances double precision cannot meet (shared by the adaptive backends)."""
    if not (MIN_RTOL <= rtol < 1) or not (MIN_ATOL <= atol):
        raise ValueError(f"tolerances must satisfy {MIN_RTOL:g} <= rtol < 1 and atol >= "
                         f"{MIN_ATOL:g} (got rtol {rtol:g}, atol {atol:g})")


#: Event times are located to this (s): far below any physical time scale.
EVENT_TIME_TOL_S = 1e-12
#: SUNDIALS IDA return flags, as its documentation explains them
IDA_FLAGS = {
    "IDA_TOO_MUCH_WORK": "max_num_steps steps taken before reaching the output time",
    "IDA_TOO_MUCH_ACC": "the solver could not satisfy the requested accuracy",
    "IDA_ERR_FAIL": "the error test failed repeatedly or with |h| = hmin",
    "IDA_CONV_FAIL": "the nonlinear (Newton) solver failed to converge repeatedly",
    "IDA_LINIT_FAIL": "the linear solver's setup failed",
    "IDA_LSETUP_FAIL": "the linear solver's setup failed in an unrecoverable manner",
    "IDA_LSOLVE_FAIL": "the linear solve failed (singular iteration matrix?)",
    "IDA_RES_FAIL": "the residual function failed unrecoverably",
    "IDA_REP_RES_ERR": "the residual function failed repeatedly (NaN or Inf?)",
    "IDA_CONSTR_FAIL": "the inequality constraints could not be met",
    "IDA_NO_RECOVERY": "the residual failed recoverably but no recovery was possible",
    "IDA_BAD_EWT": "an error weight became non-positive (check atol)",
    "IDA_FIRST_RES_FAIL": "the first residual evaluation failed",
    "IDA_ILL_INPUT": "an input to IDAS was illegal",
}
#: IDAS's counts of one integrator call, by our names.  Each linear-solver setup
#: evaluates the iteration matrix once; CasADi's own n_call_jacF counts over the
#: life of an evaluation's memory, which an in-place evaluation keeps across calls.
_STAT_KEYS = {"nsteps": "steps", "nfevals": "residual_evals", "nlinsetups": "jacobian_evals",
              "nniters": "newton_iters", "netfails": "error_test_fails",
              "nncfails": "newton_conv_fails"}


class IdasSolver:
    """Adaptive BDF (IDAS) with chunked dense output and located events."""

    name = "idas"

    def __init__(self, model: Model, rtol: float = 1e-8, atol: float = 1e-8,
                 max_step_s: float | None = None, chunk_points: int = 50,
                 chunk_s: float = 5e-3, max_steps_per_chunk: int = 50000,
                 record: tuple[str, ...] | None = None, keep_every: int = 1,
                 ordered: bool = True):
        """``ordered=False``: the unknowns in the model's order (for ``crashdae bench``)."""
        check_tolerances(rtol, atol)
        self.model, self.rtol, self.atol = model, rtol, atol
        self.chunk_s, self.chunk_points = chunk_s, chunk_points
        t0, h = ca.SX.sym("t0"), ca.SX.sym("h")
        tau = ca.SX.sym("tau")
        m = model
        t = t0 + h * tau
        f, g = m.dae_fn(t, m.x_sym, m.z_sym, m.p_sym)
        # the integrator's unknowns in a fill-reducing order (CSparse factors as given)
        self._px, self._pz = (semi_explicit_order(m.iteration_pattern, m.nx) if ordered
                              else (np.arange(m.nx), np.arange(m.nz)))
        self._back_x, self._back_z = np.argsort(self._px), np.argsort(self._pz)
        scaled = {"t": tau, "p": ca.vertcat(m.p_sym, t0, h),
                  **self._in_order(m.x_sym, m.z_sym, h * f, g)}
        opts = {"reltol": rtol,
                "abstolv": list(atol * np.concatenate([m.x_scale[self._px],
                                                       m.z_scale[self._pz]])),
                "max_num_steps": max_steps_per_chunk, "disable_internal_warnings": True,
                "linear_solver": LINEAR_SOLVER}
        if max_step_s:
            opts["max_step_size"] = max_step_s / chunk_s
        grid = np.linspace(1 / chunk_points, 1, chunk_points)
        self._grid = grid
        self._chunk_int = InPlace(ca.integrator("idas_chunk", "idas", scaled, 0.0, grid, opts),
                                  (0, 1))
        self._scaled_dae, self._options = scaled, opts       # for _step_int
        self._stats: dict[str, float] = {}
        # outputs evaluated on every output point, compiled; the full state is kept on
        # every keep_every-th point
        if chunk_points % keep_every:
            raise ValueError("chunk_points must be a multiple of keep_every")
        self.record = tuple(model.output_names if record is None else record)
        self.keep_every = keep_every
        self._record_fn = model.output_subset_fn(self.record)
        on_grid = lambda fn: InPlace(compiled(fn).map(f"{fn.name()}_on_grid", "serial",
                                                      len(grid), [3], []), (0,))
        self._record_on_grid, self._events_on_grid = on_grid(self._record_fn), \
            on_grid(model.event_fn)

    @cached_property
    def _step_int(self) -> InPlace:
        """The one-step integrator of the event search, built on the first terminal
        event (0.3-0.4 s for the EH101; most runs end at t_end without one)."""
        return InPlace(ca.integrator("idas_step", "idas", self._scaled_dae, 0.0, 1.0,
                                     self._options), (0, 1))

    def _in_order(self, x, z, ode, alg) -> dict:
        """An integrator's unknowns and equations in the solver's order."""
        px, pz = self._px.tolist(), self._pz.tolist()
        return {"x": x[px], "z": z[pz], "ode": ode[px], "alg": alg[pz]}

    # ------------------------------------------------------------------------
    def _call(self, integ, t0, h, x, z, p):
        """x and z on the integrator's grid from (t0, x, z) over h, as arrays of shape
        (points, nx) and (points, nz)."""
        try:
            with captured_c_output() as sundials_text:
                xs, zs = integ(x[self._px], z[self._pz], np.concatenate([p, [t0, h]]))
        except RuntimeError as exc:
            st = integ.stats()
            t_fail = t0 + h * st.get("tcur", 0.0) if np.isfinite(st.get("tcur", np.nan)) else t0
            flags = re.findall(r"IDA\w+", str(exc))
            where = "IDACalcIC" if "IDACalcIC" in str(exc) else "IDASolve"
            flag = next((f for f in reversed(flags) if f in IDA_FLAGS), None)
            cause = (f"{where} returned {flag} ({IDA_FLAGS[flag]})" if flag
                     else str(exc).strip().splitlines()[-1])
            names = self.model.state_names + self.model.alg_names
            state = dict(zip(names, np.concatenate([x, z])))
            err = SolverError(self.name, float(t_fail), state, f"SUNDIALS {cause}",
                              t_state=float(t0))
            err.detail = "".join(sundials_text)
            raise err from None
        for key, value in integ.stats().items():
            if key in _STAT_KEYS:
                self._stats[_STAT_KEYS[key]] = self._stats.get(_STAT_KEYS[key], 0) + value
        return xs[:, self._back_x], zs[:, self._back_z]

    def solve(self, p: np.ndarray, t_end: float, terminal: set[str] | None = None,
              t0: float = 0.0, sensitivities: tuple[str, ...] = ()) -> Result:
        """Integrate from consistent initial values until a terminal event or t_end.

        ``terminal``: names of events that end the run (default: the model's
        events marked terminal).  Non-terminal events are located and recorded.
        ``sensitivities``: parameter names whose forward sensitivities are added
        on the stored-state points (``forward_sensitivities``).
        """
        result = self._solve(p, t_end, terminal, t0)
        if sensitivities:
            wall0 = time.perf_counter()
            result.sensitivities = self.forward_sensitivities(result, tuple(sensitivities))
            result.stats["sens_wall_s"] = time.perf_counter() - wall0
            result.stats["wall_s"] += result.stats["sens_wall_s"]
        return result

    # -- forward sensitivities: CasADi's derivative of the integrator (the cross-check) --
    #: stored points per differentiated integration
    SENS_SEGMENT = 50

    def _scaled_integrators(self):
        """Chunk (SENS_SEGMENT grid points) and one-step IDAS integrators in the scaled
        unknowns x / x_scale, z / z_scale with the scalar atol: the same error weights
        as the per-component atol of the plain run, which CasADi's derivative
        integrator does not accept (it fails in IDACalcIC with IDA_ILL_INPUT)."""
        if getattr(self, "_scaled", None) is None:
            m = self.model
            t0, h, tau = ca.SX.sym("t0"), ca.SX.sym("h"), ca.SX.sym("tau")
            xs, zs = ca.SX.sym("xs", m.nx), ca.SX.sym("zs", m.nz)
            dx, dz = ca.DM(m.x_scale), ca.DM(m.z_scale)
            f, g = m.dae_fn(t0 + h * tau, dx * xs, dz * zs, m.p_sym)
            dae = {"t": tau, "p": ca.vertcat(m.p_sym, t0, h),
                   **self._in_order(xs, zs, h * f / dx, g)}
            opts = {"reltol": self.rtol, "abstol": self.atol, "max_num_steps": 50000,
                    "disable_internal_warnings": True, "linear_solver": LINEAR_SOLVER,
                    }
            n = self.SENS_SEGMENT
            grid = np.linspace(1 / n, 1, n)
            self._scaled = (ca.integrator("idas_sens_chunk", "idas", dae, 0.0, grid, opts),
                            ca.integrator("idas_sens_step", "idas", dae, 0.0, 1.0, opts), {})
        return self._scaled

    def forward_sensitivities(self, result: Result, names: tuple[str, ...]):
        """s = dy/dp on the stored points of a solved run, by chain rule across
        segments: from each stored point, CasADi's forward derivative of the
        integrator over the next stored points, seeded with s there."""
        m = self.model
        system = sensitivity_system(m, names)
        chunk, step, fwd = self._scaled_integrators()
        st = result.states
        p = st.p
        s0 = system.initial(p, st.t[0], st.x[0], st.z[0])
        S = np.zeros((len(st.t), system.ns, m.nx + m.nz))
        S[0] = s0
        # seeds p_j e_j: the derivative integrator then carries p_j s_j, all of the
        # order of the states, which its error test needs
        pbar = system.scales(p)
        seed_p = np.zeros((m.np + 2, system.ns))
        seed_p[system.index, np.arange(system.ns)] = pbar
        dx, dz = m.x_scale[:, None], m.z_scale[:, None]
        px, pz, back_x, back_z = self._px, self._pz, self._back_x, self._back_z
        n, k = self.SENS_SEGMENT, 0
        while k < len(st.t) - 1:
            dt = np.diff(st.t[k:k + n + 1])
            uniform = len(dt) == n and np.allclose(dt, dt[0], rtol=1e-9, atol=0)
            integ, count, h = (chunk, n, st.t[k + n] - st.t[k]) if uniform else (step, 1, dt[0])
            key = (integ.name(), system.ns)
            if key not in fwd:
                fwd[key] = integ.forward(system.ns)
            xs0, zs0 = (st.x[k] / m.x_scale)[px], (st.z[k] / m.z_scale)[pz]
            pp = np.concatenate([p, [st.t[k], h]])
            try:
                with captured_c_output():
                    nominal = integ(x0=xs0, z0=zs0, p=pp)
                    d = fwd[key](x0=xs0, z0=zs0, p=pp, out_xf=nominal["xf"], out_zf=nominal["zf"],
                                 fwd_x0=(S[k, :, :m.nx].T * pbar / dx)[px],
                                 fwd_z0=(S[k, :, m.nx:].T * pbar / dz)[pz],
                                 fwd_p=seed_p)
            except RuntimeError as exc:
                raise SolverError(self.name, float(st.t[k]), {}, "SUNDIALS IDAS forward "
                                  f"sensitivities: {str(exc).strip().splitlines()[-1]}") from None
            sx = np.array(d["fwd_xf"])[back_x]
            sz = np.array(d["fwd_zf"])[back_z]
            for j in range(count):
                cols = [c * count + j for c in range(system.ns)]
                S[k + 1 + j, :, :m.nx] = (sx[:, cols] * dx / pbar).T
                S[k + 1 + j, :, m.nx:] = (sz[:, cols] * dz / pbar).T
            k += count
        return StateSensitivities(names, st.t, S, {})

    def _solve(self, p: np.ndarray, t_end: float, terminal: set[str] | None = None,
               t0: float = 0.0) -> Result:
        m = self.model
        p = np.asarray(p, float)
        terminal = terminal_events(m, terminal)
        wall0 = time.perf_counter()
        self._stats = {}
        x, z = m.initial_state(p, t0)
        kept = _Kept(m, t0, np.array(self._record_fn(t0, x, z, p)).reshape(1, -1), x, z)
        e_prev = np.array(m.event_fn(t0, x, z, p)).ravel()
        events = EventTracker(m.events, terminal, e_prev)
        end_reason, t, h = "t_end", t0, self.chunk_s
        budget = step_budget(t_end - t0, self.chunk_s / (len(self._grid) - 1))
        while t < t_end - 1e-15 and end_reason == "t_end":
            try:
                h_used, xs, zs = self._advance(t, h, x, z, p)
                if self._stats.get("steps", 0) > budget:
                    raise SolverError(self.name, float(t + h_used), {}, (
                        f"{self._stats['steps']:.0f} internal steps before t_end = {t_end:g} s "
                        "(the run's step budget: too much work, a stiff or singular region)"),
                        t_state=float(t))
            except SolverError as err:
                err.partial = self._finish(kept, events, "solver_failed", None, t, p, wall0)
                raise
            h = min(self.chunk_s, 2 * h_used)
            ts = t + h_used * self._grid
            ev, = self._events_on_grid(ts, xs, zs, p)
            ys, = self._record_on_grid(ts, xs, zs, p)
            cut = self._events_in_chunk(events, t, x, z, ts, xs, zs, ev, e_prev, p)
            kept.add(ts, ys, xs, zs, cut[3] if cut is not None else len(ts), self.keep_every)
            if cut is not None:
                te, xe, ze, _, end_reason = cut
                kept.end(te, np.array(self._record_fn(te, xe, ze, p)).reshape(1, -1), xe, ze)
                break
            t = ts[-1]
            x, z = xs[-1], zs[-1]
            e_prev = ev[-1]
        # a chunk may pass t_end: its recorded hits after t_end are not the run's
        return self._finish(kept, events, end_reason, t_end if end_reason == "t_end" else None,
                            cut[0] if end_reason != "t_end" else t_end, p, wall0)

    def _finish(self, kept, events, end_reason, cut_at, t_last, p, wall0) -> Result:
        """The Result of the kept chunks (cut at ``cut_at`` if given), with the event hits
        up to ``t_last``: the run's end, or its last good chunk before a failure."""
        m = self.model
        T, Y, TS, XS, ZS = kept.arrays(cut_at)
        self._stats["wall_s"] = time.perf_counter() - wall0
        states = StateTrajectory(m, TS, XS, ZS, p)
        signals = RecordedSignals({n: Y[:, j] for j, n in enumerate(self.record)}, states,
                                  same_grid=self.keep_every == 1)
        return Result(m.name, self.name, T, signals, events.hits_until(t_last), end_reason,
                      dict(self._stats), dict(zip(m.param_names, map(float, p))), states)

    def _advance(self, t, h, x, z, p):
        """The next chunk from t: its length and the solution on its grid.  A terminal
        event may lie before a failure (the model can be undefined beyond it): a
        failed chunk is retried ten times shorter, down to 1e-4 of a chunk."""
        while True:
            try:
                xs, zs = self._call(self._chunk_int, t, h, x, z, p)
                return h, xs, zs
            except SolverError:
                if h <= self.chunk_s * 1e-4:
                    raise
                h /= 10

    def _events_in_chunk(self, events, t, x, z, ts, xs, zs, ev, e_prev, p):
        """Record the chunk's event hits; returns the earliest terminal one as
        (t, x, z, grid index, name), or None.  A recorded-only event is timed by the
        root of the dense output's cubic (no restart); a terminal one by Brent."""
        cut = None
        for k, fired in events.firings(ev):
            for i in fired:
                if not events.is_terminal(i):
                    events.record(i, crossing_time(ts, ev[:, i], k, t, e_prev[i]))
                    continue
                tk0, (xk0, zk0) = (t, (x, z)) if k == 0 else (ts[k - 1], (xs[k - 1], zs[k - 1]))
                te, xe, ze = self._locate(i, tk0, ts[k] - tk0, xk0, zk0, p)
                events.record(i, te)
                if cut is None or te < cut[0]:
                    cut = (te, xe, ze, k, events.events[i].name)
            if cut is not None:
                return cut
        return None

    def _locate(self, i, t0, dt, x0, z0, p):
        """First root of event i in (t0, t0 + dt], by Brent on the step length."""
        from scipy.optimize import brentq     # scipy.optimize: 0.8 s to import, only here
        m = self.model

        def value(h):
            xf, zf = self._call(self._step_int, t0, h, x0, z0, p)
            return float(m.event_fn(t0 + h, xf[0], zf[0], p)[i])


        try:
            h = brentq(value, 0.0, dt, xtol=EVENT_TIME_TOL_S, rtol=4 * np.finfo(float).eps) \
                if value(dt) <= 0 < float(m.event_fn(t0, x0, z0, p)[i]) else dt
        except ValueError:
            h = dt
        if h <= 0:
            return t0, x0, z0
        xf, zf = self._call(self._step_int, t0, h, x0, z0, p)
        return t0 + h, xf[0], zf[0]


@lru_cache(maxsize=32)
def idas_solver(model: Model, rtol: float = 1e-8, atol: float = 1e-8,
                max_step_s: float | None = None, chunk_s: float = 5e-3,
                chunk_points: int = 50, record: tuple[str, ...] | None = None,
                keep_every: int = 1, ordered: bool = True) -> IdasSolver:
    """One IdasSolver per model and options: built once, reused for every solve."""
    return IdasSolver(model, rtol, atol, max_step_s, chunk_points, chunk_s,
                      record=record, keep_every=keep_every, ordered=ordered)


class _Kept:
    """The recorded outputs on every grid point and the states on every keep-th,
    chunk by chunk."""

    def __init__(self, m, t0, y0, x0, z0):
        self.m = m
        self.T, self.Y = [np.array([t0])], [y0]
        self.TS, self.XS, self.ZS = [np.array([t0])], [x0[None]], [z0[None]]

    def add(self, ts, ys, xs, zs, n_keep, keep):
        idx = np.arange(keep - 1, n_keep, keep)
        self.T.append(ts[:n_keep])
        self.Y.append(ys[:n_keep])
        if len(idx):
            self.TS.append(ts[idx])
            self.XS.append(xs[idx])
            self.ZS.append(zs[idx])

    def end(self, te, ye, xe, ze):
        """The terminal event's point."""
        self.T.append(np.array([te]))
        self.Y.append(ye)
        self.TS.append(np.array([te]))
        self.XS.append(xe[None])
        self.ZS.append(ze[None])

    def arrays(self, t_end=None):
        """T, Y, TS, XS, ZS; cut at t_end (a chunk may end past it) when given."""
        T, Y = np.concatenate(self.T), np.concatenate(self.Y)
        TS, XS = np.concatenate(self.TS), np.concatenate(self.XS)
        ZS = np.concatenate(self.ZS).reshape(len(TS), self.m.nz)
        if t_end is None:
            return T, Y, TS, XS, ZS
        keep_t, keep_s = T <= t_end + 1e-12, TS <= t_end + 1e-12
        return T[keep_t], Y[keep_t], TS[keep_s], XS[keep_s], ZS[keep_s]
