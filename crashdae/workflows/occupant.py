"""Occupant injury criteria on their own: the DRI spine (``components/spine.py``) under a
prescribed seat pulse, for checking the criterion against its analytic solution and
for judging a seat pulse without an aircraft (issue 12).

>>> pulse_dri("half_sine", amplitude_g=20.0, duration_s=0.05)   # doctest: +SKIP
"""
from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from crashdae.core.dae import DAE, Model
from crashdae.analysis.criteria import DRI_LIMIT, LUMBAR_LIMIT_N, PEAK_LIMIT_G  # noqa: F401
from crashdae.components.seat import add_stroking_seat
from crashdae.components.spine import G_DRI, OMEGA_RAD_S, ZETA, add_spine
from crashdae.solve import make_solver


#: pulse shapes: the seat pan's headward acceleration A g f(t / T) for 0 <= t < T, 0 after
PULSES = {
    "half_sine": lambda u: ca.sin(math.pi * u),
    "rectangular": lambda u: ca.SX(1.0) + 0 * u,
}


@lru_cache(maxsize=None)
def pulse_model(shape: str) -> Model:
    """The spine driven by one pulse of ``shape``; parameters pulse.amplitude_g and
    pulse.duration_s (built once per shape)."""
    if shape not in PULSES:
        raise ValueError(f"pulse shape must be one of {', '.join(PULSES)} (got {shape!r})")
    dae = DAE(f"spine[{shape} pulse]")
    amplitude = dae.parameter("pulse.amplitude_g", 20.0, "g", "peak of the seat pulse")
    duration = dae.parameter("pulse.duration_s", 0.05, "s", "length of the seat pulse")
    t = dae.t
    accel = ca.if_else(t < duration, amplitude * G_DRI * PULSES[shape](t / duration), 0.0)
    dae.output("seat_accel_g", accel / G_DRI)
    add_spine(dae, "occupant", accel)
    dae.event("pulse_end", duration - t, "the pulse ends", terminal=False)
    return dae.build()


def pulse_dri(shape: str, amplitude_g: float, duration_s: float, rtol: float = 1e-10,
              output_step_s: float = 1e-5) -> float:
    """Maximum DRI of the spine under one pulse, integrated with IDAS (the pulse, then
    long enough after it for the rebound peak: two natural periods)."""
    model = pulse_model(shape)
    t_end = duration_s + 4 * math.pi / OMEGA_RAD_S
    solver = make_solver("idas", model, rtol=rtol, atol=1e-12, output_step_s=output_step_s,
                         max_step_s=duration_s / 50)
    p = model.parameter_vector({"pulse.amplitude_g": amplitude_g, "pulse.duration_s": duration_s})
    result = solver.solve(p, t_end, set())
    return float(np.max(result["occupant_dri"]))


def exact_pulse_dri(shape: str, amplitude_g: float, duration_s: float, dt: float = 1e-6) -> float:
    """The DRI of one pulse without the solver: the spine is linear, so its response is
    a matrix exponential of the state [X, X'] with the pulse as extra states (the
    rectangle a constant, the half-sine an undamped oscillator), advanced exactly on a
    ``dt`` grid during the pulse and for two spine periods after it.  The maximum on a
    1e-6 s grid is within 1e-8 of the true one."""
    from scipy.linalg import expm
    w, zeta = OMEGA_RAD_S, ZETA
    spine = np.array([[0.0, 1.0], [-w ** 2, -2 * zeta * w]])
    a = amplitude_g * G_DRI
    if shape == "rectangular":                 # [X, X', 1]
        m = np.zeros((3, 3))
        m[:2, :2], m[1, 2] = spine, a
        z0 = np.array([0.0, 0.0, 1.0])
    elif shape == "half_sine":                 # [X, X', s, c], s = sin(pi t / T)
        om = math.pi / duration_s
        m = np.zeros((4, 4))
        m[:2, :2], m[1, 2] = spine, a
        m[2, 3], m[3, 2] = om, -om
        z0 = np.array([0.0, 0.0, 0.0, 1.0])
    else:
        raise ValueError(f"pulse shape must be one of {', '.join(PULSES)} (got {shape!r})")
    xs, z, step = [], z0, expm(m * dt)
    for _ in range(int(round(duration_s / dt))):
        xs.append(z[0])
        z = step @ z
    y, after = (expm(m * duration_s) @ z0)[:2], expm(spine * dt)
    for _ in range(int(4 * math.pi / w / dt)):
        xs.append(y[0])
        y = after @ y
    return w ** 2 * max(xs) / G_DRI


def short_pulse_factor() -> float:
    """DRI / dv of an impulse (dv in m/s): omega e^(-zeta phi / sqrt(1 - zeta^2)) / g with
    phi = atan(sqrt(1 - zeta^2) / zeta), the time of the impulse response's maximum
    (3.96 s/m for Stech and Payne's omega and zeta)."""
    root = math.sqrt(1 - ZETA ** 2)
    return OMEGA_RAD_S * math.exp(-ZETA / root * math.atan(root / ZETA)) / G_DRI


# -- a seat on a floor pulse -------------------------------------------------------
#: floor pulses: headward floor deceleration A g f(t / T) for 0 <= t < T
FLOOR_PULSES = {
    "triangular": lambda u: 1 - ca.fabs(2 * u - 1),       # peak at T/2 (14 CFR 27.562 style)
    "rectangular": lambda u: ca.SX(1.0) + 0 * u,
}
SEAT_DEFAULTS = {
    "seat.stroking_mass_kg": 90.0, "seat.limit_load_N": 12e3, "seat.stroke_m": 0.3,
    "seat.elastic_deflection_m": 2e-3, "seat.bottoming_N_per_m": 5e6,
    "regularisation.plastic_time_s": 1e-5,
}


@lru_cache(maxsize=None)
def seat_test_model(pulse: str) -> Model:
    """A stroking seat with its occupant on a floor decelerated by one ``pulse``.

    In the floor's frame, with the 1 g weight balanced (as the aircraft's 1 g lift):
    m delta'' = m a_floor(t) - F_seat(delta), delta the stroke; the seat pan (and the
    occupant's pelvis) decelerates at F_seat / m, which drives the DRI spine.  Energy in
    that frame: m delta'^2 / 2 + absorber work = work of the inertial force m a_floor."""
    if pulse not in FLOOR_PULSES:
        raise ValueError(f"floor pulse must be one of {', '.join(FLOOR_PULSES)} (got {pulse!r})")
    dae = DAE(f"seat test[{pulse} pulse]")
    peak = dae.parameter("pulse.peak_g", 30.0, "g", "peak floor deceleration")
    duration = dae.parameter("pulse.duration_s", 0.062, "s", "length of the floor pulse")
    P = {k: dae.parameter(k, v) for k, v in SEAT_DEFAULTS.items()}
    m = P["seat.stroking_mass_kg"]
    t = dae.t
    a_floor = ca.if_else(t < duration, peak * G_DRI * FLOOR_PULSES[pulse](t / duration), 0.0)
    delta = dae.state("seat.stroke_position_m", 0.0, scale=0.01, unit="m")
    rate = dae.state("seat.stroke_rate_mps", 0.0, scale=1.0, unit="m/s")
    seat = add_stroking_seat(dae, "seat", delta, rate,
                             stroke_points=[P["seat.elastic_deflection_m"], P["seat.stroke_m"]],
                             force_points=[P["seat.limit_load_N"], P["seat.limit_load_N"]],
                             bottoming_stiffness=P["seat.bottoming_N_per_m"],
                             plastic_time_s=P["regularisation.plastic_time_s"])
    dae.derivative(delta, rate)
    dae.derivative(rate, a_floor - seat.force / m)
    dae.output("floor_accel_g", a_floor / G_DRI)
    dae.output("seat_accel_g", seat.force / m / G_DRI)
    add_spine(dae, "occupant", seat.force / m)
    dae.energy("seat.relative_kinetic_J", m * rate ** 2 / 2)
    dae.energy("seat.absorber_work_J", dae.integral("seat.absorber_work", seat.absorbed_power,
                                                    scale=1e3, unit="J"))
    dae.energy("seat.pulse_work_J", -dae.integral("seat.pulse_work", m * a_floor * rate,
                                                  scale=1e3, unit="J"))
    dae.event("pulse_end", duration - t, "the floor pulse ends", terminal=False)
    return dae.build()


def seat_test(pulse: str, peak_g: float, duration_s: float, seat: dict | None = None,
              rtol: float = 1e-8, output_step_s: float = 1e-5):
    """The seat (``SEAT_DEFAULTS`` with ``seat`` over them) on one floor pulse, to two
    spine periods after the relative motion has stopped; returns the Result."""
    model = seat_test_model(pulse)
    values = {**SEAT_DEFAULTS, **(seat or {}), "pulse.peak_g": peak_g, "pulse.duration_s": duration_s}
    v_rel = peak_g * G_DRI * duration_s          # at most the floor's velocity change
    a_seat = values["seat.limit_load_N"] / values["seat.stroking_mass_kg"]
    t_end = duration_s + v_rel / a_seat + 4 * math.pi / OMEGA_RAD_S
    solver = make_solver("idas", model, rtol=rtol, atol=1e-10, output_step_s=output_step_s,
                         max_step_s=duration_s / 50)
    return solver.solve(model.parameter_vector(values), t_end, set())
