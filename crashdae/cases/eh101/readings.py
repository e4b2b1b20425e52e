"""What a crash's summary reads besides its results (cases/eh101/run.py's rules): the
case, the peaks' dependence on the rebound cut, CFC-filtered peaks, the occupants'
durations and pass marks, whether criteria were still changing, the energy balance.

Each is a reading of core/plan.py, so Python (analysis/summary.py) and the exported
program (codegen/c/main.c) write the same summary.json from one table.
"""
from __future__ import annotations

import json

from crashdae.analysis.criteria import DRI_LIMIT, DURATION_LEVELS_G, LUMBAR_LIMIT_N, PEAK_LIMIT_G
from crashdae.core import plan as k
from crashdae.core.dae import ENERGY_TOTAL, Model
from crashdae.core.plan import MAX, MIN_REFINED, NULL, SummaryRule as R

ROLES = ("pilot", "passenger", "engine")
OCCUPANTS = ("pilot", "passenger")
FILTER_CLASSES = (60, 180)
#: the before-rebound cut moved by this much either way (how a peak depends on it)
CUT_SHIFT_S = 2e-3
#: an occupant criterion's key -> its key up to rebound
TO_REBOUND = {"dri": "dri_to_rebound", "lumbar_load_N": "lumbar_load_to_rebound_N",
              "peak_g": "peak_to_rebound_g"}


def _text(group, key, value) -> R:
    return R(group, key, k.TEXT, text=json.dumps(value))


def case_readings(case) -> tuple[R, ...]:
    """``case``: the files and options that make the run, its scenario values as run,
    and every ``--set`` override."""
    scenario = [R("case.scenario", "velocity_mps", k.PARAMETER, "scenario.velocity_mps"),
                _text("case.scenario", "gear", case.scenario["scenario.gear"])]
    scenario += [R("case.scenario", key, k.SETTING, level=i)
                 for i, key in enumerate(("t_end_s", "output_step_s", "rtol", "atol"))]
    positions = [_text("case", "airbag_positions", case.positions())] if case.airbag_groups else []
    return (_text("case", "aircraft", case.aircraft_file), *scenario,
            _text("case", "airbags", case.design), _text("case", "airbag_model", case.airbag_model),
            *positions, _text("case", "seats", case.seats),
            R("case", "overrides", k.OVERRIDES, text=json.dumps(list(case.overrides))),
            R("case", "parameters_file", k.PARAMETERS_FILE))


def peak_readings() -> tuple[R, ...]:
    """``peak_cut`` (is each peak the last sample before rebound, and the peak with the
    cut moved CUT_SHIFT_S either way; docs/theory.md, peaks) and ``filtered_peaks_g``."""
    out = [R("peak_cut", "shift_s", k.CONSTANT, level=CUT_SHIFT_S)]
    for role in ROLES:
        g, sig = f"peak_cut.{role}", f"{role}_accel_g"
        out += [R(g, "on_cut", k.ON_CUT, sig, before="rebound"),
                R(g, "minus_shift_g", MIN_REFINED, sig, before="rebound", level=-CUT_SHIFT_S),
                R(g, "plus_shift_g", MIN_REFINED, sig, before="rebound", level=CUT_SHIFT_S),
                R(g, "own_peak_g", k.OWN_PEAK, sig, before="rebound"),
                R(g, "own_peak_t_s", k.OWN_PEAK_TIME, sig, before="rebound")]
    return tuple(out) + tuple(R(f"filtered_peaks_g.CFC{c}", role, k.FILTERED_MIN, f"{role}_accel_g",
                                before="rebound", level=c)
                              for c in FILTER_CLASSES for role in ROLES)


def occupant_readings(occupant: str, stroking: bool) -> tuple[R, ...]:
    """An occupant's seat, DRI time, time beyond each level (the seat pan), pass marks
    over the whole run and up to rebound, seat bottoming."""
    g, accel = f"occupants.{occupant}", f"{occupant}_seat_accel_g"
    out = [_text(g, "seat", "stroking" if stroking else "rigid"),
           R(g, "t_dri_s", k.TIME_OF_MAX, f"{occupant}_dri"),
           R(g, "time_beyond_25g_s", k.TIME_BEYOND, accel, level=PEAK_LIMIT_G),
           R(g, "longest_beyond_25g_s", k.LONGEST_BEYOND, accel, level=PEAK_LIMIT_G)]
    out += [R(f"{g}.time_beyond_s", f"{level:g}g", k.TIME_BEYOND, accel, level=level)
            for level in DURATION_LEVELS_G]
    out.append(R(g, "bottomed", k.BELOW, of=f"{g}.stroke_margin_m") if stroking else R(g, "bottomed", NULL))
    for passes, keys in (("passes", ("dri", "lumbar_load_N", "peak_g")),
                         ("passes_to_rebound", tuple(TO_REBOUND.values()))):
        dri, lumbar, peak = (f"{g}.{key}" for key in keys)
        out += [R(f"{g}.{passes}", "dri", k.AT_MOST, of=dri, level=DRI_LIMIT),
                R(f"{g}.{passes}", "lumbar_load", k.AT_MOST, of=lumbar, level=LUMBAR_LIMIT_N),
                R(f"{g}.{passes}", "peak_g", k.AT_LEAST, of=peak, level=-PEAK_LIMIT_G)]
    if stroking:
        out.append(R(g, "stroke_to_rebound_m", MAX, f"{occupant}_seat.stroke_used_m", before="rebound"))
    return tuple(out)


def settled_readings(stroking: bool) -> tuple[R, ...]:
    """``still_changing_at_end``: the occupant criteria still rising in the run's last
    SETTLED_WINDOW_S (analysis/peaks.py): a longer run may raise them."""
    signals = {"dri": "{}_dri", "lumbar_load_N": "{}_lumbar_load_N"}
    if stroking:
        signals["stroke_used_m"] = "{}_seat.stroke_used_m"
    return tuple(R("still_changing_at_end", f"occupants.{occ}.{key}", k.STILL_RISING,
                   signal.format(occ)) for occ in OCCUPANTS for key, signal in signals.items())


def energy_readings(model: Model) -> tuple[R, ...]:
    """``energy``: the initial kinetic energy, the largest drift of the energy total
    relative to it (analysis/energy.py), and every term at the end."""
    return (R("energy", "initial_kinetic_J", k.AT_START, "kinetic_energy_J"),
            R("energy", "max_drift_rel", k.MAX_DRIFT, ENERGY_TOTAL, of="kinetic_energy_J"),
            *(R("energy.final_J", name, k.AT_END, name) for name in model.energy_names))


def readings(case, model: Model) -> tuple[R, ...]:
    stroking = case.seats == "stroking"
    return (case_readings(case) + peak_readings()
            + tuple(r for occ in OCCUPANTS for r in occupant_readings(occ, stroking))
            + settled_readings(stroking) + energy_readings(model))
