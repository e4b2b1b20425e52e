"""The trade-off between bag size and the worst occupant's DRI: an ε-constraint sweep.

Its two ends: the design with the lowest worst-case DRI (the objective worst_dri, no
DRI limit), and the smallest bag system (total gas volume, or gas mass when the
spec's objective is gas mass) with no DRI limit; between them, for N - 2 levels ε of
the worst DRI, the smallest bag system with worst DRI <= ε, each started from its
neighbour's design.  Every point keeps the spec's other constraints (lumbar load,
seat stroke, no bottoming): past the smallest system's DRI a looser ε buys nothing.  The paper's three designs are evaluated (not
optimised) on the same load cases for the same axes.
"""
from __future__ import annotations

import csv
import dataclasses

import numpy as np

from crashdae.workflows.optimize.problem import Problem, load_case
from crashdae.workflows.optimize.search import optimise_from
from crashdae.workflows.run import simulate

PAPER_DESIGNS = ("design1", "design2", "design3")
#: iterations of each front point's search (it starts next to its answer)
FRONT_ITERATIONS = 15


def epsilon_front(problem: Problem, chosen, n: int, out, progress=None) -> dict:
    """N points from the lowest worst DRI to the smallest bag system with no DRI limit."""
    size = "gas_mass" if problem.spec.objective == "gas_mass" else "volume"
    history = out / "history.csv"
    lowest = optimise_from(_variant(problem, "worst_dri", None), chosen.x, history_file=history,
                           label="front: lowest DRI")
    smallest = optimise_from(_variant(problem, size, None), chosen.x, history_file=history,
                             label="front: no DRI limit")
    ends = [_point(problem, r, size) for r in (lowest, smallest)]
    levels = np.linspace(ends[0]["worst_dri"], ends[1]["worst_dri"], max(n, 2))[1:-1]
    points, x = [ends[0]], lowest.x
    for k, eps in enumerate(levels):
        found = optimise_from(_variant(problem, size, float(eps)), x, history_file=history,
                              label=f"front: DRI <= {eps:.3f}")
        x = found.x
        points.append({**_point(problem, found, size), "epsilon_dri": float(eps)})
        if progress is not None:
            progress(k + 1, found)
    points.append(ends[1])
    _write_csv(out / "front.csv", points)
    return {"size": size, "points": points, "paper_designs": paper_designs(problem, size)}


def _point(problem: Problem, found, size: str) -> dict:
    entry = problem.evaluate(np.array(found.x))
    return {"epsilon_dri": None, "size": _size(problem, entry, size), "worst_dri": _worst_dri(entry),
            "feasible": found.feasible, **dict(zip(problem.keys, map(float, found.x)))}


def _variant(problem: Problem, objective: str, dri_max) -> Problem:
    """The same evaluations (and measures) with another objective and DRI limit, and at
    most FRONT_ITERATIONS iterations (each point starts from a neighbour's optimum)."""
    spec = problem.spec
    optimizer = {**spec.optimizer, "max_iterations": min(FRONT_ITERATIONS,
                                                         int(spec.optimizer["max_iterations"]))}
    spec = dataclasses.replace(spec, objective=objective, weights={}, optimizer=optimizer,
                               constraints={**spec.constraints, "dri_max": dri_max})
    variant = Problem(spec, problem.evaluate, problem.references)
    variant.dri_limit = problem.dri_limit
    return variant


def _size(problem: Problem, entry, size: str) -> float:
    first = entry["cases"][problem.spec.cases[0].name]["measures"]
    return float(first["volume_m3" if size == "volume" else "gas_mass_kg"]["value"])


def _worst_dri(entry) -> float:
    return max(occ["dri"] for c in entry["cases"].values() for occ in c["summary"]["occupants"].values())


def paper_designs(problem: Problem, size: str) -> list[dict]:
    """The paper's designs on the spec's load cases (their own vents; plain runs)."""
    spec, out = problem.spec, []
    for design in PAPER_DESIGNS:
        plain = dataclasses.replace(spec, airbags=design, overrides=())
        worst, total = 0.0, None
        for i, case in enumerate(plain.cases):
            run = simulate(load_case(plain, i, {}), solver="native")
            worst = max(worst, *(o["dri"] for o in run.summary()["occupants"].values()))
            if total is None:
                total = _initial_total(run, ".volume_m3" if size == "volume" else ".gas_mass_kg")
        out.append({"design": design, "worst_dri": worst, "size": total})
    return out


def _initial_total(run, suffix: str):
    names = [n for n in run.model.output_names
             if n.startswith("bag[") and n.endswith(suffix) and n.count(".") == 1]
    if not names:
        return None
    st = run.result.states
    return float(run.model.evaluate_outputs(st.t[:1], st.x[:1], st.z[:1], st.p, names)[0].sum())


def _write_csv(path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
