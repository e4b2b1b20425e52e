"""The compiled model as a backend: the exported C (``crashdae export``) in-process.

The model's CasADi Functions and crashdae's C driver (SUNDIALS IDA with the
KLU sparse direct solver, ``codegen/c/driver.c``) are built once per model
structure into a shared library, cached by the model's structure digest
(``codegen/library.py``: a warm run generates no C; a structure's first use
runs on a tcc build while the optimised one builds, ``codegen/first_use.py``),
and called through ctypes with the parameter vector as input: a new parameter
value never recompiles.  The same library serves the ``ida`` backend's residual,
iteration matrix, events and outputs (one generated code for both).
"""
from __future__ import annotations

import ctypes
import hashlib
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from crashdae.core.dae import Model
from crashdae.core.plan import step_budget
from crashdae.core.files import CACHE_DIR
from crashdae.codegen.library import LIBRARY, cached_library, build_library
from crashdae.codegen import first_use
from crashdae.codegen.generate import STRUCTURE_FILES, keep_parametric_residual, write_sources
from crashdae.solve.forward import StateSensitivities, native_sensitivity
from crashdae.solve.idas import check_tolerances
from crashdae.core.result import EventHit, RecordedSignals, Result, SolverError, StateTrajectory
from crashdae.solve.events import terminal_events

_dp, _ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)


class _Sensitivity(ctypes.Structure):
    _fields_ = [("ns", ctypes.c_int), ("s0", _dp), ("pbar", _dp), ("dq_dp", _dp),
                ("b", ctypes.c_void_p), ("b_work", ctypes.c_void_p), ("error_control", ctypes.c_int),
                ("idas_corrector", ctypes.c_int), ("s_keep", _dp), ("s_keep_cap", ctypes.c_long)]


class _Options(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("t0", "t_end", "output_step", "rtol", "atol",
                                                 "max_step", "fixed_dt")] + [
        ("keep_every", ctypes.c_int), ("terminal", _ip), ("sens", ctypes.POINTER(_Sensitivity)),
        ("max_steps", ctypes.c_long), ("t_buf", _dp), ("rec_buf", _dp), ("t_keep_buf", _dp),
        ("y_keep_buf", _dp), ("out_cap", ctypes.c_long), ("keep_cap", ctypes.c_long)]


class _Result(ctypes.Structure):
    _fields_ = [("n_out", ctypes.c_long), ("t", _dp), ("rec", _dp),
                ("n_keep", ctypes.c_long), ("t_keep", _dp), ("y_keep", _dp),
                ("s_keep", _dp), ("sens_residual_evals", ctypes.c_long),
                ("sens_newton_iters", ctypes.c_long), ("sens_newton_conv_fails", ctypes.c_long),
                ("n_hits", ctypes.c_int), ("hit_event", _ip), ("hit_t", _dp),
                ("hit_terminal", _ip), ("end_event", ctypes.c_int)] + [
        (n, ctypes.c_long) for n in ("steps", "residual_evals", "jacobian_evals", "newton_iters",
                                     "error_test_fails", "newton_conv_fails", "redone_chunks")] + [
        ("wall_s", ctypes.c_double), ("status", ctypes.c_int), ("t_fail", ctypes.c_double),
        ("t_state", ctypes.c_double), ("y_state", _dp), ("message", ctypes.c_char * 512),
        ("outputs_borrowed", ctypes.c_int)]


class NativeLibrary(first_use.Switching):
    """The shared library of one model structure and recorded-output set."""

    def __init__(self, model: Model, record: tuple[str, ...], cache_dir: Path = CACHE_DIR):
        self.model, self.record = model, record

        def write(src: Path) -> bytes:
            write_sources(model, record, src)
            keep_parametric_residual(model, record, src)      # for its sensitivity libraries
            return b"".join(name.encode() + b"\0" + (src / name).read_bytes()
                            for name in STRUCTURE_FILES)
        digest = getattr(model, "structure_digest", None)
        key = None if digest is None else hashlib.sha1(
            f"{digest}\0{record!r}".encode()).hexdigest()[:16]
        target = cached_library("native", LIBRARY, write,
                                lambda src: build_library(src, cache_dir), key, cache_dir,
                                first_use.FirstUse(cache_dir))
        self._load(target)

    def _load(self, folder: Path) -> None:
        dll = ctypes.CDLL(str(folder / LIBRARY))
        dll.cd_simulate.argtypes = [_dp, ctypes.POINTER(_Options), ctypes.POINTER(_Result)]
        dll.cd_free.argtypes = [ctypes.POINTER(_Result)]
        dims = [ctypes.c_int() for _ in range(5)]
        dll.cd_dimensions(*[ctypes.byref(d) for d in dims])
        got = tuple(d.value for d in dims)
        m = self.model
        want = (m.nx, m.nz, m.np, len(self.record), len(m.events))
        if got != want:
            raise RuntimeError(f"native library {folder} has dimensions {got}, expected {want}")
        self.directory, self.dll = folder, dll
        #: the optimised library a quick one (codegen/first_use.py) waits for, or None
        self.optimised = first_use.optimised_twin(folder)


@lru_cache(maxsize=32)
def native_library(model: Model, record: tuple[str, ...]) -> NativeLibrary:
    return NativeLibrary(model, record)


class NativeSolver:
    """Adaptive IDAS + KLU (optionally with forward sensitivities) on the compiled model."""

    name = "native"
    #: sensitivities in IDAS's error test: off, the steps are the plain run's (4x fewer
    #: on a gas-bag crash), and the sensitivities still agree with central differences
    #: of full runs to the tolerance the suite checks (tests/test_sensitivity.py)
    sensitivity_error_control = False
    #: the sensitivities' corrector: "exact" (the driver's: one Newton step on the step's
    #: own matrix, the BDF sensitivities to rounding, and the steps the plain run takes)
    #: or "idas" (IDAS's, iterating on the states' older matrix; `crashdae bench` compares)
    sensitivity_corrector = "exact"

    def __init__(self, model: Model, rtol: float = 1e-8, atol: float = 1e-8,
                 max_step_s: float | None = None, output_step_s: float = 1e-4,
                 record: tuple[str, ...] | None = None, keep_every: int = 1,
                 fixed_dt: float = 0.0):
        """``fixed_dt`` > 0: the driver's fixed-step BDF2 (the exported program's
        ``--fixed``, the same scheme and counts as the ``fixed`` backend) instead of IDAS."""
        check_tolerances(rtol, atol)
        self.model, self.rtol, self.atol, self.fixed_dt = model, rtol, atol, float(fixed_dt)
        self.max_step_s, self.output_step_s = max_step_s or 0.0, output_step_s
        self.record = tuple(model.output_names if record is None else record)
        self.keep_every = keep_every
        self.lib = native_library(model, self.record)

    def sensitivity_library(self, names: tuple[str, ...]):
        """The compiled dF/dp of ``names`` that sensitivity runs of this solver load."""
        return native_sensitivity(self.model, self.record, tuple(names), self.lib.directory)

    def solve(self, p, t_end: float, terminal: set[str] | None = None, t0: float = 0.0,
              sensitivities: tuple[str, ...] = ()) -> Result:
        """As IdasSolver.solve; ``sensitivities``: parameter names whose forward
        sensitivities IDAS integrates with the states (``solve/forward.py``)."""
        m = self.model
        wall0 = time.perf_counter()
        p = np.ascontiguousarray(p, dtype=float)
        terminal = terminal_events(m, terminal)
        term = (ctypes.c_int * max(1, len(m.events)))(*[int(e.name in terminal) for e in m.events])
        opt = _Options(t0, t_end, self.output_step_s, self.rtol, self.atol, self.max_step_s,
                       self.fixed_dt, self.keep_every, term)   # fixed_dt 0: adaptive IDAS
        opt.max_steps = step_budget(t_end - t0, self.output_step_s)
        buffers = self._output_buffers(opt, t0, t_end)
        names = tuple(sensitivities)
        if names:
            keep_alive = self._sensitivity_options(p, t0, t_end, names)
            opt.sens = ctypes.pointer(keep_alive[0])
        res = _Result()
        self.lib.refresh()
        self.lib.dll.cd_simulate(p.ctypes.data_as(_dp), ctypes.byref(opt), ctypes.byref(res))
        self.lib.ran(res.wall_s)
        if names:
            keep_alive[-1].ran(res.wall_s)            # the sensitivity library
        try:
            if res.status:
                names = m.state_names + m.alg_names
                state = (dict(zip(names, np.ctypeslib.as_array(res.y_state, (len(names),)).copy()))
                         if res.y_state else {})      # none when the set-up ran out of memory
                err = SolverError(self.name, res.t_fail, state, res.message.decode(),
                                  t_state=res.t_state)
                err.partial = (self._result(res, p, buffers, "solver_failed") if res.n_out > 1
                               else None)
                raise err
            result = self._result(res, p, buffers)
            if names:
                ns, ny = len(names), m.nx + m.nz
                s = keep_alive[1][:res.n_keep * ns * ny]       # written in place by the driver
                result.sensitivities = StateSensitivities(
                    names, result.states.t, s.reshape(res.n_keep, ns, ny),
                    {k: int(getattr(res, k)) for k in ("sens_residual_evals", "sens_newton_iters",
                                                        "sens_newton_conv_fails")})
                result.stats.update(result.sensitivities.stats)
        finally:
            self.lib.dll.cd_free(ctypes.byref(res))
        result.stats["wall_s"] = time.perf_counter() - wall0
        return result

    def _sensitivity_options(self, p, t0, t_end, names):
        """The cd_sensitivity of a run, and the arrays it points to (kept alive): s_x(t0)
        = dx0/dp (the driver makes s_z and s' consistent) and the buffer s is written to."""
        m = self.model
        lib = self.sensitivity_library(names)
        lib.refresh()
        ns, ny = len(names), m.nx + m.nz
        s0 = np.zeros((ns, ny))
        s0[:, :m.nx] = lib.dx0(p).T
        pbar = np.ascontiguousarray(lib.system.scales(p))
        dq = lib.dq_dp(p)
        n_grid = int(np.floor((t_end - t0) / self.output_step_s + 1e-9))
        cap = (n_grid // self.keep_every + 3) * ns * ny          # the driver's own bound
        s_keep = np.empty(cap)
        ptr = lambda a: a.ctypes.data_as(_dp)
        sens = _Sensitivity(ns, ptr(s0), ptr(pbar), ptr(dq if dq.size else np.zeros(1)),
                            lib.b, lib.b_work, int(self.sensitivity_error_control),
                            int(self.sensitivity_corrector == "idas"), ptr(s_keep), cap)
        return sens, s_keep, s0, pbar, dq, lib

    def _output_buffers(self, opt: _Options, t0: float, t_end: float) -> dict:
        """numpy arrays the driver writes the output grid and kept points into (no copy
        after the run): the grid's points, its end and a terminal event's point at most."""
        ny = self.model.nx + self.model.nz
        step = min(self.output_step_s, self.fixed_dt or np.inf)   # the fixed step records each step
        n_out = int(np.ceil((t_end - t0) / step - 1e-9)) + 3
        n_keep = n_out // self.keep_every + 3
        buffers = {"t": np.empty(n_out), "rec": np.empty((n_out, max(1, len(self.record)))),
                   "t_keep": np.empty(n_keep), "y_keep": np.empty((n_keep, ny))}
        for name, array in buffers.items():
            setattr(opt, f"{name}_buf", array.ctypes.data_as(_dp))
        opt.out_cap, opt.keep_cap = n_out, n_keep
        return buffers

    def _result(self, res: _Result, p, buffers: dict, end: str | None = None) -> Result:
        m = self.model
        t = buffers["t"][:res.n_out]
        rec = buffers["rec"][:res.n_out, :len(self.record)]
        t_keep = buffers["t_keep"][:res.n_keep]
        y_keep = buffers["y_keep"][:res.n_keep]
        hits = [EventHit(m.events[res.hit_event[i]].name, float(res.hit_t[i]),
                         bool(res.hit_terminal[i]), m.events[res.hit_event[i]].doc)
                for i in range(res.n_hits)]
        end = end or ("t_end" if res.end_event < 0 else m.events[res.end_event].name)
        states = StateTrajectory(m, t_keep, y_keep[:, :m.nx], y_keep[:, m.nx:], p)
        signals = RecordedSignals({n: rec[:, j] for j, n in enumerate(self.record)}, states,
                                  same_grid=self.keep_every == 1 and len(t_keep) == len(t))
        stats = {k: int(getattr(res, k)) for k in ("steps", "residual_evals", "jacobian_evals",
                                                     "newton_iters", "error_test_fails",
                                                     "newton_conv_fails", "redone_chunks")}
        stats["solver_wall_s"] = float(res.wall_s)
        return Result(m.name, self.name, t, signals, sorted(hits, key=lambda h: h.t), end, stats,
                      dict(zip(m.param_names, map(float, p))), states)
