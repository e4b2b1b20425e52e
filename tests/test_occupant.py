"""The DRI spine (crashdae/components/spine.py) against its own analytic solution (issue 12).

The spine is linear, so its exact response to a rectangular or half-sine pulse is a
matrix exponential: the state [X, X'] (with, for the half-sine, the pulse itself as
an undamped oscillator [s, c]) advanced exactly, during the pulse and after it.  The
maximum of X on a 1e-6 s grid is within 1e-8 of the true maximum; the bound of the
issue is 1%.  The short-pulse limit DRI = 3.96 dv (dv in m/s) is the same solution for
an impulse (3.96 = omega e^-(zeta/sqrt(1-zeta^2)) atan(sqrt(1-zeta^2)/zeta) / g).
"""
import math

from pathlib import Path

import numpy as np
import pytest

from crashdae.components.spine import G_DRI, OMEGA_RAD_S as W, ZETA
from crashdae.workflows.occupant import exact_pulse_dri as exact_dri, pulse_dri

ROOT = Path(__file__).resolve().parents[1]
BOUND = 0.01


@pytest.mark.parametrize("shape, amplitude_g, duration_s", [
    ("half_sine", 20.0, 0.05), ("half_sine", 40.0, 0.02), ("half_sine", 15.0, 0.1),
    ("rectangular", 10.0, 0.05), ("rectangular", 25.0, 0.01)])
def test_dri_matches_the_exact_solution(shape, amplitude_g, duration_s):
    got, want = pulse_dri(shape, amplitude_g, duration_s), exact_dri(shape, amplitude_g, duration_s)
    assert got == pytest.approx(want, rel=BOUND)
    assert got == pytest.approx(want, rel=1e-5)      # what IDAS at rtol 1e-10 achieves


def test_short_pulse_limit_is_3_96_dv():
    """0.5 ms at 100 g: dv = 0.49 m/s, a pulse 1/50 of the spine's quarter period."""
    dv = 100.0 * G_DRI * 0.0005
    factor = W * math.exp(-ZETA / math.sqrt(1 - ZETA ** 2)
                          * math.atan(math.sqrt(1 - ZETA ** 2) / ZETA)) / G_DRI
    assert factor == pytest.approx(3.96, abs=5e-3)
    assert pulse_dri("rectangular", 100.0, 0.0005) == pytest.approx(3.96 * dv, rel=BOUND)


@pytest.mark.parametrize("gear", ["up", "down"])
def test_the_requirement_crash_scenarios_load(gear):
    """13 m/s onto flat ground (Def Stan 00-970 as the paper quotes it), gear up and down."""
    import warnings
    from crashdae import crash
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # inside every checked range
        case = crash.load(str(ROOT / "models" / "eh101.toml"),
                          str(ROOT / "models" / "scenarios" / f"requirement_gear_{gear}.toml"))
    assert case.scenario["scenario.velocity_mps"] == 13.0 and case.scenario["scenario.gear"] == gear


# -- the stroking seat (crashdae/components/seat.py) on a floor pulse -----------------------
def exact_stroke(peak_g, duration_s, limit_load, mass, elastic_deflection):
    """Elastic-perfectly-plastic absorber on a rectangular floor pulse, exactly: the
    elastic phase (an oscillator under constant A) until the force reaches F_L, then
    constant relative deceleration A - F_L/m during the pulse and F_L/m after it."""
    A, a = peak_g * G_DRI, limit_load / mass
    w = math.sqrt(limit_load / elastic_deflection / mass)
    t1 = math.acos(1 - a / A) / w
    d1, v1 = A / w ** 2 * (1 - math.cos(w * t1)), A / w * math.sin(w * t1)
    d_end = d1 + v1 * (duration_s - t1) + (A - a) * (duration_s - t1) ** 2 / 2
    v_end = v1 + (A - a) * (duration_s - t1)
    return d_end + v_end ** 2 / (2 * a)


@pytest.mark.parametrize("elastic_deflection", [2e-3, 5e-3])
def test_seat_stroke_matches_the_exact_elastic_plastic_solution(elastic_deflection):
    """30 g for 30 ms on a 90 kg seat limited at 12 kN: the stroke within 1e-6 (100x the
    solver's rtol 1e-8: the permanent set's relaxation, 1e-5 s, delays the switch at the
    stroke's end; 4e-8 measured), the plateau at F_L / m."""
    from crashdae.workflows.occupant import seat_test
    r = seat_test("rectangular", 30.0, 0.03, {"seat.elastic_deflection_m": elastic_deflection})
    want = exact_stroke(30.0, 0.03, 12e3, 90.0, elastic_deflection)
    assert r["seat.stroke_used_m"].max() == pytest.approx(want, rel=1e-6)
    assert r["seat_accel_g"].max() == pytest.approx(12e3 / 90.0 / G_DRI, rel=1e-5)
    energy = sum(r[n] for n in ("seat.relative_kinetic_J", "seat.absorber_work_J",
                                "seat.pulse_work_J"))
    assert np.max(np.abs(energy - energy[0])) < 1e-6 * r["seat.absorber_work_J"].max()


def test_a_seat_that_runs_out_of_stroke_bottoms_and_says_so():
    from crashdae.workflows.occupant import seat_test
    r = seat_test("rectangular", 30.0, 0.03, {"seat.stroke_m": 0.1})
    assert r["seat.stroke_margin_m"].min() < 0                   # stroke used up
    assert r["seat_accel_g"].max() > 2 * 12e3 / 90.0 / G_DRI     # the bottoming spike


def test_the_stroking_seat_lowers_the_dri_of_a_floor_pulse():
    """The same 30 g, 30 ms floor pulse: a rigid seat passes it to the spine whole."""
    from crashdae.workflows.occupant import seat_test
    stroking = seat_test("rectangular", 30.0, 0.03)["occupant_dri"].max()
    rigid = pulse_dri("rectangular", 30.0, 0.03)
    assert stroking < 0.8 * rigid


# -- durations above levels (crashdae/analysis/tolerance.py) ---------------------------
def test_time_above_a_level_of_a_half_sine_is_exact():
    """A half-sine of 40 g over 50 ms is above L for T (1 - 2 asin(L/A) / pi)."""
    from crashdae.analysis.tolerance import time_above
    t = np.arange(0.0, 0.08, 1e-5)
    a = np.where(t < 0.05, -40.0 * np.sin(np.pi * t / 0.05), 0.0)   # the paper's sign
    for level in (10.0, 25.0, 39.0):
        want = 0.05 * (1 - 2 * math.asin(level / 40.0) / math.pi)
        total, longest = time_above(t, a, level)
        assert total == pytest.approx(want, rel=1e-4) and longest == total
    assert time_above(t, a, 41.0)[0] == 0.0


def test_time_above_counts_every_excursion_and_the_longest():
    from crashdae.analysis.tolerance import time_above
    t = np.linspace(0.0, 1.0, 100001)
    a = np.where((t > 0.1) & (t < 0.2) | (t > 0.5) & (t < 0.8), 30.0, 0.0)
    total, longest = time_above(t, a, 25.0)
    assert total == pytest.approx(0.4, abs=1e-4) and longest == pytest.approx(0.3, abs=1e-4)


# -- occupants in the crash model (crashdae/cases/eh101/assemble.py) --------------------------------
@pytest.fixture(scope="module")
def stroking_run():
    from crashdae import crash
    return crash.simulate(crash.load(str(ROOT / "models" / "eh101.toml"), 1, seats="stroking"))


def test_the_crash_dri_is_the_spine_driven_by_the_recorded_seat_pan(stroking_run):
    """DRI(t) of the model against scipy's exact linear filter of the recorded seat-pan
    acceleration: within 1e-4 of its maximum (the input is linear between 1e-5 s
    samples, (omega_b dt)^2 / 12 ~ 2e-6 for the bottoming spike's 534 rad/s; the
    solver's rtol 1e-6)."""
    from scipy.signal import lsim
    r = stroking_run.result
    for occ in ("pilot", "passenger"):
        headward = -r[f"{occ}_seat_accel_g"] * 9.80665
        spine = ([[0.0, 1.0], [-W ** 2, -2 * ZETA * W]], [[0.0], [1.0]], [[W ** 2 / G_DRI, 0.0]],
                 [[0.0]])
        _, dri, _ = lsim(spine, headward, r.t)
        assert np.max(np.abs(dri - r[f"{occ}_dri"])) < 1e-4 * np.max(dri), occ


def test_stroking_seats_start_at_rest_and_close_the_energy_audit(stroking_run):
    """At t = 0 the absorbers carry their buckets' weight exactly (no seat-pan pulse
    before the floor moves); the audit, absorbers' work included, closes within the
    issue's 1e-4 of the initial kinetic energy."""
    r, s = stroking_run.result, stroking_run.summary()
    for occ in ("pilot", "passenger"):
        assert abs(r[f"{occ}_seat_accel_g"][0]) < 1e-9
        o = s["occupants"][occ]
        assert o["bottomed"] == (o["stroke_margin_m"] < 0)
        assert o["stroke_used_m"] == pytest.approx(0.305 - o["stroke_margin_m"], rel=1e-12)
    assert s["energy"]["max_drift_rel"] < 1e-4
    assert s["energy"]["final_J"]["seat_absorbed_J"] > 0


def test_rigid_seats_pass_the_node_acceleration_to_the_spine():
    from crashdae import crash
    run = crash.simulate(crash.load(str(ROOT / "models" / "eh101.toml"), 1,
                                    overrides=["scenario.t_end_s=0.03"]))
    r, occupants = run.result, run.summary()["occupants"]
    for occ in ("pilot", "passenger"):
        assert np.array_equal(r[f"{occ}_seat_accel_g"], r[f"{occ}_accel_g"])
        assert occupants[occ]["stroke_used_m"] is None and occupants[occ]["seat"] == "rigid"
