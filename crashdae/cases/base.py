"""The Case protocol: what a case kind gives every workflow, and the registry of kinds.

A case kind (the single bag, the EH101 crash, a test's one-mass drop) is one
folder under ``cases/``.  It loads a source file with its options and ``--set``
overrides into a :class:`Case`; the workflows (run, sensitivity, sweep, export,
verify, bench, calibration) and the command line use only this protocol, never
the kind itself:

>>> case = load("models/airbags/design1.toml")                       # the kind by the file
>>> case = load("models/eh101.toml", {"test": "2", "airbags": "design1"})
"""
from __future__ import annotations

import copy
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from crashdae.analysis.summary import read_paths, read_rules
from crashdae.core.dae import Model
from crashdae.core.files import atomic_write_text
from crashdae.core.plan import RunPlan, history_stride
from crashdae.core.result import Result
from crashdae.core.schema import ConfigError, Field, read_toml


class Case(Protocol):
    """A loaded, validated case: its values, its model's structure and how its runs read."""

    kind: str                 # the CaseKind's name
    source: str               # the file it was loaded from

    def options(self) -> dict:
        """The options that, with ``source`` and the overrides, load this case again."""

    def model(self) -> Model:
        """The symbolic model, built once per structure (values are parameters)."""

    def plan(self, model: Model, rtol: float | None = None, atol: float | None = None) -> RunPlan:
        """Settings, recorded signals, terminal events, history columns, summary rules."""

    def parameters(self, model: Model) -> np.ndarray:
        """The parameter vector of ``model`` with this case's values."""

    def values(self) -> dict[str, float]:
        """Every numeric ``--set`` key (list entries as key[i]) and its value."""

    def schema(self) -> dict[str, Field]:
        """Every key's Field (bounds and meaning): the keys ``--set`` accepts, and the
        exported program's checks."""

    def settings(self) -> dict:
        """Every key of ``schema()`` with its loaded value (numbers, text, lists)."""

    def relations(self) -> list:
        """The conditions between keys (core/relations.py)."""

    def sensitivity_parameters(self, model: Model) -> list[str]:
        """The parameters ``crashdae sens`` differentiates by default."""

    def command(self, verb: str) -> str:
        """The command line that makes this case (``crashdae <verb> SOURCE --options``)."""

    def sweep_columns(self) -> dict[str, str]:
        """A sweep's result columns: column -> dotted path into the run's summary."""

    def run(self, model: Model, result: Result) -> "Run":
        """The run object of a solved result (summary, history, write)."""


@dataclass
class Run:
    """A solved case: its summary (the case's reading of the result) and files."""

    case: Case
    model: Model
    result: Result
    _summary: dict | None = field(default=None, init=False, repr=False, compare=False)

    def summary(self) -> dict:
        """summary.json: the plan's rules and readings (core/plan.py; the exported
        program writes the same from the same table), the model, how and when the run
        ended, its events and the solver's statistics.  Read once (`crashdae crash --out`
        writes it and prints it: 0.07 s each), a copy to every caller."""
        if self._summary is None:
            self._summary = self._read_summary()
        return copy.deepcopy(self._summary)

    def _read_summary(self) -> dict:
        r, plan = self.result, self.case.plan(self.model)
        return {"model": r.model, **read_rules(r, plan.summary_rules(), plan.settings),
                "end_reason": r.end_reason, "end_time_s": r.t_end,
                "events": [{"name": e.name, "t_s": e.t, "terminal": e.terminal} for e in r.events],
                "solver": {"name": r.backend, "rtol": plan.rtol, "atol": plan.atol, **r.stats}}

    def values(self, paths) -> dict:
        """The summary's values at the dotted ``paths`` (a sweep's columns): read from
        the rules that place them alone where they can be, else from the whole summary;
        the same values either way (tests/test_sweep.py)."""
        plan = self.case.plan(self.model)
        found = read_paths(self.result, plan.summary_rules(), paths)
        if found is None:
            summary = self.summary()
            found = {path: _at(summary, path) for path in paths}
        return found

    def history_columns(self) -> dict[str, str]:
        """history.csv column -> signal (the case's plan)."""
        return dict(self.case.plan(self.model).history)

    def describe(self) -> str:
        """What ``crashdae <verb>`` prints for the run (the case kind's own text)."""
        return json.dumps(self.summary(), indent=2)

    def write(self, out_dir, history_step_s: float | None = None) -> None:
        """history.csv every ``history_step_s`` (0: every output point; None: the grid
        thinned to at most HISTORY_NUMBERS numbers, core/plan.py) and summary.json."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        plan, columns = self.case.plan(self.model), self.history_columns()
        stride = history_stride(plan.t_end_s / plan.output_step_s + 1, len(columns) + 1,
                                history_step_s, plan.output_step_s)
        self.result.to_csv(out / "history.csv", columns, stride)
        summary = self.summary() if self.result.failure is None else self.failed_summary()
        atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")

    def failed_summary(self) -> dict:
        """A run cut short by a solver failure: what its summary can read of the part that
        was solved, with ``end_reason`` "solver_failed" and the ``failure`` (time, cause,
        backend) first; readings that need the rest of the run are left out, and why."""
        head = {"end_reason": "solver_failed", "failure": self.result.failure}
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)    # means of empty windows
                return {**head, **self.summary(), **head}
        except (ArithmeticError, IndexError, KeyError, ValueError) as exc:
            r = self.result
            return {**head, "end_time_s": r.t_end, "summary_not_read": str(exc),
                    "solver": {"name": r.backend, **r.stats}}


@dataclass(frozen=True)
class CaseKind:
    """A case kind: which source files it takes, which options, and its loader."""

    name: str
    noun: str                            # what its source file is ("an aircraft")
    accepts: Callable[[dict], bool]      # the source file's parsed TOML -> is it mine
    load: Callable[..., Case]            # (source, options, overrides) -> Case
    options: tuple[str, ...] = ()        # the options it takes (test, airbags, ...)


KINDS: dict[str, CaseKind] = {}


def register(kind: CaseKind) -> CaseKind:
    """Make a case kind known to ``load`` (the shipped kinds register on import)."""
    KINDS[kind.name] = kind
    return kind


def kind_of(source) -> CaseKind:
    """The case kind that takes the source file (the first that accepts its contents)."""
    raw = read_toml(source)
    for kind in KINDS.values():
        if kind.accepts(raw):
            return kind
    raise ConfigError(str(source), "", "not a case file of any kind "
                                       f"({', '.join(KINDS)})")


def load(source, options: dict | None = None, overrides=None, kind: str | None = None) -> Case:
    """The case in ``source`` with ``options`` (None values: the kind's defaults) and
    ``--set`` overrides; an option the kind does not take is refused."""
    found = KINDS[kind] if kind else kind_of(source)
    given = {k: v for k, v in (options or {}).items() if v is not None}
    for name in given:
        if name not in found.options:
            raise ConfigError("--" + name.replace("_", "-"), "",
                              f"is for {_takers(name)}, not the {found.name} case {source}")
    return found.load(source, given, list(overrides or []))


def _takers(option: str) -> str:
    return " or ".join(k.noun for k in KINDS.values() if option in k.options) or "no case"


def _at(doc: dict, path: str):
    """The value at a dotted path of a nested dict."""
    for part in path.split("."):
        doc = doc[part]
    return doc
