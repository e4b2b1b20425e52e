"""Forward sensitivities against central differences of full runs, and the two
backends against each other.

Bound: 1% (issue 9).  Both the sensitivity runs and the difference runs use tight
tolerances (bag rtol 1e-11, crash rtol 1e-9) so that solver noise in the
differences, about rtol |R| / h, stays far below it; the step is h = 1e-4 |p|.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from crashdae import crash
from crashdae.cases import eh101 as aircraft
from crashdae import bag
from crashdae.app.cli import main
from crashdae.solve.forward import sensitivity_system
from crashdae.workflows.sensitivity import sensitivities

FD_BOUND = 0.01
REL_STEP = 1e-4


def _fd_bag(prm, value, rtol, atol):
    out = []
    for sign in (1, -1):
        case = bag.load_case("models/airbags/design1.toml",
                             [f"{prm}={value + sign * REL_STEP * abs(value)!r}"])
        out.append(sensitivities(case, [prm], rtol=rtol, atol=atol))
    return out


def test_bag_all_default_parameters_match_central_differences():
    rtol, atol = 1e-11, 1e-13
    sens = sensitivities(bag.load_case("models/airbags/design1.toml"), rtol=rtol, atol=atol)
    assert len(sens.parameters) == 5
    worst = 0.0
    for prm in sens.parameters:
        v = sens.values[prm]
        plus, minus = _fd_bag(prm, v, rtol, atol)
        for key, d in sens.results.items():
            if d.value is None:          # the bag did not bottom: no value, no derivative
                assert sens.derivative(key, prm) is None, key
                continue
            fd = (plus.results[key].value - minus.results[key].value) / (2 * REL_STEP * abs(v))
            an = sens.derivative(key, prm)
            err = abs(an - fd) / abs(fd)
            worst = max(worst, err)
            assert err < FD_BOUND, (prm, key, an, fd)
    assert worst > 0


#: crash peaks are parabola vertices through output samples 1e-5 s apart: their
#: sampling error varies as the peak moves across samples, by about 1e-6 of the peak.
#: A step of 1e-4 |p| moves a small-elasticity peak by only 2e-3 g (the pilot with
#: springs, F1[2]: 1.4% off); at 1e-3 |p| it agrees to 0.03%, truncation O(h^2) ~ 1e-6
CRASH_REL_STEP = 1e-3


def _fd_crash(case, model, prm, rtol, atol):
    """Central differences of the crash results by the parameter vector (list entries too)."""
    from crashdae.solve import plan_solver
    plan = crash.plan(case, model, rtol, atol)
    backend = plan_solver("native", model, plan)
    p = case.parameters(model)
    j = model.param_names.index(prm)
    h = CRASH_REL_STEP * abs(p[j])
    runs = []
    for sign in (1, -1):
        q = p.copy()
        q[j] += sign * h
        runs.append(crash.CrashRun(case, model, backend.solve(q, plan.t_end_s, terminal=set()))
                    .summary())
    return runs, h


GAS = ["airbag.bag.semi_axis_x_m", "airbag.bag.semi_axis_y_m", "airbag.bag.p0_gauge_Pa",
       "airbag.bag.vent.rate_Pa_per_s"]
SPRING = ["airbag.krash_spring.S1_m", "airbag.krash_spring.S3_m", "airbag.krash_spring.F1_N[2]"]


@pytest.mark.parametrize("airbag_model, params", [("gas", GAS), ("spring", SPRING)])
def test_crash_sensitivities_match_central_differences(airbag_model, params):
    rtol, atol = 1e-9, 1e-11
    case = crash.load("models/eh101.toml", test=1, airbags="design1", airbag_model=airbag_model)
    model = aircraft.crash_model(case)
    sens = sensitivities(case, params, rtol=rtol, atol=atol)
    compared = 0
    for prm in params:
        (plus, minus), h = _fd_crash(case, model, prm, rtol, atol)
        for key, read in (("peaks_g.pilot", lambda s: s["peaks_g"]["pilot"]),
                          ("peaks_g.passenger", lambda s: s["peaks_g"]["passenger"]),
                          ("t_rebound_s", lambda s: s["t_rebound_s"]),
                          ("cabin_airbag_peak_N", lambda s: s["cabin_airbag_peak_N"]),
                          ("cabin_airbag_peak_pressure_Pa",
                           lambda s: s["cabin_airbag_peak_pressure_Pa"]),
                          ("occupants.pilot.dri", lambda s: s["occupants"]["pilot"]["dri"]),
                          ("occupants.passenger.lumbar_load_N",
                           lambda s: s["occupants"]["passenger"]["lumbar_load_N"])):
            if read(plus) is None:   # springs: no bag pressure
                assert sens.results[key].value is None
                continue
            an = sens.derivative(key, prm)
            if an is None:           # on the rebound cut: said so, not differentiable
                assert "not differentiable" in sens.results[key].note
                continue
            fd = (read(plus) - read(minus)) / (2 * h)
            assert abs(an - fd) <= FD_BOUND * abs(fd), (prm, key, an, fd)
            compared += 1
    assert compared >= 4 * len(params)


def test_native_and_casadi_forward_sensitivities_agree():
    """CasADi's integrator derivative (idas) cross-checks IDAS's sensitivity module
    (native): both at rtol 1e-8, agreement to 1e-3 (measured: 2.4e-4 at worst)."""
    case = bag.load_case("models/airbags/design2.toml")
    a = sensitivities(case, solver="native")
    b = sensitivities(case, solver="idas")
    for key in a.results:
        for prm in a.parameters:
            x, y = a.derivative(key, prm), b.derivative(key, prm)
            if a.results[key].value is None:      # did not bottom: neither has a number
                assert x is None and y is None, key
                continue
            assert abs(x - y) <= 1e-3 * abs(y), (key, prm, x, y)


def _gas_crash():
    return crash.load("models/eh101.toml", test=1, airbags="design1", airbag_model="gas")


def test_a_sensitivity_run_takes_the_plain_runs_steps():
    """The driver's exact corrector solves each step's (linear) sensitivity system in one
    Newton step on that step's own matrix and never fails, so IDAS takes the plain run's
    steps: a sensitivity run's results are the plain run's, bit for bit (IDAS's corrector,
    iterating on the states' older matrix, failed 53 times on this run and moved 20 of its
    21 values by up to 1e-5).  And the states' residual is evaluated where the plain run
    evaluates it: not once more at each converged step for IDAS's staggered sensitivity
    residual, which reads none (codegen/c/driver.c states_newton_solve; 1,560 evaluations
    of 3,917 before), but once, in IDACalcIC's own staggered step at the initial values."""
    case = _gas_crash()
    sens = sensitivities(case)
    stats = sens.run.result.stats
    assert stats["sens_newton_iters"] == stats["steps"]
    assert stats["sens_newton_conv_fails"] == 0
    plain = crash.simulate(case, solver="native")
    assert plain.result.stats["steps"] == stats["steps"]
    assert stats["residual_evals"] == plain.result.stats["residual_evals"] + 1
    drop = lambda s: {k: v for k, v in s.items() if k != "solver"}
    assert drop(sens.run.summary()) == drop(plain.summary())


def test_the_exact_corrector_agrees_with_idas_own():
    """IDAS's own corrector (kept for `crashdae bench`'s side-by-side ratio) and the exact
    one differ by IDAS's iteration error (its test stops within about rtol) and by the
    steps its failures change, whose integration error in s, not error-tested, is not
    bounded by rtol: at rtol 1e-9 the bound is 1e-6 relative, 1000 rtol (measured: 1.8e-8
    at most, 4.1e-10 the median)."""
    case, params = _gas_crash(), GAS[:2]
    exact = sensitivities(case, params, rtol=1e-9, atol=1e-11)
    idas = sensitivities(case, params, rtol=1e-9, atol=1e-11, corrector="idas")
    assert idas.run.result.stats["sens_newton_iters"] > exact.run.result.stats["steps"]
    compared = []
    for key in exact.results:
        for prm in params:
            a, b = exact.derivative(key, prm), idas.derivative(key, prm)
            if a is None or b is None or b == 0:
                assert a == b, (key, prm)
                continue
            compared.append(abs(a - b) / abs(b))
    assert len(compared) >= 20 and max(compared) <= 1e-6, max(compared)


def test_values_equal_the_run_summary():
    case = crash.load("models/eh101.toml", test=1, airbags="design1", airbag_model="spring")
    sens = sensitivities(case, SPRING)        # the parameter set (compiled once) of the test above
    summary = sens.run.summary()
    for role in ("pilot", "passenger", "engine"):
        assert sens.results[f"peaks_g.{role}"].value == pytest.approx(summary["peaks_g"][role],
                                                                      rel=1e-12)
    # spring peaks sit on the rebound cut: no number, a reason
    assert sens.derivative("peaks_g.passenger", "airbag.krash_spring.S1_m") is None
    assert "rebound cut" in sens.results["peaks_g.passenger"].note
    assert sens.results["oleo_peak_N"].grad is None   # gear up: not defined


def test_cli_sens_json_and_plot(tmp_path, capsys):
    assert main(["sens", "models/airbags/design1.toml", "--json", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    entry = doc["sensitivities"]["bag.semi_axis_y_m"]
    assert entry["value"] == 0.5
    assert entry["d_peak_force_N"] < 0 and entry["d_max_displacement_m"] > 0
    assert set(entry["elasticity"]) >= {"peak_force_N", "max_displacement_m"}     # summary.json's names
    assert (tmp_path / "tornado.png").stat().st_size > 1000
    saved = json.loads((tmp_path / "sensitivities.json").read_text())
    assert saved["sensitivities"].keys() == doc["sensitivities"].keys()


@pytest.mark.parametrize("argv, words", [
    (["--params", "bag.nonsense"], "not a numeric key"),
    (["--params", "simulation.rtol"], "run setting"),
    (["--params", "bag.semi_axis_x_m,bag.semi_axis_x_m"], "named twice"),
    (["--test", "2"], "is for an aircraft"),
])
def test_cli_sens_bad_requests(argv, words, capsys):
    assert main(["sens", "models/airbags/design1.toml", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]


def test_parameter_outside_the_model_has_zero_derivative():
    case = crash.load("models/eh101.toml", test=1, airbags="design1", airbag_model="spring")
    sens = sensitivities(case, ["airbag.bag.p0_gauge_Pa", *SPRING])
    assert "airbag.bag.p0_gauge_Pa" in sens.absent
    assert sens.derivative("peaks_g.pilot", "airbag.bag.p0_gauge_Pa") == 0.0
    assert np.isfinite(sens.derivative("peaks_g.pilot", "airbag.krash_spring.S3_m"))


def test_signal_sensitivities_on_many_points_are_those_of_each_point():
    """solve/forward.py evaluates a signal's derivative on all points in one CasADi
    call; it must give, bitwise, what one call per point gives."""
    case = bag.load_case("models/airbags/design1.toml")
    m = case.model()
    system = sensitivity_system(m, ("bag.p0_gauge_Pa", "bag.semi_axis_y_m", "bag.vent.rate_Pa_per_s"))
    p = case.parameters(m)
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 0.02, 5)
    y = rng.normal(size=(5, m.nx + m.nz))
    s = rng.normal(size=(5, system.ns, m.nx + m.nz))
    names = ("bag.force_N", m.state_names[0], "bag.pressure_gauge_Pa")
    vals, sens = system.signal_sensitivities(names, t, y, s, p)
    fn = system.signal_function(names)
    for k in range(len(t)):
        v, d = fn(t[k], y[k, :m.nx], y[k, m.nx:], p, s[k, :, :m.nx].T, s[k, :, m.nx:].T)
        np.testing.assert_array_equal(vals[k], np.array(v).ravel())
        np.testing.assert_array_equal(sens[k], np.array(d))
