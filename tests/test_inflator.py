"""Inflation before impact (issue 20, sec 3): a gas generator or a bottle fills the
folded bag (components/inflator.py), which unfolds at ambient pressure, pressurises,
and meets the impactor in the state the inflation produced."""
import numpy as np
import pytest

from crashdae import bag
from crashdae.analysis.energy import energy_audit
from crashdae.app.cli import main
from crashdae.components import chamber, inflator
from crashdae.core.dae import DAE
from crashdae.solve.idas import IdasSolver

from conftest import assert_forward_matches_central_differences

GAMMA, R, PA = 1.4, 287.05, 101325.0
#: design 1 sealed (orifice vent, area 0), filled by a generator of 5 kg/s at 400 K for
#: 0.2 s, fired 0.3 s before contact
GENERATOR = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.inflator.kind='generator'",
             "bag.inflator.fire_before_contact_s=0.3", "bag.inflator.time_s=[0.01, 0.1, 0.2, 0.21]",
             "bag.inflator.mass_flow_kg_per_s=[5.0, 5.0, 5.0, 0.0]",
             "bag.inflator.gas_temperature_K=400.0"]
#: the same bag filled from a 20 l bottle at 150 bar through 5 cm^2
BOTTLE = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.inflator.kind='bottle'",
          "bag.inflator.fire_before_contact_s=0.3", "bag.inflator.bottle_volume_m3=0.02",
          "bag.inflator.bottle_pressure_Pa=1.5e7", "bag.inflator.orifice_area_m2=5e-4"]
ENERGY_TOL = 1e-6          # as tests/test_landing_bag.py, of the energy that entered


def _case(models, overrides, extra=()):
    return bag.load_case(models / "airbags" / "design1.toml", [*overrides, *extra])


def _vessel_on_a_generator(V, P0, T0, mdot, T_in):
    """A rigid vessel of air fed by the generator component at a constant mass flow."""
    dae = DAE("vessel on a generator")
    prm = lambda key, default, unit, doc: dae.parameter(key, default, unit, doc)
    p = inflator.declare_inflator_parameters(prm, "generator", 2)
    P = P0 * dae.algebraic("pressure_ratio", 1.0)
    m0 = P0 * V / (R * T0)
    gas = chamber.add_chamber(dae, "vessel", P, V, P0, V, m0, GAMMA, inflow=True)
    inflows, _ = inflator.add_inflator(dae, "inflator", "generator", p, gas, R, 1.0, P0 * V)
    chamber.set_flows(dae, gas, 0, inflows)
    dae.output("pressure_Pa", P)
    dae.output("temperature_K", P * V / (gas.mass_fraction * m0 * R))
    model = dae.build()
    values = {"inflator.time_s[0]": 1e-6, "inflator.time_s[1]": 10.0, "inflator.gas_temperature_K": T_in,
              "inflator.mass_flow_kg_per_s[0]": mdot, "inflator.mass_flow_kg_per_s[1]": mdot}
    return model, model.parameter_vector(values)


def test_a_rigid_vessel_filled_at_constant_mass_flow_follows_the_energy_balance():
    """m = m0 + mdot t, U = U0 + mdot c_p T_in t (no work, no heat), P = (gamma-1) U / V,
    T = P V / (m R): within 0.1% (the issue's bound); at rtol 1e-10 within 1e-8."""
    V, P0, T0, mdot, T_in = 0.5, PA, 293.15, 2.0, 600.0
    model, p = _vessel_on_a_generator(V, P0, T0, mdot, T_in)
    r = IdasSolver(model, rtol=1e-10, atol=1e-12).solve(p, 0.5)
    m = P0 * V / (R * T0) + mdot * r.t
    U = P0 * V / (GAMMA - 1) + mdot * GAMMA / (GAMMA - 1) * R * T_in * r.t
    np.testing.assert_allclose(r["pressure_Pa"], (GAMMA - 1) * U / V, rtol=1e-8)
    np.testing.assert_allclose(r["temperature_K"], (GAMMA - 1) * U / (m * R), rtol=1e-8)
    assert r["temperature_K"][-1] > T_in     # compression heating: towards gamma T_in


def test_the_folded_bag_unfolds_at_ambient_pressure_then_pressurises(models):
    """Filling at constant (ambient) pressure: gamma/(gamma-1) p_a dV = h_in dm, so the
    bag is full (V = V_r(0)) when the gas in it is p_a (V_r(0) - V_pack) / (R T_in) kg
    more: at 5 kg/s that fixes the time; the run's fill time matches within 0.1%, its
    gauge stays within 0.1% of p_a (100 Pa) until then, and it rises after."""
    run = bag.simulate(_case(models, GENERATOR))
    r = run.result
    V_full = 4 / 3 * np.pi * 0.6**2 * 0.5
    t_full = PA * V_full * (1 - 0.01) / (R * 400.0) / 5.0
    filling = r.t < t_full * 0.999
    assert np.abs(r["bag.pressure_gauge_Pa"][filling]).max() < 1e-3 * PA
    t_run = r.t[np.argmax(r["bag.fill_fraction"] >= 1 - 1e-4)]
    assert t_run == pytest.approx(t_full, rel=1e-3)
    s = run.summary()["inflation"]
    assert s["contact_t_s"] == pytest.approx(0.3, abs=1e-6)
    assert s["fill_fraction_at_contact"] == pytest.approx(1, abs=1e-6)
    assert s["gauge_at_contact_Pa"] > 10e3


@pytest.mark.parametrize("solver", ["native", "idas"])
def test_a_slack_bag_is_not_a_bag_below_ambient_pressure(models, solver):
    """While it unfolds the bag is 1e-3 Pa above ambient at most, the sign of which is the
    integration's noise: the Fig 3 below-ambient criterion is not an inflating bag's (it
    ended these runs within 1 ms before), so they reach contact."""
    hot = [o for o in GENERATOR if not o.startswith(("bag.inflator.gas_temp", "bag.inflator.mass_flow"))]
    run = bag.simulate(_case(models, hot, ["bag.inflator.gas_temperature_K=500.0",
                                           "bag.inflator.mass_flow_kg_per_s=[7.0, 7.0, 7.0, 0.0]"]),
                       solver=solver)
    assert "bag.pressure_below_ambient" not in [e.name for e in run.model.events]
    assert run.summary()["inflation"]["contact_t_s"] == pytest.approx(0.3, abs=1e-6)


@pytest.mark.parametrize("overrides", [GENERATOR, BOTTLE], ids=["generator", "bottle"])
def test_the_energy_audit_closes_with_the_inflator(models, overrides):
    """Sum of every term constant within ENERGY_TOL of what entered: the impact energy plus
    the enthalpy the inflator supplied (the bottle: its gas's internal energy is a term)."""
    run = bag.simulate(_case(models, overrides))
    r = run.result
    supplied = (-r["bag.inflator.supplied_enthalpy_J"][-1] if "bag.inflator.supplied_enthalpy_J" in
                run.model.energy_names else r["bag.inflator.bottle_internal_energy_J"][0])
    audit = energy_audit(r, run.model.energy_names, r["impactor.kinetic_energy_J"][0] + supplied)
    assert audit.max_drift < ENERGY_TOL


def test_the_bottle_and_the_bag_share_their_gas(models):
    """Mass leaves the bottle only into the (sealed) bag: their sum is constant to 1e-9
    relative (a linear invariant: the Newton tolerance)."""
    r = bag.simulate(_case(models, BOTTLE)).result
    total = r["bag.gas_mass_kg"] - r["bag.inflator.supplied_mass_kg"]
    assert np.max(np.abs(total / total[0] - 1)) < 1e-9
    assert r["bag.inflator.bottle_pressure_Pa"][-1] < 0.5 * 1.5e7


@pytest.mark.parametrize("solver", ["ida", "fixed", "native"])
def test_every_backend_inflates_the_bag(models, solver):
    """State at contact and peaks as IDAS: adaptive backends to 1e-5, the 1e-5 s fixed
    step to 1e-3 (as tests/test_chambers.py)."""
    case = _case(models, GENERATOR)
    ref, got = bag.simulate(case).summary(), bag.simulate(case, solver=solver).summary()
    rel = 1e-3 if solver == "fixed" else 1e-5
    for key in ("peak_force_N", "max_displacement_m"):
        assert got[key] == pytest.approx(ref[key], rel=rel)
    assert got["inflation"]["gauge_at_contact_Pa"] == pytest.approx(ref["inflation"]["gauge_at_contact_Pa"],
                                                                    rel=rel)


@pytest.mark.parametrize("prm", ["bag.inflator.fire_before_contact_s", "bag.inflator.gas_temperature_K",
                                 "bag.inflator.mass_flow_kg_per_s[1]"])
def test_inflator_sensitivities_match_central_differences(models, prm):
    """Every result's forward sensitivity by the firing time, gas temperature and a table
    entry: within 1% of central differences (tests/conftest.py).  The table's secants
    are all non-zero: where one is zero the Fritsch-Carlson slope has a kink in the
    entries (docs/theory.md), as GENERATOR's flat 5 kg/s has."""
    def make(changed):
        extra = [f"{k}={v!r}" for k, v in changed.items() if "[" not in k]
        flows = [2.0, 6.0, 5.0, 0.0]
        for k, v in changed.items():
            if "[" in k:
                flows[int(k[k.index("[") + 1])] = v
        overrides = [o for o in GENERATOR if not o.startswith(("bag.inflator.mass_flow", *changed))]
        return _case(models, overrides, [*extra, f"bag.inflator.mass_flow_kg_per_s={flows}",
                                         "simulation.t_end_s=0.36"])
    assert_forward_matches_central_differences(make, prm)


@pytest.mark.parametrize("overrides, message", [
    (["bag.inflator.fire_before_contact_s=0.3"], "not used by inflator kind 'none'"),
    (GENERATOR[2:], "bag.vent.model: must be 'orifice' with an inflator"),
    (GENERATOR + ["bag.inflator.bottle_volume_m3=0.05"], "not used by inflator kind 'generator'"),
    ([o for o in GENERATOR if "fire" not in o], "fire_before_contact_s: must be > 0"),
    (GENERATOR[:-2] + ["bag.inflator.mass_flow_kg_per_s=[5.0]"], "at least 2"),
    (BOTTLE[:-1], "orifice_area_m2: must be > 0 for a bottle"),
    (BOTTLE + ["bag.inflator.bottle_pressure_Pa=9e4"], "must be above the ambient pressure"),
    (["bag.inflator.gamma=1.3"], "not used by inflator kind 'none'"),
    (GENERATOR + ["bag.inflator.gamma=1.3", "bag.gamma=1.3"], "give the bag's gas once"),
    (GENERATOR + ["bag.inflator.gamma=0.9"], "must be > 1"),
])
def test_bad_inflator_settings_are_refused_in_one_line(models, capfd, overrides, message):
    args = ["bag", str(models / "airbags" / "design1.toml")]
    seen = {}
    for o in overrides:
        seen[o.split("=")[0]] = o
    for o in seen.values():
        args += ["--set", o]
    assert main(args) == 2
    err = capfd.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err


def test_the_inflator_gas_is_the_bag_gas(models):
    """An inflator's gamma and molar mass are the bag's gamma and R = 8.314462618 / M: the
    same run as giving those (nitrogen, 0.028 kg/mol, gamma 1.4 -> R = 296.95 J/(kg K))."""
    given = _case(models, GENERATOR, ["bag.inflator.gamma=1.4", "bag.inflator.molar_mass_kg_per_mol=0.028"])
    assert given.values_by_key["bag.gas_constant_J_per_kgK"] == pytest.approx(8.314462618 / 0.028, rel=1e-15)
    as_bag = _case(models, GENERATOR, [f"bag.gas_constant_J_per_kgK={8.314462618 / 0.028!r}"])
    assert (bag.simulate(given).summary()["inflation"] == bag.simulate(as_bag).summary()["inflation"])


def test_the_crash_refuses_an_inflator_in_one_line(models, capfd):
    """The aircraft starts at first contact: an inflating design is refused, not ignored."""
    args = ["crash", str(models / "eh101.toml"), "--airbags", "design1_generator"]
    assert main(args) == 2
    err = capfd.readouterr().err.strip()
    assert err.startswith("error: ") and "bag.inflator.kind" in err and "\n" not in err
