"""The single-bag DAE against analytic results, its energy audit, convergence."""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from crashdae import bag
from crashdae.analysis.energy import energy_audit

#: energy audit bound of the issue: drift <= 1e-6 of the initial kinetic energy
ENERGY_TOL = 1e-6
TIGHT = ["simulation.rtol=1e-8", "simulation.atol=1e-12"]


def audit(run):
    return energy_audit(run.result, run.model.energy_names, "impactor.kinetic_energy_J")


def test_analytic_sealed_unstretched_no_gravity(models):
    """0.5 m u0^2 = int_0^s* F ds with F = (P0 (V0/V_r)^gamma - Pa) A (S = 0, k = 0, g = 0)."""
    case = bag.load_case(models / "airbags" / "design1.toml",
                         ["bag.stretch_m2_per_N=0", "bag.vent.rate_Pa_per_s=0",
                          "environment.gravity_mps2=0"])
    v = case.values()
    X, Y, m, u0 = (v["bag.semi_axis_x_m"], v["bag.semi_axis_y_m"],
                   v["impactor.mass_kg"], v["impactor.velocity_mps"])
    Pa, gam = v["environment.p_atm_Pa"], v["bag.gamma"]
    P0 = Pa + v["bag.p0_gauge_Pa"]
    Vr = lambda s: 2 * np.pi * X**2 * ((Y - s / 2) - (Y - s / 2) ** 3 / (3 * Y**2))
    A = lambda s: np.pi * X**2 * (1 - (Y - s / 2) ** 2 / Y**2)
    F = lambda s: (P0 * (Vr(0) / Vr(s)) ** gam - Pa) * A(s)
    work = lambda s: quad(F, 0, s, epsabs=1e-10, epsrel=1e-13, limit=200)[0]
    s_star = brentq(lambda s: work(s) - 0.5 * m * u0**2, 1e-3 * Y, 1.9 * Y, xtol=1e-14)

    summary = bag.simulate(case).summary()
    assert summary["end_reason"] == "max_compression"
    assert summary["max_displacement_m"] == pytest.approx(s_star, rel=1e-3)
    assert summary["peak_force_N"] == pytest.approx(F(s_star), rel=1e-3)


@pytest.mark.parametrize("name", ["design1", "design2", "design3"])
def test_energy_balance_vented_constant_rate(models, name):
    run = bag.simulate(bag.load_case(models / "airbags" / f"{name}.toml", TIGHT))
    a = audit(run)
    assert a.max_drift <= ENERGY_TOL
    # the vent term is a real part of the balance, not a negligible one
    assert abs(a.terms["bag.vented_energy_J"][-1]) > 100 * ENERGY_TOL * a.reference_J


@pytest.mark.parametrize("path,overrides", [
    ("airbags/design1.toml", ["bag.vent.rate_Pa_per_s=0"]),
    ("impactors/nieboer_fe.toml", []),
])
def test_energy_balance_sealed(models, path, overrides):
    run = bag.simulate(bag.load_case(models / path, TIGHT + overrides))
    a = audit(run)
    assert a.max_drift <= ENERGY_TOL
    assert abs(a.terms["bag.stretch_work_J"][-1]) > 100 * ENERGY_TOL * a.reference_J


def test_energy_balance_orifice_and_porosity(models):
    run = bag.simulate(bag.load_case(models / "airbags" / "design1.toml", TIGHT + [
        "bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.vent.area_m2=0.01",
        "bag.vent.porosity_m3_per_s_Pa=1e-7"]))
    a = audit(run)
    assert run.result["bag.gas_mass_fraction"][-1] < 0.9   # it does vent
    assert a.max_drift <= ENERGY_TOL


def test_linearised_area_breaks_the_balance(models):
    """Eq 9's area is not dV_r/ds of eq 12: the audit exposes it."""
    run = bag.simulate(bag.load_case(models / "airbags" / "design1.toml",
                                     TIGHT + ["bag.area_model='linearised'"]))
    assert audit(run).max_drift > 1e-2


#: stated accuracy of the bag results at the default rtol 1e-8 (relative)
DEFAULT_ACCURACY = 1e-5


@pytest.mark.parametrize("name", ["airbags/design1", "airbags/design3", "impactors/nieboer_fe"])
def test_tolerance_convergence(models, name):
    """Peaks converge in proportion to rtol (IDAS tolerance proportionality).

    Against a rtol 1e-10 reference: at the default rtol 1e-8 the peak force,
    maximum displacement and end time agree to DEFAULT_ACCURACY; from rtol 1e-6
    to 1e-8 the peak-force error falls by a factor 20-500 (ideal: 100).
    """
    path = models / f"{name}.toml"
    run = lambda rtol: bag.simulate(bag.load_case(
        path, [f"simulation.rtol={rtol}", f"simulation.atol={rtol / 100}"])).summary()
    ref, default, loose = run(1e-10), run(1e-8), run(1e-6)
    err = lambda s, key: abs(s[key] / ref[key] - 1)
    for key in ("peak_force_N", "max_displacement_m", "end_time_s"):
        assert err(default, key) <= DEFAULT_ACCURACY, key
    ratio = err(loose, "peak_force_N") / err(default, "peak_force_N")
    assert 20 <= ratio <= 500
    assert loose["solver"]["steps"] < default["solver"]["steps"] < ref["solver"]["steps"]


def test_event_located_to_microsecond(models):
    """At the located maximum compression v = 0 up to |v/a| <= 1e-6 s."""
    run = bag.simulate(bag.load_case(models / "airbags" / "design1.toml"))
    r = run.result
    assert r.end_reason == "max_compression"
    v_end = r["velocity_mps"][-1]
    a_end = r["accel_mps2"][-1]
    assert abs(v_end / a_end) < 1e-6


def test_stretch_constraint_and_initial_state(models):
    case = bag.load_case(models / "airbags" / "design1.toml")
    run = bag.simulate(case)
    r, v = run.result, case.values()
    X, Y, S = v["bag.semi_axis_x_m"], v["bag.semi_axis_y_m"], v["bag.stretch_m2_per_N"]
    Vr = lambda s: 2 * np.pi * X**2 * ((Y - s / 2) - (Y - s / 2) ** 3 / (3 * Y**2))
    # V0 = V_r(0) (1 + S p0): consistent initial values, computed
    assert r["bag.volume_m3"][0] == pytest.approx(Vr(0) * (1 + S * v["bag.p0_gauge_Pa"]), rel=1e-12)
    assert r["bag.pressure_gauge_Pa"][0] == pytest.approx(v["bag.p0_gauge_Pa"], rel=1e-10)
    # eq 14 holds along the trajectory
    s = r["displacement_m"]
    # eq 14 holds along the trajectory, to IDAS's Newton tolerance (~ rtol 1e-8)
    np.testing.assert_allclose(r["bag.volume_m3"], Vr(s) * (1 + S * r["bag.pressure_gauge_Pa"]),
                               rtol=1e-7)


def test_sealed_bag_rebounds_and_leaves(models):
    """Without max-compression stop a sealed bag throws the impactor back (s < 0)."""
    run = bag.simulate(bag.load_case(models / "impactors" / "nieboer_exp.toml",
                                     ["simulation.stop_at_max_compression=false"]))
    r = run.result
    assert r.end_reason == "bag_left"
    assert r.event_time("max_compression") < r.t_end
    # nearly elastic: exit speed close to the entry speed (stretch path work is lost)
    assert -r["velocity_mps"][-1] == pytest.approx(4.70, rel=0.05)
