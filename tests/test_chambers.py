"""Chambers of issue 20: the anti-bottoming bag inside the main bag (sealed, or joined
to it by a passage orifice) and two communicating chambers (components/chamber.py)."""
import numpy as np
import pytest

from crashdae import bag
from crashdae.analysis.energy import energy_audit
from crashdae.app.cli import main
from crashdae.components import chamber, vent
from crashdae.core.dae import DAE
from crashdae.solve.idas import IdasSolver
from conftest import assert_forward_matches_central_differences

GAMMA, PA = 1.4, 101325.0
#: an anti-bottoming bag in design 1 (X 0.6 m, Y 0.5 m): 0.5 m wide, 0.3 m high, 30 kPa,
#: stiffer fabric than the main bag's
INNER = ["bag.anti_bottoming.semi_axis_x_m=0.5", "bag.anti_bottoming.semi_axis_y_m=0.15",
         "bag.anti_bottoming.p0_gauge_Pa=30000", "bag.anti_bottoming.stretch_m2_per_N=2e-7"]
ORIFICE = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.vent.area_m2=0.05",
           "simulation.stop_at_max_compression=false", "simulation.t_end_s=0.2"]
PASSAGE = ["bag.anti_bottoming.passage_area_m2=0.002"]
#: energy audit bound, as tests/test_landing_bag.py: drift <= 1e-6 of the kinetic energy
ENERGY_TOL = 1e-6


def _merged(*overrides):
    """``key=value`` lists joined, a later value of a key replacing an earlier one."""
    out = {}
    for o in (x for group in overrides for x in group):
        out[o.split("=")[0]] = o
    return list(out.values())


def _case(models, *overrides):
    return bag.load_case(models / "airbags" / "design1.toml", _merged(*overrides))


def _rigid_volume(X, Y, s):
    """V_r(s), paper eqs 10-12, written out again for the closed form."""
    y = Y - s / 2
    return 2 * np.pi * X**2 * (y - y**3 / (3 * Y**2))


def test_the_sealed_anti_bottoming_bag_follows_the_sealed_bag_first_integral(models):
    """No vent, no stretch: the impactor's energy plus both gases' internal energies plus
    the atmosphere's work is constant, so v(x) is known in closed form from the two
    ellipsoids' volumes (main gas V_r(s) - V_ri(s_i), inner V_ri(s_i)).  Within 0.1% (the
    issue's bound), and to ENERGY_TOL of the initial kinetic energy in v^2."""
    case = _case(models, INNER, ["bag.anti_bottoming.semi_axis_y_m=0.35",
                                 "bag.anti_bottoming.stretch_m2_per_N=0", "bag.stretch_m2_per_N=0",
                                 "bag.vent.rate_Pa_per_s=0", "simulation.rtol=1e-10"])
    r = bag.simulate(case).result
    v = case.values_by_key
    m, u0, g = v["impactor.mass_kg"], v["impactor.velocity_mps"], v["environment.gravity_mps2"]
    X, Y, Xi, Yi = (v[k] for k in ("bag.semi_axis_x_m", "bag.semi_axis_y_m",
                                   "bag.anti_bottoming.semi_axis_x_m", "bag.anti_bottoming.semi_axis_y_m"))
    P0, Pi0 = PA + v["bag.p0_gauge_Pa"], PA + v["bag.anti_bottoming.p0_gauge_Pa"]
    x = r["displacement_m"]
    s_i = np.maximum(x - 2 * (Y - Yi), 0)
    Vi, Vi0 = _rigid_volume(Xi, Yi, s_i), _rigid_volume(Xi, Yi, 0)
    V, V0 = _rigid_volume(X, Y, x) - Vi, _rigid_volume(X, Y, 0) - Vi0
    U = (P0 * V0 * (V0 / V) ** (GAMMA - 1) + Pi0 * Vi0 * (Vi0 / Vi) ** (GAMMA - 1)) / (GAMMA - 1)
    U0 = (P0 * V0 + Pi0 * Vi0) / (GAMMA - 1)
    work = U - U0 + PA * (V + Vi - V0 - Vi0)
    v_closed = np.sqrt(np.maximum(u0**2 + 2 * g * x - 2 * work / m, 0))
    assert s_i.max() > 0.5 * 2 * Yi, "the inner bag takes load"
    moving = v_closed > 0.05 * u0
    np.testing.assert_allclose(r["velocity_mps"][moving], v_closed[moving], rtol=1e-3)
    # as an energy balance: within the audit bound of the initial kinetic energy
    assert np.max(np.abs(r["velocity_mps"] ** 2 - v_closed**2)) / u0**2 < ENERGY_TOL


def _two_vessels(Va, Vb, Pa, Pb, T, R, area, cd):
    """Two rigid vessels of air joined by an orifice; each a chamber with inflow."""
    dae = DAE("two vessels")
    out = {}
    for name, V, P0 in (("a", Va, Pa), ("b", Vb, Pb)):
        P = P0 * dae.algebraic(f"{name}.pressure_ratio", 1.0)
        out[name] = chamber.add_chamber(dae, name, P, V, P0, V, P0 * V / (R * T), GAMMA, inflow=True)
        dae.output(f"{name}.pressure_Pa", P)
        dae.output(f"{name}.mass_kg", out[name].mass_fraction * out[name].initial_mass)
        dae.output(f"{name}.energy_J", P * V / (GAMMA - 1))
    a, b = out["a"], out["b"]
    a_to_b, b_to_a = vent.passage_mass_flows(a.pressure, a.density, b.pressure, b.density,
                                             area, cd, GAMMA, 1.0)
    chamber.set_flows(dae, a, a_to_b, [(b_to_a, b.enthalpy)])
    chamber.set_flows(dae, b, b_to_a, [(a_to_b, a.enthalpy)])
    return dae.build()


def test_two_rigid_communicating_chambers_equalise_conserving_mass_and_energy():
    """A 0.1 m^3 vessel at 3 bar into a 0.3 m^3 vessel at 1 bar: total mass and total
    internal energy sum(P V)/(gamma - 1) stay constant to 1e-9 relative (the issue's
    bound; linear invariants hold to the Newton tolerance, the energy to rtol 1e-12), and
    both end at the mixed pressure sum(P V) / sum(V) within 0.1%."""
    Va, Vb, Pa, Pb = 0.1, 0.3, 3 * PA, PA
    model = _two_vessels(Va, Vb, Pa, Pb, 293.15, 287.05, 1e-3, 0.6)
    r = IdasSolver(model, rtol=1e-12, atol=1e-14).solve(model.parameter_vector(), 5.0)
    mass = r["a.mass_kg"] + r["b.mass_kg"]
    energy = r["a.energy_J"] + r["b.energy_J"]
    assert np.max(np.abs(mass / mass[0] - 1)) < 1e-9
    assert np.max(np.abs(energy / energy[0] - 1)) < 1e-9
    mixed = (Pa * Va + Pb * Vb) / (Va + Vb)
    assert r["a.pressure_Pa"][-1] == pytest.approx(mixed, rel=1e-3)
    assert r["b.pressure_Pa"][-1] == pytest.approx(mixed, rel=1e-3)
    # the gas that arrives is warmer than the gas that stayed: b ends hotter than a
    rho = lambda n: r[f"{n}.mass_kg"][-1] / (Va if n == "a" else Vb)
    assert r["b.pressure_Pa"][-1] / rho("b") > r["a.pressure_Pa"][-1] / rho("a")


@pytest.mark.parametrize("overrides", [INNER, ORIFICE + INNER, ORIFICE + INNER + PASSAGE],
                         ids=["sealed in constant-rate bag", "sealed in orifice bag", "passage"])
def test_the_energy_audit_closes_with_the_inner_chamber(models, overrides):
    run = bag.simulate(_case(models, overrides))
    assert run.result["bag.anti_bottoming.force_N"].max() > 0, "the inner bag takes load"
    audit = energy_audit(run.result, run.model.energy_names, "impactor.kinetic_energy_J")
    assert audit.max_drift < ENERGY_TOL


def test_the_anti_bottoming_bag_stops_a_bag_that_bottomed(models):
    """Design 1 with a 0.05 m^2 orifice bottoms (tests/test_landing_bag.py); with the inner
    bag it stops short of the floor."""
    without = bag.simulate(_case(models, ORIFICE)).summary()
    with_inner = bag.simulate(_case(models, ORIFICE + INNER)).summary()
    assert without["bottomed"]["t_s"] is not None
    assert with_inner["bottomed"]["t_s"] is None
    assert with_inner["max_displacement_m"] < 0.99


@pytest.mark.parametrize("solver", ["ida", "fixed", "native"])
def test_every_backend_runs_the_anti_bottoming_bag(models, solver):
    """Peak force and stroke as IDAS: adaptive backends to 1e-5 (their tolerance
    difference), the 1e-5 s fixed step to 1e-3 (its first-order event and BDF2 error)."""
    case = _case(models, ORIFICE + INNER + PASSAGE)
    ref = bag.simulate(case).summary()
    got = bag.simulate(case, solver=solver).summary()
    rel = 1e-3 if solver == "fixed" else 1e-5
    for key in ("peak_force_N", "max_displacement_m"):
        assert got[key] == pytest.approx(ref[key], rel=rel)


@pytest.mark.parametrize("prm", ["bag.anti_bottoming.p0_gauge_Pa", "bag.anti_bottoming.semi_axis_y_m",
                                 "bag.anti_bottoming.passage_area_m2"])
def test_inner_chamber_sensitivities_match_central_differences(models, prm):
    """Forward sensitivities of every result through the inner bag's contact and the
    passage flow both ways: within 1% of central differences (tests/conftest.py)."""
    def make(changed):
        return _case(models, ORIFICE, INNER, PASSAGE, ["simulation.t_end_s=0.08"],
                     [f"{k}={v!r}" for k, v in changed.items()])
    assert_forward_matches_central_differences(make, prm)


@pytest.mark.parametrize("overrides, message", [
    (["bag.anti_bottoming.semi_axis_x_m=0.5"], "bag.anti_bottoming.semi_axis_y_m: must be > 0"),
    (["bag.anti_bottoming.p0_gauge_Pa=3e4"], "needs bag.anti_bottoming.semi_axis_x_m > 0"),
    (INNER + PASSAGE, "passage_area_m2: needs vent model 'orifice'"),
    (INNER + ["bag.anti_bottoming.semi_axis_x_m=0.7"], "must be below bag.semi_axis_x_m"),
    (INNER + ["bag.anti_bottoming.p0_gauge_Pa=1000"], "must be above bag.p0_gauge_Pa"),
])
def test_bad_anti_bottoming_settings_are_refused_in_one_line(models, capfd, overrides, message):
    args = ["bag", str(models / "airbags" / "design1.toml")]
    for o in _merged(overrides):
        args += ["--set", o]
    assert main(args) == 2
    err = capfd.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err
