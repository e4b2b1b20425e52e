"""How long an occupant's acceleration stays above given levels (issue 12): the
duration side of the human tolerance limits (the paper's 25 g of Def Stan 00-970;
duration-based tolerance curves such as Eiband's).

Durations are read off the sampled signal with the crossing times linearly
interpolated between samples, so they converge with the output step squared.
"""
from __future__ import annotations

import numpy as np


def time_above(t, accel_g, level_g) -> tuple[float, float]:
    """(total, longest continuous) time with |accel| above ``level_g`` (g >= 0)."""
    t, above = np.asarray(t, float), np.abs(np.asarray(accel_g, float)) - level_g
    inside = above > 0
    i = np.flatnonzero(inside[1:] != inside[:-1])           # a crossing in (t[i], t[i+1])
    crossing = t[i] + (t[i + 1] - t[i]) * above[i] / (above[i] - above[i + 1])
    starts = np.concatenate([t[:1][inside[:1]], crossing[inside[i + 1]]])
    ends = np.concatenate([crossing[~inside[i + 1]], t[-1:][inside[-1:]]])
    spans = ends - starts
    return float(spans.sum()), float(spans.max(initial=0.0))
