"""The baseline aircraft's calibration targets: the paper's results without airbags.

Fixed before any fit (issue 10) and never changed after seeing one:

* Tables 6 and 7, rows without airbags: pilot, passenger and engine peaks at
  11 and 15 m/s, gear up (six numbers, g, the paper's sign);
* Test 3 without airbags (15 m/s, gear down), from the paper's text on Fig 14
  and Fig 15a, each turned into a number with a tolerance (``TEST3``):

  1. "load on the oleo without airbags is transmitted from 0.007 s" (tyre
     compression first): the time the total oleo load first exceeds 1% of its
     maximum, 0.007 s +- 0.003 s (the figure's reading resolution);
  2. "the oleo compression reaches the maximum at 0.09 s": the time of the
     maximum total oleo load, 0.09 s +- 0.01 s;
  3. "after this peak, the level of load drops dramatically ... failure": the
     load falls below 10% of its maximum within 0.02 s of it (value: the time
     it takes, target 0 +- 0.02 s, one-sided);
  4. "this failure corresponds to the maximum aircraft acceleration": the
     passenger peak (before rebound) within +- 0.01 s of that drop;
  5. "the response of the mass points ... is delayed by around 0.01 s"
     (against Test 2): the time the passenger acceleration first exceeds 5 g
     in magnitude, Test 3 minus Test 2, 0.010 s +- 0.005 s;
  6. "load fluctuations around zero load from 0.15 s": after 0.15 s the oleo
     load stays within +- 5% of its maximum (value: max |load| / maximum,
     target 0 +- 0.05, one-sided).

A peak that lies on the before-rebound cut (``CrashRun.cut_dependence``) is a
value of the cut, not of the structure: it is flagged, so that a fit can weight
it as such.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.cases.eh101.paper_tables import PAPER
from crashdae.cases.eh101.run import ROLES
from crashdae.workflows.calibration.measure import Measured, Signals, crossing, difference, maximum, window_abs_max_ratio

#: Tables 6-7 rows without airbags (g): (test, role) -> paper value
PEAK_TARGETS = {(test, role): float(PAPER[test]["none"][j]) for test in (1, 2)
                for j, role in enumerate(ROLES)}
#: the calibration bound the issue sets for these six peaks
PEAK_TOL = 0.10


@dataclass(frozen=True)
class TimelineTarget:
    key: str
    quote: str              # the paper's words it comes from
    target: float
    tolerance: float        # absolute, in the value's unit
    unit: str
    one_sided: bool = False  # only values above the target count as misses

    def deviation(self, value: float | None) -> float | None:
        if value is None or not np.isfinite(value):
            return None
        d = value - self.target
        return max(d, 0.0) if self.one_sided else d

    def met(self, value: float | None) -> bool:
        d = self.deviation(value)
        return d is not None and abs(d) <= self.tolerance


TEST3 = (
    TimelineTarget("oleo_onset_s", "load on the oleo ... is transmitted from 0.007 s",
                   0.007, 0.003, "s"),
    TimelineTarget("oleo_peak_time_s", "the oleo compression reaches the maximum at 0.09 s",
                   0.09, 0.01, "s"),
    TimelineTarget("oleo_drop_after_peak_s", "after this peak, the level of load drops "
                   "dramatically ... the failure of the oleo element", 0.0, 0.02, "s",
                   one_sided=True),
    TimelineTarget("failure_to_peak_accel_s", "this failure corresponds to the maximum "
                   "aircraft acceleration", 0.0, 0.01, "s"),
    TimelineTarget("response_delay_vs_test2_s", "the response of the mass points ... is "
                   "delayed by around 0.01 s", 0.010, 0.005, "s"),
    TimelineTarget("late_load_fraction", "load fluctuations around zero load from 0.15 s",
                   0.0, 0.05, "-", one_sided=True),
)
ONSET_FRACTION = 0.01        # of the maximum oleo load: "transmitted"
DROP_FRACTION = 0.10         # of the maximum: "drops dramatically"
RESPONSE_G = 5.0             # passenger acceleration magnitude: "response" begins
LATE_S = 0.15


def gear_timeline(sig3: Signals, sig2: Signals) -> dict[str, Measured]:
    """The six Test 3 values (``TEST3``) of a Test 3 and a Test 2 run without airbags,
    with derivatives where the Signals carry sensitivities (``measure.py``)."""
    load = "oleo_force_total_N"
    peak, t_peak = maximum(sig3, load)
    frac = lambda f: Measured(f * peak.value, None if peak.grad is None else f * peak.grad)
    t_drop = crossing(sig3, load, frac(DROP_FRACTION), after=t_peak.value, upward=False)
    t_pass = maximum(sig3, "passenger_accel_g", sign=-1.0, until=sig3.run.t_rebound)[1]
    onset = lambda sig: crossing(sig, "passenger_accel_g", Measured(RESPONSE_G, sig.zero()),
                                 absolute=True)
    return {
        "oleo_onset_s": crossing(sig3, load, frac(ONSET_FRACTION)),
        "oleo_peak_time_s": t_peak,
        "oleo_drop_after_peak_s": difference(t_drop, t_peak),
        "failure_to_peak_accel_s": difference(t_pass, t_drop),
        "response_delay_vs_test2_s": difference(onset(sig3), onset(sig2)),
        "late_load_fraction": window_abs_max_ratio(sig3, load, LATE_S, peak),
    }


def gear_timeline_values(run3, run2) -> dict[str, float | None]:
    """``gear_timeline`` of two plain runs: the values only."""
    return {k: m.value for k, m in gear_timeline(Signals(run3), Signals(run2)).items()}


def peak_values(runs: dict) -> dict[tuple[int, str], dict]:
    """The six Tables 6-7 peaks of the runs {1: CrashRun, 2: CrashRun} (no airbags),
    with their deviation and whether they lie on the before-rebound cut."""
    out = {}
    for (test, role), paper in PEAK_TARGETS.items():
        run = runs[test]
        value = run.peaks()[role][0]
        out[(test, role)] = {"value": value, "paper": paper, "deviation": value / paper - 1,
                             "on_cut": run.cut_dependence()[role]["on_cut"]}
    return out
