"""The gradient check: every measure's gradient (forward sensitivities) at a design
against central finite differences of full runs,

    (m(x + h e_j) - m(x - h e_j)) / 2h,   h = ``rel_step`` * scale_j,

agreeing within ``rel_tol`` of the larger of the two, or within a noise floor: the
difference of two runs carries the solver's error, up to about NOISE_RTOLS * rtol * |m|,
over 2h, so the floor is NOISE_RTOLS * rtol * |m| / (2h) (rtol the crash's 1e-6).  The
step, 1% of the variable's scale, keeps the floor below 1% of the gradients that matter
and the central difference's O(h^2) error small."""
from __future__ import annotations

import numpy as np

from crashdae.workflows.optimize.problem import Evaluator

#: run-to-run error of a measure, in units of the relative tolerance
NOISE_RTOLS = 10.0
RTOL = 1e-6


def gradient_check(evaluator: Evaluator, x, rel_step: float = 1e-2, rel_tol: float = 0.01) -> list[dict]:
    """One row per (case, measure, variable): exact, central difference, error, floor, ok."""
    spec = evaluator.spec
    x = np.asarray(x, float)
    at = evaluator(x)["cases"]
    rows = []
    for j, v in enumerate(spec.variables):
        h = rel_step * v.scale
        up, down = x.copy(), x.copy()
        up[j], down[j] = x[j] + h, x[j] - h
        plus, minus = evaluator(up)["cases"], evaluator(down)["cases"]
        for case, found in at.items():
            for name, m in found["measures"].items():
                exact = float(m["grad"][j])
                fd = (plus[case]["measures"][name]["value"] - minus[case]["measures"][name]["value"]) / (2 * h)
                floor = NOISE_RTOLS * RTOL * abs(m["value"]) / (2 * h)
                err = abs(exact - fd)
                within = err <= rel_tol * max(abs(exact), abs(fd))
                rows.append({"case": case, "measure": name, "variable": v.key, "exact": exact,
                             "central_difference": fd, "error": err, "floor": floor,
                             "within_rel_tol": bool(within), "ok": bool(within or err <= floor)})
    return rows
