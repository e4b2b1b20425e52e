"""Verification of an optimum by full runs: at the optimum and with each variable moved
by ±1% (inside its bounds).  The optimum must be feasible, and no feasible neighbour may
have an objective better by more than the optimiser's tolerance.  Feasibility is judged
twice: on the optimiser's smooth measures (KS, conservative) and on the runs' own
summaries (the maxima as summary.json reports them)."""
from __future__ import annotations

import numpy as np

from crashdae.workflows.optimize.problem import EvaluationFailed, Problem
from crashdae.workflows.optimize.search import StartResult


def verify(problem: Problem, chosen: StartResult, fraction: float) -> dict:
    x = np.array(chosen.x)
    at = design_point(problem, x)
    tol = float(problem.spec.optimizer["tolerance"]) * max(1.0, abs(at["objective"]))
    rows = []
    for j, v in enumerate(problem.spec.variables):
        for sign in (-1, 1):
            xp = x.copy()
            xp[j] = x[j] * (1 + sign * fraction) if x[j] else sign * fraction * v.scale
            if not v.lower <= xp[j] <= v.upper:
                rows.append({"variable": v.key, "step": sign * fraction, "skipped": "outside the bounds"})
                continue
            pt = design_point(problem, xp)
            better = pt["feasible"] and pt["objective"] < at["objective"] - tol
            rows.append({"variable": v.key, "step": sign * fraction, "value": float(xp[j]), **pt,
                         "better_and_feasible": bool(better)})
    return {"optimum": at, "perturbations": rows, "tolerance": tol,
            "no_better_feasible_neighbour": not any(r.get("better_and_feasible") for r in rows)}


def design_point(problem: Problem, x) -> dict:
    """Objective, the smallest constraint (>= 0 met) and the runs' own criteria at design x."""
    try:
        u = problem.start(np.asarray(x, float))
        _, values, _ = problem.constraints(u)
        entry = problem.evaluate(np.asarray(x, float))
    except EvaluationFailed as exc:
        return {"objective": None, "min_constraint": None, "feasible": False, "failed": str(exc)}
    summary_ok, worst = summary_limits(problem, entry)
    return {"objective": float(problem.objective(u)[0]), "min_constraint": float(values.min()),
            "feasible": bool(values.min() >= -problem.feasible_tol), "summary_within_limits": summary_ok,
            "summary": worst}


def summary_limits(problem: Problem, entry: dict) -> tuple[bool, dict]:
    """Are the runs' own maxima (summary.json) within the spec's limits?  And the worst
    DRI, lumbar load, smallest stroke margin and bottomed bag parts over the cases."""
    c = problem.spec.constraints
    dri, lumbar, margin, bottomed = 0.0, 0.0, np.inf, []
    for name, found in entry["cases"].items():
        s = found["summary"]
        for occ in s["occupants"].values():
            dri, lumbar = max(dri, occ["dri"]), max(lumbar, occ["lumbar_load_N"])
            if occ.get("stroke_margin_m") is not None:
                margin = min(margin, occ["stroke_margin_m"])
        bottomed += [f"{name}:{b}" for b, v in (s.get("airbags") or {}).items()
                     if v.get("bottomed_t_s") is not None]
    ok = ((c["dri_max"] is None or dri <= c["dri_max"])
          and (c["lumbar_max_N"] is None or lumbar <= c["lumbar_max_N"])
          and (c["seat_stroke_margin_min_m"] is None or margin >= c["seat_stroke_margin_min_m"])
          and (c["bag_clearance_min"] is None or not bottomed))
    return bool(ok), {"dri": dri, "lumbar_load_N": lumbar,
                      "stroke_margin_m": None if margin == np.inf else margin,
                      "bottomed": bottomed}
