"""The gradient check: every measure's gradient (forward sensitivities) at a design
against central finite differences of full runs,

    (m(x + h e_j) - m(x - h e_j)) / 2h,   h = ``rel_step`` * scale_j,

agreeing within ``rel_tol`` of the larger of |exact| and a floor: the difference of
two runs carries the solver's error, about NOISE_RTOLS * rtol * |m|, over 2h,
so the floor is NOISE_RTOLS * rtol * |m| / (2h) (the case's rtol, 1e-6 for the crash)."""
from __future__ import annotations

import numpy as np

from crashdae.workflows.optimize.problem import Evaluator

#: run-to-run error of a measure, in units of the relative tolerance
NOISE_RTOLS = 100.0
RTOL = 1e-6


def gradient_check(evaluator: Evaluator, x, rel_step: float = 1e-3, rel_tol: float = 0.01) -> list[dict]:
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
                rows.append({"case": case, "measure": name, "variable": v.key, "exact": exact,
                             "central_difference": fd, "error": err, "floor": floor,
                             "ok": bool(err <= rel_tol * max(abs(exact), abs(fd)) or err <= floor)})
    return rows
