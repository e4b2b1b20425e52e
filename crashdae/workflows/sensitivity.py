"""Local sensitivities of a run's results to its model numbers (IDAS forward sensitivities).

>>> from crashdae import crash
>>> from crashdae.workflows.sensitivity import sensitivities
>>> sens = sensitivities(crash.load("models/eh101.toml", test=1, airbags="design1"))
>>> sens.derivative("peaks_g.pilot", "airbag.bag.semi_axis_y_m")       # g per m
>>> sens.elasticity("peaks_g.pilot", "airbag.bag.p0_gauge_Pa")          # % per %

Parameters are named by their ``--set`` keys.  Default: the airbag design's own
parameters (``default_parameters``).  Results are the run's summary rules
(the case's plan: ``crash.summary_rules``, ``bag.SUMMARY_RULES``); their derivative rules are in
``analysis/derivatives.py``, the sensitivity equations in ``solve/forward.py``.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crashdae.analysis.derivatives import ResultDerivative, derivatives
from crashdae.codegen.first_use import optimise
from crashdae.core.files import atomic_write_text
from crashdae.core.schema import ConfigError
from crashdae.solve import plan_solver
from crashdae.solve.forward import sensitivity_system

SOLVERS = ("native", "idas")
#: the native backend's sensitivity correctors (solve/native.py, codegen/c/driver.c)
CORRECTORS = ("exact", "idas")


def default_parameters(case, model) -> list[str]:
    """The case's own choice (``Case.sensitivity_parameters``): a bag's parameters, or the
    airbag design's in a crash; none without airbags (then name them with ``params``)."""
    return case.sensitivity_parameters(model)


@dataclass
class Sensitivities:
    """A run (``run``: BagRun or CrashRun) with the derivatives of its results."""

    run: object
    parameters: list[str]
    values: dict[str, float]                      # parameter -> its value
    results: dict[str, ResultDerivative]          # "group.key" or "key" -> derivative
    absent: set[str]                              # parameters that do not enter the model
    rules: tuple                                  # the run's summary rules (core/plan.py)

    def derivative(self, result: str, parameter: str) -> float | None:
        d = self.results[result]
        if parameter in self.absent:
            return 0.0 if d.value is not None else None
        return None if d.grad is None else d.grad[parameter]

    def elasticity(self, result: str, parameter: str) -> float | None:
        """(dR/R) / (dp/p): % change of the result per % change of the parameter."""
        d, value = self.derivative(result, parameter), self.results[result].value
        if d is None or not value:
            return None
        return d * self.values[parameter] / value

    def time_derivative(self, result: str, parameter: str) -> float | None:
        d = self.results[result]
        if parameter in self.absent:
            return 0.0 if d.time_grad is not None else None
        return None if d.time_grad is None else d.time_grad[parameter]

    def to_dict(self) -> dict:
        """The ``crashdae sens --json`` document (docs/theory.md, sensitivities)."""
        rules = self.rules
        out_values = _grouped({r.path: self.results[r.path].value for r in rules}, rules)
        times = {}
        for r in rules:
            if r.time_group:
                times.setdefault(r.time_group, {})[r.key] = self.results[r.path].time
        sens = {}
        for prm in self.parameters:
            entry = {"value": self.values[prm]}
            entry.update({f"d_{g}": v for g, v in _grouped(
                {r.path: self.derivative(r.path, prm) for r in rules}, rules).items()})
            for r in rules:
                if r.time_group:
                    entry.setdefault(f"d_{r.time_group}", {})[r.key] = self.time_derivative(
                        r.path, prm)
            entry["elasticity"] = _grouped({r.path: self.elasticity(r.path, prm)
                                            for r in rules}, rules)
            if prm in self.absent:
                entry["note"] = "does not enter this model: no result depends on it"
            sens[prm] = entry
        notes = {k: d.note for k, d in self.results.items() if d.note}
        r = self.run.result
        return {**out_values, **times, "sensitivities": sens, "notes": notes,
                "solver": {"name": r.backend, **r.stats}}

    def write(self, out_dir) -> list[Path]:
        """DIR/sensitivities.json and DIR/tornado.png (elasticities)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "sensitivities.json", json.dumps(self.to_dict(), indent=2) + "\n")
        plot_tornado(self, out / "tornado.png")
        return [out / "sensitivities.json", out / "tornado.png"]


def _grouped(flat: dict, rules) -> dict:
    """Nested as the summary: group "a.b" is group b inside group a."""
    out: dict = {}
    for r in rules:
        place = out
        for part in filter(None, r.group.split(".")):
            place = place.setdefault(part, {})
        place[r.key] = flat[r.path]
    return out


def _check_parameters(model, names, numeric, settings) -> tuple[list[str], set[str]]:
    """``names`` must be numeric keys of the case and not run settings; those the model
    does not use are returned apart (their derivatives are 0)."""
    absent = set()
    for n in names:
        if n in settings:
            raise ConfigError("--params", n, "a run setting, not a model parameter")
        if n not in numeric:
            raise ConfigError("--params", n, "not a numeric key of this case "
                                             "(any key --set accepts; lists as key[i])")
        if n not in model.param_names or n in model.unused_parameters():
            absent.add(n)
    if len(set(names)) != len(names):
        raise ConfigError("--params", "", "a parameter is named twice")
    return list(names), absent


def _chosen(case, model, plan, params) -> tuple[list[str], set[str]]:
    """The parameters asked for (default: ``default_parameters``), checked, and those of
    them the model does not contain."""
    names = default_parameters(case, model) if params is None else list(params)
    if not names:
        raise ConfigError("--params", "", "this case has no airbags: name the parameters")
    return _check_parameters(model, names, set(case.values()),
                             {k for k in plan.setting_keys if k})


def prepare_sensitivities(case, params=None, solver: str = "native",
                          rtol: float | None = None) -> None:
    """Before many sensitivity runs of ``case``'s structure (an optimisation's load
    cases): as workflows/run.py ``prepare`` does for plain runs, the model library and
    the sensitivity library of ``params`` optimised (codegen/first_use.py ``optimise``):
    a first use starts both builds at once and waits, where the runs would otherwise
    start on tcc's builds (an error-controlled sensitivity run of a test 1 cut at 0.15 s:
    1.2-1.4 s of solver against 0.93-0.97 s)."""
    if solver != "native":
        return
    model = case.model()
    plan = case.plan(model, rtol)
    names, absent = _chosen(case, model, plan, params)
    inside = tuple(n for n in names if n not in absent)
    backend = plan_solver(solver, model, plan)
    sens = [backend.sensitivity_library(inside).directory] if inside else []
    optimise(backend.lib.directory, *sens)


def sensitivities(case, params=None, solver: str = "native", rtol: float | None = None,
                  atol: float | None = None, keep_every: int | None = None,
                  error_control: bool = False, corrector: str = "exact") -> Sensitivities:
    """Solve ``case`` (any Case, cases/base.py) with the forward sensitivities of
    ``params`` (default: ``default_parameters``) and differentiate its results.
    ``keep_every``: store states and sensitivities on every k-th output point (default:
    the case's plan); between stored points s is a cubic, so a result read inside a
    transient shorter than the spacing needs a finer one.  ``error_control``: the
    sensitivities take part in IDAS's error test (native; about 2x the steps): needed
    where a result reads s inside a sharp transient (the gear's contact and failure).
    ``corrector`` (native): "exact", one Newton step a step on that step's own matrix
    (the BDF sensitivities to rounding; IDAS then takes the plain run's steps), or
    "idas", IDAS's own iteration on the states' older matrix (`crashdae bench` compares)."""
    if solver not in SOLVERS:
        raise ConfigError("--solver", "", f"sensitivities need {' or '.join(SOLVERS)} "
                                          f"(got {solver!r})")
    if corrector not in CORRECTORS:
        raise ValueError(f"corrector: {' or '.join(CORRECTORS)} (got {corrector!r})")
    model = case.model()
    plan, p, values = case.plan(model, rtol, atol), case.parameters(model), case.values()
    if keep_every is not None:
        plan = dataclasses.replace(plan, keep_every=int(keep_every))
    names, absent = _chosen(case, model, plan, params)
    inside = tuple(n for n in names if n not in absent)
    backend = plan_solver(solver, model, plan)
    if error_control and hasattr(backend, "sensitivity_error_control"):
        backend.sensitivity_error_control = True
    if hasattr(backend, "sensitivity_corrector"):
        backend.sensitivity_corrector = corrector
    result = backend.solve(p, plan.t_end_s, set(plan.terminal), sensitivities=inside)
    by_rule = {(r.group, r.key): r.path for r in plan.rules}
    if inside:
        found = derivatives(result, sensitivity_system(model, inside), plan.rules)
        results = {by_rule[k]: d for k, d in found.items()}
    else:
        results = {key: ResultDerivative(None, None, note="no parameter enters the model")
                   for key in by_rule.values()}
    return Sensitivities(case.run(model, result), names, {n: values[n] for n in names},
                         results, absent, plan.rules)


def plot_tornado(sens: Sensitivities, path) -> None:
    """Elasticities (% per %) of each result, one panel per result, parameters as bars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = [k for k, d in sens.results.items() if d.grad is not None and d.value]
    if not keys:
        keys = list(sens.results)[:1]
    ncol = min(3, len(keys))
    nrow = int(np.ceil(len(keys) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 0.45 * len(sens.parameters) * nrow + 1.5),
                             squeeze=False)
    short = [p.replace("airbag.", "").replace("bag.", "") for p in sens.parameters]
    for ax, key in zip(axes.flat, keys):
        e = np.array([sens.elasticity(key, p) or 0.0 for p in sens.parameters])
        order = np.argsort(np.abs(e))
        ax.barh(np.arange(len(e)), e[order], color=np.where(e[order] >= 0, "tab:red", "tab:blue"))
        ax.set_yticks(np.arange(len(e)), [short[i] for i in order], fontsize=8)
        ax.axvline(0, color="k", lw=0.6)
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("elasticity (% per %)", fontsize=8)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
