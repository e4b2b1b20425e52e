"""Every backend on every shipped crash case (crashdae/app/study/matrix.py; the full
matrix, 70 cases x 4 backends to the end of every run, is `crashdae study matrix`).
Here: all 70 cases load, every model structure runs to 2 ms on idas, the compiled and
fixed-step backends run the structure with every component (gear down, gas bags,
stroking seats), and IDA runs the case it used to fail on past the old failure."""
import pytest

from crashdae.app.study import matrix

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


def test_ida_passes_where_it_used_to_fail():
    """Test 3 with design 1 gas bags: IDA failed at t = 0.047 s when the right main
    gear's failure fraction, a rounding error below zero, grew as exp(t / tau_f) to
    -1.7e11 (components/gear.py now counts damage >= 0 only)."""
    r = matrix.run_one((("test 3", "design1", "gas", "rigid"), "ida", 0.06))
    assert r["status"] == "ok" and r["end_s"] == pytest.approx(0.06), r
