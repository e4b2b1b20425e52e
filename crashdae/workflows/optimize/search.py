"""The search: one gradient-based optimisation from a start, multi-start from a Latin
hypercube, the KKT residual of an optimum, and the ε-constraint front.

The NLP solver is scipy's SLSQP (sequential quadratic programming with a BFGS
Hessian): the problem has a handful of variables and a few dozen inequality
constraints whose gradients are exact and cost one run each; SLSQP handles that
size with few evaluations and needs no second derivatives, which the forward
sensitivities do not give.  trust-constr is offered as the alternative
(``optimizer.method``); IPOPT through CasADi's nlpsol would need the model's
callbacks wrapped as a CasADi Function for the same information.
"""
from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field

import numpy as np
from crashdae.workflows.optimize.problem import EvaluationFailed, Problem, load_case

#: a constraint within this of zero (its normalised units) counts as active (KKT check)
ACTIVE_TOL = 1e-3


@dataclass
class StartResult:
    start: list[float]
    x: list[float]                    # the design found (--set values)
    objective: float
    constraints: dict[str, float]
    feasible: bool
    iterations: int
    evaluations: int
    message: str
    kkt_residual: float | None = None
    active: list[str] = field(default_factory=list)
    history: list[dict] = field(default_factory=list)


def optimise_from(problem: Problem, x0, extra=None, history_file=None, label: str = "") -> StartResult:
    """One SLSQP (or trust-constr) run from design x0; ``extra``: more constraints
    (name, fn(u) -> (value, grad)) as the front's epsilon bound."""
    from scipy.optimize import minimize
    spec = problem.spec
    u0 = problem.start(x0)
    history: list[dict] = []
    before = problem.evaluate.count

    def fun(u):
        return problem.objective(u)[0]

    def jac(u):
        return problem.objective(u)[1]

    def cons(u):
        values = problem.constraints(u)[1]
        return np.concatenate([values, [fn(u)[0] for _, fn in extra or []]])

    def cons_jac(u):
        jac_c = problem.constraints(u)[2]
        return np.vstack([jac_c] + [fn(u)[1][None, :] for _, fn in extra or []])

    def record(u, *_):
        history.append(_iterate(problem, u, len(history), label))
        if history_file is not None:
            _append_history(history_file, history[-1])

    record(u0)
    options = {"maxiter": int(spec.optimizer["max_iterations"])}
    kw = {"ftol": float(spec.optimizer["tolerance"])} if spec.optimizer["method"] == "SLSQP" \
        else {"gtol": float(spec.optimizer["tolerance"]), "xtol": 1e-8}
    try:
        res = minimize(fun, u0, jac=jac, method=spec.optimizer["method"], bounds=problem.bounds(),
                       constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                       options={**options, **kw}, callback=record)
        u, message = res.x, str(res.message)
    except EvaluationFailed as exc:
        u, message = np.array(_last_u(history, u0)), f"stopped: a run failed ({exc})"
    u, message = _best_feasible(problem, u, message, history, extra)
    return _result(problem, x0, u, message, history, problem.evaluate.count - before, extra)


def _best_feasible(problem, u, message: str, history, extra):
    """SLSQP's last point, or the best feasible iterate it passed when that is better (on
    steep constraints, such as a seat's stop, SLSQP can leave the feasible region and
    end outside it)."""
    def judged(v):
        v = problem.start(problem.design(np.asarray(v, float)))
        values = list(problem.constraints(v)[1]) + [fn(v)[0] for _, fn in extra or []]
        return min(values, default=0.0) >= -problem.feasible_tol, problem.objective(v)[0]
    try:
        final_ok, final_f = judged(u)
        found = [(judged(h["u"]), k) for k, h in enumerate(history) if "u" in h]
    except EvaluationFailed:
        return u, message
    better = [(f, k) for (ok, f), k in found if ok and (not final_ok or f < final_f)]
    if not better:
        return u, message
    f, k = min(better)
    return (np.array(history[k]["u"]), f"{message}; reported: iterate {k}, the best feasible "
            f"one (objective {f:.6g}; the last point: {final_f:.6g}, "
            f"{'feasible' if final_ok else 'infeasible'})")


def _last_u(history, u0):
    return history[-1]["u"] if history else u0


def _result(problem, x0, u, message, history, evaluations, extra) -> StartResult:
    """The design found, judged as a design: an epigraph variable is set to the worst DRI
    there (SLSQP ends with it up to its tolerance below, an artefact, not a violation)."""
    u = problem.start(problem.design(u))
    names, values, _ = problem.constraints(u)
    extra_values = {name: float(fn(u)[0]) for name, fn in extra or []}
    constraints = {**dict(zip(names, map(float, values))), **extra_values}
    feasible = min(constraints.values()) >= -problem.feasible_tol if constraints else True
    kkt, active = kkt_residual(problem, u, extra)
    return StartResult(list(map(float, x0)), list(map(float, problem.design(u))),
                       float(problem.objective(u)[0]), constraints, bool(feasible),
                       len(history) - 1, evaluations, message, kkt, active, history)


def _iterate(problem: Problem, u, k: int, label: str) -> dict:
    value, grad = problem.objective(u)
    names, c, _ = problem.constraints(u)
    return {"start": label, "iteration": k, "u": list(map(float, u)),
            **dict(zip(problem.keys, map(float, problem.design(u)))),
            "objective": float(value), "max_violation": float(max(0.0, -min(c, default=0.0))),
            "gradient_norm": float(np.linalg.norm(grad)),
            **{f"c:{n}": float(v) for n, v in zip(names, c)}}


def _append_history(path, row: dict) -> None:
    """One iterate appended to history.csv (its header written with the first row)."""
    keys = [k for k in row if k != "u"]
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow({k: row[k] for k in keys})


def kkt_residual(problem: Problem, u, extra=None) -> tuple[float, list[str]]:
    """|grad f - sum lambda_i grad c_i - bound multipliers| / max(1, |grad f|) with
    lambda >= 0 on the active constraints and bounds (non-negative least squares)."""
    _, grad = problem.objective(u)
    names, values, jac = problem.constraints(u)
    for name, fn in extra or []:
        v, g = fn(u)
        names, values, jac = names + [name], np.append(values, v), np.vstack([jac, g])
    active = [i for i, v in enumerate(values) if v <= ACTIVE_TOL]
    columns = [jac[i] for i in active]
    labels = [names[i] for i in active]
    for j, (lo, hi) in enumerate(problem.bounds()):
        if u[j] - lo <= ACTIVE_TOL * max(1.0, abs(lo)):
            columns.append(np.eye(len(u))[j]), labels.append(f"lower bound of u[{j}]")
        elif hi - u[j] <= ACTIVE_TOL * max(1.0, abs(hi)):
            columns.append(-np.eye(len(u))[j]), labels.append(f"upper bound of u[{j}]")
    if not columns:
        return float(np.linalg.norm(grad) / max(1.0, np.linalg.norm(grad))), labels
    from scipy.optimize import nnls
    _, residual = nnls(np.array(columns).T, grad)
    return float(residual / max(1.0, np.linalg.norm(grad))), labels


def latin_starts(problem: Problem, n: int, seed: int) -> list[np.ndarray]:
    """n designs: the spec's start, then n - 1 from a Latin hypercube over the bounds."""
    spec = problem.spec
    first = np.array([v.start if v.start is not None else _base(problem, v) for v in spec.variables])
    if n <= 1:
        return [first]
    lo = np.array([v.lower for v in spec.variables])
    hi = np.array([v.upper for v in spec.variables])
    from scipy.stats import qmc
    sample = qmc.LatinHypercube(d=len(lo), seed=seed).random(n - 1)
    return [first] + [lo + s * (hi - lo) for s in sample]


def _base(problem: Problem, variable) -> float:
    """The base design's value of a variable (the case as the spec loads it)."""
    value = load_case(problem.spec, 0, {}).values().get(variable.key)
    if value is None:
        raise KeyError(variable.key)
    return float(np.clip(value, variable.lower, variable.upper))


def multistart(problem: Problem, starts: list[np.ndarray], history_file=None, progress=None
               ) -> list[StartResult]:
    out = []
    for k, x0 in enumerate(starts):
        t0 = time.perf_counter()
        found = optimise_from(problem, x0, history_file=history_file, label=f"start {k + 1}")
        found.history.append({"wall_s": time.perf_counter() - t0})
        out.append(found)
        if progress is not None:
            progress(k + 1, found)
    return out


def best(results: list[StartResult]) -> StartResult:
    """The feasible result with the lowest objective; else the least violated one."""
    feasible = [r for r in results if r.feasible]
    if feasible:
        return min(feasible, key=lambda r: r.objective)
    return max(results, key=lambda r: min(r.constraints.values()))
