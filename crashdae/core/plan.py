"""What a run asks of a backend besides the parameter vector: settings, recorded
signals, which events end it, and how its summary reads the signals.

A case module (``bag``, ``crash``) makes one RunPlan; every backend and the C
export (``crashdae export``) take their settings from it, so the exported
program runs with the same tolerances, output grid and events as Python.
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: summary rule kinds (the same numbers in crashdae/codegen/c/crashdae_model.h)
MIN_REFINED, MAX, NEG_MIN, AT_MAX_OF, EVENT_TIME, NULL, AT_EVENT = range(7)

#: an adaptive run's step budget: this many internal steps per output interval of its
#: span, at least MIN_STEP_BUDGET (the same numbers in crashdae/codegen/c/driver.h).
#: The digest runs take at most 8% of it (3,852 of 50,000 steps, a 13 m/s crash); a run
#: whose step size collapses near a singularity stops at 50,000 steps in a crash, not
#: 200,000 (docs/theory.md).
STEPS_PER_OUTPUT_INTERVAL = 2
MIN_STEP_BUDGET = 20_000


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
    ``time_group``: where the time of the value goes ("" = not reported).
    """

    group: str
    key: str
    kind: int
    signal: str = ""
    of: str = ""
    before: str = ""
    time_group: str = ""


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

    @property
    def settings(self) -> tuple[float, float, float, float, float]:
        return (self.t_end_s, self.output_step_s, self.rtol, self.atol, self.max_step_s)

    def recorded(self, model) -> tuple[str, ...]:
        return tuple(model.output_names) if self.record is None else self.record
