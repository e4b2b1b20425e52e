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
    return Field("number", default, check, warn=warn)


AIRCRAFT_FIXED: dict[str, Field] = {
    "aircraft.panel_thickness_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 1, "m"))),
    "aircraft.ground_clearance_m": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0, 10, "m"))),
    "aircraft.lift_node": Field("string", REQUIRED),
    "aircraft.lift_fraction": Field("number", 1.0, cfg.within(0, 2)),
    "aircraft.pilot_node": Field("string", REQUIRED),
    "aircraft.passenger_node": Field("string", REQUIRED),
    "aircraft.engine_node": Field("string", REQUIRED),
    "aircraft.cabin_centre_bag": Field("raw", REQUIRED),
    "aircraft.pitch_inertia_radius_m": Field("number", 0.3, cfg.both(cfg.positive, cfg.within(0, 10, "m"))),
    "aircraft.gravity_mps2": Field("number", 9.81, cfg.both(cfg.positive, cfg.within(0, 100, "m/s^2"))),
    "aircraft.p_atm_Pa": Field("number", 101325.0, cfg.within(1e3, 1e7, "Pa")),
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
    "regularisation.contact_m": Field("number", 1e-3, cfg.both(cfg.positive, cfg.within(0, 0.05, "m"))),
    "regularisation.plastic_time_s": Field("number", 1e-4, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s"))),
    "regularisation.failure_time_s": Field("number", 1e-4, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s"))),
    "regularisation.vent_cutoff_Pa": Field("number", 1.0, cfg.both(cfg.positive, cfg.within(0, 1e4, "Pa"))),
    "structure.beams": Field("raw", REQUIRED),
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
                                                                   cfg.within(0, 1e3, "kg"))),
        p + "stroke_m": Field("list", REQUIRED, cfg.both(cfg.increasing_positive,
                                                         cfg.each(cfg.within(0, 2, "m")))),
        p + "force_N": Field("list", REQUIRED, cfg.each(cfg.both(cfg.positive,
                                                                 cfg.within(0, 1e7, "N")))),
        p + "bottoming_N_per_m": Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                    cfg.within(0, 1e12, "N/m"))),
    }
SCENARIO_SCHEMA: dict[str, Field] = {
    "scenario.velocity_mps": Field("number", REQUIRED, cfg.both(cfg.positive, cfg.within(0.1, 100, "m/s")), "vertical impact velocity",
                                   cfg.checked_on(5, 20, "m/s", "of survivable vertical crashes "
                                                  "(the paper's tests: 11 and 15 m/s)")),
    "scenario.gear": Field("string", REQUIRED, cfg.one_of("up", "down"), "undercarriage"),
    "scenario.t_end_s": Field("number", 0.25, cfg.both(cfg.positive, cfg.within(0, 10, "s"))),
    "scenario.output_step_s": Field("number", 1e-5, cfg.both(cfg.positive, cfg.within(0, 1e-2, "s"))),
    "scenario.rtol": Field("number", 1e-6, cfg.in_range(1e-14, 0.1)),
    "scenario.atol": Field("number", 1e-8, cfg.greater_than(1e-20)),
}
GEAR_LISTS = ("tyre_deflection_m", "tyre_force_N")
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
        for key in ("x_m", "y_m", "z_m"):
            schema[p + key] = Field("number", REQUIRED, cfg.within(-100, 100, "m"))
        schema[p + "mass_kg"] = Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                    cfg.within(0, 1e5, "kg")))
        schema[p + "belly"] = Field("string", "", cfg.one_of("", *belly_names))
        schema[p + "springs_per_bag"] = Field("number", 0, lambda v: None if v in (0, 1, 2, 3)
                                              else f"must be 0 (none), 1, 2 or 3 (got {v:g})")
    for name in (raw.get("sections") or {}):
        p = f"sections.{name}."
        for key in ("EA_N", "EI_Nm2", "GJ_Nm2"):
            schema[p + key] = Field("number", REQUIRED, cfg.both(cfg.positive,
                                                                  cfg.within(0, 1e12)))
        schema[p + "load_limit_N"] = Field("number", 0.0, cfg.within(0, 1e9, "N"), "0 = elastic")
    for name in belly_names:
        p = f"belly.{name}."
        schema[p + "deflection_m"] = Field("list", REQUIRED, cfg.both(
            cfg.increasing_positive, cfg.each(cfg.within(0, 2, "m"))))
        schema[p + "force_N"] = Field("list", REQUIRED, cfg.both(
            cfg.increasing_positive, cfg.each(cfg.within(0, 1e9, "N"))))
        schema[p + "unloading_N_per_m"] = Field("number", REQUIRED, cfg.both(
            cfg.positive, cfg.within(0, 1e12, "N/m")))
        key = f"calibration.belly_force_scale_{name}"
        schema[key] = _calibrated(key, 1.0)
    for name in (raw.get("gear") or {}):
        p = f"gear.{name}."
        schema[p + "nodes"] = Field("raw", REQUIRED)
        for key in GEAR_KEYS:
            kind = "list" if key in GEAR_LISTS else "number"
            check = (cfg.both(cfg.increasing_positive, cfg.each(cfg.within(0, *GEAR_RANGES[key])))
                     if kind == "list" else
                     cfg.in_range(0, 1) if key == "discharge_coefficient" else
                     cfg.both(cfg.positive, cfg.within(*GEAR_RANGES[key])))
            schema[p + key] = Field(kind, REQUIRED, check)
    return schema
