"""KRASH spring breakpoints vs the paper's Tables 2-4."""
import numpy as np
import pytest

from crashdae import bag
from crashdae.analysis.springfit import fit_krash_spring
from crashdae.app.study.bag_validation import spring_comparison

#: the issue's bound: forces at the paper's S1, S3 within 10% of F1, F2
TABLE_TOL = 0.10


@pytest.mark.parametrize("name", ["design1", "design2", "design3"])
def test_forces_at_paper_breakpoints(models, name):
    run = bag.simulate(bag.load_case(models / "airbags" / f"{name}.toml"))
    rows = spring_comparison(run, 1)
    paper = rows["paper"]
    assert rows["force_at_paper_S1_N"] == pytest.approx(paper["F1_N"], rel=TABLE_TOL)
    assert rows["force_at_paper_S3_N"] == pytest.approx(paper["F2_N"], rel=TABLE_TOL)
    # the fitted breakpoints land near the paper's (the fit is not given them)
    assert rows["fit"]["S1_m"] == pytest.approx(paper["S1_m"], rel=0.05)
    assert rows["fit"]["S3_m"] == pytest.approx(paper["S3_m"], rel=0.05)


@pytest.mark.parametrize("n", [2, 3])
def test_split_springs_scale_with_count(models, n):
    run = bag.simulate(bag.load_case(models / "airbags" / "design1.toml"))
    one, split = spring_comparison(run, 1), spring_comparison(run, n)
    assert split["fit"]["F2_N"] == pytest.approx(one["fit"]["F2_N"] / n, rel=1e-12)
    assert split["fit"]["S3_m"] == one["fit"]["S3_m"]
    # and the paper's columns scale the same way (Table 2: 145.6 / 72.83 / 48.55 kN)
    assert split["paper"]["F2_N"] == pytest.approx(one["paper"]["F2_N"] / n, rel=0.01)


def test_exact_area_reproduces_tables_better_than_eq9(models):
    """Design note claim, checked: eq 9's linearised area misses Table 2 by > 10%."""
    devs = {}
    for area in ("exact", "linearised"):
        run = bag.simulate(bag.load_case(models / "airbags" / "design1.toml",
                                         [f"bag.area_model='{area}'"]))
        rows = spring_comparison(run, 1)
        devs[area] = max(abs(rows["force_at_paper_S1_N"] / rows["paper"]["F1_N"] - 1),
                         abs(rows["force_at_paper_S3_N"] / rows["paper"]["F2_N"] - 1))
    assert devs["exact"] < TABLE_TOL < devs["linearised"]


def test_fit_recovers_a_piecewise_linear_curve():
    s = np.linspace(0, 1, 4001)
    truth = np.interp(s, [0, 0.3, 0.7], [0, 10e3, 90e3]) + np.where(s > 0.7, 500e3 * (s - 0.7), 0)
    fit = fit_krash_spring(s, truth)
    assert fit.S1_m == pytest.approx(0.3, abs=1e-3)
    assert fit.S3_m == pytest.approx(0.7, abs=1e-3)
    assert fit.Kx_N_per_m == pytest.approx(500e3, rel=1e-3)
    assert fit.rms_error_N < 1e-3 * truth.max()
