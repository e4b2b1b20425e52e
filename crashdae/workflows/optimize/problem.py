"""The nonlinear program of a specification: scaled variables, objective and
constraints (each >= 0) with their gradients, from the load cases' measures.

Variables are u = x / scale (the spec's scale of each --set key); a worst-DRI
objective adds the epigraph variable tau (the worst DRI over the cases and
occupants, over the DRI limit) with one constraint per case and occupant,
tau - w_c DRI_c,o / limit >= 0: the maximum over cases becomes smooth constraints,
not a kink in the objective.  Every constraint is divided by its limit, so that
one tolerance means the same for a DRI, a load in newtons and a clearance.

Each design is evaluated once: its cases run in parallel (forked local processes,
or a Dask cluster), and the evaluation is appended to DIR/evaluations.jsonl at
once; an interrupted optimisation run again with the same DIR reads the designs it
has seen from there instead of solving them again (the optimiser is deterministic,
so it retraces its path to where it stopped).
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from crashdae import cases
from crashdae.core.result import SolverError
from crashdae.core.schema import ConfigError
from crashdae.core.process import adaptive_allocation, one_blas_thread
from crashdae.workflows.optimize.measures import evaluate_case
from crashdae.workflows.sensitivity import prepare_sensitivities
from crashdae.workflows.optimize.spec import STANAG_DRI_LIMIT, OptimisationSpec

EVALUATIONS = "evaluations.jsonl"
#: a stroke margin's normaliser (m): a margin of 0.1 m counts as 1
MARGIN_SCALE_M = 0.1


class EvaluationFailed(RuntimeError):
    """A load case could not be solved at a design (the reason names case and values)."""


def load_case(spec: OptimisationSpec, index: int, values: dict[str, float]):
    case = spec.cases[index]
    return cases.load(spec.aircraft, spec.case_options(case), spec.case_overrides(case, values))


def run_load_case(spec: OptimisationSpec, index: int, values: dict[str, float]) -> dict:
    """One load case at one design: its measures (workflows/optimize/measures.py), or
    {"failed": reason}."""
    try:
        case = load_case(spec, index, values)
        with one_blas_thread():
            return evaluate_case(case, [v.key for v in spec.variables], spec.constraints,
                                 float(spec.optimizer["sharpness"]),
                                 bool(spec.optimizer["sensitivity_error_control"]))
    except (SolverError, ConfigError) as exc:
        return {"failed": f"{spec.cases[index].name}: {exc}"}


def dask_load_case(spec: OptimisationSpec, index: int, values: dict[str, float]) -> dict:
    """``run_load_case`` as a Dask task: glibc's adaptive allocation first
    (core/process.py)."""
    adaptive_allocation()
    return run_load_case(spec, index, values)


class Evaluator:
    """Designs -> their load cases' measures: cached in memory and in DIR, cases in
    parallel on ``workers`` local processes or a Dask ``client``."""

    def __init__(self, spec: OptimisationSpec, out_dir, workers: int = 1, client=None,
                 on_evaluation=None):
        self.spec, self.workers, self.client = spec, workers, client
        self.on_evaluation = on_evaluation        # (count, values, wall_s) after each solve
        # (and before the first, with wall_s None)
        self.path = Path(out_dir) / EVALUATIONS
        self.seen: dict[tuple, dict] = {}
        self.pool = None
        self.count = 0                        # evaluations this process solved
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue                  # a torn last line: solved again
                self.seen[tuple(entry["x"])] = entry

    def __call__(self, x: np.ndarray) -> dict:
        key = tuple(float(v) for v in x)
        if key not in self.seen:
            values = dict(zip([v.key for v in self.spec.variables], key))
            t0 = time.perf_counter()
            if self.on_evaluation is not None and self.count == 0:
                self.on_evaluation(1, values, None)       # the first design: builds, compiles
            entry = {"x": list(key), "cases": self._solve(values)}
            with open(self.path, "a") as fh:
                fh.write(json.dumps(entry) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            self.seen[key] = entry
            self.count += 1
            if self.on_evaluation is not None:
                self.on_evaluation(self.count, values, time.perf_counter() - t0)
        entry = self.seen[key]
        failed = [c["failed"] for c in entry["cases"].values() if "failed" in c]
        if failed:
            raise EvaluationFailed(failed[0])
        return entry

    def prepare(self) -> None:
        """Before a long job (an optimisation runs each load case many times): every load
        case's optimised model and sensitivity libraries, built at once and waited for
        (workflows/sensitivity.py ``prepare_sensitivities``; the variables only change
        values, not the structure), in this machine's cache: a local Dask cluster's
        workers find them there, remote ones build their own.  A few evaluations do better
        without: the first use's quick libraries then serve them (codegen/first_use.py)."""
        keys = [v.key for v in self.spec.variables]
        values = {v.key: v.start for v in self.spec.variables if v.start is not None}
        for i in range(len(self.spec.cases)):
            try:
                prepare_sensitivities(load_case(self.spec, i, values), keys)
            except ConfigError:
                pass                      # run_load_case reports it as the case's failure

    def _solve(self, values: dict) -> dict:
        n = len(self.spec.cases)
        if self.client is not None:
            futures = [self.client.submit(dask_load_case, self.spec, i, values, pure=False)
                       for i in range(n)]
            found = self.client.gather(futures)
        elif self.workers <= 1 or n == 1:
            found = [run_load_case(self.spec, i, values) for i in range(n)]
        else:
            if self.pool is None:
                # the first design runs here, so forked workers start with every
                # case's model and compiled libraries built
                found = [run_load_case(self.spec, i, values) for i in range(n)]
                self.pool = ProcessPoolExecutor(max_workers=self.workers,
                                                mp_context=get_context("fork"))
                return {c.name: f for c, f in zip(self.spec.cases, found)}
            found = list(self.pool.map(run_load_case, [self.spec] * n, range(n), [values] * n))
        return {c.name: f for c, f in zip(self.spec.cases, found)}

    def close(self):
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None


class Problem:
    """The NLP in scaled variables: objective(u), constraints(u) >= 0, their gradients."""

    def __init__(self, spec: OptimisationSpec, evaluate: Evaluator, references: dict):
        self.spec, self.evaluate = spec, evaluate
        self.keys = [v.key for v in spec.variables]
        self.scale = np.array([v.scale for v in spec.variables])
        self.epigraph = spec.objective == "worst_dri" or "worst_dri" in spec.weights
        self.references = references              # volume, gas mass of the start design
        self.dri_limit = spec.constraints["dri_max"] or STANAG_DRI_LIMIT
        #: a design is feasible when no constraint is below -feasible_tol: the spec's
        #: optimizer tolerance, in the constraints' normalised units (1e-4 of a limit)
        self.feasible_tol = float(spec.optimizer["tolerance"])

    # -- variables ----------------------------------------------------------------------
    def design(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u[:len(self.keys)]) * self.scale

    def bounds(self) -> list[tuple[float, float]]:
        b = [(v.lower / v.scale, v.upper / v.scale) for v in self.spec.variables]
        return b + [(0.0, 10.0)] if self.epigraph else b

    def start(self, x: np.ndarray) -> np.ndarray:
        """u for design x (tau: the worst DRI there, so the start is feasible in tau)."""
        u = np.asarray(x, float) / self.scale
        if not self.epigraph:
            return u
        worst = max(v for _, v, _ in self._weighted_dri(self.evaluate(np.asarray(x, float))))
        return np.append(u, worst / self.dri_limit)

    # -- objective ----------------------------------------------------------------------
    def objective(self, u) -> tuple[float, np.ndarray]:
        """(value, gradient by u)."""
        terms = self.spec.weights or {self.spec.objective: 1.0}
        value, grad = 0.0, np.zeros(len(u))
        entry = self.evaluate(self.design(u))
        for term, w in terms.items():
            if term == "worst_dri":
                value += w * u[-1]
                grad[-1] += w
            else:
                m, ref = self._design_measure(entry, term), self.references[term]
                value += w * m["value"] / ref
                grad[:len(self.keys)] += w * np.array(m["grad"]) * self.scale / ref
        return value, grad

    # -- constraints --------------------------------------------------------------------
    def constraints(self, u) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, values (m,), Jacobian (m, len(u))), every one >= 0 when met."""
        entry = self.evaluate(self.design(u))
        rows = list(self._case_constraints(entry)) + list(self._design_constraints(entry))
        if self.epigraph:
            rows += [(f"{name}.epigraph", u[-1] - v / self.dri_limit, -np.array(g) / self.dri_limit)
                     for name, v, g in self._weighted_dri(entry)]
        names = [r[0] for r in rows]
        values = np.array([r[1] for r in rows])
        jac = np.zeros((len(rows), len(u)))
        for i, (_, _, g) in enumerate(rows):
            jac[i, :len(self.keys)] = np.asarray(g) * self.scale
        if self.epigraph:
            jac[len(rows) - len(self._weighted_dri(entry)):, -1] = 1.0
        return names, values, jac

    def _weighted_dri(self, entry) -> list[tuple[str, float, np.ndarray]]:
        """(case.dri.occupant, w_c DRI, its gradient by x) of every case and occupant."""
        return [(f"{case.name}.{key}", case.weight * m["value"], case.weight * np.array(m["grad"]))
                for case in self.spec.cases
                for key, m in entry["cases"][case.name]["measures"].items() if key.startswith("dri.")]

    def _case_constraints(self, entry):
        """(name, value / limit form, gradient by x) of each case's limits."""
        c = self.spec.constraints
        for case in self.spec.cases:
            for key, m in entry["cases"][case.name]["measures"].items():
                kind = key.split(".")[0]
                g = np.array(m["grad"])
                if kind == "dri" and c["dri_max"] is not None:
                    yield f"{case.name}.{key}", 1 - m["value"] / c["dri_max"], -g / c["dri_max"]
                elif kind == "lumbar_N" and c["lumbar_max_N"] is not None:
                    yield f"{case.name}.{key}", 1 - m["value"] / c["lumbar_max_N"], -g / c["lumbar_max_N"]
                elif kind == "stroke_margin_m" and c["seat_stroke_margin_min_m"] is not None:
                    yield (f"{case.name}.{key}", (m["value"] - c["seat_stroke_margin_min_m"])
                           / MARGIN_SCALE_M, g / MARGIN_SCALE_M)
                elif kind == "bag_clearance" and c["bag_clearance_min"] is not None:
                    yield f"{case.name}.{key}", m["value"] - c["bag_clearance_min"], g
                elif kind == "rebound_energy_fraction" and c["rebound_energy_fraction_max"] is not None:
                    f = c["rebound_energy_fraction_max"]
                    yield f"{case.name}.{key}", 1 - m["value"] / f, -g / f
                elif kind == "engine_peak_g" and c["engine_peak_max_g"] is not None:
                    f = c["engine_peak_max_g"]
                    yield f"{case.name}.{key}", 1 - m["value"] / f, -g / f

    def _design_constraints(self, entry):
        for term, key in (("volume_m3", "volume_max_m3"), ("gas_mass_kg", "gas_mass_max_kg")):
            limit = self.spec.constraints[key]
            if limit is not None:
                m = self._design_measure(entry, term)
                yield term, 1 - m["value"] / limit, -np.array(m["grad"]) / limit

    def _design_measure(self, entry, term: str) -> dict:
        name = {"volume": "volume_m3", "gas_mass": "gas_mass_kg"}.get(term, term)
        first = entry["cases"][self.spec.cases[0].name]["measures"]
        if name not in first:
            raise ConfigError(self.spec.source, term, "this design has no gas mass (it needs "
                              "orifice-vented bags: bag.vent.model = 'orifice')")
        return first[name]
