"""Does an exported program reproduce Python?  Runs and comparisons shared by the
tests (``tests/test_export.py``) and ``crashdae study export``.

* ``run_program``: one run of ``DIR/simulate``; its summary and history;
* ``history_deviation``: per recorded signal, the largest deviation from a
  Python result on the same output grid, relative to the signal's largest
  magnitude;
* ``verify_case``: export, build and every comparison of issue 8 for one case.
"""
from __future__ import annotations


import csv
import json
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crashdae import cases
from crashdae.codegen.library import make_with_kept_objects
from crashdae.workflows.export import export_case
from crashdae.workflows.run import simulate

#: tolerance pair 100x tighter than the case's, for the convergence check
TIGHTER = 100.0


@dataclass
class ProgramRun:
    summary: dict
    header: list[str]
    table: np.ndarray
    process_s: float


def build(folder: Path, make_vars: tuple = ()) -> str:
    """``make -C folder`` (linking the objects an earlier export of the same structure
    compiled, unless ``make_vars`` change how); returns what the compiler printed
    (warnings)."""
    made = make_with_kept_objects(Path(folder), "all", make_vars=make_vars, generated=True)
    if made.returncode:
        raise RuntimeError(f"make failed in {folder}: {made.stderr.strip()[-600:]}")
    return made.stderr


def run_program(folder: Path, *args: str, out: Path | None = None) -> ProgramRun:
    out = Path(out or Path(folder) / "run")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    done = subprocess.run([str(Path(folder) / "simulate"), "--out", str(out), "--output-step", "0",
                           *args],
                          capture_output=True, text=True)
    process = time.perf_counter() - t0
    if done.returncode:
        raise RuntimeError(f"simulate {' '.join(args)} exited {done.returncode}: {done.stderr.strip()}")
    with open(out / "history.csv") as fh:
        rows = list(csv.reader(fh))
    return ProgramRun(json.loads((out / "summary.json").read_text()), rows[0],
                      np.array(rows[1:], float), process)


def history_deviation(result, signals: list[str], table: np.ndarray,
                      skip_last: bool = False) -> dict[str, float]:
    """max |python - program| / max |python| per signal (table columns after t_s).

    ``skip_last``: leave out the final point (a terminal event, timed by each
    solver on its own)."""
    n = len(table) - (1 if skip_last else 0)
    if np.max(np.abs(result.t[:n] - table[:n, 0])) > 1e-12:
        raise ValueError("the program's output grid differs from Python's")
    return {name: float(np.max(np.abs(result[name][:n] - table[:n, j]))
                        / max(np.max(np.abs(result[name][:n])), 1e-300))
            for j, name in enumerate(signals, 1)}


def relative_differences(got: dict, want: dict) -> dict[str, float]:
    """|got/want - 1| per key (None must match None: reported as 0)."""
    out = {}
    for key, value in want.items():
        if value is None or got[key] is None:
            out[key] = 0.0 if value is got[key] else float("inf")
        else:
            out[key] = abs(got[key] / value - 1) if value else abs(got[key])
    return out


def summary_values(summary: dict, rules) -> dict:
    """The values of a summary's rules (core/plan.py) by "group.key", and the bag's end
    time: what the exported program and Python must agree on."""
    out = {}
    for rule in rules:
        place = summary
        for part in filter(None, rule.group.split(".")):
            place = place[part]
        out[rule.path] = place[rule.key]
    if "end_time_s" in summary:
        out["end_time_s"] = summary["end_time_s"]
    return out


@dataclass(frozen=True)
class Case:
    """A case to verify: its label, source file and options (cases/base.py)."""

    label: str
    source: str
    options: tuple = ()        # (name, value) pairs

    def load(self, overrides=()):
        return cases.load(self.source, dict(self.options), list(overrides))

    @property
    def kind(self) -> str:
        """The case kind's name (bag, eh101)."""
        return self.load().kind


def _python(case: Case, overrides, solver="idas"):
    run = simulate(case.load(overrides), solver=solver)
    return run, summary_values(run.summary(), run.case.plan(run.model).rules)


def verify_case(case: Case, folder: Path, fixed: bool = True) -> dict:
    """Export, build, run; every figure of issue 8's comparison for one case."""
    loaded = case.load()
    plan = loaded.plan(loaded.model())
    export_case(case.source, folder, dict(case.options))
    t0 = time.perf_counter()
    warnings = build(folder)
    out = {"case": case.label, "build_s": time.perf_counter() - t0,
           "warnings": warnings.lower().count("warning")}
    skip = bool(plan.terminal)         # a terminal event ends the run: timed by each solver
    program = run_program(folder)
    values_of = lambda summary: summary_values(summary, plan.rules)
    run, values = _python(case, [])
    out["peak_dev"] = max(relative_differences(values_of(program.summary), values).values())
    signals = [plan.history.get(c, c) for c in program.header[1:]]
    dev = history_deviation(run.result, signals, program.table, skip)
    out["history_dev"] = max(dev.values())
    out["history_worst"] = max(dev, key=dev.get)
    rtol, atol = (program.summary["solver"][k] for k in ("rtol", "atol"))
    keys = plan.setting_keys[2:4]
    tight = [f"{keys[0]}={rtol / TIGHTER!r}", f"{keys[1]}={atol / TIGHTER!r}"]
    program_t = run_program(folder, *tight, out=folder / "tight")
    run_t, _ = _python(case, tight)
    out["history_dev_tight"] = max(history_deviation(run_t.result, signals, program_t.table,
                                                      skip).values())
    native, native_values = _python(case, [], solver="native")
    out["native_dev"] = max(relative_differences(native_values,
                                                 values_of(program.summary)).values())
    out["wall_s"] = {"C program": program.summary["solver"]["solver_wall_s"],
                     "native": native.result.stats["wall_s"], "idas": run.result.stats["wall_s"]}
    out["steps"] = {"C program": program.summary["solver"]["steps"], "idas": run.result.stats["steps"]}
    if fixed:
        fixed_out = _fixed_comparison(case, folder, signals, values_of)
        out["wall_s"].update(fixed_out.pop("wall_fixed_s"))
        out.update(fixed_out)
    return out


def _fixed_comparison(case: Case, folder: Path, signals, values_of) -> dict:
    program_f = run_program(folder, "--fixed", "1e-5", out=folder / "fixed")
    run_f, values_f = _python(case, [], solver="fixed")
    return {"fixed_peak_dev": max(relative_differences(values_of(program_f.summary),
                                                       values_f).values()),
            "fixed_history_dev": max(history_deviation(run_f.result, signals,
                                                       program_f.table).values()),
            "wall_fixed_s": {"C program fixed": program_f.summary["solver"]["solver_wall_s"],
                             "fixed": run_f.result.stats["wall_s"]}}
