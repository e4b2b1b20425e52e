"""The calibration targets (issue 10) are computed on real runs and read as stated."""
import numpy as np
import pytest

from crashdae import crash
from crashdae.workflows.calibration.targets import PEAK_TARGETS, TEST3, TimelineTarget, peak_values, gear_timeline_values


@pytest.fixture(scope="module")
def runs():
    return {t: crash.simulate(crash.load("models/eh101.toml", t, "none"), solver="native")
            for t in (1, 2, 3)}


def test_six_peak_targets_are_the_no_airbag_rows_of_tables_6_and_7(runs):
    assert PEAK_TARGETS[(1, "pilot")] == -71 and PEAK_TARGETS[(2, "passenger")] == -225
    values = peak_values(runs)
    assert len(values) == 6
    for (test, role), v in values.items():
        assert v["value"] == runs[test].summary()["peaks_g"][role]
        assert v["deviation"] == pytest.approx(v["value"] / v["paper"] - 1)
        assert isinstance(v["on_cut"], bool)


def test_gear_timeline_values_are_measured(runs):
    values = gear_timeline_values(runs[3], runs[2])
    assert set(values) == {t.key for t in TEST3}
    assert all(v is not None and np.isfinite(v) for v in values.values())
    r = runs[3].result
    load = np.asarray(r["oleo_force_total_N"])
    # the parabola through the three samples around the maximum moves it by < one step
    assert abs(values["oleo_peak_time_s"] - r.t[int(np.argmax(load))]) <= r.t[1] - r.t[0]
    assert 0 <= values["oleo_onset_s"] < values["oleo_peak_time_s"]


def test_one_sided_targets_count_only_excess():
    tgt = TimelineTarget("x", "", 0.0, 0.02, "s", one_sided=True)
    assert tgt.met(-0.5) and tgt.met(0.02) and not tgt.met(0.021) and not tgt.met(None)
    two = TimelineTarget("y", "", 0.09, 0.01, "s")
    assert two.met(0.081) and not two.met(0.079) and two.deviation(0.1) == pytest.approx(0.01)
