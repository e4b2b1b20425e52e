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
