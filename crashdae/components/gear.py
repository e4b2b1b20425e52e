"""Undercarriage leg: tyre in series with an oleo-pneumatic strut.

The axle is a mass with vertical motion z_a (height above ground).  Between
ground and axle the tyre, a compression-only elastic spring (points).  Between
axle and airframe attachment the oleo, stroke x = z_a + L_oleo - z_att
(positive in compression), force

    F = (1 - d) [ (P_g - P_atm) A_p  +  rho A_h^3 / (2 (C_d A_eff)^2) x' |x'|
                  + k_bottom max(x - x_max, 0)  +  k_stop min(x, 0) ]
    P_g = P_g0 (V_g0 / (V_g0 - A_p min(x, x_max)))^n     polytropic gas spring
    A_eff = A_o + phi A_v,  phi = (1 + tanh((dP_o - P_set) / dP_w)) / 2
                                                          crash-release valve
    dP_o = rho/2 (A_h x' / (C_d A_o))^2                   pressure across the orifice
    d' = (1 - d) (max(F_intact / F_fail - 1, 0) + max(d - d_on, 0)) / tau_f
                                    failure above F_fail, self-propagating from d_on

d (0 intact, 1 failed) is irreversible: once the strut has failed it carries no
load (the paper's Fig 15a).  d_on = FAILURE_ONSET (1e-6) keeps an intact leg
intact: without it d = 0 is an unstable equilibrium, and a rounding error of
1e-18 in d grows by e every tau_f until the leg fails (``failure_rate``).  The
extension stop holds the gas preload at full extension; the initial stroke sits
at its equilibrium x0 = -(F0 + m_a g)/k_stop, so the leg starts in equilibrium
and the tyre just touches the ground when the attachment is at the gear height.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.components.crush import crush_force


@dataclass
class GearTerms:
    oleo_force: ca.SX       # N, on the airframe (up) and the axle (down)
    tyre_force: ca.SX
    stroke: ca.SX
    absorbed_power: ca.SX   # into tyre and oleo
    kinetic_energy: ca.SX
    potential_energy: ca.SX


#: failure fraction from which a leg's failure propagates by itself: 1e12 x the
#: rounding error that failed an intact leg, 100 x the absolute tolerance on it
#: (scenario.atol 1e-8, unit scale), and reached within 1e-6 tau_f / overload
FAILURE_ONSET = 1e-6

#: keys of a leg's parameters in the model file ([gear.NAME])
GEAR_KEYS = ("axle_mass_kg", "tyre_radius_m", "tyre_deflection_m", "tyre_force_N",
             "piston_area_m2", "gas_pressure_Pa", "gas_volume_m3", "polytropic_exponent",
             "hydraulic_area_m2", "orifice_area_m2", "discharge_coefficient",
             "oil_density_kg_per_m3", "valve_set_pressure_Pa", "valve_area_m2",
             "valve_width_Pa", "stroke_m", "bottoming_N_per_m", "extension_stop_N_per_m",
             "failure_load_N")


def failure_rate(damage, f_intact, failure_load, failure_time_s):
    """d' of the failure fraction: started by the overload, then self-propagating
    (the d term), so that the failure completes within about failure_time_s x
    ln(1/overload) however slowly the load crossed F_fail (a failing strut does not
    recover).  The self-propagation counts damage above FAILURE_ONSET only: at d = 0 a
    rounding error would otherwise grow as exp(t / failure_time_s).  Below zero it did,
    to -1.7e11 in an IDA run of test 3; above zero, 2.8e-18 left by IDA's Newton update
    in an intact main leg (test 3, design 1 springs, t = 47.3 ms, load 12% of F_fail)
    failed it 0.3 ms later."""
    overload = ca.fmax(ca.fabs(f_intact) / failure_load - 1, 0)
    propagation = ca.fmax(damage - FAILURE_ONSET, 0)
    return (1 - damage) * (overload + propagation) / failure_time_s


def add_gear(dae, name, prm, attach_z0, attach_w, attach_dw, gear_height, gravity, p_atm,
             velocity_z0, contact_eps, failure_time_s) -> GearTerms:
    """Add one leg. ``prm`` maps GEAR_KEYS to parameter symbols (tyre curve: lists).

    attach_z0, attach_w, attach_dw: initial height above ground, vertical
    displacement and velocity of the airframe attachment; gear_height: the
    attachment height at which the extended leg's tyre touches the ground.
    """
    A_p, P_g0, V_g0 = prm["piston_area_m2"], prm["gas_pressure_Pa"], prm["gas_volume_m3"]
    m_a, r_t = prm["axle_mass_kg"], prm["tyre_radius_m"]
    k_stop = prm["extension_stop_N_per_m"]
    F0 = (P_g0 - p_atm) * A_p
    x0 = -(F0 + m_a * gravity) / k_stop
    L_oleo = gear_height - r_t + x0
    za = dae.state(f"{name}.axle_height_m", attach_z0 - gear_height + r_t, scale=0.01, unit="m")
    va = dae.state(f"{name}.axle_velocity_mps", velocity_z0, scale=0.1, unit="m/s")
    damage = dae.state(f"{name}.failure_fraction", 0.0, unit="-")

    # tyre: elastic crush spring between ground and axle
    tyre_force, tyre_power = crush_force(dae, f"{name}.tyre", r_t - za, -va,
                                         prm["tyre_deflection_m"], prm["tyre_force_N"],
                                         contact_eps=contact_eps)
    # oleo
    z_att = attach_z0 + attach_w
    x = za + L_oleo - z_att
    dx = va - attach_dw
    # beyond full stroke the gas is not compressed further (metal-to-metal
    # bottoming takes over), so its volume stays positive
    x_gas = ca.fmin(x, prm["stroke_m"])
    P_g = P_g0 * (V_g0 / (V_g0 - A_p * x_gas)) ** prm["polytropic_exponent"]
    rho, A_h, cd = prm["oil_density_kg_per_m3"], prm["hydraulic_area_m2"], prm["discharge_coefficient"]
    A_o, A_v = prm["orifice_area_m2"], prm["valve_area_m2"]
    dP_o = rho / 2 * (A_h * dx / (cd * A_o)) ** 2
    phi = (1 + ca.tanh((dP_o - prm["valve_set_pressure_Pa"]) / prm["valve_width_Pa"])) / 2
    A_eff = A_o + phi * A_v
    f_gas = (P_g - p_atm) * A_p
    f_damp = rho * A_h**3 / (2 * (cd * A_eff) ** 2) * dx * ca.fabs(dx)
    f_bottom = prm["bottoming_N_per_m"] * ca.fmax(x - prm["stroke_m"], 0)
    f_intact = f_gas + f_damp + f_bottom
    dae.derivative(damage, failure_rate(damage, f_intact, prm["failure_load_N"],
                                        failure_time_s))
    f_oleo = (1 - damage) * (f_intact + k_stop * ca.fmin(x, 0))

    dae.derivative(za, va)
    dae.derivative(va, (tyre_force - f_oleo) / m_a - gravity)
    dae.output(f"{name}.oleo_force_N", f_oleo)
    dae.output(f"{name}.tyre_force_N", tyre_force)
    dae.output(f"{name}.stroke_m", x)
    dae.output(f"{name}.valve_open_fraction", phi)
    dae.output(f"{name}.failure_fraction", damage)
    # power into the leg: tyre compression + oleo stroke (x' > 0 compresses)
    return GearTerms(oleo_force=f_oleo, tyre_force=tyre_force, stroke=x,
                     absorbed_power=tyre_power + f_oleo * dx,
                     kinetic_energy=m_a * va**2 / 2, potential_energy=m_a * gravity * za)
