"""EH101 crash runs: the run plan, the summary rules, and the reading of a solved run
(peaks as the paper reads them, occupants, energy).

>>> run = crashdae.crash.simulate(crashdae.crash.load("models/eh101.toml", test=1))
>>> run.summary()["peaks_g"]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.analysis.energy import EnergyAudit, energy_audit
from crashdae.analysis.filters import cfc_filter
from crashdae.analysis.peaks import SETTLED_WINDOW_S, negative_peak, still_rising, window
from crashdae.core.dae import ENERGY_TOTAL, Model
from crashdae.core.plan import AT_EVENT, AT_MAX_OF, EVENT_TIME, MAX, MIN_REFINED, NULL, RunPlan, SummaryRule
from crashdae.analysis.criteria import DRI_LIMIT, DURATION_LEVELS_G, LUMBAR_LIMIT_N, PEAK_LIMIT_G
from crashdae.analysis.summary import read_rules
from crashdae.analysis.tolerance import durations_above
from crashdae.cases.base import Run
from crashdae.cases.eh101.schema import OCCUPANTS

ROLES = ("pilot", "passenger", "engine")

#: IDAS restarts (order 1, small first step) at every chunk: 0.05 s chunks of
#: 5000 output points cost 27% fewer residual evaluations than 5 ms ones
CHUNK_POINTS = 5000
#: full state stored on every 10th output point (1e-4 s by default)
KEEP_EVERY = 10
FILTER_CLASSES = (60, 180)
#: the before-rebound cut moved by this much either way (how a peak depends on it)
CUT_SHIFT_S = 2e-3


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
    return RunPlan(t_end_s=sc["scenario.t_end_s"], rtol=rtol or sc["scenario.rtol"],
                   atol=atol or sc["scenario.atol"], output_step_s=sc["scenario.output_step_s"],
                   record=history + tuple(r.signal for r in bottoming if r.signal)
                   + (ENERGY_TOTAL,),
                   keep_every=KEEP_EVERY, chunk_points=CHUNK_POINTS,
                   setting_keys=SETTING_KEYS, history={n: n for n in history},
                   rules=summary_rules(case) + bottoming)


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


#: an occupant criterion's key -> its key up to rebound
TO_REBOUND = {"dri": "dri_to_rebound", "lumbar_load_N": "lumbar_load_to_rebound_N",
              "peak_g": "peak_to_rebound_g"}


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

    def cut_dependence(self, shift_s: float = CUT_SHIFT_S) -> dict[str, dict]:
        """Per role: is the peak an interior extremum of the signal, or the last sample
        before the rebound cut (the signal still rising in magnitude there), and the
        peak with the cut moved by -shift_s and +shift_s.  A value on the cut belongs
        to the cut, not to the structure (docs/theory.md, peaks)."""
        r, t_reb = self.result, self.t_rebound
        out = {}
        for role in ROLES:
            x = self.signal(role)
            if t_reb is None:
                out[role] = {"on_cut": None, "minus_shift_g": None, "plus_shift_g": None}
                continue
            sel = np.flatnonzero(window(r.t, t_reb))
            last = sel[-1]
            on_cut = bool(sel[np.argmin(x[sel])] == last)
            entry = {"on_cut": on_cut,
                     "minus_shift_g": negative_peak(r.t, x, t_reb - shift_s)[0],
                     "plus_shift_g": negative_peak(r.t, x, t_reb + shift_s)[0],
                     "own_peak_g": None, "own_peak_t_s": None}
            if on_cut:
                # where the still-rising signal turns: its first minimum after the cut
                after = np.flatnonzero((x[last + 1:-1] <= x[last:-2]) & (x[last + 1:-1] <= x[last + 2:]))
                if len(after):
                    k = last + 1 + int(after[0])
                    entry.update(own_peak_g=float(x[k]), own_peak_t_s=float(r.t[k]))
            out[role] = entry
        return out

    def filtered_peaks(self, cfc: float) -> dict[str, float]:
        out = {}
        for role in ROLES:
            tf, xf = cfc_filter(self.result.t, self.signal(role), cfc)
            out[role] = negative_peak(tf, xf, self.t_rebound)[0]
        return out

    def energy(self) -> EnergyAudit:
        return energy_audit(self.result, self.model.energy_names, "kinetic_energy_J")

    def summary(self) -> dict:
        r = self.result
        rules = read_rules(r, self.case.plan(self.model).rules)
        audit = self.energy()
        top = {k: v for k, v in rules.items() if k != "occupants"}
        return {
            "case": {"aircraft": self.case.aircraft_file,
                     "scenario": {k.split(".", 1)[1]: v for k, v in self.case.scenario.items()
                                  if k.startswith("scenario.")},
                     "airbags": self.case.design, "airbag_model": self.case.airbag_model,
                     **({"airbag_positions": self.case.positions()} if self.case.airbag_groups else {}),
                     "seats": self.case.seats},
            **top,
            "peak_cut": {"shift_s": CUT_SHIFT_S, **self.cut_dependence()},
            "filtered_peaks_g": {f"CFC{c}": self.filtered_peaks(c) for c in FILTER_CLASSES},
            "occupants": {occ: self.occupant(occ, rules["occupants"][occ]) for occ in OCCUPANTS},
            "still_changing_at_end": self.still_changing(),
            "energy": {"initial_kinetic_J": audit.reference_J, "max_drift_rel": audit.max_drift,
                       "final_J": {k: float(v[-1]) for k, v in audit.terms.items()}},
            "solver": {"name": r.backend, **r.stats},
            "end_time_s": r.t_end,
        }

    def occupant(self, occupant: str, criteria: dict) -> dict:
        """One occupant's summary: the values of ``occupant_rules`` (``criteria``) with
        their limits, the time the seat pan spends beyond each level and beyond the
        25 g tolerance, whether the seat bottomed."""
        r = self.result
        beyond = durations_above(r.t, r[f"{occupant}_seat_accel_g"],
                                 (*DURATION_LEVELS_G, PEAK_LIMIT_G))
        out = {"seat": self.case.seats, **criteria,
               "t_dri_s": float(r.t[int(np.argmax(r[f"{occupant}_dri"]))]),
               "time_beyond_25g_s": beyond[PEAK_LIMIT_G]["total_s"],
               "longest_beyond_25g_s": beyond[PEAK_LIMIT_G]["longest_s"],
               "time_beyond_s": {f"{level:g}g": beyond[level]["total_s"]
                                 for level in DURATION_LEVELS_G},
               "bottomed": None,
               "passes": _passes(criteria["dri"], criteria["lumbar_load_N"], criteria["peak_g"]),
               "passes_to_rebound": _passes(*(criteria[TO_REBOUND[k]] for k in
                                              ("dri", "lumbar_load_N", "peak_g")))}
        if self.case.seats == "stroking":
            out["bottomed"] = criteria["stroke_margin_m"] < 0
            used = r[f"{occupant}_seat.stroke_used_m"]
            out["stroke_to_rebound_m"] = float(np.max(used[window(r.t, self.t_rebound)]))
        return out

    def still_changing(self) -> list[str]:
        """The occupant criteria (summary keys) still rising in the run's last
        SETTLED_WINDOW_S (analysis/peaks.py): the run ended before they settled."""
        r, out = self.result, []
        signals = {"dri": "{}_dri", "lumbar_load_N": "{}_lumbar_load_N"}
        if self.case.seats == "stroking":
            signals["stroke_used_m"] = "{}_seat.stroke_used_m"
        for occ in OCCUPANTS:
            out += [f"occupants.{occ}.{key}" for key, signal in signals.items()
                    if still_rising(r.t, r[signal.format(occ)])]
        return out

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


def _passes(dri, lumbar, peak) -> dict:
    return {"dri": dri <= DRI_LIMIT, "lumbar_load": lumbar <= LUMBAR_LIMIT_N,
            "peak_g": -peak <= PEAK_LIMIT_G}


def format_occupants(occupants: dict) -> str:
    """One line per occupant: each criterion against its limit (analysis/criteria.py)."""
    mark = lambda ok: "pass" if ok else "FAIL"
    lines = [f"  occupants ({next(iter(occupants.values()))['seat']} seats): DRI (limit "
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
