"""The EH101 crash model against the paper (calibration and predictions), its
energy audit, and independence of regularisation scales and the output grid."""
from functools import lru_cache

import numpy as np
import pytest

from crashdae import crash
from crashdae.analysis.peaks import SETTLED_REL, still_rising
from crashdae.app.study.paper import PAPER, REGULARISATION_KEYS, ROLES, SOLVER

#: issue bounds
CALIBRATION_TOL = 0.10        # the six no-airbag peaks of Tables 6-7 (issue 10)
ENERGY_TOL = 1e-4             # energy balance drift / initial kinetic energy
REGULARISATION_TOL = 0.01     # peaks vs regularisation scale x0.5 / x2
GRID_TOL = 0.005              # peaks vs a 2x finer output grid


@lru_cache(maxsize=None)
def summary(test, airbags="none", model="spring", overrides=()):
    """On the backend of the paper study (study/paper.py SOLVER), whose tables these
    claims are read from."""
    return crash.simulate(crash.load("models/eh101.toml", test, airbags, model,
                                     list(overrides)), SOLVER).summary()


@pytest.mark.parametrize("test", [1, 2])
def test_calibrated_no_airbag_peaks(test):
    """The shipped calibration (docs/calibration/report.md) meets its peak targets."""
    peaks = summary(test)["peaks_g"]
    for j, role in enumerate(ROLES):
        assert peaks[role] == pytest.approx(PAPER[test]["none"][j], rel=CALIBRATION_TOL)


@pytest.mark.parametrize("test", [1, 2])
def test_design2_gives_the_lowest_peaks_spring(test):
    """Paper: design 2 (1.5 m bags) is best at every point in tests 1 and 2."""
    peaks = {d: summary(test, d)["peaks_g"] for d in ("design1", "design2", "design3")}
    for role in ROLES:
        assert peaks["design2"][role] > max(peaks["design1"][role], peaks["design3"][role])


def test_design2_response_lags_in_test3():
    """Paper: with the gear down, design 2 responds about 0.03 s later."""
    t1 = summary(3, "design1")["t_peak_s"]["passenger"]
    t2 = summary(3, "design2")["t_peak_s"]["passenger"]
    assert 0.01 < t2 - t1 < 0.06


@pytest.mark.parametrize("case", [(1, "none", "spring"), (3, "none", "spring"),
                                  (1, "design1", "spring"), (1, "design3", "gas")])
def test_energy_balance_closes(case):
    s = summary(*case)
    assert s["energy"]["max_drift_rel"] <= ENERGY_TOL
    # every element class of the case takes part in the balance
    final = s["energy"]["final_J"]
    expected = {"beam_elastic_J", "beam_damping_dissipated_J", "lift_potential_J"}
    if case[1] != "none":
        expected.add("airbag_spring_absorbed_J" if case[2] == "spring" else
                     "bag[u9].gas_internal_energy_J")
    if case[0] == 3:
        expected.add("gear_absorbed_J")
    assert expected <= set(final)


def test_peaks_do_not_depend_on_regularisation_scales():
    from crashdae.cases.eh101 import load_aircraft
    base = load_aircraft("models/eh101.toml")
    ref = summary(3)["peaks_g"]
    for factor in (0.5, 2.0):
        over = tuple(f"{k}={base[k] * factor}" for k in REGULARISATION_KEYS)
        peaks = summary(3, overrides=over)["peaks_g"]
        for role in ROLES:
            assert peaks[role] == pytest.approx(ref[role], rel=REGULARISATION_TOL)


def test_peaks_do_not_depend_on_output_grid():
    ref = summary(1)["peaks_g"]
    fine = summary(1, overrides=("scenario.output_step_s=5e-6",))["peaks_g"]
    for role in ROLES:
        assert fine[role] == pytest.approx(ref[role], rel=GRID_TOL)


def test_rebound_cuts_the_peak_window():
    s = summary(1, "design1")
    assert 0 < s["t_rebound_s"] < 0.25
    assert all(t <= s["t_rebound_s"] + 1e-12 for t in s["t_peak_s"].values())


@pytest.mark.parametrize("test", [1, 2])
def test_peaks_say_whether_they_lie_on_the_rebound_cut(test):
    """A wider window can only deepen a minimum; a peak on the cut is the last sample
    before rebound, and where its signal turns lies after the cut and deeper."""
    s = summary(test)
    cut = s["peak_cut"]
    assert cut["shift_s"] == crash.CUT_SHIFT_S
    on_cut = [role for role in ROLES if cut[role]["on_cut"]]
    assert "engine" in on_cut                    # tests 1-2 without airbags (issue 10)
    for role in ROLES:
        c, peak = cut[role], s["peaks_g"][role]
        assert c["plus_shift_g"] <= peak + 1e-9 <= c["minus_shift_g"] + 2e-9
        if c["on_cut"]:
            assert c["own_peak_t_s"] > s["t_rebound_s"] and c["own_peak_g"] < peak
            assert c["plus_shift_g"] < peak           # still deepening after the cut
        else:
            assert c["own_peak_g"] is None
            assert s["t_peak_s"][role] < s["t_rebound_s"]


def test_a_criterion_is_still_rising_if_its_maximum_grew_in_the_last_window():
    """analysis/peaks.py: still_rising: growth above SETTLED_REL in the last SETTLED_WINDOW_S."""
    t = np.linspace(0, 0.1, 1001)
    assert still_rising(t, t)                                        # rising to the end
    assert not still_rising(t, np.sin(np.pi * t / 0.05))            # peaked at 25 ms
    # levelling off at 0.09 s (the window's start) plus half / twice the bound
    assert not still_rising(t, np.minimum(t, 0.09 * (1 + 0.5 * SETTLED_REL)))
    assert still_rising(t, np.minimum(t, 0.09 * (1 + 2 * SETTLED_REL)))


def test_a_crash_cut_short_flags_the_criteria_still_changing():
    run = crash.simulate(crash.load("models/eh101.toml", 1, "design2", seats="stroking",
                                    overrides=["scenario.t_end_s=0.06"]), solver="native")
    changing = run.summary()["still_changing_at_end"]
    assert "occupants.pilot.dri" in changing and "occupants.pilot.stroke_used_m" in changing
    assert "still changing in the last 10 ms" in run.describe()


def test_every_peak_is_labelled_with_its_window():
    """summary.json's windows and the terminal say which peaks are read before rebound
    (the paper's) and which over the whole run (the occupants')."""
    run = crash.simulate(crash.load("models/eh101.toml", 1, "design1", "gas",
                                    ["scenario.t_end_s=0.12"]), solver="native")
    windows = run.summary()["windows"]
    for group in ("peaks_g", "filtered_peaks_g.CFC60", "filtered_peaks_g.CFC180"):
        assert windows[group] == "before rebound", group
    for occ in ("pilot", "passenger"):
        assert windows[f"occupants.{occ}.peak_g"] == "whole run"
        assert windows[f"occupants.{occ}.peak_to_rebound_g"] == "before rebound"
    text = run.describe()
    assert "before rebound at 0.10" in text and "over the whole run" in text
