"""One airbag as an index-1 DAE component (paper eqs 6-16, Fig 3).

Unknowns per bag: volume V and absolute pressure P (algebraic), and one gas
state: the cumulative vent decrement q (Pa) for the paper's constant-rate vent,
or the gas mass fraction mu = m / m0 for the orifice vent.  Constraints:

    0 = V - V_r(s) (1 + S (P - P_a))          stretch, eq 14
    0 = P - P0 (V0 / V)^gamma + q             isentropic gas with vent, eqs 13, 16
    0 = P - P0 (mu V0 / V)^gamma              isentropic gas of mass mu m0 (orifice)

V0 = V_r(0) (1 + S p0): the bag is pre-stretched by its initial gauge pressure.
The bag never pulls: F = max(P - P_a, 0) A(s).

Energy bookkeeping (all in J, exact identities of the equations above):
  gas internal energy   U = P V / (gamma - 1)
  atmosphere work       P_a (V - V0)
  stretch work          int (P - P_a) d(V - V_r)
                        = S/2 (V_r g^2 - V_r0 g0^2) + int S/2 g^2 dV_r,  g = P - P_a
  vented energy         constant rate: gamma q V / (gamma - 1) - int k V dt
                        orifice:       int mdot h dt,  h = gamma/(gamma-1) P / rho
  slack work            int -min(P - P_a, 0) A ds  (the no-pull clamp's share)
so that the impactor's work on the bag equals their sum (docs/theory.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.components import ellipsoid, vent as venting
from crashdae.core.dae import DAE


#: a bag compressed by this fraction of its height 2Y has bottomed (Fig 3's s > 2Y): the
#: last percent holds the folded fabric, and there the gas volume and the contact
#: area's change vanish together, which no integrator can follow to the end
BOTTOMED_AT = 0.99
#: beyond BOTTOMED_AT the compression a bag in an aircraft sees levels off, within this
#: fraction of its height, at (BOTTOMED_AT + FLAT_BLEND / 2) 2Y: the bag lies flat
FLAT_BLEND = 0.005


def flattened(s, Y):
    """(s_bag, ds_bag/ds): the compression s as the bag sees it, equal to s up to
    BOTTOMED_AT of the height 2Y, then levelling off (C1: s - (s - a)^2 / (2 d) over
    [a, a + d], d = FLAT_BLEND 2Y) so that the gas volume stays positive.  The force
    the bag exerts, F ds_bag/ds, fades to zero as it flattens: the airframe's belly,
    which reaches the ground at s = 2Y, takes over (docs/theory.md)."""
    a, d = 2 * Y * BOTTOMED_AT, 2 * Y * FLAT_BLEND
    u = ca.fmin(ca.fmax(s - a, 0), d)
    return s - ca.fmax(s - a - d, 0) - u**2 / (2 * d), 1 - u / d


@dataclass
class AirbagTerms:
    """What a bag hands back to the structure it is attached to."""

    force: ca.SX          # N, on the impactor / airframe, >= 0
    pressure: ca.SX       # Pa absolute
    volume: ca.SX         # m^3
    area: ca.SX           # m^2 contact area


@dataclass
class BagParameters:
    """The parameter symbols of one bag design, shared by all bags built from it."""

    vent_model: str
    X: ca.SX
    Y: ca.SX
    p0_gauge: ca.SX
    stretch: ca.SX
    gamma: ca.SX
    p_atm: ca.SX
    vent: dict


def declare_bag_parameters(dae: DAE, prefix: str, vent_model: str, p_atm,
                           valve_points: int = 0) -> BagParameters:
    """Declare ``{prefix}.<key>`` parameters with the model-file key names;
    ``valve_points``: the length of the orifice's area-versus-gauge table (0: none,
    the orifice has its fixed area)."""
    if vent_model not in venting.VENT_MODELS:
        raise ValueError(f"unknown vent model {vent_model!r}")
    prm = lambda key, default, unit, doc: dae.parameter(f"{prefix}.{key}", default, unit, doc)
    vent = {}
    if vent_model == "constant_rate":
        vent["k"] = prm("vent.rate_Pa_per_s", 400e3, "Pa/s", "pressure decrement rate k, eq 15")
    else:
        vent["T0"] = prm("gas_temperature_K", 293.15, "K", "initial gas temperature")
        vent["R"] = prm("gas_constant_J_per_kgK", 287.05, "J/(kg K)", "gas constant")
        vent["area"] = prm("vent.area_m2", 0.0, "m^2", "vent area")
        vent["cd"] = prm("vent.discharge_coefficient", 0.6, "-", "vent discharge coefficient")
        vent["leak"] = prm("vent.porosity_m3_per_s_Pa", 0.0, "m^3/(s Pa)", "fabric leak coefficient")
        vent["dp_reg"] = prm("vent.regularisation_Pa", 1.0, "Pa",
                             "orifice law linear below this gauge pressure")
        vent["burst"] = prm("vent.burst_gauge_Pa", 0.0, "Pa",
                            "orifice closed until this gauge pressure, 0 = open from the start")
        vent["t_open"] = prm("vent.open_after_contact_s", venting.NEVER_S, "s",
                             "orifice opens this long after contact (default: never)")
        vent["tau"] = prm("vent.opening_time_s", 1e-3, "s", "time constant of the opening")
        table = "vent.area_vs_gauge"
        vent["valve"] = ([prm(f"{table}.gauge_Pa[{i}]", 1e4 * (i + 1), "Pa", "valve table: gauge pressure")
                          for i in range(valve_points)],
                         [prm(f"{table}.area_m2[{i}]", 0.0, "m^2", "valve table: vent area")
                          for i in range(valve_points)]) if valve_points else None
    return BagParameters(
        vent_model=vent_model,
        X=prm("semi_axis_x_m", 0.6, "m", "horizontal semi-axis X (Fig 2)"),
        Y=prm("semi_axis_y_m", 0.5, "m", "vertical semi-axis Y, bag height 2Y (Fig 2)"),
        p0_gauge=prm("p0_gauge_Pa", 4000.0, "Pa", "initial gauge pressure"),
        stretch=prm("stretch_m2_per_N", 2e-6, "m^2/N", "fabric stretch factor S, eq 14"),
        gamma=prm("gamma", 1.4, "-", "isentropic exponent, eq 13"),
        p_atm=p_atm, vent=vent)


def add_airbag(dae: DAE, prm: BagParameters, compression, compression_rate, *,
               name: str = "bag", area_model: str = "exact", area_fraction=1.0,
               vent_cutoff_Pa=None, contact=None) -> AirbagTerms:
    """Add one bag compressed by ``compression`` (m) at rate ``compression_rate``.

    Variables, outputs and events are named ``{name}.*``.  ``area_fraction``
    multiplies X^2 (the paper's sub-bags: n springs per bag each carry area and
    volume / n at equal pressure).  ``vent_cutoff_Pa`` (crash model): venting
    stops smoothly once the bag is at ambient pressure, q' = k (1 + tanh(g /
    cutoff)) / 2, instead of the paper's run ending there (Fig 3).  ``contact``:
    positive while the bag touches the ground (default: the compression), the clock
    of a timed vent.
    """
    X, Y, p0, S, gamma, p_atm = (prm.X * ca.sqrt(area_fraction), prm.Y, prm.p0_gauge,
                                 prm.stretch, prm.gamma, prm.p_atm)
    prefix = name
    s, ds = compression, compression_rate
    V_r = ellipsoid.rigid_volume(X, Y, s)
    V_r0 = ellipsoid.rigid_volume(X, Y, 0)
    A = ellipsoid.contact_area(X, Y, s, area_model)
    A_exact = ellipsoid.contact_area(X, Y, s, "exact")   # = -dV_r/ds
    P0 = p_atm + p0
    V0 = V_r0 * (1 + S * p0)

    # unknowns made dimensionless by the initial state so that one absolute
    # tolerance means the same for a 60 l passenger bag and a 750 l helicopter bag
    E0 = P0 * V0                                       # J, energy scale of the bag
    V = V0 * dae.algebraic(f"{prefix}.volume_ratio", 1.0, unit="V/V0")
    P = P0 * dae.algebraic(f"{prefix}.pressure_ratio", 1.0, unit="P/P0")
    g = P - p_atm
    dae.constraint(f"{prefix}.stretch", (V - V_r * (1 + S * g)) / V0)        # eq 14

    vent_energy = _add_gas(dae, prefix, prm, V, P, V0, P0, area_fraction, E0,
                           g, vent_cutoff_Pa, s if contact is None else contact)

    # stretch work: S/2 (V_r g^2 - V_r0 p0^2) + int S/2 g^2 dV_r, dV_r = -A ds
    w_path = E0 * dae.integral(f"{prefix}.stretch_path_work_ratio",
                               -S / 2 * g**2 * A_exact * ds / E0, unit="J/(P0 V0)")
    force = ca.fmax(g, 0) * A
    # the bag never pulls: below ambient pressure the clamp discards the work
    # g A ds the gas still exchanges (zero whenever the bag is pressurised)
    w_slack = E0 * dae.integral(f"{prefix}.slack_work_ratio",
                                -ca.fmin(g, 0) * A_exact * ds / E0, unit="J/(P0 V0)")
    dae.output(f"{prefix}.force_N", force)
    dae.output(f"{prefix}.pressure_gauge_Pa", g)
    dae.output(f"{prefix}.volume_m3", V)
    dae.output(f"{prefix}.contact_area_m2", A)
    dae.output(f"{prefix}.compression_rate_mps", ds)
    dae.energy(f"{prefix}.gas_internal_energy_J", P * V / (gamma - 1))
    dae.energy(f"{prefix}.atmosphere_work_J", p_atm * (V - V0))
    dae.energy(f"{prefix}.stretch_work_J", S / 2 * (V_r * g**2 - V_r0 * p0**2) + w_path)
    dae.energy(f"{prefix}.vented_energy_J", vent_energy)
    dae.energy(f"{prefix}.slack_work_J", w_slack)

    _add_fig3_events(dae, prefix, V / V0, g, (2 * Y * BOTTOMED_AT - s) / Y)
    return AirbagTerms(force=force, pressure=P, volume=V, area=A)


def _add_fig3_events(dae, prefix, volume_ratio, gauge, clearance):
    """Fig 3's termination criteria, each positive while the bag model is valid."""
    dae.event(f"{prefix}.volume_exhausted", volume_ratio, "bag volume <= 0 (Fig 3)")
    dae.event(f"{prefix}.pressure_below_ambient", gauge / 1e3,
              "bag pressure below atmospheric (Fig 3)")
    dae.event(f"{prefix}.bottomed_out", clearance,
              f"bag crushed to {1 - BOTTOMED_AT:.0%} of its height 2Y (Fig 3: s > 2Y)")


def _add_gas(dae, prefix, prm: BagParameters, V, P, V0, P0, area_fraction, E0, g,
             vent_cutoff_Pa, contact):
    """Gas law with venting; returns the vented-energy expression (J)."""
    gamma, p_atm = prm.gamma, prm.p_atm
    if prm.vent_model == "constant_rate":
        k = prm.vent["k"]
        if vent_cutoff_Pa is not None:
            k = k * (1 + ca.tanh(g / vent_cutoff_Pa)) / 2
        q_ratio = dae.state(f"{prefix}.vent_decrement_ratio", 0.0, unit="q/P0")
        q = P0 * q_ratio
        dae.derivative(q_ratio, k / P0)                                       # eq 15
        dae.constraint(f"{prefix}.gas", (P - P0 * (V0 / V) ** gamma + q) / P0)  # eq 16
        dae.output(f"{prefix}.vent_decrement_Pa", q)
        int_kV = E0 * dae.integral(f"{prefix}.vent_kV_integral_ratio", k * V / E0,
                                   unit="J/(P0 V0)")
        return gamma * q * V / (gamma - 1) - int_kV

    # orifice + porosity: mass fraction mu = m / m0
    v = prm.vent
    m0 = P0 * V0 / (v["R"] * v["T0"])
    mu = dae.state(f"{prefix}.gas_mass_fraction", 1.0, unit="m/m0")
    rho = mu * m0 / V
    open_fraction = _add_vent_opening(dae, prefix, v, g, contact)
    area = v["area"] if v["valve"] is None else venting.monotone_table(g, *v["valve"])
    dae.output(f"{prefix}.vent_area_m2", area * open_fraction)
    mdot = (venting.orifice_mass_flow(P, rho, p_atm, area * area_fraction * open_fraction,
                                      v["cd"], gamma, v["dp_reg"])
            + venting.porosity_mass_flow(P, rho, p_atm, v["leak"] * area_fraction))
    dae.derivative(mu, -mdot / m0)
    dae.constraint(f"{prefix}.gas", (P - P0 * (mu * V0 / V) ** gamma) / P0)    # eq 13
    dae.output(f"{prefix}.vent_mass_flow_kg_per_s", mdot)
    enthalpy = gamma / (gamma - 1) * P / rho
    return E0 * dae.integral(f"{prefix}.vented_enthalpy_ratio", mdot * enthalpy / E0,
                             unit="J/(P0 V0)")


def _add_vent_opening(dae, prefix, v, g, contact):
    """The orifice's open fraction phi (components/vent.py: a latch state) and the
    recorded event ``{prefix}.vent_opening``; phi = 1 throughout for a vent with
    neither a burst membrane nor a timer."""
    clock = dae.integral(f"{prefix}.contact_time_s", ca.if_else(contact > 0, 1, 0), unit="s")
    phi = dae.state(f"{prefix}.vent_open_fraction",
                    ca.if_else(venting.starts_open(v["burst"], v["t_open"]), 1, 0), unit="-")
    dae.derivative(phi, venting.opening_rate(phi, g, v["burst"], clock, v["t_open"], v["tau"]))
    dae.output(f"{prefix}.vent_open_fraction", phi)
    dae.event(f"{prefix}.vent_opening", venting.opening_margin(g, v["burst"], clock, v["t_open"]),
              "the vent starts to open (burst pressure reached or timer run out)", terminal=False)
    return phi
