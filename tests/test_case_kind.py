"""A third case kind that lives in the tests only: a mass dropped onto a spring-damper.

It implements the Case protocol (crashdae/cases/base.py) and registers itself; the
workflows run it, sweep it, differentiate it and export it to C without knowing it
(issue 19: no line of workflows/ or app/ names a case kind).  Physics checked
against the closed form: undamped, the largest compression is u0 sqrt(m / k) at a
quarter period; solver tolerance 1e-10, so 1e-6 relative covers the output grid's
parabola-free sampling (the maximum is read on a 1e-5 s grid: relative error below
(pi/2 * 1e-5 / T)^2 / 2, about 2e-7 here).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from crashdae import cases
from crashdae.analysis.summary import read_rules
from crashdae.cases.base import CaseKind, Run, register
from crashdae.core import schema as cfg
from crashdae.core.dae import DAE
from crashdae.core.plan import MAX, RunPlan, SummaryRule
from crashdae.core.schema import Field, REQUIRED
from crashdae.workflows import sweep
from crashdae.workflows.export import export_case
from crashdae.workflows.run import simulate
from crashdae.workflows.sensitivity import sensitivities
from crashdae.workflows.verify import build, run_program, summary_values

SCHEMA = {
    "drop.mass_kg": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 1e4, "kg"))),
    "drop.velocity_mps": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 50, "m/s"))),
    "drop.stiffness_N_per_m": Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                 cfg.within(0, 1e9, "N/m"))),
    "drop.damping_Ns_per_m": Field("number", 0.0, cfg.within(0, 1e7, "N s/m")),
    "simulation.t_end_s": Field("number", 0.05, cfg.both(cfg.positive, cfg.within(0, 10, "s"))),
    "simulation.output_step_s": Field("number", 1e-5, cfg.both(cfg.positive,
                                                               cfg.within(0, 1e-2, "s"))),
    "simulation.rtol": Field("number", 1e-10, cfg.in_range(1e-14, 0.1)),
    "simulation.atol": Field("number", 1e-12, cfg.greater_than(1e-20)),
}
RULES = (SummaryRule("", "peak_force_N", MAX, "force_N", time_group="t_peak_s"),
         SummaryRule("", "max_compression_m", MAX, "compression_m"))
SETTINGS = ("simulation.t_end_s", "simulation.output_step_s", "simulation.rtol",
            "simulation.atol", "")


@lru_cache(maxsize=None)
def drop_model():
    """m x'' = -F, F = k x + c x' (the force an algebraic variable: a DAE), x(0) = 0,
    x'(0) = u0."""
    dae = DAE("drop")
    m, u0, k, c = (dae.parameter(key, default) for key, default in (
        ("drop.mass_kg", 100.0), ("drop.velocity_mps", 5.0), ("drop.stiffness_N_per_m", 1e6),
        ("drop.damping_Ns_per_m", 0.0)))
    x = dae.state("compression_m", 0.0, scale=0.01, unit="m")
    v = dae.state("velocity_mps", u0, scale=1.0, unit="m/s")
    force = dae.algebraic("force_N", 0.0, scale=1e4, unit="N")
    dae.constraint("force", (force - k * x - c * v) / (k * 0.01))
    dae.derivative(x, v)
    dae.derivative(v, -force / m)
    dae.output("compression_m", x)
    dae.output("force_N", force)
    dae.energy("kinetic_J", m * v**2 / 2)
    dae.energy("spring_J", k * x**2 / 2)
    dae.energy("damper_J", dae.integral("damper_work", c * v**2, scale=1e3, unit="J"))
    dae.event("max_compression", v, "the mass stops", terminal=False)
    return dae.build()


@dataclass
class DropCase:
    source: str
    by_key: dict
    kind = "drop"

    def options(self):
        return {}

    def model(self):
        return drop_model()

    def plan(self, model=None, rtol=None, atol=None):
        v = self.by_key
        return RunPlan(t_end_s=v["simulation.t_end_s"], rtol=rtol or v["simulation.rtol"],
                       atol=atol or v["simulation.atol"],
                       output_step_s=v["simulation.output_step_s"], setting_keys=SETTINGS,
                       history={"compression_m": "compression_m", "force_N": "force_N"},
                       rules=RULES)

    def parameters(self, model):
        return model.parameter_vector({k: v for k, v in self.by_key.items()
                                       if k in model.param_names})

    def values(self):
        return {k: float(v) for k, v in self.by_key.items()}

    def schema(self):
        return SCHEMA

    def relations(self):
        return []

    def sensitivity_parameters(self, model):
        return ["drop.stiffness_N_per_m", "drop.mass_kg"]

    def command(self, verb):
        return f"crashdae {verb} {self.source}"

    def sweep_columns(self):
        return {"peak_force_N": "peak_force_N", "max_compression_m": "max_compression_m"}

    def run(self, model, result):
        return DropRun(self, model, result)


@dataclass
class DropRun(Run):
    def summary(self):
        r = self.result
        return {**read_rules(r, RULES), "solver": {"name": r.backend, **r.stats}}


def _load(source, options, overrides):
    return DropCase(str(source), cfg.load(source, SCHEMA, overrides))


register(CaseKind("drop", "a drop", lambda raw: "drop" in raw, _load))

M, U0, K = 100.0, 5.0, 1e6
QUARTER = math.pi / 2 * math.sqrt(M / K)


@pytest.fixture(scope="module")
def drop_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("drop") / "drop.toml"
    path.write_text(f"[drop]\nmass_kg = {M}\nvelocity_mps = {U0}\nstiffness_N_per_m = {K}\n")
    return path


@pytest.mark.parametrize("solver", ["idas", "ida", "native", "fixed"])
def test_the_drop_runs_on_every_backend(drop_file, solver):
    case = cases.load(drop_file)
    s = simulate(case, solver=solver).summary()
    tol = 1e-3 if solver == "fixed" else 1e-6         # BDF2 at 1e-5 s: O(dt^2 w^2) = 1e-5
    assert s["max_compression_m"] == pytest.approx(U0 * math.sqrt(M / K), rel=tol)
    assert s["t_peak_s"]["peak_force_N"] == pytest.approx(QUARTER, abs=2e-5)


def test_a_runs_summary_is_read_once_and_each_caller_gets_its_own(drop_file, monkeypatch):
    """cases/base.py Run.summary: `crashdae crash --out` writes and prints it; the rules
    are read once, and a caller that changes its copy changes no other."""
    run = simulate(cases.load(drop_file), solver="idas")
    first = run.summary()
    monkeypatch.setattr(run, "_read_summary", lambda: pytest.fail("read again"))
    first["t_peak_s"]["peak_force_N"] = -1.0
    second = run.summary()
    assert second["t_peak_s"]["peak_force_N"] == pytest.approx(QUARTER, abs=2e-5)
    assert second == run.summary() and second is not run.summary()


def test_the_drop_sweeps(drop_file, tmp_path):
    spec = sweep.SweepSpec(str(drop_file), keys=["drop.stiffness_N_per_m"],
                           rows=[["1e6"], ["4e6"]])
    counts = sweep.run(spec, tmp_path / "sweep", workers=1, progress=False)
    assert counts["failed"] == 0
    rows = sweep.read_runs(tmp_path / "sweep")
    ratio = float(rows[1]["max_compression_m"]) / float(rows[0]["max_compression_m"])
    assert ratio == pytest.approx(0.5, rel=1e-6)       # x_max ~ k^-1/2


def test_the_drop_has_sensitivities(drop_file):
    """d x_max / d k = -x_max / (2 k), d x_max / d m = x_max / (2 m)."""
    sens = sensitivities(cases.load(drop_file))
    x_max = U0 * math.sqrt(M / K)
    assert sens.derivative("max_compression_m", "drop.stiffness_N_per_m") == pytest.approx(
        -x_max / (2 * K), rel=1e-3)
    assert sens.derivative("max_compression_m", "drop.mass_kg") == pytest.approx(
        x_max / (2 * M), rel=1e-3)


def test_the_drop_exports_to_c(drop_file, tmp_path):
    folder = export_case(drop_file, tmp_path / "export")
    build(folder)
    program = run_program(folder)
    python = simulate(cases.load(drop_file), solver="native")
    got = summary_values(program.summary, RULES)
    want = summary_values(python.summary(), RULES)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9), key
    assert np.allclose(program.table[:, 2], python.result["force_N"], rtol=0, atol=1e-6 * 5e4)
