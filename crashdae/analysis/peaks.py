"""Peak values of crash signals, as the paper reads them.

The paper ignores everything after rebound ('from the moment total kinetic
energy starts to increase again'); crashdae locates rebound as the time the
aircraft's vertical momentum reverses (event ``rebound``; docs/theory.md says
why) and takes peaks on [0, t_rebound].  A peak is the most negative value
(the paper's sign: the impact pulse is negative), refined between output
points by the parabola through the three samples around the grid minimum.
"""
from __future__ import annotations

import numpy as np


def window(t, t_end=None):
    t = np.asarray(t)
    return np.ones(len(t), bool) if t_end is None else t <= t_end + 1e-15


def negative_peak(t, x, t_end=None) -> tuple[float, float]:
    """(value, time) of the minimum of x on t <= t_end, parabola-refined."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    sel = np.flatnonzero(window(t, t_end))
    i = sel[np.argmin(x[sel])]
    if 0 < i < sel[-1] and i - 1 in sel:
        t3, x3 = t[i - 1:i + 2], x[i - 1:i + 2]
        c = np.polyfit(t3 - t3[1], x3, 2)
        if c[0] > 0:
            tv = -c[1] / (2 * c[0])
            if abs(tv) <= max(t3[1] - t3[0], t3[2] - t3[1]):
                return float(np.polyval(c, tv)), float(t3[1] + tv)
    return float(x[i]), float(t[i])


#: a criterion whose running maximum grew by more than SETTLED_REL of itself in the last
#: SETTLED_WINDOW_S of a run was still changing when the run stopped: a longer run could
#: raise it (a stroking seat still stroking, a DRI still rising)
SETTLED_WINDOW_S, SETTLED_REL = 0.01, 1e-3


def still_rising(t, x) -> bool:
    """Whether the maximum of x over the run exceeds its maximum up to the last
    SETTLED_WINDOW_S by more than SETTLED_REL (of the maximum's magnitude)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    before = t <= t[-1] - SETTLED_WINDOW_S
    if not before.any():
        return True
    top, earlier = float(np.max(x)), float(np.max(x[before]))
    return top - earlier > SETTLED_REL * max(abs(top), 1e-300)
