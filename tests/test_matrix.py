"""Every backend on every shipped crash case (crashdae/app/study/matrix.py; the full
matrix to the end of every run is `crashdae study matrix`).  Here: all 70 cases to
2 ms on idas, the compiled and fixed-step backends on the structure with every
component (gear down, gas bags, stroking seats), and the case IDA used to fail."""
import pytest

from crashdae.app.study import matrix

SHORT_S = 0.002


def test_the_matrix_holds_every_shipped_case():
    keys = matrix.matrix_cases()
    assert len(keys) == len(matrix.SCENARIOS) * 7 * 2 == len(set(keys)) == 70


def test_every_shipped_crash_case_runs_on_idas():
    bad = {}
    for key in matrix.matrix_cases():
        r = matrix.run_one((key, "idas", SHORT_S))
        if r["status"] != "ok" or r["end"] != "t_end" or r["end_s"] != pytest.approx(SHORT_S):
            bad[key] = r
    assert not bad, bad


@pytest.mark.parametrize("backend", ["native", "ida", "fixed"])
def test_the_full_structure_runs_on_every_backend(backend):
    key = ("test 3", "design1", "gas", "stroking")
    r = matrix.run_one((key, backend, 0.01))
    assert r["status"] == "ok" and r["end"] == "t_end", r
    report = matrix.report({(key, b): r for b in matrix.BACKENDS}, quick=True)
    assert "4 runs: 4 ended, 0 failed, 0 refused" in report


def test_ida_passes_where_it_used_to_fail():
    """Test 3 with design 1 gas bags: IDA failed at t = 0.047 s (convergence test
    failures) when a trial step's residual was not finite and the Python backend did
    not tell IDA to retry a shorter step, as the C driver does."""
    r = matrix.run_one((("test 3", "design1", "gas", "rigid"), "ida", 0.06))
    assert r["status"] == "ok" and r["end_s"] == pytest.approx(0.06), r
