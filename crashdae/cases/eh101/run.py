"""EH101 crash runs: the run plan, the summary rules, and the reading of a solved run
(peaks as the paper reads them, occupants, energy).

>>> run = crashdae.crash.simulate(crashdae.crash.load("models/eh101.toml", test=1))
>>> run.summary()["peaks_g"]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.analysis.peaks import SETTLED_WINDOW_S, negative_peak
from crashdae.core.dae import ENERGY_TOTAL, Model
from crashdae.core.plan import AT_EVENT, AT_MAX_OF, EVENT_TIME, MAX, MIN_REFINED, NULL, RunPlan, SummaryRule
from crashdae.analysis.criteria import DRI_LIMIT, LUMBAR_LIMIT_N, PEAK_LIMIT_G
from crashdae.analysis.summary import read_rules, window_readings
from crashdae.cases.base import Run
from crashdae.cases.eh101 import readings as crash_readings
from crashdae.cases.eh101.readings import OCCUPANTS, ROLES, TO_REBOUND

#: IDAS restarts (order 1, small first step) at every chunk: 0.05 s chunks of
#: 5000 output points cost 27% fewer residual evaluations than 5 ms ones
CHUNK_POINTS = 5000
#: full state stored on every 10th output point (1e-4 s by default)
KEEP_EVERY = 10


#: a sweep's result columns -> their place in the summary
SWEEP_COLUMNS = {path: path for path in (
    "peaks_g.pilot", "peaks_g.passenger", "occupants.pilot.dri", "occupants.passenger.dri",
    *(f"peaks_g.{role}" for role in ROLES if role not in OCCUPANTS),
    "t_rebound_s", "oleo_peak_N", "cabin_airbag_peak_N", "cabin_airbag_peak_pressure_Pa",
    *(f"occupants.{occ}.{key}" for occ in OCCUPANTS for key in ("lumbar_load_N", "stroke_used_m")))}
SETTING_KEYS = ("scenario.t_end_s", "scenario.output_step_s", "scenario.rtol", "scenario.atol", "")


def plan(case: "CrashCase", model: Model, rtol: float | None = None,
         atol: float | None = None) -> RunPlan:
    """Settings and recorded signals of a crash run; no event ends it (rebound is recorded)."""
    sc = case.scenario
    history = recorded_outputs(model)
    bottoming = bottoming_rules(model)
    rules = summary_rules(case) + bottoming
    readings = crash_readings.readings(case, model)
    return RunPlan(t_end_s=sc["scenario.t_end_s"], rtol=rtol or sc["scenario.rtol"],
                   atol=atol or sc["scenario.atol"], output_step_s=sc["scenario.output_step_s"],
                   record=history + tuple(r.signal for r in bottoming if r.signal)
                   + (ENERGY_TOTAL,),
                   keep_every=KEEP_EVERY, chunk_points=CHUNK_POINTS,
                   setting_keys=SETTING_KEYS, history={n: n for n in history},
                   rules=rules,
                   readings=readings + window_readings(rules + readings))


def summary_rules(case: "CrashCase") -> tuple[SummaryRule, ...]:
    """The exported program's reading of CrashRun.summary's peaks (before rebound)."""
    rules = [SummaryRule("peaks_g", role, MIN_REFINED, f"{role}_accel_g", before="rebound",
                         time_group="t_peak_s") for role in ROLES]
    rules.append(SummaryRule("", "t_rebound_s", EVENT_TIME, before="rebound"))
    rules.append(SummaryRule("", "oleo_peak_N", MAX, "oleo_force_total_N", before="rebound")
                 if case.gear_down else SummaryRule("", "oleo_peak_N", NULL))
    rules.append(SummaryRule("", "cabin_airbag_peak_N", MAX, "cabin_airbag_force_N",
                             before="rebound")
                 if case.airbag_model != "none" else SummaryRule("", "cabin_airbag_peak_N", NULL))
    rules.append(SummaryRule("", "cabin_airbag_peak_pressure_Pa", MAX,
                             "cabin_airbag_pressure_gauge_Pa", before="rebound")
                 if case.airbag_model == "gas"
                 else SummaryRule("", "cabin_airbag_peak_pressure_Pa", NULL))
    rules += [r for occ in OCCUPANTS for r in occupant_rules(case, occ)]
    return tuple(rules)


def bottoming_rules(model: Model) -> tuple[SummaryRule, ...]:
    """``airbags.<bag>`` of the summary for each gas bag: when it bottomed (crushed to
    components/airbag.py's BOTTOMED_AT of its height) and its closing speed then; null
    for a bag that did not."""
    bags = [e.name[:-len(".bottomed_out")] for e in model.events
            if e.name.endswith(".bottomed_out")]
    return tuple(r for b in bags for r in (
        SummaryRule(f"airbags.{b}", "bottomed_t_s", EVENT_TIME, before=f"{b}.bottomed_out"),
        SummaryRule(f"airbags.{b}", "closing_speed_mps", AT_EVENT, f"{b}.compression_rate_mps",
                    before=f"{b}.bottomed_out")))


def occupant_rules(case: "CrashCase", occupant: str) -> list[SummaryRule]:
    """``occupants.<occupant>`` of the summary, each over the whole run (the spine lags
    the pulse, and a stroking seat goes on stroking, and may bottom, after the airframe
    rebounds): DRI and lumbar load maxima, the seat pan's peak, the stroke used and the
    margin left then (stroking seats)."""
    group, seat = f"occupants.{occupant}", f"{occupant}_seat."
    stroking = case.seats == "stroking"
    criteria = [SummaryRule(group, "dri", MAX, f"{occupant}_dri"),
                SummaryRule(group, "lumbar_load_N", MAX, f"{occupant}_lumbar_load_N"),
                SummaryRule(group, "peak_g", MIN_REFINED, f"{occupant}_seat_accel_g")]
    # the same up to the airframe's rebound, the paper's window
    criteria += [SummaryRule(group, TO_REBOUND[r.key], r.kind, r.signal, before="rebound")
                 for r in criteria]
    return criteria + [
            SummaryRule(group, "stroke_used_m", MAX, seat + "stroke_used_m") if stroking
            else SummaryRule(group, "stroke_used_m", NULL),
            SummaryRule(group, "stroke_margin_m", AT_MAX_OF, seat + "stroke_margin_m",
                        of=seat + "stroke_used_m") if stroking
            else SummaryRule(group, "stroke_margin_m", NULL)]


def occupant_signals(occupant: str) -> tuple[str, ...]:
    """An occupant's recorded signals (components/spine.py, components/seat.py): the seat pan's
    acceleration (the DRI's input, paper's sign), DRI(t), lumbar load, seat stroke."""
    return (f"{occupant}_seat_accel_g", f"{occupant}_dri", f"{occupant}_lumbar_load_N",
            f"{occupant}_seat.stroke_used_m", f"{occupant}_seat.stroke_margin_m")


def recorded_outputs(model: Model) -> tuple[str, ...]:
    """Signals kept on every output point: accelerations, loads, the occupants'
    criteria and seat strokes, energies."""
    names = [f"{role}_accel_g" for role in ROLES] + [
        "oleo_force_total_N", "cabin_airbag_force_N", "vertical_momentum_Ns"]
    names += [n for occ in OCCUPANTS for n in occupant_signals(occ)
              if n in model.output_names]
    names += [n for n in model.output_names if n.endswith(".oleo_force_N")]
    if "cabin_airbag_pressure_gauge_Pa" in model.output_names:
        names.append("cabin_airbag_pressure_gauge_Pa")
    return tuple(names + model.energy_names)


@dataclass
class CrashRun(Run):
    """A solved crash case: its summary rules' values and the paper's readings."""

    @property
    def t_rebound(self) -> float | None:
        return self.result.event_time("rebound")

    def signal(self, role: str) -> np.ndarray:
        return self.result[f"{role}_accel_g"]

    def peaks(self) -> dict[str, tuple[float, float]]:
        """Unfiltered peak (g, paper's sign) and its time, before rebound."""
        r = self.result
        return {role: negative_peak(r.t, self.signal(role), self.t_rebound) for role in ROLES}

    def cut_dependence(self) -> dict[str, dict]:
        """Per role: is the peak the last sample before the rebound cut, and the peak
        with the cut moved CUT_SHIFT_S either way (the summary's ``peak_cut``)."""
        return read_rules(self.result, crash_readings.peak_readings())["peak_cut"]

    def history_columns(self) -> dict[str, str]:
        return {name: name for name in recorded_outputs(self.model)}

    def describe(self) -> str:
        """The printout of ``crashdae crash``: peaks before rebound, occupants, energy."""
        s = self.summary()
        peaks, times = s["peaks_g"], s["t_peak_s"]
        model = "" if self.case.airbag_model == "none" else f" ({self.case.airbag_model})"
        reb = s["t_rebound_s"]
        lines = [f"test {self.case.test}, airbags {self.case.airbags}{model}: peak vertical "
                 f"acceleration (paper's sign, before rebound at "
                 f"{'-' if reb is None else f'{reb:.4f} s'})"]
        for role in peaks:
            lines.append(f"  {role:9s} {peaks[role]:8.1f} g at t = {times[role]:.4f} s   "
                         f"(CFC60 {s['filtered_peaks_g']['CFC60'][role]:7.1f} g, "
                         f"CFC180 {s['filtered_peaks_g']['CFC180'][role]:7.1f} g)")
        lines.append(format_occupants(s["occupants"]))
        if s["still_changing_at_end"]:
            lines.append(f"  still changing in the last {SETTLED_WINDOW_S * 1e3:g} ms of the run "
                         f"(to {s['end_time_s']:.3f} s; a longer run may raise them): "
                         + ", ".join(s["still_changing_at_end"]))
        bottomed = {b: v for b, v in s.get("airbags", {}).items() if v["bottomed_t_s"] is not None}
        if bottomed:
            first = min(bottomed, key=lambda b: bottomed[b]["bottomed_t_s"])
            fastest = max(bottomed, key=lambda b: bottomed[b]["closing_speed_mps"])
            lines.append(f"  airbags BOTTOMED: {len(bottomed)} of {len(s['airbags'])} bag parts "
                         f"(summary.json airbags); first {first} at "
                         f"{bottomed[first]['bottomed_t_s']:.4f} s, fastest {fastest} at "
                         f"{bottomed[fastest]['closing_speed_mps']:.2f} m/s")
        sv = s["solver"]
        lines.append(f"  energy balance drift {s['energy']['max_drift_rel']:.1e} of the initial "
                     f"KE; {sv['steps']} steps, {sv['residual_evals']} residual evals, "
                     f"{sv['wall_s']:.2f} s")
        return "\n".join(lines)


def format_occupants(occupants: dict) -> str:
    """One line per occupant: each criterion against its limit (analysis/criteria.py)."""
    mark = lambda ok: "pass" if ok else "FAIL"
    lines = [f"  occupants ({next(iter(occupants.values()))['seat']} seats), over the whole run: DRI (limit "
             f"{DRI_LIMIT:g}), lumbar load (limit {LUMBAR_LIMIT_N / 1e3:.2f} kN), seat pan peak "
             f"(limit {PEAK_LIMIT_G:g} g)"]
    for occ, o in occupants.items():
        ok = o["passes"]
        stroke = ("" if o["stroke_used_m"] is None else
                  f", stroke {o['stroke_used_m']:.3f} m" + (" BOTTOMED" if o["bottomed"] else
                                                             f" ({o['stroke_margin_m']:.3f} m left)"))
        lines.append(f"  {occ:9s} DRI {o['dri']:5.1f} {mark(ok['dri'])}, lumbar "
                     f"{o['lumbar_load_N'] / 1e3:5.2f} kN {mark(ok['lumbar_load'])}, peak "
                     f"{o['peak_g']:7.1f} g {mark(ok['peak_g'])}{stroke}")
    return "\n".join(lines)
