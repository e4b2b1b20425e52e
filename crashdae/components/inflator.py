"""Inflation before impact: a gas generator or a stored-gas bottle fills the folded bag,
which unfolds at ambient pressure and then pressurises (docs/theory.md, "Inflation").

The run starts at the firing, ``fire_before_contact_s`` before contact.  The bag's gas
is one ideal gas (``bag.gamma``, ``bag.gas_constant_J_per_kgK``: the inflator's); the
folded bag holds ``packed_volume_fraction`` of its full volume of it at ambient pressure
and temperature.  Its fabric is taut or slack, a complementarity pair

    taut:  V = V_env = V_r(s) (1 + S g),  g >= 0        slack:  g = 0,  V <= V_env

smoothed by Fischer-Burmeister, 0 = a + b - sqrt(a^2 + b^2 + eps^2) with a = (V_env - V)/V0,
b = g/P0: away from the corner a b = eps^2/2, so a taut bag at gauge g lacks
eps^2 P0/(2 g) of V0 (1.3e-7 at 4 kPa) and a slack one is eps^2 P0/(2 a) above ambient.
"""
from __future__ import annotations

import casadi as ca

from crashdae.components import chamber, vent as venting
from crashdae.core.dae import DAE

INFLATORS = ("none", "generator", "bottle")
#: the Fischer-Burmeister smoothing of taut/slack fabric (dimensionless, see above)
UNFOLD_EPS = 1e-4


def declare_inflator_parameters(prm, kind: str, points: int) -> dict:
    """``prm(key, default, unit, doc)`` declares ``{prefix}.inflator.<key>``; ``points``:
    length of a generator's mass-flow table."""
    key = lambda k: f"inflator.{k}"
    out = {"fire": prm(key("fire_before_contact_s"), 0.2, "s", "firing time before contact"),
           "packed": prm(key("packed_volume_fraction"), 0.01, "-",
                         "gas volume of the folded bag / its full volume")}
    if kind == "generator":
        out["table"] = ([prm(key(f"time_s[{i}]"), 0.01 * i, "s", "generator table: time after firing")
                         for i in range(points)],
                        [prm(key(f"mass_flow_kg_per_s[{i}]"), 0.0, "kg/s", "generator table: mass flow")
                         for i in range(points)])
        out["T"] = prm(key("gas_temperature_K"), 600.0, "K", "generator gas temperature")
    elif kind == "bottle":
        out["V"] = prm(key("bottle_volume_m3"), 0.05, "m^3", "bottle volume")
        out["P"] = prm(key("bottle_pressure_Pa"), 20e6, "Pa", "bottle pressure (absolute) at firing")
        out["T"] = prm(key("bottle_temperature_K"), 293.15, "K", "bottle gas temperature at firing")
        out["area"] = prm(key("orifice_area_m2"), 5e-4, "m^2", "bottle outlet orifice")
        out["cd"] = prm(key("discharge_coefficient"), 0.6, "-", "its discharge coefficient")
    else:
        raise ValueError(f"unknown inflator {kind!r} (expected generator or bottle)")
    return out


def packed_state(p_atm, V_pack, P0, V0, gamma):
    """(mu, theta) of the folded bag's gas, V_pack at ambient pressure and the reference
    temperature, against the design state P0, V0 at that temperature
    (components/chamber.py): mu = p_atm V_pack / (P0 V0), theta = (P0 / p_atm)^(gamma - 1)."""
    return p_atm * V_pack / (P0 * V0), (P0 / p_atm) ** (gamma - 1)


def unfolding_residual(V_envelope, V, g, V0, P0):
    """Taut or slack fabric (module docstring), scaled to order one."""
    a, b = (V_envelope - V) / V0, g / P0
    return a + b - ca.sqrt(a**2 + b**2 + UNFOLD_EPS**2)


def add_inflator(dae: DAE, prefix: str, kind: str, p: dict, bag: chamber.Chamber, R, dp_reg, E0):
    """The gas entering the bag: ([(mdot_in, h_in)], mdot back out of the bag).  Declares
    ``{prefix}.mass_flow_kg_per_s``, ``{prefix}.supplied_mass_kg`` and the energy term
    of the inflator (the enthalpy supplied, or the bottle's gas)."""
    gamma = bag.gamma
    if kind == "generator":
        mdot = venting.monotone_table(dae.t, *p["table"])
        h = gamma / (gamma - 1) * R * p["T"]
        supplied = E0 * dae.integral(f"{prefix}.supplied_enthalpy_ratio", mdot * h / E0, unit="J/(P0 V0)")
        dae.energy(f"{prefix}.supplied_enthalpy_J", -supplied)
        inflows, back = [(mdot, h)], 0
        mass = dae.integral(f"{prefix}.supplied_mass", mdot, unit="kg")
    else:
        bottle, out_of_bottle, back = _add_bottle(dae, prefix, p, bag, R, dp_reg)
        inflows, mdot = [(out_of_bottle, bottle.enthalpy)], out_of_bottle - back
        mass = bottle.initial_mass * (1 - bottle.mass_fraction)
    dae.output(f"{prefix}.mass_flow_kg_per_s", mdot)
    dae.output(f"{prefix}.supplied_mass_kg", mass)
    return inflows, back


def _add_bottle(dae, prefix, p, bag, R, dp_reg):
    """A rigid bottle of the same gas blowing down into the bag through its orifice (and
    back, should the bag ever be the higher pressure)."""
    V, P0, gamma = p["V"], p["P"], bag.gamma
    P = P0 * dae.algebraic(f"{prefix}.bottle_pressure_ratio", 1.0, unit="P/P0")
    bottle = chamber.add_chamber(dae, f"{prefix}.bottle", P, V, P0, V, P0 * V / (R * p["T"]),
                                 gamma, inflow=True)
    out_of_bottle, back = venting.passage_mass_flows(P, bottle.density, bag.pressure, bag.density,
                                                     p["area"], p["cd"], gamma, dp_reg)
    chamber.set_flows(dae, bottle, out_of_bottle, [(back, bag.enthalpy)])
    dae.output(f"{prefix}.bottle_pressure_Pa", P)
    dae.energy(f"{prefix}.bottle_internal_energy_J", P * V / (gamma - 1))
    return bottle, out_of_bottle, back
