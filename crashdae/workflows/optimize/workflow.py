"""``crashdae optimize SPEC --out DIR``: multi-start search, verification of the optimum
by full runs, the optional ε-constraint front, and the files (docs/optimisation.md).

>>> from crashdae.workflows.optimize.workflow import optimize
>>> doc = optimize("models/optimisation/test1_vent.toml", "out/opt")
>>> doc["variables"], doc["feasible"]
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from crashdae.cases.eh101.load import airbag_design_path
from crashdae.core.files import atomic_write_text, claim_folder, make_output_folder
from crashdae.core.schema import ConfigError, parse_override, read_toml, toml_value
from crashdae.workflows.optimize import report
from crashdae.workflows.sweep import check_preloaded, dask_client
from crashdae.workflows.optimize.front import epsilon_front
from crashdae.workflows.optimize.problem import Evaluator, Problem
from crashdae.workflows.optimize.search import StartResult, best, latin_starts, multistart
from crashdae.workflows.optimize.spec import OptimisationSpec, load_spec
from crashdae.workflows.optimize.verify import verify

REQUEST = "request.json"
#: seconds to wait for a Dask scheduler before giving up
CONNECT_TIMEOUT_S = 20.0
#: a perturbation of each variable in the verification (fraction of its value)
PERTURBATION = 0.01


def optimize(spec_path, out_dir, workers: int = 1, client=None, starts: int | None = None,
             front: int = 0, progress=None, on_evaluation=None, start: dict | None = None) -> dict:
    """Run the specification; returns the ``--json`` document (and writes DIR's files).
    ``progress(k, StartResult)`` after each start, ``on_evaluation(n, values, wall_s)``
    after each design solved.  ``start``: {key: value} in place of the spec's first start
    (a warm start, e.g. from another optimisation's optimum)."""
    spec = load_spec(spec_path)
    if start:
        spec.variables = [_started(v, start) for v in spec.variables]
    if starts is not None:
        if starts < 1:
            raise ConfigError("--starts", "", f"must be >= 1 (got {starts})")
        spec.optimizer["starts"] = int(starts)
    if front < 0 or front == 1:
        raise ConfigError("--front", "", f"0 (none) or at least 2 points (got {front})")
    out = make_output_folder(out_dir)
    _claim(out, spec_path, spec, front, start)
    t0 = time.perf_counter()
    evaluator = Evaluator(spec, out, workers, client, on_evaluation)
    try:
        evaluator.prepare()
        problem = _problem(spec, evaluator)
        designs = latin_starts(problem, int(spec.optimizer["starts"]), int(spec.optimizer["seed"]))
        results = multistart(problem, designs, out / "history.csv", progress)
        chosen = best(results)
        checked = verify(problem, chosen, PERTURBATION)
        traced = epsilon_front(problem, chosen, front, out, progress) if front else None
    finally:
        evaluator.close()
    doc = _document(problem, chosen, results, checked, evaluator, time.perf_counter() - t0)
    _write(out, spec, problem, chosen, results, checked, traced, doc)
    return doc


def connect(scheduler: str):
    """A Dask client of the cluster at ``scheduler`` (refused in one line if unreachable;
    one warning if its workers were started without the sweep's preload)."""
    client = dask_client(scheduler, CONNECT_TIMEOUT_S)
    check_preloaded(client)
    return client


def _problem(spec: OptimisationSpec, evaluator: Evaluator) -> Problem:
    """The NLP with the start design's volume and gas mass as the objective's units."""
    problem = Problem(spec, evaluator, {})
    x0 = latin_starts(problem, 1, 0)[0]
    first = evaluator(x0)["cases"][spec.cases[0].name]["measures"]
    problem.references = {"volume": first["volume_m3"]["value"],
                          "gas_mass": first.get("gas_mass_kg", {}).get("value", 1.0)}
    return problem


def _started(variable, start: dict):
    """The variable with the given start (clipped to its bounds)."""
    if variable.key not in start:
        return variable
    value = float(np.clip(start[variable.key], variable.lower, variable.upper))
    return dataclasses.replace(variable, start=value)


def _claim(out: Path, spec_path, spec: OptimisationSpec, front: int, start) -> None:
    """DIR belongs to one request (the spec's text and the options): a different one
    is refused rather than mixed with, or written over, the earlier results."""
    request = {"spec_sha256": hashlib.sha256(Path(spec_path).read_bytes()).hexdigest(),
               "starts": spec.optimizer["starts"], "front": front}
    if start:
        request["start"] = {k: float(v) for k, v in start.items()}
    claim_folder(out, REQUEST, request, "optimisation (spec or options changed)")


def _document(problem: Problem, chosen: StartResult, results, checked: dict, evaluator,
              wall_s: float) -> dict:
    same = [r for r in results if abs(r.objective - chosen.objective)
            <= 0.01 * max(abs(chosen.objective), 1e-12) and r.feasible]
    objectives = [r.objective for r in results]
    return {"objective": chosen.objective, "objective_kind": problem.spec.objective,
            "variables": dict(zip(problem.keys, chosen.x)),
            "constraints": chosen.constraints, "feasible": chosen.feasible,
            "evaluations": len(evaluator.seen), "solved_here": evaluator.count,
            "kkt_residual": chosen.kkt_residual, "active": chosen.active,
            "message": chosen.message, "verification": checked,
            "starts": {"count": len(results), "reaching_best": len(same),
                       "objective_min": min(objectives), "objective_max": max(objectives),
                       "results": [{"start": r.start, "x": r.x, "objective": r.objective,
                                    "feasible": r.feasible, "iterations": r.iterations,
                                    "evaluations": r.evaluations, "message": r.message}
                                   for r in results]},
            "wall_s": wall_s}


def _write(out: Path, spec, problem, chosen, results, checked, traced, doc) -> None:
    atomic_write_text(out / "optimum.toml", optimum_toml(spec, dict(zip(problem.keys, chosen.x))))
    report.write_report(out, spec, problem, chosen, results, checked, traced, doc)   # adds the cost
    if traced:
        doc["front"] = traced
    atomic_write_text(out / "result.json", json.dumps(doc, indent=2, default=float) + "\n")


# -- the optimum as a design file ----------------------------------------------------------
def optimum_toml(spec: OptimisationSpec, values: dict[str, float]) -> str:
    """The base design file with the spec's and the optimum's airbag.bag.* values: a file
    for ``crashdae crash --airbags``.  Keys of a position group (airbag[<group>].) and
    keys outside the bag are listed in its header as the --set lines they need."""
    base = spec.airbags if spec.airbags != "positions" else \
        read_toml(spec.aircraft)["airbag_positions"]["default"]      # every bag not in a group
    path = airbag_design_path(base, Path(spec.aircraft).parent)
    design = read_toml(path)
    rest = []
    for text in [*spec.overrides, *(f"{k}={float(v)!r}" for k, v in values.items())]:
        key, value = parse_override(text)
        if key.startswith("airbag.bag."):
            _set_nested(design, key[len("airbag."):].split("."), value)
        else:
            rest.append(f"{key}={value!r}")
    design["description"] = f"optimum of {spec.source} (crashdae optimize)"
    head = "".join(f"# also: --set {r}\n" for r in rest)
    return head + toml_text(design)


def _set_nested(table: dict, parts: list[str], value) -> None:
    for part in parts[:-1]:
        table = table.setdefault(part, {})
    table[parts[-1]] = value


def toml_text(table: dict, prefix: str = "") -> str:
    """A TOML document of nested tables of numbers, text, booleans and lists."""
    lines = [f"{k} = {toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in table.items():
        if isinstance(v, dict):
            name = f"{prefix}.{k}" if prefix else k
            text += f"\n[{name}]\n" + toml_text(v, name)
    return text


