"""The baseline aircraft's calibration parameters: multipliers of the [calibration]
section of models/eh101.toml, each chosen by physics with a plausible range.

Every multiplier acts on assumed numbers of the model file (docs/models/eh101.md
lists them); none touches an airbag or bag-model number.  The fit works on
log(multiplier) within [low, high]; ``tests`` are the calibration runs whose
targets the parameter can move (the gear is retracted in tests 1 and 2).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CalibrationParameter:
    key: str            # --set key
    low: float
    high: float
    acts_on: str
    reason: str
    tests: tuple[int, ...] = (1, 2, 3)


PARAMETERS = (
    CalibrationParameter("calibration.belly_force_scale_cockpit", 0.5, 2.0,
                         "the cockpit belly's crush forces and unloading slope (u1-u6, u13-u18)",
                         "the crush curves are assumed; crushable subfloors of this class "
                         "differ by about 2x either way, and the cockpit's (under the pilot) "
                         "is built differently from the cabin's"),
    CalibrationParameter("calibration.belly_force_scale_cabin", 0.5, 2.0,
                         "the cabin belly's crush forces and unloading slope (u7-u12, u19-u24)",
                         "as the cockpit's; the cabin floor carries the passenger"),
    CalibrationParameter("calibration.belly_bottoming_force_scale", 0.5, 2.0,
                         "the last (bottoming) force of every belly crush curve",
                         "how hard the crushed subfloor bottoms decides the 15 m/s peaks; "
                         "the assumed 5x step over the plateau is a guess"),
    CalibrationParameter("calibration.belly_crush_depth_scale", 0.7, 1.6,
                         "panel thickness and the deflections of the belly crush curves",
                         "the subfloor depth is assumed (0.20 m); 0.14-0.32 m spans "
                         "transport-helicopter subfloors, and it decides when the belly bottoms "
                         "at 15 m/s"),
    CalibrationParameter("calibration.pilot_seat_stiffness_scale", 0.3, 3.0,
                         "EA, EI, GJ of section seat_pilot",
                         "the cockpit floor and seat flexibility is an assumed section"),
    CalibrationParameter("calibration.passenger_seat_stiffness_scale", 0.3, 3.0,
                         "EA, EI, GJ of section seat_passenger",
                         "the cabin floor and troop seat flexibility is an assumed section"),
    CalibrationParameter("calibration.engine_mount_stiffness_scale", 0.01, 0.1,
                         "EA, EI, GJ of section engine_mount",
                         "elastomeric mounts: 0.3-3 times the Test 1 value"),
    CalibrationParameter("calibration.structural_damping_ratio", 0.03, 0.25,
                         "damping ratio of every beam",
                         "structural damping of riveted airframes, 3-25% of critical"),
    CalibrationParameter("calibration.oleo_orifice_area_scale", 0.3, 3.0,
                         "orifice area of every oleo",
                         "oleo damping sets how long the stroke takes (oleo peak at 0.09 s)",
                         tests=(3,)),
    CalibrationParameter("calibration.oleo_gas_pressure_scale", 0.5, 2.0,
                         "gas preload of every oleo",
                         "the load at which the oleo starts to stroke after the tyre "
                         "(onset at 0.007 s)", tests=(3,)),
    CalibrationParameter("calibration.oleo_stroke_scale", 0.7, 1.6,
                         "stroke and gas volume of every oleo (same compression ratio)",
                         "available stroke of the legs, 0.25-0.72 m main", tests=(3,)),
    CalibrationParameter("calibration.crash_valve_pressure_scale", 0.5, 2.0,
                         "set pressure of every crash-release valve",
                         "'the variation in slopes up to the maximum' (paper)", tests=(3,)),
    CalibrationParameter("calibration.gear_failure_load_scale", 0.5, 4.0,
                         "failure load of every leg",
                         "the drop after the maximum (failure) and its time", tests=(3,)),
)
BY_KEY = {p.key: p for p in PARAMETERS}
