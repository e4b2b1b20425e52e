"""The symbolic DAE container that every component adds to.

Components declare named differential states ``x``, algebraic variables ``z``,
parameters ``p`` (every physical number is a CasADi symbol, never a float baked
into an expression), equations, named outputs, energy terms and event
functions.  :meth:`DAE.build` turns them into CasADi Functions once; every
solver backend uses those Functions and nothing else.

Form: semi-explicit index 1,

    dx/dt = f(t, x, z, p)        (DAE.derivative)
        0 = g(t, x, z, p)        (DAE.constraint, dg/dz non-singular)

The fully implicit residual F(t, y, y', p) = [x' - f; g] with y = [x; z] and
its iteration matrix dF/dy + cj dF/dy' are derived from the same expressions
for implicit backends (IDA, fixed-step BDF).
"""
from __future__ import annotations

import pickle
import threading
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
from crashdae.core.result import SolverError

#: the output holding the sum of a model's energy terms (analysis/energy.py)
ENERGY_TOTAL = "energy_total_J"


@dataclass(frozen=True)
class Parameter:
    name: str
    default: float
    unit: str = ""
    doc: str = ""


@dataclass(frozen=True)
class Event:
    """Zero crossing of ``expr``: fires when it goes from > 0 to <= 0.

    Every event function is written positive while the model is valid, so the
    direction is fixed and a value of exactly 0 at t0 (e.g. displacement) does
    not fire until the function has been positive.
    """

    name: str
    doc: str
    terminal: bool = True


@dataclass
class _Var:
    name: str
    sym: ca.SX
    start: ca.SX  # initial value (states) or initial guess (algebraics), in p
    scale: float
    unit: str


class DAE:
    """Collects a model's symbols and equations; :meth:`build` freezes it."""

    def __init__(self, name: str = "dae"):
        self.name = name
        self.t = ca.SX.sym("t")
        self._params: list[tuple[Parameter, ca.SX]] = []
        self._states: list[_Var] = []
        self._algebraics: list[_Var] = []
        self._rhs: dict[str, ca.SX] = {}
        self._constraints: list[tuple[str, ca.SX]] = []
        self._outputs: dict[str, ca.SX] = {}
        self._energy: dict[str, ca.SX] = {}
        self._events: list[tuple[Event, ca.SX]] = []
        self._symbols: dict[str, ca.SX] = {}

    # -- declarations ---------------------------------------------------------
    def _claim(self, name: str, sym: ca.SX) -> ca.SX:
        if name in self._symbols:
            raise ValueError(f"{self.name}: symbol {name!r} declared twice")
        self._symbols[name] = sym
        return sym

    def parameter(self, name: str, default: float, unit: str = "", doc: str = "") -> ca.SX:
        """A named physical number; its value is supplied at solve time."""
        sym = self._claim(name, ca.SX.sym(name))
        self._params.append((Parameter(name, float(default), unit, doc), sym))
        return sym

    def state(self, name: str, initial, scale: float = 1.0, unit: str = "") -> ca.SX:
        """A differential state with initial value ``initial`` (expression in p)."""
        sym = self._claim(name, ca.SX.sym(name))
        self._states.append(_Var(name, sym, ca.SX(initial), float(scale), unit))
        return sym

    def algebraic(self, name: str, guess, scale: float = 1.0, unit: str = "") -> ca.SX:
        """An algebraic variable; ``guess`` (in p) seeds the consistent-IC solve."""
        sym = self._claim(name, ca.SX.sym(name))
        self._algebraics.append(_Var(name, sym, ca.SX(guess), float(scale), unit))
        return sym

    def start_at(self, state: ca.SX, initial) -> None:
        """Replace the initial value of a declared state (expression in p)."""
        var = next(v for v in self._states if v.name == state.name())
        var.start = ca.SX(initial)

    def derivative(self, state: ca.SX, rhs) -> None:
        name = state.name()
        if name in self._rhs:
            raise ValueError(f"{self.name}: derivative of {name!r} set twice")
        self._rhs[name] = ca.SX(rhs)

    def constraint(self, name: str, residual) -> None:
        """An algebraic equation 0 = residual (scale it to order one)."""
        self._constraints.append((name, ca.SX(residual)))

    def integral(self, name: str, integrand, scale: float = 1.0, unit: str = "") -> ca.SX:
        """A bookkeeping state  d(name)/dt = integrand, zero at t0."""
        sym = self.state(name, 0.0, scale, unit)
        self.derivative(sym, integrand)
        return sym

    def output(self, name: str, expr) -> None:
        if name in self._outputs:
            raise ValueError(f"{self.name}: output {name!r} declared twice")
        self._outputs[name] = ca.SX(expr)

    def energy(self, name: str, expr) -> None:
        """An energy term (J) of the conserved total; also exported as output."""
        self._energy[name] = ca.SX(expr)
        self.output(name, expr)

    def event(self, name: str, expr, doc: str = "", terminal: bool = True) -> None:
        self._events.append((Event(name, doc, terminal), ca.SX(expr)))

    def symbol(self, name: str) -> ca.SX:
        return self._symbols[name]

    # -- freezing -------------------------------------------------------------
    def build(self) -> "Model":
        if self._energy and ENERGY_TOTAL not in self._outputs:
            # the conserved total as one output, summed in declaration order (as the
            # energy audit sums the terms): computed with the other outputs, on every
            # output point, instead of from each term's column afterwards
            terms = list(self._energy.values())
            total = terms[0]
            for term in terms[1:]:
                total = total + term
            self.output(ENERGY_TOTAL, total)
        missing = [v.name for v in self._states if v.name not in self._rhs]
        if missing:
            raise ValueError(f"{self.name}: states without a derivative: {missing}")
        if len(self._constraints) != len(self._algebraics):
            raise ValueError(
                f"{self.name}: {len(self._constraints)} constraints for "
                f"{len(self._algebraics)} algebraic variables")
        return Model(self)


class Model:
    """A frozen DAE: its CasADi Functions, names, defaults and scales.

    Built once per model structure; solving with other parameter values reuses
    every Function here.  Unpickled (``core/cache.py``), its CasADi expressions and
    Functions stay one serialized blob until something asks for one of them: a warm
    run on the native backend needs only the names, defaults and scales, and
    deserializing them took 0.09 s of a 0.95 s command (docs/performance.md).
    """

    def __init__(self, dae: DAE):
        self.name = dae.name
        t = dae.t
        x = ca.vertcat(*[v.sym for v in dae._states])
        z = ca.vertcat(*[v.sym for v in dae._algebraics])
        p = ca.vertcat(*[s for _, s in dae._params])
        f = ca.vertcat(*[dae._rhs[v.name] for v in dae._states])
        g = ca.vertcat(*[r for _, r in dae._constraints])
        self.t_sym, self.x_sym, self.z_sym, self.p_sym = t, x, z, p
        self.f_expr, self.g_expr = f, g

        self.parameters = [prm for prm, _ in dae._params]
        self.param_names = [prm.name for prm in self.parameters]
        self.state_names = [v.name for v in dae._states]
        self.alg_names = [v.name for v in dae._algebraics]
        self.constraint_names = [n for n, _ in dae._constraints]
        self.output_names = list(dae._outputs)
        self.energy_names = list(dae._energy)
        self.events = [e for e, _ in dae._events]
        self.x_scale = np.array([v.scale for v in dae._states])
        self.z_scale = np.array([v.scale for v in dae._algebraics])
        self.nx, self.nz, self.np = x.numel(), z.numel(), p.numel()

        args, names = [t, x, z, p], ["t", "x", "z", "p"]
        #: semi-explicit right-hand sides (f, g)
        self.dae_fn = ca.Function("dae", args, [f, g], names, ["ode", "alg"])
        self._subsets: dict[tuple, ca.Function] = {}
        self.output_fn = ca.Function(
            "outputs", args, [ca.vertcat(*dae._outputs.values())], names, ["y"])
        self.event_fn = ca.Function(
            "events", args, [ca.vertcat(*[e for _, e in dae._events])], names, ["e"])
        self.x0_fn = ca.Function("x0", [p], [ca.vertcat(*[v.start for v in dae._states])])
        self.z_guess_fn = ca.Function(
            "z_guess", [p], [ca.vertcat(*[v.start for v in dae._algebraics])])

    # -- pickling: the symbolic part deserialized on first use ------------------------
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if _LAZY in state:                       # never materialized: pass the blob on
            return state
        symbolic = {k: v for k, v in state.items() if _is_symbolic(v)}
        for k in symbolic:
            del state[k]
        with ca.global_pickle_context():
            state[_LAZY] = (tuple(symbolic), pickle.dumps(symbolic, pickle.HIGHEST_PROTOCOL))
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def __getattr__(self, name: str):
        """Only for attributes not found: the symbolic ones of an unpickled model."""
        names, blob = self.__dict__.get(_LAZY, ((), None))
        if name not in names:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        with _MATERIALIZING, ca.global_unpickle_context():
            if _LAZY in self.__dict__:
                self.__dict__.update(pickle.loads(blob))
                del self.__dict__[_LAZY]
        return self.__dict__[name]

    # -- built on first use (the native backend's warm runs need none of them) ----------
    @cached_property
    def _implicit(self):
        """F(t, y, y', p) = [x' - f; g] for the IDA / fixed-step backends, with y, y'."""
        xdot = ca.SX.sym("xdot", self.nx)
        zdot = ca.SX.sym("zdot", self.nz)
        y, yp = ca.vertcat(self.x_sym, self.z_sym), ca.vertcat(xdot, zdot)
        return ca.vertcat(xdot - self.f_expr, self.g_expr), y, yp

    @cached_property
    def residual_fn(self) -> ca.Function:
        res, y, yp = self._implicit
        return ca.Function("residual", [self.t_sym, y, yp, self.p_sym], [res],
                           ["t", "y", "yp", "p"], ["res"])

    @cached_property
    def residual_jac_fn(self) -> ca.Function:
        """The iteration matrix dF/dy + cj dF/dy'."""
        res, y, yp = self._implicit
        cj = ca.SX.sym("cj")
        return ca.Function("residual_jac", [self.t_sym, y, yp, self.p_sym, cj],
                           [ca.jacobian(res, y) + cj * ca.jacobian(res, yp)],
                           ["t", "y", "yp", "p", "cj"], ["jac"])

    @cached_property
    def iteration_pattern(self) -> ca.Sparsity:
        """The pattern of ``residual_jac_fn``'s matrix, d[f; g]/d[x; z] + cj [I 0; 0 0],
        from CasADi's sparsity propagation: no expression of the Jacobian is built."""
        unknowns = ca.vertcat(self.x_sym, self.z_sym)
        pattern = ca.jacobian_sparsity(ca.vertcat(self.f_expr, self.g_expr), unknowns)
        n, states = self.nx + self.nz, list(range(self.nx))
        return pattern + ca.Sparsity.triplet(n, n, states, states)

    @cached_property
    def _ic_solver(self) -> ca.Function:
        """Consistent algebraic initial values: Newton on g(t0, x0, z, p) = 0."""
        t, x, z, p = self.t_sym, self.x_sym, self.z_sym, self.p_sym
        g_of_z = ca.Function("g_of_z", [z, ca.vertcat(t, x, p)], [self.g_expr])
        return ca.rootfinder("consistent_ic", "newton", g_of_z,
                             {"abstol": 1e-12, "max_iter": 100, "error_on_fail": True})

    # -- parameters -----------------------------------------------------------
    def parameter_vector(self, values: dict[str, float] | None = None) -> np.ndarray:
        """Defaults, overridden by ``values`` (names as in the model files)."""
        values = dict(values or {})
        unknown = set(values) - set(self.param_names)
        if unknown:
            raise KeyError(f"unknown parameter(s): {sorted(unknown)}")
        return np.array([float(values.get(prm.name, prm.default)) for prm in self.parameters])

    def unused_parameters(self) -> set[str]:
        """Parameters no equation, initial value, output or event depends on (e.g. the
        gas-bag numbers of a model with KRASH springs): results cannot depend on them."""
        if not hasattr(self, "_unused"):
            t, x, z, p = self.t_sym, self.x_sym, self.z_sym, self.p_sym
            everything = ca.vertcat(self.f_expr, self.g_expr, self.x0_fn(p), self.z_guess_fn(p),
                                    self.output_fn(t, x, z, p), self.event_fn(t, x, z, p))
            cols = np.diff(np.array(ca.jacobian_sparsity(everything, p).colind()))
            self._unused = {n for n, c in zip(self.param_names, cols) if c == 0}
        return self._unused

    # -- initial values -------------------------------------------------------
    def initial_state(self, p: np.ndarray, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """x0 from the model's start expressions; z0 solved consistently (g = 0)."""
        x0 = np.array(self.x0_fn(p)).ravel()
        guess = np.array(self.z_guess_fn(p)).ravel()
        if self.nz == 0:
            return x0, guess
        z0 = np.array(self._ic_solver(guess, np.concatenate([[t0], x0, p]))).ravel()
        resid = np.array(self.dae_fn(t0, x0, z0, p)[1]).ravel()
        if not np.all(np.isfinite(z0)) or np.max(np.abs(resid)) > 1e-8:
            raise SolverError("initial values", t0, dict(zip(self.state_names, x0)),
                              "consistent initial values not found: max |g| = "
                              f"{np.max(np.abs(resid)):.3g}")
        return x0, z0

    def evaluate_outputs(self, t, x, z, p, names=None) -> np.ndarray:
        """Outputs on a trajectory; t (n,), x (n, nx), z (n, nz) -> (n, n_outputs).

        ``names``: only these outputs (a Function of just them is built once
        and cached, so CasADi evaluates only what they depend on)."""
        fn = self.output_fn if names is None else self.output_subset_fn(tuple(names))
        return _on_trajectory(fn, t, x, z, p)

    def output_subset_fn(self, names: tuple) -> ca.Function:
        if names not in self._subsets:
            index = {n: i for i, n in enumerate(self.output_names)}
            unknown = [n for n in names if n not in index]
            if unknown:
                raise KeyError(f"unknown output(s) {unknown}")
            expr = self.output_fn(self.t_sym, self.x_sym, self.z_sym, self.p_sym)
            self._subsets[names] = ca.Function(
                "outputs_subset", [self.t_sym, self.x_sym, self.z_sym, self.p_sym],
                [ca.vertcat(*[expr[index[n]] for n in names])])
        return self._subsets[names]


#: the key of an unpickled Model's serialized CasADi part, and the lock that turns it
#: back into objects once
_LAZY = "_symbolic_pickle"
_MATERIALIZING = threading.Lock()


def _is_symbolic(value) -> bool:
    """A CasADi object, or a non-empty dict or tuple of them (Model._subsets, _implicit)."""
    if isinstance(value, dict):
        value = tuple(value.values())
    if isinstance(value, tuple):
        return bool(value) and all(_is_symbolic(v) for v in value)
    return isinstance(value, (ca.SX, ca.MX, ca.DM, ca.Function))


def _on_trajectory(fn: ca.Function, t, x, z, p) -> np.ndarray:
    """Evaluate fn(t, x, z, p) column-wise: CasADi broadcasts the row vector t
    and the single column p over the n columns of x and z."""
    n = len(t)
    out = fn(np.asarray(t, float).reshape(1, n), np.asarray(x, float).T.reshape(-1, n),
             np.asarray(z, float).T.reshape(-1, n), np.asarray(p, float).reshape(-1, 1))
    return np.array(out).T.reshape(n, -1)
