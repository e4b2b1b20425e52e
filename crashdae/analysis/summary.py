"""A run's summary values read by its summary rules (core/plan.py).

The same rule table drives this reading, the exported program's summary
(codegen/c/driver.c) and the derivatives of ``crashdae sens``
(analysis/derivatives.py), so a summary value is written down once.
"""
from __future__ import annotations

import numpy as np

from crashdae.analysis.peaks import negative_peak, window
from crashdae.core.plan import AT_EVENT, AT_MAX_OF, EVENT_TIME, MAX, MIN_REFINED, NEG_MIN, NULL, SummaryRule


def value_reaching(t: np.ndarray, x: np.ndarray, t_event: float) -> float:
    """The signal as the event is reached.  Inside the run: linear through the last two
    output points at or before it (a signal may have a kink at the event, e.g. at
    contact, so the points after it are not used).  In the run's last interval (a
    terminal event: the last point is the step that ended on it): linear between the
    two.  The C program's at_time is the same."""
    n = len(t)
    k = int(np.searchsorted(t, t_event, side="right")) - 1
    if k < 0 or k == n - 1 or t[k] == t_event:
        return float(x[max(k, 0)])
    j = k + 1 if k == n - 2 or k == 0 else k - 1     # the other point of the pair
    return float(x[k] + (x[j] - x[k]) / (t[j] - t[k]) * (t_event - t[k]))


def rule_value(result, rule: SummaryRule) -> tuple[float | None, float | None]:
    """(value, time) of one rule on a solved result; time None where it has none."""
    if rule.kind == NULL:
        return None, None
    t_end = result.event_time(rule.before) if rule.before else None
    if rule.kind == EVENT_TIME:
        return t_end, None
    if rule.kind == AT_EVENT:
        if t_end is None:
            return None, None
        return value_reaching(result.t, result[rule.signal], t_end), t_end
    if rule.kind == MIN_REFINED:
        return negative_peak(result.t, result[rule.signal], t_end)
    sel = window(result.t, t_end)
    x = result[rule.signal][sel]
    if rule.kind == MAX:
        i = int(np.argmax(x))
        return float(x[i]), float(result.t[sel][i])
    if rule.kind == NEG_MIN:
        i = int(np.argmin(x))
        return float(-x[i]), float(result.t[sel][i])
    if rule.kind == AT_MAX_OF:
        i = int(np.argmax(result[rule.of][sel]))
        return float(x[i]), float(result.t[sel][i])
    raise ValueError(f"unknown summary rule kind {rule.kind}")


def place(out: dict, group: str) -> dict:
    """The nested dict of a dotted group ("occupants.pilot"), made where missing."""
    for part in filter(None, group.split(".")):
        out = out.setdefault(part, {})
    return out


def read_rules(result, rules) -> dict:
    """Every rule's value at its group and key, and its time under ``time_group``."""
    out: dict = {}
    for rule in rules:
        value, t = rule_value(result, rule)
        place(out, rule.group)[rule.key] = value
        if rule.time_group:
            place(out, rule.time_group)[rule.key] = t
    return out
