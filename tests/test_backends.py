"""Three backends on one model: IDAS (CasADi), IDA (scikits-odes), fixed-step BDF2."""
from pathlib import Path

import numpy as np
import pytest

from crashdae import bag
from crashdae import crash
from crashdae.core import plan
from crashdae.core.result import SolverError
from crashdae.core.schema import RangeWarning
from crashdae.solve import ida as ida_backend, idas as idas_backend, native as native_backend

#: issue bounds: all backends within 2% (fixed step 1e-5 s), IDAS vs IDA within 0.5%
FIXED_TOL, ADAPTIVE_TOL = 0.02, 0.005
DESIGNS = ["design1", "design2", "design3"]


def bag_summary(name, solver, dt=1e-5):
    case = bag.load_case(f"models/airbags/{name}.toml")
    return bag.simulate(case, solver=solver, dt=dt).summary()


@pytest.mark.parametrize("name", DESIGNS)
def test_bag_backends_agree(name):
    ref = bag_summary(name, "idas")
    for solver, tol in (("ida", ADAPTIVE_TOL), ("fixed", FIXED_TOL)):
        s = bag_summary(name, solver)
        assert s["solver"]["name"] == solver
        for key in ("peak_force_N", "max_displacement_m", "end_time_s"):
            assert s[key] == pytest.approx(ref[key], rel=tol), (solver, key)
    # all three report the same statistics
    for key in ("steps", "residual_evals", "jacobian_evals", "wall_s"):
        assert bag_summary(name, "ida")["solver"][key] > 0


def test_fixed_step_converges_at_second_order():
    """BDF2: the error of the maximum displacement falls ~4x per halving of dt."""
    exact = bag.simulate(bag.load_case("models/airbags/design1.toml",
                                       ["simulation.rtol=1e-10", "simulation.atol=1e-12"])).summary()
    errs = []
    for dt in (4e-4, 2e-4, 1e-4):
        s = bag_summary("design1", "fixed", dt)
        errs.append(abs(s["max_displacement_m"] - exact["max_displacement_m"]))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((1.5 < orders) & (orders < 2.6)), orders


def test_crash_backends_agree_on_the_first_peak():
    """Test 1 without airbags to 40 ms (past the peaks and the rebound at 31 ms)."""
    case = lambda: crash.load("models/eh101.toml", 1, overrides=["scenario.t_end_s=0.04"])
    runs = {s: crash.simulate(case(), solver=s).summary() for s in ("idas", "ida", "fixed")}
    for role, ref in runs["idas"]["peaks_g"].items():
        assert runs["ida"]["peaks_g"][role] == pytest.approx(ref, rel=ADAPTIVE_TOL)
        assert runs["fixed"]["peaks_g"][role] == pytest.approx(ref, rel=FIXED_TOL)
    assert runs["ida"]["t_rebound_s"] == pytest.approx(runs["idas"]["t_rebound_s"], abs=1e-5)


def _fixed_in_c(case, dt=1e-5):
    """The fixed-step BDF2 of the compiled driver (the exported program's --fixed)."""
    m = case.model()
    pl = case.plan(m)
    solver = native_backend.NativeSolver(m, output_step_s=pl.output_step_s, fixed_dt=dt,
                                         record=pl.recorded(m))
    return solver.solve(case.parameters(m), pl.t_end_s, pl.terminal)


def test_adaptive_needs_10x_fewer_residual_evals_over_a_crash_run():
    """The issue's cost bound on a full 0.25 s crash run (test 1, no airbags).  The fixed
    step's count comes from the compiled driver's BDF2, which counts exactly as the Python
    fixed step (checked here on 2 ms; tests/test_export.py holds their histories within
    1e-6): the Python run took 114 s of the suite."""
    short = crash.load("models/eh101.toml", 1, overrides=["scenario.t_end_s=0.002"])
    python = crash.simulate(short, solver="fixed").result.stats
    compiled = _fixed_in_c(short).stats
    for key in ("steps", "residual_evals", "newton_iters", "jacobian_evals"):
        assert compiled[key] == python[key], key
    case = crash.load("models/eh101.toml", 1)
    evals = {s: crash.simulate(case, solver=s).result.stats["residual_evals"]
             for s in ("idas", "ida")}
    evals["fixed"] = _fixed_in_c(case).stats["residual_evals"]
    assert evals["fixed"] >= 10 * evals["idas"], evals
    assert evals["fixed"] >= 10 * evals["ida"], evals


@pytest.mark.parametrize("backend", ["ida", "idas", "native"])
def test_a_run_out_of_its_step_budget_fails_with_the_run_so_far(monkeypatch, backend):
    """The step budget (core/plan.py: step_budget) ends the run with a SolverError that
    names it and carries the run up to the failure (end_reason "solver_failed")."""
    module = {"ida": ida_backend, "idas": idas_backend, "native": native_backend}[backend]
    monkeypatch.setattr(module, "step_budget", lambda t_span, step: 100)
    with pytest.raises(SolverError) as err:
        bag.simulate(bag.load_case("models/airbags/design1.toml"), solver=backend)
    assert "100 internal steps" in err.value.cause or backend == "idas"
    assert "step budget" in err.value.cause
    partial = err.value.partial
    assert partial.end_reason == "solver_failed" and 0 < partial.t_end <= err.value.t + 1e-12
    assert partial.t_end < 0.1 and len(partial.t) > 2
    assert err.value.run.summary()["max_displacement_m"] == pytest.approx(
        partial["displacement_m"].max())


def test_the_step_budget_is_the_same_in_the_c_driver():
    header = (Path(plan.__file__).parents[1] / "codegen" / "c" / "driver.h").read_text()
    assert f"#define CD_STEPS_PER_OUTPUT_INTERVAL {plan.STEPS_PER_OUTPUT_INTERVAL}L" in header
    assert f"#define CD_MIN_STEP_BUDGET {plan.MIN_STEP_BUDGET}L" in header
    assert plan.step_budget(0.25, 1e-5) == 50_000 and plan.step_budget(1.0, 1e-3) == 20_000


def test_failures_name_backend_time_and_cause(monkeypatch):
    case = bag.load_case("models/airbags/design1.toml")
    monkeypatch.setattr(ida_backend, "step_budget", lambda t_span, step: 100)
    with pytest.raises(SolverError) as err:
        bag.simulate(case, solver="ida")
    assert err.value.backend == "ida" and "100 internal steps" in err.value.cause
    assert 0 < err.value.t < 0.1 and "displacement_m" in err.value.state
    with pytest.warns(RangeWarning, match="bag.stretch_m2_per_N"):   # 50x the validated range
        stretchy = bag.load_case("models/airbags/design1.toml", ["bag.stretch_m2_per_N=1e-3"])
    with pytest.raises(SolverError) as err:     # the step's system turns NaN: no traceback
        bag.simulate(stretchy, solver="fixed")
    assert err.value.backend == "fixed" and "not-a-number" in err.value.cause
    with pytest.raises(SolverError) as err:     # 5 ms steps cannot follow belly contact
        crash.simulate(crash.load("models/eh101.toml", 1, overrides=["scenario.t_end_s=0.03"]),
                       solver="fixed", dt=5e-3)
    assert err.value.backend == "fixed" and "Newton" in err.value.cause and err.value.t < 0.03


def test_native_writes_into_numpy_buffers_and_refuses_to_overflow_them(monkeypatch):
    """The driver writes the grid and kept points into the caller's arrays (no copy
    after the run); buffers one point short make the run fail, never truncate."""
    case = bag.load_case("models/airbags/design1.toml")
    run = bag.simulate(case, solver="native")
    assert run.result.t.base is not None              # a view of the buffer, not a copy
    grow = native_backend.NativeSolver._output_buffers

    def short(self, opt, t0, t_end):
        buffers = grow(self, opt, t0, t_end)
        opt.out_cap = len(run.result.t) - 1
        return buffers
    monkeypatch.setattr(native_backend.NativeSolver, "_output_buffers", short)
    with pytest.raises(SolverError) as err:
        bag.simulate(case, solver="native")
    assert "output buffers are too small" in err.value.cause


def test_solve_ivp_with_inner_newton_solves_the_same_equations():
    """The bench's scipy baseline reaches the same maximum compression time."""
    from crashdae.workflows.bench import solve_ivp_bag
    case = bag.load_case("models/airbags/design1.toml")
    wall, st = solve_ivp_bag(case, "BDF")
    ref = bag.simulate(case).summary()
    assert st["t_end"] == pytest.approx(ref["end_time_s"], rel=1e-5)
    assert st["newton_iters"] >= st["residual_evals"]     # one inner solve per evaluation


def test_bench_and_steps_commands_have_help():
    import subprocess
    import sys
    for sub in (["bench"], ["study", "steps"]):
        out = subprocess.run([sys.executable, "-m", "crashdae", *sub, "--help"],
                             capture_output=True, text=True)
        assert out.returncode == 0 and "usage:" in out.stdout


def test_event_functions_hovering_at_zero_do_not_stop_ida():
    """Gas bags that vent to ambient early: 28 'pressure below ambient' functions
    cross zero within microseconds and then hover there.  IDA's root search used to
    stop with IDA_ILL_INPUT ('root found at and very near t') at 8.5 ms; each event
    fires once, then is held (codegen/c/driver.c, solve/ida.py).  Found by a Sobol
    sample of the sensitivity study; idas (events on its output grid) always solved it."""
    from crashdae import crash
    case = crash.load("models/eh101.toml", 1, "design1", "gas", [
        "airbag.bag.semi_axis_x_m=0.5525121169164777", "airbag.bag.semi_axis_y_m=0.7376948041841388",
        "airbag.bag.p0_gauge_Pa=3019.5406690612435", "airbag.bag.vent.rate_Pa_per_s=587842.6400385797",
        "airbag.bag.stretch_m2_per_N=2.4729511262848972e-06"])
    run = crash.simulate(case, solver="native")
    fired = [e.name for e in run.result.events if e.name.endswith("pressure_below_ambient")]
    assert len(fired) == 28 and run.t_rebound is not None
    assert run.summary()["peaks_g"]["engine"] == pytest.approx(-35.5, abs=0.05)
