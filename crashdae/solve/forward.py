"""Forward sensitivities of a model's solution: the sensitivity system, its
initial values, and derivatives of signals along a solved trajectory.

Differentiating F(t, y, y', p) = 0 (``core/dae.py``: F = [x' - f; g]) along the
solution with respect to a chosen parameter p_j gives, for s_j = dy/dp_j,

    dF/dy s_j + dF/dy' s_j' + dF/dp_j = 0                         (1)

with initial values from y0 = [x0(p); z0], g(t0, x0, z0, p) = 0:

    s_x(t0) = dx0/dp_j,   dg/dz s_z(t0) = -(dg/dx s_x(t0) + dg/dp_j),
    s_x'(t0) = df/dx s_x + df/dz s_z + df/dp_j,   s_z'(t0) = 0     (2)

(as y_z'(t0) = 0 for the state).  IDAS integrates (1) with the states (its
staggered corrector reuses the factored iteration matrix); the ``native``
backend gets dF/dy from the model's generated iteration matrix at cj = 0 and
dF/dp_j from ``cd_sens_b``, generated here from the same hoisted residual as the
model library (so that q = cd_derived(p) enters through dq/dp_j).  The ``idas``
backend lets CasADi differentiate its integrator instead (the cross-check).

A signal sigma(t, x, z, p) of the solution then has the sensitivity

    d sigma/dp_j = dsigma/dx s_x + dsigma/dz s_z + dsigma/dp_j       (3)

evaluated by ``SensitivitySystem.signal_sensitivities`` on the points where
the state and s are stored.
"""
from __future__ import annotations

import ctypes
import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from crashdae.core.dae import Model
from crashdae.codegen.ccode import LibraryFunction
from crashdae.codegen.generate import generate_c, parametric_residual
from crashdae.core.files import CACHE_DIR
from crashdae.codegen import first_use
from crashdae.codegen.library import SENS_LIBRARY as LIBRARY, cached_library, compile_shared


class SensitivitySystem:
    """Sensitivity equations of ``model`` for the parameters ``names``."""

    def __init__(self, model: Model, names: tuple[str, ...]):
        unknown = [n for n in names if n not in model.param_names]
        if unknown:
            raise KeyError(f"not a parameter of this model: {', '.join(unknown)}")
        if len(set(names)) != len(names):
            raise ValueError("a parameter is named twice")
        self.model, self.names = model, tuple(names)
        self.index = np.array([model.param_names.index(n) for n in names], dtype=int)
        self.ns = len(names)
        m = model
        self.E = ca.DM(ca.Sparsity.triplet(m.np, self.ns, list(self.index), list(range(self.ns))),
                       1.0)
        x, z, p, t = m.x_sym, _algebraics(m), m.p_sym, m.t_sym
        g = m.g_expr if m.nz else ca.SX(0, 1)
        dx0 = ca.densify(ca.jtimes(m.x0_fn(p), p, self.E))
        self._dx0_fn = ca.Function("sens_dx0", [p], [dx0])
        # dg/dx, dg/dz, dg/dp at t0 for s_z(t0) (the idas backend; native does it in C)
        self._ic_fn = ca.Function("sens_ic", [t, x, z, p], [
            ca.densify(ca.jacobian(g, x)), ca.densify(ca.jacobian(g, z)),
            ca.densify(ca.jtimes(g, p, self.E)), dx0])
        self._signal_fns: dict[tuple, ca.Function] = {}

    # -- (2): initial values ---------------------------------------------------------
    def initial(self, p, t0: float, x0, z0) -> np.ndarray:
        """Consistent s(t0) (ns, nx + nz); IDACalcIC gives s'(t0) with the states."""
        m = self.model
        gx, gz, gp, sx = (np.array(v) for v in self._ic_fn(t0, x0, z0, p))
        sz = -np.linalg.solve(gz, gx @ sx + gp) if m.nz else np.zeros((0, self.ns))
        return np.ascontiguousarray(np.vstack([sx, sz]).T)

    def scales(self, p) -> np.ndarray:
        """|p_j| (1 where p_j = 0): IDAS's sensitivity tolerances are atol / scale."""
        v = np.abs(np.asarray(p, float)[self.index])
        return np.where(v > 0, v, 1.0)

    # -- (3): derivatives of signals on stored points --------------------------------
    def signal_function(self, names: tuple[str, ...]) -> ca.Function:
        """(t, x, z, p, S_x, S_z) -> d(names)/dp (len(names) x ns), eq. (3)."""
        if names not in self._signal_fns:
            m = self.model
            x, z, p, t = m.x_sym, _algebraics(m), m.p_sym, m.t_sym
            exprs = []
            for n in names:
                if n in m.state_names:
                    exprs.append(x[m.state_names.index(n)])
                elif n in m.alg_names:
                    exprs.append(z[m.alg_names.index(n)])
                elif n in m.output_names:
                    exprs.append(m.output_fn(t, x, z, p)[m.output_names.index(n)])
                elif n.startswith("event:"):
                    k = [e.name for e in m.events].index(n[len("event:"):])
                    exprs.append(m.event_fn(t, x, z, p)[k])
                else:
                    raise KeyError(f"no signal {n!r}")
            sig = ca.vertcat(*exprs)
            Sx, Sz = ca.SX.sym("Sx", m.nx, self.ns), ca.SX.sym("Sz", m.nz, self.ns)
            d = ca.jtimes(sig, ca.vertcat(x, z, p), ca.vertcat(Sx, Sz, self.E))
            self._signal_fns[names] = ca.Function("signal_sens", [t, x, z, p, Sx, Sz],
                                                  [sig, ca.densify(d)])
        return self._signal_fns[names]

    def signal_sensitivities(self, names, t, y, s, p) -> tuple[np.ndarray, np.ndarray]:
        """Values (n, k) and sensitivities (n, k, ns) of k signals on n stored points
        (t (n,), y (n, nx + nz), s (n, ns, nx + nz))."""
        fn = self.signal_function(tuple(names))
        nx, n, k = self.model.nx, len(t), len(names)
        y, s = np.asarray(y, float), np.asarray(s, float)
        # one call for the n points: CasADi evaluates fn on each column block of inputs
        # n times as wide (t, x, z) or n times as many columns (S_x, S_z), and p is shared
        sx = s[:, :, :nx].transpose(2, 0, 1).reshape(nx, n * self.ns)
        sz = s[:, :, nx:].transpose(2, 0, 1).reshape(-1, n * self.ns)
        v, d = fn(np.asarray(t, float).reshape(1, n), y[:, :nx].T, y[:, nx:].T,
                  np.asarray(p, float).reshape(-1, 1), sx, sz)
        vals = np.array(v).reshape(k, n).T
        sens = np.array(d).reshape(k, n, self.ns).transpose(1, 0, 2)
        return vals, sens


def _algebraics(m: Model):
    """z as a symbol vector (empty for a model without algebraic variables)."""
    return m.z_sym if m.nz else ca.SX.sym("z", 0)


@lru_cache(maxsize=32)
def sensitivity_system(model: Model, names: tuple[str, ...]) -> SensitivitySystem:
    """One SensitivitySystem per model and parameter set: built once, reused."""
    return SensitivitySystem(model, names)


@dataclass
class StateSensitivities:
    """s = dy/dp on the stored-state points: t (n,), s (n, ns, nx + nz)."""

    names: tuple[str, ...]
    t: np.ndarray
    s: np.ndarray
    stats: dict


# -- the native backend's generated dF/dp ----------------------------------------------
class NativeSensitivity(first_use.Switching):
    """``cd_sens_b(t, y, y', p, q, dq/dp) -> dF/dp`` of the chosen parameters, compiled:
    dF/dp_j = dF/dp_j|q + dF/dq dq/dp_j over the q's that depend on the p_j.

    Built from the model library's own hoisted residual and q (``parametric_residual``
    of ``codegen/generate.py``: kept in the model library's folder ``library_dir``),
    cached by structure like the model library (``codegen/library.py``), and loaded
    beside it; ``dq_dp(p)`` gives its last input, once per run."""

    def __init__(self, model: Model, record: tuple[str, ...], names: tuple[str, ...],
                 cache_dir: Path, library_dir: Path | None = None):
        system = sensitivity_system(model, names)
        self.system, m = system, model

        def write(src: Path) -> bytes:
            generate_c(src, "sens.c", _sensitivity_functions(model, record, system, library_dir),
                       cut=True, cold=SENSITIVITY_COLD)
            return b"".join(f.name.encode() + b"\0" + f.read_bytes()
                            for f in sorted(src.glob("sens*.c")))
        digest = getattr(m, "structure_digest", None)
        key = None if digest is None else hashlib.sha1(
            f"{digest}\0{record!r}\0{names!r}".encode()).hexdigest()[:16]
        target = cached_library("sens", LIBRARY, write, lambda src: compile_shared(src, LIBRARY),
                                key, cache_dir, first_use.FirstUse(cache_dir))
        self._nx = m.nx
        self._load(target)

    def _load(self, folder: Path) -> None:
        self.directory, self.dll = folder, ctypes.CDLL(str(folder / LIBRARY))
        self.b = ctypes.cast(self.dll.cd_sens_b, ctypes.c_void_p).value
        self.b_work = ctypes.cast(self.dll.cd_sens_b_work, ctypes.c_void_p).value
        self._dq = LibraryFunction(self.dll, "cd_sens_dq")
        self._dx0 = LibraryFunction(self.dll, "cd_sens_dx0")
        #: the optimised library a quick one (codegen/first_use.py) waits for, or None
        self.optimised = first_use.optimised_twin(folder)

    def dq_dp(self, p) -> np.ndarray:
        """Nonzeros of dq/dp_chosen (column-major, the pattern of cd_sens_b's input 5)."""
        return self._dq(p)[0].copy()

    def dx0(self, p) -> np.ndarray:
        """dx0/dp of the chosen parameters, (nx, ns)."""
        return self._dx0(p)[0].reshape(self.system.ns, self._nx).T.copy()


def _sensitivity_functions(m: Model, record, system, library_dir) -> list[ca.Function]:
    """cd_sens_b, and once per run cd_sens_dq (dq/dp in dq_sym's pattern) and cd_sens_dx0."""
    derived, residual = parametric_residual(m, record, library_dir)
    t, p = m.t_sym, m.p_sym
    ny = m.nx + m.nz
    y, yp = ca.SX.sym("y", ny), ca.SX.sym("yp", ny)
    q = ca.SX.sym("q", derived.nnz_out(0))
    # Jacobians, not jtimes: they keep the structural zeros (a bag parameter
    # touches a few hundred of the thousands of q's and residuals)
    p_chosen = ca.vertcat(*[p[i] for i in system.index])
    dq = ca.jacobian(derived(p), p_chosen)
    rows = sorted(set(dq.sparsity().get_triplet()[0]))
    dq = dq[rows, :] if rows else ca.SX(0, system.ns)
    dq_sym = ca.SX.sym("dq_dp", dq.sparsity())
    F = residual(t, y, yp, p, q)
    B = ca.jacobian(F, p_chosen)
    if rows:
        B = B + ca.mtimes(ca.jacobian(F, ca.vertcat(*[q[i] for i in rows])), dq_sym)
    b_fn = ca.Function("cd_sens_b", [t, y, yp, p, q, dq_sym], [ca.densify(B)],
                       ["t", "y", "yp", "p", "q", "dq_dp"], ["b"])
    dq_fn = ca.Function("cd_sens_dq", [p], [dq], ["p"], ["dq_dp"])
    dx0_fn = ca.Function("cd_sens_dx0", [p], [ca.densify(system._dx0_fn(p))], ["p"], ["dx0"])
    return [b_fn, dq_fn, dx0_fn]


#: the sensitivity library's Functions called once a run: their parts compiled by tcc where
#: it is installed (as the model library's derived parameters, codegen/c/Makefile), else at -Og
SENSITIVITY_COLD = ("cd_sens_dq", "cd_sens_dx0")


@lru_cache(maxsize=32)
def native_sensitivity(model: Model, record: tuple[str, ...], names: tuple[str, ...],
                       library_dir: Path | None = None):
    return NativeSensitivity(model, record, names, CACHE_DIR, library_dir)
