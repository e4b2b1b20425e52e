"""Event timing on a grid of solution points (IDAS's dense output, the fixed step's steps)."""
from __future__ import annotations

import numpy as np


def crossing_time(ts, values, k, t_before, value_before) -> float:
    """Time where an event value crosses zero between grid points k-1 and k.

    ``ts``/``values``: the grid and the event's values on it; ``t_before``/
    ``value_before``: the point before ts[0].  Root of the cubic through the
    four grid points around the crossing (O(h^4): on a 1e-5 s grid far below
    the solution's own accuracy), falling back to the linear crossing if the
    cubic has no root in the bracket.
    """
    tt = np.concatenate([[t_before], ts])
    vv = np.concatenate([[value_before], values])
    j = k + 1                                    # bracket (tt[j-1], tt[j]]
    lo = max(0, min(j - 2, len(tt) - 4))
    t4, v4 = tt[lo:lo + 4], vv[lo:lo + 4]
    a, b = tt[j - 1], tt[j]
    linear = a + (b - a) * vv[j - 1] / (vv[j - 1] - vv[j]) if vv[j - 1] != vv[j] else b
    if len(t4) < 4:
        return float(linear)
    roots = np.roots(np.polyfit((t4 - a) / (b - a), v4, 3))     # on the unit bracket
    inside = [a + (b - a) * r.real for r in roots if abs(r.imag) < 1e-9 and 0 <= r.real <= 1]
    return float(min(inside, key=lambda r: abs(r - linear))) if inside else float(linear)
