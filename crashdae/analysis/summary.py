"""A run's summary values read by its summary rules (core/plan.py).

The same rule table drives this reading, the exported program's summary
(codegen/c/driver.c) and the derivatives of ``crashdae sens``
(analysis/derivatives.py), so a summary value is written down once.
"""
from __future__ import annotations

import json

import numpy as np

from crashdae.analysis.filters import cfc_filter
from crashdae.analysis.peaks import negative_peak, still_rising, window
from crashdae.analysis.tolerance import time_above
from crashdae.core import plan as kinds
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
    if rule.kind == MIN_REFINED and rule.level:         # the cut moved by level s
        return (None, None) if t_end is None else negative_peak(
            result.t, result[rule.signal], t_end + rule.level)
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


def reading_value(result, rule: SummaryRule, settings, found: dict):
    """The value of one reading (RunPlan.readings; kinds in core/plan.py): ``settings``
    the run's, ``found`` the values read so far by dotted path."""
    k, x = rule.kind, (result[rule.signal] if rule.signal and rule.kind != kinds.PARAMETER
                       else None)
    t_cut = result.event_time(rule.before) if rule.before else None
    if k == kinds.FILTERED_MIN:
        try:
            return negative_peak(*cfc_filter(result.t, x, rule.level), t_cut)[0]
        except ValueError:              # a grid too coarse for the class: null, as in C
            return None
    if k in (kinds.AT_START, kinds.AT_END):
        return float(x[0 if k == kinds.AT_START else -1])
    if k == kinds.MAX_DRIFT:
        return float(np.max(np.abs(x - x[0])) / result[rule.of][0])
    if k == kinds.TIME_OF_MAX:
        return float(result.t[int(np.argmax(x))])
    if k in (kinds.TIME_BEYOND, kinds.LONGEST_BEYOND):
        return time_above(result.t, x, rule.level)[0 if k == kinds.TIME_BEYOND else 1]
    if k in (kinds.AT_MOST, kinds.AT_LEAST, kinds.BELOW):
        v = found[rule.of]
        return None if v is None else bool(v <= rule.level if k == kinds.AT_MOST else
                                           v >= rule.level if k == kinds.AT_LEAST else
                                           v < rule.level)
    if k in (kinds.ON_CUT, kinds.OWN_PEAK, kinds.OWN_PEAK_TIME):
        return _cut_reading(result, x, t_cut, k) if t_cut is not None else None
    if k == kinds.STILL_RISING:
        return still_rising(result.t, x)
    return {kinds.CONSTANT: lambda: rule.level, kinds.TEXT: lambda: json.loads(rule.text),
            kinds.PARAMETER: lambda: result.parameters[rule.signal],
            kinds.SETTING: lambda: float(settings[int(rule.level)]),
            kinds.OVERRIDES: lambda: json.loads(rule.text),
            kinds.PARAMETERS_FILE: lambda: None}[k]()


def _cut_reading(result, x, t_cut, kind):
    """Whether the minimum before the cut is its last sample (the signal still falling
    there), and then the first local minimum after the cut (value or time)."""
    sel = np.flatnonzero(window(result.t, t_cut))
    last = sel[-1]
    on_cut = bool(sel[np.argmin(x[sel])] == last)
    if kind == kinds.ON_CUT:
        return on_cut
    after = np.flatnonzero((x[last + 1:-1] <= x[last:-2]) & (x[last + 1:-1] <= x[last + 2:]))
    if not on_cut or not len(after):
        return None
    k = last + 1 + int(after[0])
    return float(x[k] if kind == kinds.OWN_PEAK else result.t[k])


def place(out: dict, group: str) -> dict:
    """The nested dict of a dotted group ("occupants.pilot"), made where missing."""
    for part in filter(None, group.split(".")):
        out = out.setdefault(part, {})
    return out


def read_rules(result, rules, settings=()) -> dict:
    """Every rule's value at its group and key, and its time under ``time_group``; a
    STILL_RISING rule's key is listed in its group if its signal still rises."""
    out: dict = {}
    found: dict = {}
    for rule in rules:
        if rule.kind <= AT_EVENT:
            value, t = rule_value(result, rule)
        else:
            value, t = reading_value(result, rule, settings, found), None
        path = rule.path
        found[path] = value
        if rule.kind == kinds.STILL_RISING:
            listed = out.setdefault(rule.group, [])
            listed += [rule.key] if value else []
            continue
        place(out, rule.group)[rule.key] = value
        if rule.time_group:
            place(out, rule.time_group)[rule.key] = t
    return out


def read_paths(result, rules, paths) -> dict | None:
    """{path: value} of the dotted ``paths`` read from the rules that place them alone,
    as ``read_rules`` reads them (a rule's value, or its time under ``time_group``,
    depends on no other rule): what a sweep keeps of a run, without the readings it
    does not keep (filters, cut and tolerance readings: 90% of a crash summary's time).
    None if a path is placed by a reading or by no rule: then only the whole summary
    has it."""
    placed = _placing(rules, paths)
    if placed is None:
        return None
    return {path: rule_value(result, rule)[which] for path, (rule, which) in placed.items()}


def signals_read(rules, paths) -> tuple[str, ...] | None:
    """The recorded signals that ``read_paths`` reads for ``paths`` (each rule's
    ``signal`` and ``of``), in rule order; None where it would return None."""
    placed = _placing(rules, paths)
    if placed is None:
        return None
    names = [n for rule, _ in placed.values() for n in (rule.signal, rule.of) if n]
    return tuple(dict.fromkeys(names))


def _placing(rules, paths) -> dict | None:
    """path -> (the last rule placing it, 0 for its value or 1 for its time), as
    ``read_rules`` places them; None if a path is placed by a reading or by none."""
    placed = {}
    for rule in rules:
        placed[rule.path] = (rule, 0)
        if rule.time_path:
            placed[rule.time_path] = (rule, 1)
    if not all(path in placed and placed[path][0].kind <= AT_EVENT for path in paths):
        return None
    return {path: placed[path] for path in paths}


def window_readings(rules) -> tuple[SummaryRule, ...]:
    """``windows`` of the summary: the window of each group of peaks (or of a value),
    "before <event>" or "whole run"."""
    peaks = (MIN_REFINED, MAX, NEG_MIN, AT_MAX_OF, kinds.FILTERED_MIN)
    by_place: dict = {}
    for r in rules:
        if r.kind in peaks and not (r.kind == MIN_REFINED and r.level):     # not a moved cut
            path = r.path
            by_place.setdefault(r.group or path, set()).add((path, r.before))
    out = []
    for group, entries in by_place.items():
        befores = {b for _, b in entries}
        named = [(group, befores.pop())] if len(befores) == 1 else sorted(entries)
        out += [SummaryRule("windows", path, kinds.TEXT,
                            text=json.dumps(f"before {b}" if b else "whole run"))
                for path, b in named]
    return tuple(out)
