"""Bag venting laws (paper eqs 15-16, and compressible orifice flow).

``constant_rate``: the paper's model. Pressure falls at a constant rate k
(eq 15) on top of isentropic compression (eq 16); the cumulative decrement
q = integral k dt is the differential state.

``orifice``: isentropic nozzle flow of the bag gas to the atmosphere through
a vent of area A_v with discharge coefficient C_d, choked or unchoked, plus an
optional linear fabric-porosity leak.  The bag gas mass is the state.
"""
from __future__ import annotations

import casadi as ca

VENT_MODELS = ("constant_rate", "orifice")


def critical_pressure_ratio(gamma):
    """p*/p0 = (2 / (gamma + 1))^(gamma / (gamma - 1)); below it the vent chokes."""
    return (2 / (gamma + 1)) ** (gamma / (gamma - 1))


def orifice_mass_flow(P, rho, P_atm, area, discharge_coefficient, gamma, regularisation_Pa):
    """Mass flow (kg/s) out of a bag at absolute pressure P and gas density rho.

    mdot = C_d A_v sqrt(P rho) psi(r),  r = P_atm / P, with
      unchoked (r > r*):  psi^2 = 2 gamma/(gamma-1) (r^(2/gamma) - r^((gamma+1)/gamma))
      choked   (r <= r*): psi^2 = gamma (2/(gamma+1))^((gamma+1)/(gamma-1))
    (standard isentropic nozzle flow; continuous at r*).  Near r = 1 the flow
    behaves like sqrt(2 rho dP), whose slope is infinite at dP = 0; psi is
    regularised as psi^2 / sqrt(psi^2 + delta^2), delta^2 = 2 dP_reg / P,
    which is linear in dP below dP_reg and within 1% of psi above 50 dP_reg.
    No inflow: psi = 0 for P <= P_atm.
    """
    r = P_atm / P
    r_crit = critical_pressure_ratio(gamma)
    psi2_unchoked = 2 * gamma / (gamma - 1) * (r ** (2 / gamma) - r ** ((gamma + 1) / gamma))
    psi2_choked = gamma * (2 / (gamma + 1)) ** ((gamma + 1) / (gamma - 1))
    psi2 = ca.fmax(ca.if_else(r > r_crit, psi2_unchoked, psi2_choked), 0)
    delta2 = 2 * regularisation_Pa / P
    psi = psi2 / ca.sqrt(psi2 + delta2)
    return discharge_coefficient * area * ca.sqrt(P * rho) * psi


def porosity_mass_flow(P, rho, P_atm, leak_coefficient):
    """Linear fabric leak: volume flow = c_leak (P - P_atm), outward only."""
    return rho * leak_coefficient * ca.fmax(P - P_atm, 0)
