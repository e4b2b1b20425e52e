"""Every backend on every shipped crash case (crashdae/app/study/matrix.py; the full
matrix, 70 cases x 4 backends to the end of every run, is `crashdae study matrix`).
Here: all 70 cases load, every model structure runs to 2 ms on idas, the compiled and
fixed-step backends run the structure with every component (gear down, gas bags,
stroking seats), and IDA agrees with IDAS on the cases it used to get wrong."""
import numpy as np
import pytest

from crashdae.app.study import matrix
from crashdae.components.gear import FAILURE_ONSET
from crashdae.workflows.run import simulate

SHORT_S = 0.002


def test_the_matrix_holds_every_shipped_case_and_each_loads():
    keys = matrix.matrix_cases()
    assert len(keys) == len(matrix.SCENARIOS) * 7 * 2 == len(set(keys)) == 70
    structures = {matrix.load(key).structure_key() for key in keys}
    assert len(structures) == 2 * 3 * 2          # gear up/down x none/spring/gas x seats


def test_every_model_structure_runs_on_idas():
    picked = matrix.structures()
    assert len(picked) == 12
    bad = {}
    for key in picked:
        r = matrix.run_one((key, "idas", SHORT_S))
        if r["status"] != "ok" or r["end"] != "t_end" or r["end_s"] != pytest.approx(SHORT_S):
            bad[key] = r
    assert not bad, bad


@pytest.mark.parametrize("backend", ["native", "ida", "fixed"])
def test_the_full_structure_runs_on_every_backend(backend):
    key = ("test 3", "design1", "gas", "stroking")
    r = matrix.run_one((key, backend, 0.01))
    assert r["status"] == "ok" and r["end"] == "t_end", r
    report = matrix.report({(key, backend): r}, quick=True)
    assert "1 runs: 1 ended, 0 failed, 0 refused" in report and "## test 3" in report


def test_the_report_marks_a_run_whose_peaks_are_off_from_idas():
    """Ending is not agreeing: IDA's old run of test 3 with design 1 springs ended with
    the passenger at -61.0 g against IDAS's -69.9 g."""
    key = ("test 3", "design1", "spring", "rigid")
    run = lambda backend, passenger: {"key": key, "backend": backend, "status": "ok",
                                      "end": "t_end", "end_s": 0.25, "wall_s": 1.0,
                                      "peaks_g": {"pilot": -59.7, "passenger": passenger}}
    results = {(key, "idas"): run("idas", -69.9), (key, "ida"): run("ida", -61.0),
               (key, "native"): run("native", -69.9 * (1 + 0.9 * matrix.PEAK_BOUND))}
    text = matrix.report(results, quick=False)
    assert "2 runs compared, 1 off by more than 1%, the largest deviation 12.7325%" in text
    assert "-59.7 g, **12.7325% off** (1 s)" in text and "-59.7 g, 0.9000% (1 s)" in text


@pytest.mark.parametrize("airbag_model", ["spring", "gas"])
def test_ida_agrees_with_idas_on_test_3_with_airbags(airbag_model):
    """Test 3 with design 1 bags to 60 ms, past where IDA's intact main legs used to
    fail: a rounding error in a leg's failure fraction grew as exp(t / tau_f), below
    zero to -1.7e11 (gas bags: IDA stopped at 47 ms) and above zero from 2.8e-18 at
    47.3 ms (springs: the left main oleo force fell to 0 within 0.3 ms, 32% of the
    passenger's largest acceleration off).  components/gear.py now propagates damage
    above FAILURE_ONSET only.  Bound: 1e-3 of each signal's largest value, the export
    comparison's bound for two adaptive solvers at rtol 1e-6 (measured: 4e-5)."""
    key = ("test 3", "design1", airbag_model, "rigid")
    case = matrix.load(key, 0.06)
    runs = {b: simulate(case, solver=b).result for b in ("idas", "ida")}
    assert runs["ida"].t_end == pytest.approx(0.06)
    for signal in ("pilot_accel_g", "passenger_accel_g", "gear.main_left.oleo_force_N",
                   "gear.main_right.oleo_force_N"):
        ref, got = runs["idas"][signal], runs["ida"][signal]
        assert np.abs(got - ref).max() <= 1e-3 * np.abs(ref).max(), signal
    for leg in ("main_left", "main_right", "nose"):
        damage = runs["ida"].states[f"gear.{leg}.failure_fraction"]
        assert np.abs(damage).max() < FAILURE_ONSET, leg
