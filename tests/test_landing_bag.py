"""Landing-bag physics of issue 20 on the single bag: burst and timed vents (a latch
state, components/vent.py), energy audit with them, every backend."""
import numpy as np
import pytest

from crashdae import bag
from crashdae.app.cli import main
from crashdae.analysis.energy import energy_audit
from conftest import assert_forward_matches_central_differences

#: the orifice vent of design 1, vent closed by a membrane that bursts at BURST_PA
ORIFICE = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0",
           "simulation.output_step_s=1e-5", "simulation.stop_at_max_compression=false",
           "simulation.t_end_s=0.15"]
BURST_PA = 15e3
#: energy audit bound of the bag's audit tests: drift <= 1e-6 of the kinetic energy
ENERGY_TOL = 1e-6


def _run(models, overrides, solver="idas", area_m2=0.02):
    case = bag.load_case(models / "airbags" / "design1.toml",
                         ORIFICE + [f"bag.vent.area_m2={area_m2}"] + overrides)
    return bag.simulate(case, solver=solver)


def _crossing(t, values, level):
    """First time ``values`` reach ``level`` from below (linear on the 1e-5 s grid: the
    error, h^2/8 |g''/g'|, is below 1e-9 s here)."""
    k = int(np.argmax(values >= level))
    return t[k - 1] + (level - values[k - 1]) / (values[k] - values[k - 1]) * (t[k] - t[k - 1])


@pytest.mark.parametrize("solver", ["idas", "native"])
def test_the_burst_vent_opens_when_the_sealed_compression_reaches_the_burst_pressure(models, solver):
    """The vented bag is sealed until the burst: its vent opens at the time the sealed bag
    (area 0) reaches p_b, within 0.1% (the issue's bound); no gas leaves before; the
    open fraction only grows and reaches 1."""
    sealed = _run(models, [], solver, area_m2=0).result
    t_sealed = _crossing(sealed.t, sealed["bag.pressure_gauge_Pa"], BURST_PA)
    vented = _run(models, [f"bag.vent.burst_gauge_Pa={BURST_PA}"], solver).result
    t_burst = vented.event_time("bag.vent_opening")
    assert t_burst == pytest.approx(t_sealed, rel=1e-3)
    before = vented.t < t_burst
    assert np.all(vented["bag.gas_mass_fraction"][before] == 1.0)
    phi = vented["bag.vent_open_fraction"]
    assert np.all(np.diff(phi) >= -1e-12) and phi[before].max() == 0 and phi[-1] > 0.999
    assert vented["bag.gas_mass_fraction"][-1] < 0.9, "gas left once the vent opened"


def test_a_timed_vent_opens_its_delay_after_contact(models):
    run = _run(models, ["bag.vent.open_after_contact_s=0.02"]).result
    assert run.event_time("bag.vent_opening") == pytest.approx(0.02, abs=1e-6)
    assert run["bag.vent_open_fraction"][run.t < 0.02].max() == 0


@pytest.mark.parametrize("overrides", [[f"bag.vent.burst_gauge_Pa={BURST_PA}"],
                                       ["bag.vent.open_after_contact_s=0.02"]],
                         ids=["burst", "timed"])
def test_the_energy_audit_closes_with_a_vent_that_opens(models, overrides):
    """The drift is the integration error of the vented enthalpy: at 0.02 m^2 it is
    2e-6 with rtol 1e-8 (with or without the membrane), 3e-8 with rtol 1e-10."""
    run = _run(models, overrides + ["simulation.rtol=1e-10", "simulation.atol=1e-12"])
    audit = energy_audit(run.result, run.model.energy_names, "impactor.kinetic_energy_J")
    assert run.result["bag.gas_mass_fraction"][-1] < 0.9          # it does vent
    assert audit.max_drift <= ENERGY_TOL


def test_an_orifice_vent_without_membrane_or_timer_is_open_from_the_start(models):
    run = _run(models, []).result
    assert np.all(run["bag.vent_open_fraction"] == 1.0)
    assert run.event_time("bag.vent_opening") is None


#: design 1 crushed flat: the orifice vents too much (issue 20: IDA_TOO_MUCH_WORK before)
FLAT = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.vent.area_m2=0.05"]


@pytest.mark.parametrize("solver", ["native", "idas", "ida", "fixed"])
def test_a_bag_crushed_flat_reports_that_it_bottomed(models, solver):
    """Bottoming is a located event (99% of the height 2Y, components/airbag.py), not a
    solver failure: the run ends there with the speed and the kinetic energy left.  The
    adaptive backends end on the located event (stroke within 1e-6); the fixed step ends
    on the step after it (one 1e-5 s step at about 5 m/s: 5e-5 m)."""
    case = bag.load_case(models / "airbags" / "design1.toml", FLAT)
    s = bag.simulate(case, solver=solver).summary()
    assert s["end_reason"] == "bag.bottomed_out"
    step_s = 1e-5 if solver == "fixed" else 1e-9
    assert s["max_displacement_m"] == pytest.approx(0.99 * 2 * 0.5, abs=max(1e-6, 5 * step_s))
    bottomed = s["bottomed"]
    assert bottomed["t_s"] == pytest.approx(s["end_time_s"], abs=step_s)
    assert bottomed["velocity_mps"] > 1.0
    m = case.values_by_key["impactor.mass_kg"]
    # the fixed step reads both between two steps, where the kinetic energy changes by
    # 1.5e-3 of itself: the two linear readings agree to 1% of that
    assert bottomed["kinetic_energy_J"] == pytest.approx(m * bottomed["velocity_mps"] ** 2 / 2,
                                                         rel=1.5e-5 if solver == "fixed" else 1e-9)


def test_a_bag_that_does_not_bottom_says_null(models):
    s = bag.simulate(bag.load_case(models / "airbags" / "design1.toml")).summary()
    assert s["bottomed"] == {"t_s": None, "velocity_mps": None, "kinetic_energy_J": None}


#: central differences as tests/test_sensitivity.py: tight tolerances, step 1e-4 |p|, 1%
FD_BOUND, REL_STEP, TIGHT = 0.01, 1e-4, ["simulation.rtol=1e-11", "simulation.atol=1e-13"]
BURST = {"bag.vent.model": "'orifice'", "bag.vent.rate_Pa_per_s": 0, "bag.vent.area_m2": 0.02,
         "bag.vent.burst_gauge_Pa": BURST_PA, "bag.vent.opening_time_s": 1e-3}


def _burst_case(source, changed=None):
    values = {**BURST, **(changed or {})}
    return bag.load_case(source, [f"{k}={v!r}" if not isinstance(v, str) else f"{k}={v}"
                                  for k, v in values.items()] + TIGHT)


@pytest.mark.parametrize("prm", ["bag.vent.burst_gauge_Pa", "bag.vent.opening_time_s",
                                 "bag.vent.area_m2"])
def test_burst_vent_sensitivities_match_central_differences(models, prm):
    """The latch is smooth (C1) in the parameters, so the forward sensitivities hold
    through the opening, d/dp_b included."""
    source = models / "airbags" / "design1.toml"
    assert_forward_matches_central_differences(lambda changed: _burst_case(source, changed), prm,
                                               FD_BOUND, REL_STEP)


VALVE = ["bag.vent.area_vs_gauge.gauge_Pa=[10e3, 40e3, 100e3]",
         "bag.vent.area_vs_gauge.area_m2=[0.0, 0.02, 0.03]"]


def test_a_relief_valve_follows_its_table_and_the_energy_audit_closes(models):
    """The area follows the gauge pressure through the table (components/vent.py:
    monotone_table); rtol 1e-10 as the audit above."""
    case = bag.load_case(models / "airbags" / "design1.toml",
                         ORIFICE + VALVE + ["simulation.rtol=1e-10", "simulation.atol=1e-12"])
    run = bag.simulate(case)
    r = run.result
    gauge, area = r["bag.pressure_gauge_Pa"], r["bag.vent_area_m2"]
    assert area[gauge <= 10e3].max() == 0.0 and area.max() == pytest.approx(0.03, rel=1e-12)
    order = np.argsort(gauge)
    assert np.all(np.diff(area[order]) >= -1e-15), "the area rises with the pressure"
    audit = energy_audit(r, run.model.energy_names, "impactor.kinetic_energy_J")
    assert r["bag.gas_mass_fraction"][-1] < 0.9 and audit.max_drift <= ENERGY_TOL


@pytest.mark.parametrize("overrides, message", [
    (VALVE[:1] + ["bag.vent.area_vs_gauge.area_m2=[0.0, 0.02]"],
     "bag.vent.area_vs_gauge: gauge_Pa and area_m2 need one entry each per point"),
    (VALVE + ["bag.vent.area_m2=0.01"], "bag.vent.area_m2: give the fixed area or the area_vs_gauge table"),
    (["bag.vent.area_vs_gauge.gauge_Pa=[40e3, 10e3]", "bag.vent.area_vs_gauge.area_m2=[0.0, 0.02]"],
     "bag.vent.area_vs_gauge.gauge_Pa: must be positive and increasing"),
    (["bag.vent.model='constant_rate'"] + VALVE, "only used by vent model 'orifice'"),
    (["bag.vent.burst_gauge_Pa=-5"], "bag.vent.burst_gauge_Pa: must be within [0, 1e+06] Pa"),
], ids=["lengths", "both", "order", "other vent model", "burst range"])
def test_bad_vent_settings_are_refused_in_one_line(models, capfd, overrides, message):
    keys = {o.split("=")[0] for o in overrides}
    argv = ["bag", str(models / "airbags" / "design1.toml")]
    for o in [o for o in ORIFICE if o.split("=")[0] not in keys] + overrides:
        argv += ["--set", o]
    assert main(argv) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err


def test_the_valve_table_may_be_given_as_pairs(models, capfd):
    """``area_vs_gauge = [[gauge_Pa, area_m2], ...]`` (the issue's form) is the two lists:
    the same run to the last digit; mixing both forms, a malformed pair and gauges out of
    order are refused in one line."""
    pairs = "bag.vent.area_vs_gauge=[[10e3, 0.0], [40e3, 0.02], [100e3, 0.03]]"
    source = models / "airbags" / "design1.toml"
    base = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0"]
    as_pairs = bag.simulate(bag.load_case(source, base + [pairs])).summary()
    as_lists = bag.simulate(bag.load_case(source, base + VALVE)).summary()
    assert {k: as_pairs[k] for k in ("peak_force_N", "peak_deceleration_g")} == \
           {k: as_lists[k] for k in ("peak_force_N", "peak_deceleration_g")}
    for extra, message in (([pairs] + VALVE[:1], "not both"),
                           (["bag.vent.area_vs_gauge=[[10e3, 0.0], [40e3]]"], "pairs"),
                           (["bag.vent.area_vs_gauge=[[40e3, 0.0], [10e3, 0.02]]"], "gauge_Pa column must be")):
        args = ["bag", str(source)] + [a for o in base + extra for a in ("--set", o)]
        assert main(args) == 2
        err = capfd.readouterr().err.strip()
        assert err.startswith("error: ") and message in err and "\n" not in err, err


@pytest.mark.parametrize("prm", ["bag.vent.area_vs_gauge.area_m2[1]", "bag.vent.area_vs_gauge.gauge_Pa[1]"])
def test_relief_valve_sensitivities_match_central_differences(models, prm):
    """The valve's table entries are parameters: every result's forward sensitivity by
    them within 1% of central differences (its secants all positive: a smooth table)."""
    source = models / "airbags" / "design1.toml"

    def make(changed):
        tables = {"gauge_Pa": [10e3, 40e3, 100e3], "area_m2": [0.0, 0.02, 0.03]}
        for key, value in changed.items():
            name, index = key.rsplit(".", 1)[1].split("[")
            tables[name][int(index[:-1])] = value
        return bag.load_case(source, ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", *TIGHT]
                             + [f"bag.vent.area_vs_gauge.{k}={v}" for k, v in tables.items()])
    assert_forward_matches_central_differences(make, prm, FD_BOUND, REL_STEP)
