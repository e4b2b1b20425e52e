"""The gradient check: every measure's gradient (forward sensitivities) at a design
against central finite differences of full runs,

    (m(x + h e_j) - m(x - h e_j)) / 2h,   h = step * scale_j,

at two steps, 1% and 0.1% of the variable's scale.  A gradient passes when at one of
them the two agree within ``rel_tol`` of the larger, or within that step's noise
floor: the difference of two runs carries the solver's error, up to about
NOISE_RTOLS * rtol * |m|, over 2h, so the floor is NOISE_RTOLS * rtol * |m| / (2h)
(rtol the crash's 1e-6).  The larger step keeps the floor small; the smaller one
keeps the central difference's O(h^2) error small where a measure bends sharply
(a seat or a bag bottoming): a difference that moves towards the gradient as the
step shrinks is truncation, not a wrong gradient."""
from __future__ import annotations

import numpy as np

from crashdae.workflows.optimize.problem import Evaluator

#: run-to-run error of a measure, in units of the relative tolerance
NOISE_RTOLS = 10.0
RTOL = 1e-6
STEPS = (1e-2, 1e-3)


def gradient_check(evaluator: Evaluator, x, steps=STEPS, rel_tol: float = 0.01) -> list[dict]:
    """One row per (case, measure, variable): exact, the central difference and floor
    at each step, ok."""
    x = np.asarray(x, float)
    at = evaluator(x)["cases"]
    rows = []
    for j, v in enumerate(evaluator.spec.variables):
        diffs = [_central(evaluator, x, j, step * v.scale) for step in steps]
        for case, found in at.items():
            for name, m in found["measures"].items():
                exact = float(m["grad"][j])
                row = {"case": case, "measure": name, "variable": v.key, "exact": exact}
                ok = within = False
                for step, (h, d) in zip(steps, diffs):
                    fd = d[case][name]
                    err, floor = abs(exact - fd), NOISE_RTOLS * RTOL * abs(m["value"]) / (2 * h)
                    rel = err <= rel_tol * max(abs(exact), abs(fd))
                    row[f"fd_{step:g}"], row[f"floor_{step:g}"] = fd, floor
                    within, ok = within or rel, ok or rel or err <= floor
                rows.append({**row, "within_rel_tol": bool(within), "ok": bool(ok)})
    return rows


def _central(evaluator: Evaluator, x, j: int, h: float):
    """(h, {case: {measure: central difference}})."""
    up, down = x.copy(), x.copy()
    up[j], down[j] = x[j] + h, x[j] - h
    plus, minus = evaluator(up)["cases"], evaluator(down)["cases"]
    return h, {case: {name: (m["value"] - minus[case]["measures"][name]["value"]) / (2 * h)
                      for name, m in found["measures"].items()} for case, found in plus.items()}
