"""The EH101 case's keys: the aircraft file's (by the names it declares), the
scenario's; each a Field with its bounds (core/schema.py)."""
from __future__ import annotations

from crashdae.cases.eh101.calibration_ranges import BY_KEY as CALIBRATION_PARAMETERS
from crashdae.components.gear import GEAR_KEYS
from crashdae.core import schema as cfg
from crashdae.core.schema import Field, REQUIRED

AIRBAG_MODELS = ("spring", "gas")
SEAT_MODELS = ("rigid", "stroking")
#: the occupants, each on its aircraft.<role>_node (docs/models/occupants.md)
OCCUPANTS = ("pilot", "passenger")


#: a calibration multiplier: any factor a fit could reach, and well beyond
SCALE = cfg.both(cfg.positive, cfg.within(0, 100))


def _calibrated(key: str, default: float, check=SCALE) -> Field:
    """A [calibration] key: refused outside ``check``; a warning outside the range the
    calibration explored (cases/eh101/calibration_ranges.py)."""
    prm = CALIBRATION_PARAMETERS.get(key)
    warn = cfg.checked_on(prm.low, prm.high, "", "the calibration explored "
                          "(docs/calibration/report.md)") if prm else None
    return Field("number", default, check, warn=warn,
                 doc=f"calibration multiplier ({key.split('.', 1)[1].replace('_', ' ')})")


AIRCRAFT_FIXED: dict[str, Field] = {
    "aircraft.panel_thickness_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 1, "m")), doc="belly panel depth below the floor nodes (crushable)"),
    "aircraft.ground_clearance_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 10, "m")), doc="belly height above ground when the extended gear touches"),
    "aircraft.lift_node": Field("string", REQUIRED, doc="node that carries the rotor lift"),
    "aircraft.lift_fraction": Field("number", 1.0, cfg.within(0, 2), doc="rotor lift / weight during the crash"),
    "aircraft.pilot_node": Field("string", REQUIRED, doc="node of the pilot's seat"),
    "aircraft.passenger_node": Field("string", REQUIRED, doc="node of the passenger's seat"),
    "aircraft.engine_node": Field("string", REQUIRED, doc="node of the engine"),
    "aircraft.cabin_centre_bag": Field("raw", REQUIRED, doc="the nodes of the cabin-centre bag (paper Fig 15)"),
    "aircraft.pitch_inertia_radius_m": Field("number", 0.3, cfg.both(cfg.positive, cfg.within(0, 10, "m")), doc="radius of gyration of each node's pitch inertia"),
    "aircraft.gravity_mps2": Field("number", 9.81, cfg.both(cfg.positive, cfg.within(0, 100, "m/s^2")), doc="gravity"),
    "aircraft.p_atm_Pa": Field("number", 101325.0, cfg.within(1e3, 1e7, "Pa"), doc="ambient pressure"),
    "calibration.belly_force_scale": _calibrated("calibration.belly_force_scale", 1.0),
    "calibration.pilot_seat_stiffness_scale": _calibrated("calibration.pilot_seat_stiffness_scale", 1.0),
    "calibration.engine_mount_stiffness_scale": _calibrated("calibration.engine_mount_stiffness_scale", 1.0),
    "calibration.structural_damping_ratio": _calibrated("calibration.structural_damping_ratio", 0.05,
                                                         cfg.within(0, 2)),
    "calibration.belly_crush_depth_scale": _calibrated("calibration.belly_crush_depth_scale", 1.0),
    "calibration.belly_bottoming_force_scale": _calibrated("calibration.belly_bottoming_force_scale", 1.0),
    "calibration.passenger_seat_stiffness_scale": _calibrated("calibration.passenger_seat_stiffness_scale", 1.0),
    "calibration.oleo_orifice_area_scale": _calibrated("calibration.oleo_orifice_area_scale", 1.0),
    "calibration.oleo_gas_pressure_scale": _calibrated("calibration.oleo_gas_pressure_scale", 1.0),
    "calibration.oleo_stroke_scale": _calibrated("calibration.oleo_stroke_scale", 1.0),
    "calibration.crash_valve_pressure_scale": _calibrated("calibration.crash_valve_pressure_scale", 1.0),
    "calibration.gear_failure_load_scale": _calibrated("calibration.gear_failure_load_scale", 1.0),
    "regularisation.contact_m": Field("number", 1e-3, cfg.both(cfg.positive, cfg.within(0, 0.05, "m")), doc="smoothing depth of contact onsets"),
    "regularisation.plastic_time_s": Field("number", 1e-4, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s")), doc="time constant of plastic flow in the crush elements"),
    "regularisation.failure_time_s": Field("number", 1e-4, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s")), doc="time constant of a gear leg's failure"),
    "regularisation.vent_cutoff_Pa": Field("number", 1.0, cfg.both(cfg.positive, cfg.within(0, 1e4, "Pa")), doc="gauge pressure below which a bag's vent closes smoothly"),
    "structure.beams": Field("raw", REQUIRED, doc="[node, node, section] of every beam"),
    "occupants.mass_kg": Field("number", 77.1, cfg.both(cfg.positive, cfg.within(0, 300, "kg")),
                               "the 170 lb ATD of 14 CFR 27.562"),
    "occupants.upper_body_fraction": Field("number", 0.44, cfg.in_range(0.05, 1),
                                           "mass above the lumbar spine / occupant mass"),
}


def _seat_schema(role: str) -> dict[str, Field]:
    """A stroking seat's keys (docs/models/occupants.md): the mass it strokes, its
    absorber's load-stroke curve, the stiffness it bottoms with."""
    p = f"seats.{role}."
    return {
        p + "stroking_mass_kg": Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                   cfg.within(0, 1e3, "kg")),
                                    f"{role}'s stroking seat: mass it strokes"),
        p + "stroke_m": Field("list", REQUIRED, cfg.both(cfg.increasing_positive,
                                                         cfg.each(cfg.within(0, 2, "m"))),
                          f"{role}'s stroking seat: absorber load-stroke curve, strokes"),
        p + "force_N": Field("list", REQUIRED, cfg.each(cfg.both(cfg.positive,
                                                                 cfg.within(0, 1e7, "N"))),
                         f"{role}'s stroking seat: absorber load-stroke curve, forces"),
        p + "bottoming_N_per_m": Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                    cfg.within(0, 1e12, "N/m")),
                                   f"{role}'s stroking seat: stiffness at the end of its stroke"),
    }
SCENARIO_SCHEMA: dict[str, Field] = {
    "scenario.velocity_mps": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0.1, 100, "m/s")), "vertical impact velocity",
                                   cfg.checked_on(5, 20, "m/s", "of survivable vertical crashes "
                                                  "(the paper's tests: 11 and 15 m/s)")),
    "scenario.gear": Field("string", REQUIRED, cfg.one_of("up", "down"), "undercarriage"),
    "scenario.t_end_s": Field("number", 0.25, cfg.both(cfg.positive, cfg.within(0, 10, "s")),
                              "end time"),
    "scenario.output_step_s": Field("number", 1e-5, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s")),
                                    "output grid step (history, peaks, filters)"),
    "scenario.rtol": Field("number", 1e-6, cfg.in_range(1e-14, 0.1), "relative tolerance"),
    "scenario.atol": Field("number", 1e-8, cfg.greater_than(1e-20), "absolute tolerance (scaled)"),
}
GEAR_LISTS = ("tyre_deflection_m", "tyre_force_N")
#: what each gear key means (components/gear.py, docs/models/eh101.md)
GEAR_MEANINGS = {
    "axle_mass_kg": "unsprung mass of axle and wheel", "tyre_radius_m": "tyre radius",
    "tyre_deflection_m": "tyre load curve: deflections", "tyre_force_N": "tyre load curve: forces",
    "piston_area_m2": "oleo piston area (gas spring)", "gas_pressure_Pa": "oleo gas pressure, extended",
    "gas_volume_m3": "oleo gas volume, extended", "polytropic_exponent": "oleo gas polytropic exponent",
    "hydraulic_area_m2": "oleo area pushing oil through the orifice",
    "orifice_area_m2": "oleo damping orifice area", "discharge_coefficient": "orifice C_d",
    "oil_density_kg_per_m3": "oil density", "valve_set_pressure_Pa": "crash-release valve: set pressure",
    "valve_area_m2": "crash-release valve: full area", "valve_width_Pa": "crash-release valve: opening width",
    "stroke_m": "oleo stroke", "bottoming_N_per_m": "stiffness at the end of the stroke",
    "extension_stop_N_per_m": "stiffness of the extension stop",
    "failure_load_N": "leg failure load (the leg then carries nothing)"}
#: the range each gear key is meant for (docs/validation.md, input checks)
GEAR_RANGES = {"axle_mass_kg": (0, 1e4, "kg"), "tyre_radius_m": (0, 3, "m"),
               "tyre_deflection_m": (2, "m"), "tyre_force_N": (1e8, "N"),
               "piston_area_m2": (0, 1, "m^2"), "gas_pressure_Pa": (1e4, 1e9, "Pa"),
               "gas_volume_m3": (0, 10, "m^3"), "polytropic_exponent": (1, 2, ""),
               "hydraulic_area_m2": (0, 1, "m^2"), "orifice_area_m2": (0, 1, "m^2"),
               "oil_density_kg_per_m3": (100, 2000, "kg/m^3"),
               "valve_set_pressure_Pa": (1e4, 1e10, "Pa"), "valve_area_m2": (0, 1, "m^2"),
               "valve_width_Pa": (1, 1e9, "Pa"), "stroke_m": (0, 3, "m"),
               "bottoming_N_per_m": (1e3, 1e12, "N/m"), "extension_stop_N_per_m": (1e3, 1e12, "N/m"),
               "failure_load_N": (1e2, 1e10, "N")}
#: calibration multipliers common to every leg: gear key -> [calibration] key (the
#: gas volume follows the stroke, so the strut keeps its compression ratio)
GEAR_SCALES = {"orifice_area_m2": "oleo_orifice_area_scale",
               "gas_pressure_Pa": "oleo_gas_pressure_scale",
               "stroke_m": "oleo_stroke_scale",
               "gas_volume_m3": "oleo_stroke_scale",
               "valve_set_pressure_Pa": "crash_valve_pressure_scale",
               "failure_load_N": "gear_failure_load_scale"}


def _aircraft_schema(raw: dict, origin: str) -> dict[str, Field]:
    """The aircraft schema depends on the names the file declares."""
    schema = dict(AIRCRAFT_FIXED)
    for role in OCCUPANTS:          # another name under [seats] is an unknown key
        if role in (raw.get("seats") or {}):
            schema.update(_seat_schema(role))
    positions = raw.get("airbag_positions")
    if isinstance(positions, dict):         # used by --airbags positions
        schema["airbag_positions.default"] = Field("string", REQUIRED, None,
                                                   "the design of every bag not in a group")
        for group, table in positions.items():
            if isinstance(table, dict):
                p = f"airbag_positions.{group}."
                schema[p + "design"] = Field("string", REQUIRED, None, "the group's design")
                schema[p + "nodes"] = Field("raw", REQUIRED, None, "its bags' nodes")
    belly_names = tuple((raw.get("belly") or {}).keys())
    for name in (raw.get("nodes") or {}):
        p = f"nodes.{name}."
        for key, axis in (("x_m", "x (aft)"), ("y_m", "y (lateral)"), ("z_m", "z (up)")):
            schema[p + key] = Field("number", REQUIRED, cfg.within(-100, 100, "m"),
                                    f"node {name}: position {axis}")
        schema[p + "mass_kg"] = Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                    cfg.within(0, 1e5, "kg")),
                                      f"node {name}: lumped mass")
        schema[p + "belly"] = Field("string", "", cfg.one_of("", *belly_names),
                                    f"node {name}: its belly crush curve ('' = none)")
        schema[p + "springs_per_bag"] = Field("number", 0, cfg.one_of(0, 1, 2, 3),
                                              f"node {name}: springs of its airbag (0 = no bag)")
    for name in (raw.get("sections") or {}):
        p = f"sections.{name}."
        for key, what in (("EA_N", "axial"), ("EI_Nm2", "bending"), ("GJ_Nm2", "torsional")):
            schema[p + key] = Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                  cfg.within(0, 1e12)),
                                    f"beam section {name}: {what} stiffness")
        schema[p + "load_limit_N"] = Field("number", 0.0, cfg.within(0, 1e9, "N"),
                                           f"beam section {name}: load limit (0 = elastic)")
    for name in belly_names:
        p = f"belly.{name}."
        schema[p + "deflection_m"] = Field("list", REQUIRED, cfg.both(
            cfg.increasing_positive, cfg.each(cfg.within(0, 2, "m"))),
            f"belly {name}: crush curve deflections")
        schema[p + "force_N"] = Field("list", REQUIRED, cfg.both(
            cfg.increasing_positive, cfg.each(cfg.within(0, 1e9, "N"))),
            f"belly {name}: crush curve forces")
        schema[p + "unloading_N_per_m"] = Field("number", REQUIRED, cfg.both(
            cfg.positive, cfg.within(0, 1e12, "N/m")), f"belly {name}: unloading slope")
        key = f"calibration.belly_force_scale_{name}"
        schema[key] = _calibrated(key, 1.0)
    for name in (raw.get("gear") or {}):
        p = f"gear.{name}."
        schema[p + "nodes"] = Field("raw", REQUIRED, None, f"gear {name}: its attachment nodes")
        for key in GEAR_KEYS:
            kind = "list" if key in GEAR_LISTS else "number"
            check = (cfg.both(cfg.increasing_positive, cfg.each(cfg.within(0, *GEAR_RANGES[key])))
                     if kind == "list" else
                     cfg.in_range(0, 1) if key == "discharge_coefficient" else
                     cfg.both(cfg.positive, cfg.within(*GEAR_RANGES[key])))
            schema[p + key] = Field(kind, REQUIRED, check, f"gear {name}: {GEAR_MEANINGS[key]}")
    return schema
