"""The single-bag case (AIRBAGSIM, paper Fig 1-3): schema, loading, model, run plan,
summary.

>>> case = load_case("models/airbags/design1.toml", ["bag.stretch_m2_per_N=0"])
>>> crashdae.bag.simulate(case).summary()["peak_force_N"]
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import math
import warnings
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from crashdae.core.cache import cached_model
from crashdae.core import schema as cfg
from crashdae.core import relations as validity
from crashdae.core.schema import Field, REQUIRED
from crashdae.core.dae import DAE, Model
from crashdae.components.airbag import BagStructure, add_airbag, declare_bag_parameters
from crashdae.components.ellipsoid import AREA_MODELS
from crashdae.components.impactor import add_impactor, start_before_contact
from crashdae.components.inflator import INFLATORS
from crashdae.components.vent import NEVER_S, VENT_MODELS
from crashdae.core.plan import (AT_EVENT, AT_MAX_OF, EVENT_TIME, MAX, NEG_MIN, OVERRIDES,
                                PARAMETERS_FILE, TEXT, RunPlan, SummaryRule)
from crashdae.analysis.summary import window_readings
from crashdae.cases.base import Run

G0 = 9.80665  # m/s^2, standard gravity for accelerations in g
#: where the bag model was checked against evidence (outside: a warning, the run goes on)
VALIDATED_DROPS = "of the bag validations (Nieboer drops at 4.7 and 24 m/s, designs at 10 m/s)"
BAG_SIZES = "of the validated bag (0.16-0.3 m) and the paper's designs (0.5-0.75 m)"

SCHEMA: dict[str, Field] = {
    "impactor.mass_kg": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(1.0, 1e5, "kg")), "impactor mass m_I"),
    "impactor.velocity_mps": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 100, "m/s")), "impact velocity u_0",
                                   cfg.checked_on(1, 30, "m/s", VALIDATED_DROPS)),
    "bag.semi_axis_x_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0.01, 10, "m")), "semi-axis X",
                               cfg.checked_on(0.1, 2, "m", BAG_SIZES)),
    "bag.semi_axis_y_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0.01, 10, "m")), "semi-axis Y",
                               cfg.checked_on(0.1, 2, "m", BAG_SIZES)),
    "bag.p0_gauge_Pa": Field("number", REQUIRED, cfg.within(-1e7, 1e6, "Pa"), "initial gauge pressure",
                              cfg.checked_on(0, 1e5, "Pa", "of inflated fabric bags (the paper's "
                                             "4 kPa designs; below 0 the bag is slack at contact)")),
    "bag.stretch_m2_per_N": Field("number", 2e-6, cfg.within(0, 1e-3, "m^2/N"), "stretch factor S",
                                  cfg.checked_on(0, 2e-5, "m^2/N", "up to 10x the Nieboer fabric "
                                                 "value the bag model was validated with")),
    "bag.gamma": Field("number", 1.4, cfg.both(cfg.greater_than(1), cfg.within(1, 2)), "isentropic exponent"),
    "bag.gas_temperature_K": Field("number", 293.15, cfg.within(150, 1500, "K"), "initial gas temperature",
                                   cfg.checked_on(200, 600, "K", "of ambient to warm inflator gas "
                                                  "(ideal gas, constant gamma)")),
    "bag.gas_constant_J_per_kgK": Field("number", 287.05, cfg.within(50, 5000, "J/(kg K)"), "gas constant"),
    "bag.area_model": Field("string", "exact", cfg.one_of(*AREA_MODELS), "contact area law"),
    "bag.vent.model": Field("string", "constant_rate", cfg.one_of(*VENT_MODELS), "vent law"),
    "bag.vent.rate_Pa_per_s": Field("number", 0.0, cfg.within(0, 1e8, "Pa/s"), "constant-rate k"),
    "bag.vent.area_m2": Field("number", 0.0, cfg.within(0, 10, "m^2"), "orifice area"),
    "bag.vent.discharge_coefficient": Field("number", 0.6, cfg.in_range(0, 1), "orifice C_d"),
    "bag.vent.porosity_m3_per_s_Pa": Field("number", 0.0, cfg.within(0, 1e-2, "m^3/(s Pa)"), "fabric leak"),
    "bag.vent.burst_gauge_Pa": Field("number", 0.0, cfg.within(0, 1e6, "Pa"),
                                     "orifice closed until this gauge pressure (burst membrane), 0 = open from the start"),
    "bag.vent.open_after_contact_s": Field("number", NEVER_S, cfg.both(cfg.positive, cfg.within(0, NEVER_S, "s")),
                                           "timed vent: opens this long after contact (absent: never)"),
    "bag.vent.opening_time_s": Field("number", 1e-3, cfg.both(cfg.positive, cfg.within(0, 1, "s")),
                                     "time constant of a burst or timed vent's opening"),
    "bag.vent.area_vs_gauge": Field("raw", [], lambda v: _pairs_problem(v),
                                    "relief valve: [[gauge_Pa, area_m2], ...] (or the two lists below)"),
    "bag.vent.area_vs_gauge.gauge_Pa": Field("list", [], cfg.both(cfg.increasing_positive, cfg.each(cfg.within(0, 1e6, "Pa"))),
                                             "relief valve: gauge pressures of its area table"),
    "bag.vent.area_vs_gauge.area_m2": Field("list", [], cfg.each(cfg.within(0, 10, "m^2")),
                                            "relief valve: vent area at each gauge pressure"),
    "bag.anti_bottoming.semi_axis_x_m": Field("number", 0.0, cfg.within(0, 10, "m"),
                                              "anti-bottoming bag: semi-axis X_i (0 = none)"),
    "bag.anti_bottoming.semi_axis_y_m": Field("number", 0.0, cfg.within(0, 10, "m"),
                                              "anti-bottoming bag: semi-axis Y_i"),
    "bag.anti_bottoming.p0_gauge_Pa": Field("number", 0.0, cfg.within(0, 1e6, "Pa"),
                                            "anti-bottoming bag: initial gauge pressure"),
    "bag.anti_bottoming.stretch_m2_per_N": Field("number", 2e-6, cfg.within(0, 1e-3, "m^2/N"),
                                                 "anti-bottoming bag: stretch factor S_i"),
    "bag.anti_bottoming.passage_area_m2": Field("number", 0.0, cfg.within(0, 10, "m^2"),
                                                "orifice to the main chamber (0 = sealed)"),
    "bag.anti_bottoming.passage_discharge_coefficient": Field("number", 0.6, cfg.in_range(0, 1),
                                                              "the passage's C_d"),
    "bag.inflator.kind": Field("string", "none", cfg.one_of(*INFLATORS),
                               "inflation before contact: none, generator or bottle"),
    "bag.inflator.fire_before_contact_s": Field("number", 0.0, cfg.within(0, 10, "s"),
                                                "firing time before contact"),
    "bag.inflator.packed_volume_fraction": Field("number", 0.01, cfg.both(cfg.positive, cfg.within(0, 0.5)),
                                                 "gas volume of the folded bag / its full volume"),
    "bag.inflator.time_s": Field("list", [], cfg.both(cfg.increasing_positive, cfg.each(cfg.within(0, 10, "s"))),
                                 "generator: times after firing of its mass-flow table"),
    "bag.inflator.mass_flow_kg_per_s": Field("list", [], cfg.each(cfg.within(0, 1e4, "kg/s")),
                                             "generator: mass flow at each time"),
    "bag.inflator.gas_temperature_K": Field("number", 600.0, cfg.within(150, 3000, "K"),
                                            "generator: gas temperature"),
    "bag.inflator.gamma": Field("number", 0.0, cfg.within(0, 2),
                                "inflator gas: isentropic exponent (0: bag.gamma's)"),
    "bag.inflator.molar_mass_kg_per_mol": Field("number", 0.0, cfg.within(0, 1, "kg/mol"),
                                                "inflator gas: molar mass (0: bag.gas_constant's)"),
    "bag.inflator.bottle_volume_m3": Field("number", 0.0, cfg.within(0, 10, "m^3"), "bottle: volume"),
    "bag.inflator.bottle_pressure_Pa": Field("number", 0.0, cfg.within(0, 1e9, "Pa"),
                                             "bottle: absolute pressure at firing"),
    "bag.inflator.bottle_temperature_K": Field("number", 293.15, cfg.within(150, 1500, "K"),
                                               "bottle: gas temperature at firing"),
    "bag.inflator.orifice_area_m2": Field("number", 0.0, cfg.within(0, 1, "m^2"), "bottle: outlet orifice"),
    "bag.inflator.discharge_coefficient": Field("number", 0.6, cfg.in_range(0, 1), "bottle: outlet C_d"),
    "bag.vent.regularisation_Pa": Field("number", 1.0, cfg.both(cfg.positive, cfg.within(0, 1e4, "Pa")), "orifice regularisation"),
    "environment.gravity_mps2": Field("number", 9.81, cfg.within(0, 100, "m/s^2"), "gravity along the impact"),
    "environment.p_atm_Pa": Field("number", 101325.0, cfg.within(1e3, 1e7, "Pa"), "ambient pressure"),
    "simulation.t_end_s": Field("number", 1.0, cfg.both(cfg.positive, cfg.within(0, 100, "s")), "end time if no event stops"),
    "simulation.rtol": Field("number", 1e-8, cfg.in_range(1e-14, 0.1), "relative tolerance"),
    "simulation.atol": Field("number", 1e-10, cfg.greater_than(1e-20), "absolute tolerance (scaled)"),
    "simulation.output_step_s": Field("number", 1e-4, cfg.both(cfg.positive, cfg.within(0, 1, "s")), "output grid step"),
    "simulation.max_step_s": Field("number", 0.0, cfg.non_negative, "max step, 0 = none"),
    "simulation.stop_at_max_compression": Field("bool", True, None,
                                                "end at maximum compression (v = 0)"),
    # KRASH spring of this design (paper Tables 2-4), columns: 1, 2, 3 springs per bag
    "krash_spring.table": Field("string", "", None, "where the values come from"),
    "krash_spring.S1_m": Field("number", 0.0, cfg.non_negative, "breakpoint S1 = S2"),
    "krash_spring.S3_m": Field("number", 0.0, cfg.non_negative, "breakpoint S3 = S4"),
    "krash_spring.F1_N": Field("list", [], None, "force at S1 per spring"),
    "krash_spring.F2_N": Field("list", [], None, "force at S3 per spring"),
    "krash_spring.Kx_N_per_m": Field("list", [], None, "slope beyond S3 per spring"),
}

#: history.csv columns -> model signal names
HISTORY_COLUMNS = {
    "displacement_m": "displacement_m",
    "velocity_mps": "velocity_mps",
    "force_N": "bag.force_N",
    "pressure_gauge_Pa": "bag.pressure_gauge_Pa",
    "volume_m3": "bag.volume_m3",
    "accel_g": "accel_g",
    "contact_area_m2": "bag.contact_area_m2",
}

FIG3_EVENTS = {"bag.volume_exhausted", "bag.pressure_below_ambient", "bag.bottomed_out",
               "bag_left"}


def _pairs_problem(v) -> str | None:
    """Why ``v`` is not a list of [number, number] pairs (None if it is)."""
    ok = isinstance(v, list) and all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and math.isfinite(x) for x in p) for p in v)
    return None if ok else f"expected a list of [gauge_Pa, area_m2] pairs, got {v!r}"


def _unpack_valve_pairs(values, where):
    """``area_vs_gauge = [[g, A], ...]`` into its two lists, checked as if given so."""
    pairs = values["bag.vent.area_vs_gauge"]
    if not pairs:
        return
    if any(values[k] for k in VALVE):
        raise cfg.ConfigError(where("bag.vent.area_vs_gauge"), "bag.vent.area_vs_gauge",
                              "give the table as pairs or as gauge_Pa and area_m2 lists, not both")
    for i, key in enumerate(VALVE):
        column = [float(p[i]) for p in pairs]
        reason = SCHEMA[key].check(column)
        if reason:
            raise cfg.ConfigError(where("bag.vent.area_vs_gauge"), "bag.vent.area_vs_gauge",
                                  f"{key.rsplit('.', 1)[1]} column {reason}")
        values[key] = column


def load_case(path: str | Path, overrides: list[str] | None = None) -> "BagCase":
    hints = {f"airbag.{k}": k for k in SCHEMA}          # a crash's name of the key
    values = cfg.load(path, SCHEMA, overrides, hints=hints)
    where = cfg.origin_of(overrides, path)
    _unpack_valve_pairs(values, where)
    _check_vent(values, where)
    _check_anti_bottoming(values, where)
    _check_inflator(values, where)
    _inflator_gas(values, where)
    validity.check(relations(values), values, where)
    _check_krash_spring(values, path)
    cfg.check_output_grid(values, "simulation.t_end_s", "simulation.output_step_s", where)
    return BagCase(str(path), values, tuple(overrides or ()))


def load(source, options: dict, overrides: list[str]) -> "BagCase":
    """The CaseKind loader (cases/base.py): a bag file takes no options."""
    return load_case(source, overrides)


def _check_krash_spring(values, path):
    lists = [values[f"krash_spring.{k}"] for k in ("F1_N", "F2_N", "Kx_N_per_m")]
    if not any(lists):
        return
    if len({len(v) for v in lists}) != 1:
        raise cfg.ConfigError(str(path), "krash_spring",
                              "F1_N, F2_N and Kx_N_per_m need one value per springs-per-bag column")
    if not values["krash_spring.S1_m"] > 0:
        raise cfg.ConfigError(str(path), "krash_spring.S1_m", "need 0 < S1_m < S3_m")


def relations(values: dict, prefix: str = "") -> list:
    """The conditions between a bag file's keys (crashdae/core/relations.py); ``prefix``
    names them inside a crash case (``airbag.``)."""
    out = validity.bag_relations(prefix, f"{prefix}environment.p_atm_Pa")
    if values.get(INNER_X, 0) > 0:
        out += validity.anti_bottoming_relations(prefix)
    if values.get("bag.inflator.kind") == "bottle":
        out += validity.bottle_relations(prefix, f"{prefix}environment.p_atm_Pa")
    if values.get("krash_spring.F1_N"):
        out += validity.krash_spring_relations(prefix)
    return out


#: keys that only the orifice vent reads
ORIFICE_ONLY = ("bag.vent.area_vs_gauge", "bag.vent.area_m2", "bag.vent.porosity_m3_per_s_Pa", "bag.vent.burst_gauge_Pa",
                "bag.vent.open_after_contact_s", "bag.vent.opening_time_s",
                "bag.vent.area_vs_gauge.gauge_Pa", "bag.vent.area_vs_gauge.area_m2")
VALVE = ("bag.vent.area_vs_gauge.gauge_Pa", "bag.vent.area_vs_gauge.area_m2")


INNER_X, PASSAGE = "bag.anti_bottoming.semi_axis_x_m", "bag.anti_bottoming.passage_area_m2"
INNER = tuple(k for k in SCHEMA if k.startswith("bag.anti_bottoming."))


def _check_anti_bottoming(values, origin):
    """An inner bag needs both semi-axes; its other keys need it; a passage needs the
    orifice vent (the main chamber's gas mass is then a state)."""
    if values[INNER_X] == 0:
        for key in INNER:
            if values[key] != SCHEMA[key].default:
                raise cfg.ConfigError(origin(key), key, f"needs {INNER_X} > 0 (no anti-bottoming bag)")
        return
    key = "bag.anti_bottoming.semi_axis_y_m"
    if not values[key] > 0:
        raise cfg.ConfigError(origin(key), key, "must be > 0 (the anti-bottoming bag's height)")
    if values[PASSAGE] > 0 and values["bag.vent.model"] != "orifice":
        raise cfg.ConfigError(origin(PASSAGE), PASSAGE,
                              "needs vent model 'orifice' (model is 'constant_rate')")


INFLATOR = tuple(k for k in SCHEMA if k.startswith("bag.inflator.") and k != "bag.inflator.kind")
GENERATOR = ("bag.inflator.time_s", "bag.inflator.mass_flow_kg_per_s", "bag.inflator.gas_temperature_K")
BOTTLE = tuple(k for k in INFLATOR if "bottle" in k or k.endswith(("orifice_area_m2", "discharge_coefficient")))


def _check_inflator(values, origin):
    """An inflator's keys need it, and those of the other kind are refused; it fills an
    orifice-vented bag without an inner bag, at a firing time before contact."""
    kind = values["bag.inflator.kind"]
    other = {"none": INFLATOR, "generator": BOTTLE, "bottle": GENERATOR}[kind]
    for key in other:
        if values[key] != SCHEMA[key].default:
            raise cfg.ConfigError(origin(key), key, f"not used by inflator kind {kind!r}")
    if kind == "none":
        return
    needs = [("bag.vent.model", values["bag.vent.model"] == "orifice",
              "must be 'orifice' with an inflator (the bag's gas mass is a state)"),
             (INNER_X, values[INNER_X] == 0, "an inflator fills a bag without an anti-bottoming bag"),
             ("bag.inflator.fire_before_contact_s", values["bag.inflator.fire_before_contact_s"] > 0,
              "must be > 0 (the inflator fires before contact)")]
    if kind == "generator":
        times, flows = values["bag.inflator.time_s"], values["bag.inflator.mass_flow_kg_per_s"]
        needs.append(("bag.inflator.mass_flow_kg_per_s", len(times) == len(flows) >= 2,
                      f"time_s and mass_flow_kg_per_s need one entry each per point, at least 2 "
                      f"(got {len(times)} and {len(flows)})"))
    else:
        needs += [(k, values[k] > 0, "must be > 0 for a bottle")
                  for k in ("bag.inflator.bottle_volume_m3", "bag.inflator.orifice_area_m2")]
    for key, ok, reason in needs:
        if not ok:
            raise cfg.ConfigError(origin(key), key, reason)


#: J/(mol K), the molar gas constant (CODATA 2018, exact)
R_MOLAR = 8.314462618


def _inflator_gas(values, origin):
    """The bag holds one gas: an inflator's gamma and molar mass, where given, are the
    bag's ``gamma`` and ``gas_constant_J_per_kgK`` (R = R_molar / M), which are then
    not given as well."""
    for key, bag_key, value in (("bag.inflator.gamma", "bag.gamma", lambda v: v),
                                ("bag.inflator.molar_mass_kg_per_mol", "bag.gas_constant_J_per_kgK",
                                 lambda v: R_MOLAR / v)):
        if values[key] == 0:
            continue
        if key == "bag.inflator.gamma" and not values[key] > 1:
            raise cfg.ConfigError(origin(key), key, "must be > 1 (an ideal gas's isentropic exponent)")
        if values[bag_key] != SCHEMA[bag_key].default:
            raise cfg.ConfigError(origin(key), key, f"give the bag's gas once: here or as {bag_key}")
        values[bag_key] = value(values[key])


def _check_vent(values, origin):
    """A key of the other vent law is refused, unless ``bag.vent.model`` was switched by
    ``--set`` and the key comes from the file: it is then dropped, with a warning."""
    model = values["bag.vent.model"]
    other = ORIFICE_ONLY if model == "constant_rate" else ("bag.vent.rate_Pa_per_s",)
    owner = "orifice" if model == "constant_rate" else "constant_rate"
    for key in other:
        if values[key] == SCHEMA[key].default:
            continue
        if origin("bag.vent.model") == "--set" and origin(key) != "--set":
            warnings.warn(cfg.RangeWarning(
                f"{origin(key)}: {key}: dropped (the file's vent model '{owner}' is switched "
                f"to '{model}' by --set)"), stacklevel=2)
            values[key] = SCHEMA[key].default
            continue
        raise cfg.ConfigError(origin(key), key, f"only used by vent model '{owner}' (model is "
                              f"'{model}'; --set bag.vent.model={owner} or leave this key out)")
    if model == "orifice":
        _check_valve(values, origin)


def _check_valve(values, origin):
    """The relief valve's table: two lists of one length, at least two points, and not
    beside a fixed area."""
    gauge, area = (values[k] for k in VALVE)
    if not gauge and not area:
        return
    if len(gauge) != len(area) or len(gauge) < 2:
        raise cfg.ConfigError(origin(VALVE[1]), "bag.vent.area_vs_gauge",
                              f"gauge_Pa and area_m2 need one entry each per point, at least 2 "
                              f"(got {len(gauge)} and {len(area)})")
    if values["bag.vent.area_m2"] > 0:
        raise cfg.ConfigError(origin("bag.vent.area_m2"), "bag.vent.area_m2",
                              "give the fixed area or the area_vs_gauge table, not both")


@lru_cache(maxsize=None)
def bag_model(structure: BagStructure = BagStructure()) -> Model:
    """Impactor on one bag; built once per structure (parameters stay symbolic) and
    kept in the on-disk cache (``core/cache.py``)."""
    return cached_model("bag", structure, lambda: _assemble(structure))


def _assemble(structure: BagStructure) -> Model:
    dae = DAE(f"airbagsim[{structure.label()}]")
    p_atm = dae.parameter("environment.p_atm_Pa", 101325.0, "Pa", "ambient pressure")
    imp = add_impactor(dae)
    prm = declare_bag_parameters(dae, "bag", structure, p_atm)
    s, ds = imp.displacement, imp.velocity
    if structure.inflating:     # the run starts at the firing, above the bag
        start_before_contact(dae, imp, prm.inflator["fire"])
        s, ds = ca.fmax(s, 0), ca.if_else(s > 0, ds, 0)
    bag = add_airbag(dae, prm, s, ds, name="bag")
    imp.apply_force(dae, bag.force)
    # along the impact direction: negative while the bag decelerates the impactor
    dae.output("accel_g", (imp.gravity - bag.force / imp.mass) / G0)
    return dae.build()


#: summary.json values as the exported C program reads them (the same as BagRun.summary)
SUMMARY_RULES = (
    SummaryRule("", "peak_force_N", MAX, "bag.force_N"),
    SummaryRule("", "displacement_at_peak_force_m", AT_MAX_OF, "displacement_m", of="bag.force_N"),
    SummaryRule("", "max_displacement_m", MAX, "displacement_m"),
    SummaryRule("", "peak_deceleration_g", NEG_MIN, "accel_g"),
    SummaryRule("", "peak_pressure_gauge_Pa", MAX, "bag.pressure_gauge_Pa"),
    # the bag crushed flat (components/airbag.py: BOTTOMED_AT): when, at what speed, and
    # the kinetic energy it did not absorb; null if it did not bottom
    SummaryRule("bottomed", "t_s", EVENT_TIME, before="bag.bottomed_out"),
    SummaryRule("bottomed", "velocity_mps", AT_EVENT, "velocity_mps", before="bag.bottomed_out"),
    SummaryRule("bottomed", "kinetic_energy_J", AT_EVENT, "impactor.kinetic_energy_J",
                before="bag.bottomed_out"),
)
#: with an inflator (the run starts at its firing): the state the inflation produced at
#: contact, and the inflator's peak mass flow
INFLATION_RULES = (
    SummaryRule("inflation", "contact_t_s", EVENT_TIME, before="contact"),
    SummaryRule("inflation", "gauge_at_contact_Pa", AT_EVENT, "bag.pressure_gauge_Pa", before="contact"),
    SummaryRule("inflation", "fill_fraction_at_contact", AT_EVENT, "bag.fill_fraction", before="contact"),
    SummaryRule("inflation", "gas_mass_at_contact_kg", AT_EVENT, "bag.gas_mass_kg", before="contact"),
    SummaryRule("inflation", "gas_temperature_at_contact_K", AT_EVENT, "bag.gas_temperature_K",
                before="contact"),
    SummaryRule("inflation", "supplied_mass_at_contact_kg", AT_EVENT, "bag.inflator.supplied_mass_kg",
                before="contact"),
    SummaryRule("inflation", "peak_mass_flow_kg_per_s", MAX, "bag.inflator.mass_flow_kg_per_s"),
)
SETTING_KEYS = ("simulation.t_end_s", "simulation.output_step_s", "simulation.rtol",
                "simulation.atol", "simulation.max_step_s")


def plan(case: "BagCase", rtol: float | None = None, atol: float | None = None) -> RunPlan:
    """Settings, recorded signals and terminal events of a bag run (Fig 3 criteria end it)."""
    v = case.values_by_key
    terminal = set(FIG3_EVENTS) & {e.name for e in case.model().events}   # an inflating bag has fewer
    if v["simulation.stop_at_max_compression"]:
        terminal.add("max_compression")
    return RunPlan(t_end_s=v["simulation.t_end_s"], rtol=rtol or v["simulation.rtol"],
                   atol=atol or v["simulation.atol"], output_step_s=v["simulation.output_step_s"],
                   max_step_s=v["simulation.max_step_s"], terminal=frozenset(terminal),
                   setting_keys=SETTING_KEYS,
                   terminal_keys={"max_compression": "simulation.stop_at_max_compression"},
                   history=dict(HISTORY_COLUMNS),
                   rules=summary_rules(case),
                   readings=case_readings(case) + window_readings(summary_rules(case)))


def case_readings(case: "BagCase") -> tuple:
    """``case``: the file, every ``--set`` override, the exported program's parameter
    file (null in Python)."""
    return (SummaryRule("case", "source", TEXT, text=json.dumps(case.source)),
            SummaryRule("case", "overrides", OVERRIDES, text=json.dumps(list(case.overrides))),
            SummaryRule("case", "parameters_file", PARAMETERS_FILE))


def summary_rules(case: "BagCase") -> tuple:
    return SUMMARY_RULES + (INFLATION_RULES if case.structure.inflating else ())




def sensitivity_keys(prefix: str, vent_model: str) -> list[str]:
    """The airbag design's own parameters: semi-axes, initial pressure, vent, stretch."""
    vent = (["vent.rate_Pa_per_s"] if vent_model == "constant_rate"
            else ["vent.area_m2", "vent.discharge_coefficient"])
    return [prefix + k for k in ["semi_axis_x_m", "semi_axis_y_m", "p0_gauge_Pa", *vent,
                                 "stretch_m2_per_N"]]


@dataclass
class BagCase:
    """A validated single-bag case file: values by dotted key, plus its origin."""

    source: str
    values_by_key: dict
    #: the --set overrides it was loaded with (recorded in its summary)
    overrides: tuple = ()
    kind = "bag"

    @property
    def vent_model(self) -> str:
        return self.values_by_key["bag.vent.model"]

    @property
    def area_model(self) -> str:
        return self.values_by_key["bag.area_model"]

    @property
    def valve_points(self) -> int:
        """Points of the relief valve's area table (0: none)."""
        return len(self.values_by_key[VALVE[0]])

    @property
    def structure(self) -> BagStructure:
        """What the bag's model is made of (components/airbag.py)."""
        v = self.values_by_key
        kind = v["bag.inflator.kind"]
        return BagStructure(self.vent_model, self.area_model, self.valve_points,
                            anti_bottoming=v[INNER_X] > 0, passage=v[PASSAGE] > 0, inflator=kind,
                            inflator_points=len(v["bag.inflator.time_s"]) if kind == "generator" else 0)

    def options(self) -> dict:
        return {}

    def model(self) -> Model:
        return bag_model(self.structure)

    def plan(self, model: Model | None = None, rtol: float | None = None,
             atol: float | None = None) -> RunPlan:
        return plan(self, rtol, atol)

    def parameters(self, model: Model) -> np.ndarray:
        return model.parameter_vector(
            {k: v for k, v in self.values().items() if k in model.param_names})

    def values(self) -> dict[str, float]:
        """All numeric keys (lists expanded to key[i]) -> value."""
        return cfg.numeric_values(self.values_by_key.items())

    def settings(self) -> dict:
        return dict(self.values_by_key)

    def schema(self) -> dict[str, Field]:
        return SCHEMA

    def relations(self) -> list:
        """The relations between keys, and the valve table's order (its Field checks
        that in Python; the exported program by these relations)."""
        return (relations(self.values_by_key) + validity.order_relations(VALVE[0], self.valve_points)
                + validity.order_relations("bag.inflator.time_s", self.structure.inflator_points))

    def sensitivity_parameters(self, model: Model) -> list[str]:
        return sensitivity_keys("bag.", self.vent_model)

    def command(self, verb: str) -> str:
        return f"crashdae {verb} {self.source}"

    def sweep_columns(self) -> dict[str, str]:
        return {k: k for k in SWEEP_RESULTS}

    def run(self, model: Model, result) -> "BagRun":
        return BagRun(self, model, result)

    def reference(self) -> dict:
        """The stored KRASH spring (paper Tables 2-4), empty if the file has none."""
        ref = {k[len("krash_spring."):]: v for k, v in self.values_by_key.items()
               if k.startswith("krash_spring.")}
        return ref if ref.get("F1_N") else {}


def _inflation_line(inflation) -> str:
    """What the inflation produced at contact, for the terminal line ("" without one)."""
    if not inflation or inflation["contact_t_s"] is None:
        return ""
    return (f"inflated to {inflation['gauge_at_contact_Pa'] / 1e3:.2f} kPa gauge at contact "
            f"(t = {inflation['contact_t_s']:.4f} s after firing, "
            f"{inflation['fill_fraction_at_contact']:.1%} full, {inflation['gas_mass_at_contact_kg']:.3f} kg "
            f"at {inflation['gas_temperature_at_contact_K']:.0f} K); ")


#: a sweep's result columns (summary keys)
SWEEP_RESULTS = ("peak_force_N", "max_displacement_m", "peak_deceleration_g",
                 "peak_pressure_gauge_Pa")


@dataclass
class BagRun(Run):
    """A solved bag case; its summary is its rules' values (SUMMARY_RULES)."""

    def history_columns(self) -> dict[str, str]:
        return dict(HISTORY_COLUMNS)

    def describe(self) -> str:
        s = self.summary()
        return (f"{self.case.source}: peak force {s['peak_force_N'] / 1e3:.3f} kN at "
                f"{s['displacement_at_peak_force_m']:.4f} m, max displacement "
                f"{s['max_displacement_m']:.4f} m, peak deceleration "
                f"{s['peak_deceleration_g']:.2f} g; "
                + _inflation_line(s.get("inflation"))
                + ("" if s["bottomed"]["t_s"] is None else
                   f"BOTTOMED at {s['bottomed']['velocity_mps']:.2f} m/s "
                   f"({s['bottomed']['kinetic_energy_J'] / 1e3:.2f} kJ not absorbed); ")
                + f"end: {s['end_reason']} at "
                f"t = {s['end_time_s']:.6f} s ({s['solver']['name']}, "
                f"{s['solver']['steps']} steps)")
