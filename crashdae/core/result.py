"""Solver-independent results: named signals, events, statistics, CSV."""
from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from crashdae.core.files import atomic_open


class StateTrajectory(Mapping):
    """Signals on the grid where the full solution (x, z) is stored.

    States and algebraics are columns of it; model outputs are evaluated from
    it on first use (several at once with ``fetch``).
    """

    def __init__(self, model, t, x, z, p):
        self.model, self.t, self.x, self.z, self.p = model, t, x, z, p
        self._cache: dict[str, np.ndarray] = {}
        self._names = list(dict.fromkeys(model.output_names + model.state_names + model.alg_names))

    def fetch(self, names) -> None:
        """Evaluate the given outputs in one pass (shared subexpressions once)."""
        todo = [n for n in dict.fromkeys(names)
                if n not in self._cache and n in self.model.output_names]
        if todo:
            y = self.model.evaluate_outputs(self.t, self.x, self.z, self.p, todo)
            self._cache.update({n: y[:, j] for j, n in enumerate(todo)})

    def __getitem__(self, name):
        if name not in self._cache:
            m = self.model
            if name in m.output_names:
                self.fetch([name])
            elif name in m.state_names:
                self._cache[name] = self.x[:, m.state_names.index(name)]
            elif name in m.alg_names:
                self._cache[name] = self.z[:, m.alg_names.index(name)]
            else:
                raise KeyError(name)
        return self._cache[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


class RecordedSignals(Mapping):
    """Outputs recorded on the fine output grid during the solve; when the full
    solution is stored on the same grid, every other signal is reachable too."""

    def __init__(self, recorded: dict, states: StateTrajectory, same_grid: bool):
        self.recorded, self.states, self.same_grid = recorded, states, same_grid

    def fetch(self, names) -> None:
        if self.same_grid:
            self.states.fetch([n for n in names if n not in self.recorded])

    def __getitem__(self, name):
        if name in self.recorded:
            return self.recorded[name]
        if self.same_grid:
            return self.states[name]
        raise KeyError(f"{name!r} is not recorded on the output grid; "
                       f"use result.states[{name!r}] (stored-state grid)")

    def __iter__(self):
        return iter(list(self.recorded) + ([n for n in self.states if n not in self.recorded]
                                           if self.same_grid else []))

    def __len__(self):
        return sum(1 for _ in self)


class SolverError(RuntimeError):
    """A backend failed; carries where, in which state and why."""

    def __init__(self, backend: str, t: float, state: dict[str, float], cause: str,
                 t_state: float | None = None):
        self.backend, self.t, self.state, self.cause = backend, t, state, cause
        self.t_state = t if t_state is None else t_state
        #: the run up to its last good step (end_reason "solver_failed"), where the
        #: backend has one; the workflow turns it into ``run`` (a case's Run)
        self.partial: "Result | None" = None
        self.run = None
        shown = ", ".join(f"{k}={v:.6g}" for k, v in list(state.items())[:12])
        super().__init__(f"{backend} failed at t = {t:.9g} s: {cause}; "
                         f"state at t = {self.t_state:.9g} s: {shown}")


@dataclass
class EventHit:
    name: str
    t: float
    terminal: bool
    doc: str = ""


@dataclass
class Result:
    """A trajectory: time, every model output, states and algebraics by name."""

    model: str
    backend: str
    t: np.ndarray
    signals: Mapping[str, np.ndarray]
    events: list[EventHit]
    end_reason: str
    stats: dict[str, float]
    parameters: dict[str, float] = field(default_factory=dict)
    states: StateTrajectory | None = None
    #: forward sensitivities on the stored-state points (solve/forward.py), if asked for
    sensitivities: object | None = None
    #: a run cut short by a solver failure: {"t_s", "cause", "backend"} (else None)
    failure: dict | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        if name in ("t", "t_s"):
            return self.t
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; have {sorted(self.signals)}") from None

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def event_time(self, name: str) -> float | None:
        for hit in self.events:
            if hit.name == name:
                return hit.t
        return None

    def to_csv(self, path, columns: dict[str, str] | None = None, stride: int = 1) -> None:
        """Write one header row (units in names) and a row for every ``stride``-th time
        point and the last.

        ``columns`` maps CSV column names to signal names; default: all signals.
        """
        columns = columns or {name: name for name in self.signals}
        if hasattr(self.signals, "fetch"):
            self.signals.fetch(columns.values())
        rows = np.arange(0, len(self.t), stride)
        if len(self.t) and rows[-1] != len(self.t) - 1:
            rows = np.append(rows, len(self.t) - 1)
        data = np.column_stack([self.t[rows]] + [np.asarray(self[sig], float)[rows]
                                                 for sig in columns.values()])
        with atomic_open(path, "w", newline="") as fh:
            csv.writer(fh).writerow(["t_s", *columns])
            # one %-format per row (the same digits as f"{v:.10g}" per value, the csv
            # module's \r\n line ends): a crash's 25,001 rows in about 1 s (5 s value by
            # value); formatting the 4.6 million numbers is what is left
            np.savetxt(fh, data, fmt="%.10g", delimiter=",", newline="\r\n")

    def summary(self) -> dict:
        return {
            "model": self.model,
            "end_reason": self.end_reason,
            "t_end_s": self.t_end,
            "events": [{"name": e.name, "t_s": e.t, "terminal": e.terminal} for e in self.events],
            "solver": {"name": self.backend, **self.stats},
        }

