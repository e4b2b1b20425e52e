"""What a run asks of a backend besides the parameter vector: settings, recorded
signals, which events end it, and how its summary reads the signals.

A case module (``bag``, ``crash``) makes one RunPlan; every backend and the C
export (``crashdae export``) take their settings from it, so the exported
program runs with the same tolerances, output grid and events as Python.
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: summary rule kinds (the same numbers in crashdae/codegen/c/crashdae_model.h); the
#: first seven are a run's results (RunPlan.rules: differentiated by ``crashdae sens``),
#: the others its further readings (RunPlan.readings), ``level`` their number
MIN_REFINED, MAX, NEG_MIN, AT_MAX_OF, EVENT_TIME, NULL, AT_EVENT = range(7)
(FILTERED_MIN,      # MIN_REFINED of the signal filtered with CFC `level` (analysis/filters.py)
 AT_START, AT_END,  # the signal at the first / last output point
 MAX_DRIFT,         # max |x - x[0]| / of[0] (an energy balance's drift, analysis/energy.py)
 TIME_OF_MAX,       # the time of the signal's maximum
 TIME_BEYOND,       # total time with |x| > level (analysis/tolerance.py)
 LONGEST_BEYOND,    # longest continuous time with |x| > level
 AT_MOST, AT_LEAST, BELOW,  # the value of the rule at dotted path `of` <= / >= / < level
 CONSTANT,          # the number `level`
 ON_CUT,            # whether the minimum before event `before` is the window's last sample
 OWN_PEAK, OWN_PEAK_TIME,   # a minimum ON_CUT: the first local minimum after the cut
 STILL_RISING,      # the key is listed in the group if the signal still rises at the end
 TEXT,              # the text `text`
 PARAMETER,         # the run's value of parameter `signal`
 SETTING,           # the run's setting number `level` (RunPlan.settings)
 OVERRIDES,         # the --set overrides: `text` (JSON list), then the command line's
 PARAMETERS_FILE,   # the exported program's parameter file (null in Python)
 ) = range(7, 27)

#: an adaptive run's step budget: this many internal steps per output interval of its
#: span, at least MIN_STEP_BUDGET (the same numbers in crashdae/codegen/c/driver.h).
#: The digest runs take at most 8% of it (3,852 of 50,000 steps, a 13 m/s crash); a run
#: whose step size collapses near a singularity stops at 50,000 steps in a crash, not
#: 200,000 (docs/theory.md).
STEPS_PER_OUTPUT_INTERVAL = 2
MIN_STEP_BUDGET = 20_000


#: history.csv by default holds at most this many numbers (about 4 MB): the output grid
#: thinned 1, 2, 5, 10, 20, ... times (the same number in the exported program)
HISTORY_NUMBERS = 250_000


def history_stride(points: float, columns: int, history_step_s: float | None,
                   output_step_s: float) -> int:
    """Every how many output points history.csv writes a row: ``history_step_s`` (a
    whole multiple of the output step; 0: every point) or the default thinning."""
    if history_step_s is not None:
        if history_step_s == 0:
            return 1
        k = history_step_s / output_step_s
        if not k >= 1 - 1e-9 or abs(k - round(k)) > 1e-9 * k:
            raise ValueError(f"{history_step_s:g} s is not a whole multiple of the output "
                             f"step {output_step_s:g} s")
        return int(round(k))
    stride, numbers = 1, points * columns
    factors = (2, 5, 10)
    decade = 0
    while numbers / stride > HISTORY_NUMBERS:
        for f in factors:
            stride = f * 10 ** decade
            if numbers / stride <= HISTORY_NUMBERS:
                break
        decade += 1
    return stride


def step_budget(t_span_s: float, output_step_s: float) -> int:
    """The most internal steps an adaptive backend takes over ``t_span_s``."""
    intervals = int(t_span_s / output_step_s + 0.5) if output_step_s > 0 else 0
    return max(MIN_STEP_BUDGET, STEPS_PER_OUTPUT_INTERVAL * intervals)


@dataclass(frozen=True)
class SummaryRule:
    """One value of summary.json read from a recorded signal.

    ``group``/``key``: where it goes (``group`` "" = top level); ``before``:
    event bounding the window (t <= t_event), or whose time AT_EVENT reads the
    signal at (linear between output points; null if it did not occur);
    ``time_group``: where the time of the value goes ("" = not reported); ``level``
    and ``text``: the number or text of the readings' kinds.  A MIN_REFINED rule
    with a ``level`` reads the window with its cut moved by ``level`` s (null without
    the event).
    """

    group: str
    key: str
    kind: int
    signal: str = ""
    of: str = ""
    before: str = ""
    time_group: str = ""
    level: float = 0.0
    text: str = ""

    @property
    def path(self) -> str:
        """The value's dotted place in summary.json ("occupants.pilot.dri")."""
        return f"{self.group}.{self.key}" if self.group else self.key

    @property
    def time_path(self) -> str:
        """Where its time goes ("" = not reported)."""
        return f"{self.time_group}.{self.key}" if self.time_group else ""


@dataclass(frozen=True)
class RunPlan:
    t_end_s: float
    rtol: float
    atol: float
    output_step_s: float
    max_step_s: float = 0.0                      # 0: no limit
    record: tuple[str, ...] | None = None        # None: every output
    keep_every: int = 1
    chunk_points: int = 50
    terminal: frozenset = frozenset()
    #: the --set key of each setting (t_end, output step, rtol, atol, max step; "" = none)
    setting_keys: tuple[str, str, str, str, str] = ("", "", "", "", "")
    #: event -> boolean setting that makes it terminal
    terminal_keys: dict = field(default_factory=dict)
    #: history.csv column -> signal
    history: dict = field(default_factory=dict)
    rules: tuple[SummaryRule, ...] = ()
    #: the summary's further readings (kinds from FILTERED_MIN on), after the rules
    readings: tuple[SummaryRule, ...] = ()

    def summary_rules(self) -> tuple[SummaryRule, ...]:
        """Every rule of summary.json in its order: the case block, the results, the
        other readings (Python and the exported program write the same)."""
        case_block = [r.group.split(".")[0] == "case" for r in self.readings]
        first = tuple(r for r, case in zip(self.readings, case_block) if case)
        return first + self.rules + tuple(r for r, case in zip(self.readings, case_block)
                                          if not case)

    @property
    def settings(self) -> tuple[float, float, float, float, float]:
        return (self.t_end_s, self.output_step_s, self.rtol, self.atol, self.max_step_s)

    def recorded(self, model) -> tuple[str, ...]:
        return tuple(model.output_names) if self.record is None else self.record
