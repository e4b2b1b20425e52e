"""Bag venting laws (paper eqs 15-16, and compressible orifice flow).

``constant_rate``: the paper's model. Pressure falls at a constant rate k
(eq 15) on top of isentropic compression (eq 16); the cumulative decrement
q = integral k dt is the differential state.

``orifice``: isentropic nozzle flow of the bag gas to the atmosphere through
a vent of area A_v with discharge coefficient C_d, choked or unchoked, plus an
optional linear fabric-porosity leak.  The bag gas mass is the state.  The
orifice may be closed at first and open once (a burst membrane or a timed vent):
its open fraction phi is a latch state that only grows (docs/theory.md).
"""
from __future__ import annotations

import casadi as ca

VENT_MODELS = ("constant_rate", "orifice")
#: ``vent.open_after_contact_s`` when absent: the timed vent never opens in a run
NEVER_S = 1e9
#: a burst membrane opens over this fraction of its burst pressure above it
BURST_WIDTH = 0.01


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


def passage_mass_flows(P_a, rho_a, P_b, rho_b, area, discharge_coefficient, gamma,
                       regularisation_Pa):
    """(a -> b, b -> a): the mass flows (kg/s, >= 0) through an orifice between two
    chambers (OpenRadioss' communicating volumes), each the orifice law above with the
    other chamber as the downstream pressure; one of them is zero."""
    return (orifice_mass_flow(P_a, rho_a, P_b, area, discharge_coefficient, gamma, regularisation_Pa),
            orifice_mass_flow(P_b, rho_b, P_a, area, discharge_coefficient, gamma, regularisation_Pa))


def porosity_mass_flow(P, rho, P_atm, leak_coefficient):
    """Linear fabric leak: volume flow = c_leak (P - P_atm), outward only."""
    return rho * leak_coefficient * ca.fmax(P - P_atm, 0)


def smoothstep(u):
    """C1 step: 0 for u <= 0, 1 for u >= 1, 3u^2 - 2u^3 between."""
    x = ca.fmin(ca.fmax(u, 0), 1)
    return x * x * (3 - 2 * x)


def starts_open(burst_gauge_Pa, open_after_contact_s):
    """A vent with neither a burst membrane nor a timer is open from the start."""
    return ca.logic_and(burst_gauge_Pa <= 0, open_after_contact_s >= NEVER_S)


def opening_rate(open_fraction, gauge_Pa, burst_gauge_Pa, contact_time_s,
                 open_after_contact_s, opening_time_s):
    """d phi / dt of the vent's open fraction phi in [0, 1]: a latch that only grows.

    phi' = (1 - phi) max(d_burst, d_timed) / tau, the drives switching on (C1) once
    the gauge pressure passes the burst pressure p_b (over BURST_WIDTH p_b) or once
    the time in contact passes t_open (over tau).  Once driven, the vent opens with
    time constant tau and stays open when the drive stops: a torn membrane does
    not close.
    """
    width = BURST_WIDTH * ca.fmax(burst_gauge_Pa, 1.0)
    burst = ca.if_else(burst_gauge_Pa > 0,
                       smoothstep((gauge_Pa - burst_gauge_Pa) / width), 0)
    timed = smoothstep((contact_time_s - open_after_contact_s) / opening_time_s)
    return (1 - open_fraction) * ca.fmax(burst, timed) / opening_time_s


def opening_margin(gauge_Pa, burst_gauge_Pa, contact_time_s, open_after_contact_s):
    """Positive until the vent starts to open (an event function): the burst pressure
    not reached and the timer not run out."""
    burst = ca.if_else(burst_gauge_Pa > 0, (burst_gauge_Pa - gauge_Pa) / ca.fmax(burst_gauge_Pa, 1.0), 1)
    return ca.fmin(burst, open_after_contact_s - contact_time_s)


def monotone_table(x, knots_x, knots_y):
    """y(x) through the knots (knots_x increasing), C1 and monotone wherever the knots
    are (piecewise cubic Hermite with Fritsch-Carlson slopes: the weighted harmonic
    mean of the neighbouring secants where they agree in sign, else 0; slope 0 at the
    end knots), constant outside.  Knots may be symbols (parameters): the slopes are
    expressions of them, so derivatives by the table entries exist.

    A relief valve's area against gauge pressure, LS-DYNA's area-versus-pressure
    curve (docs/theory.md)."""
    n = len(knots_x)
    h = [knots_x[k + 1] - knots_x[k] for k in range(n - 1)]
    secant = [(knots_y[k + 1] - knots_y[k]) / h[k] for k in range(n - 1)]
    slope = [ca.SX(0)] * n
    for k in range(1, n - 1):
        a, b = secant[k - 1], secant[k]
        w1, w2 = 2 * h[k] + h[k - 1], h[k] + 2 * h[k - 1]
        # the quotient guarded where unused: a 0/0 there would reach derivatives as NaN
        agree = a * b > 0
        slope[k] = ca.if_else(agree, (w1 + w2) * a * b / ca.if_else(agree, w1 * b + w2 * a, 1), 0)
    y = knots_y[0]
    for k in range(n - 1):
        t = (x - knots_x[k]) / h[k]
        hermite = ((2 * t**3 - 3 * t**2 + 1) * knots_y[k] + (t**3 - 2 * t**2 + t) * h[k] * slope[k]
                   + (-2 * t**3 + 3 * t**2) * knots_y[k + 1] + (t**3 - t**2) * h[k] * slope[k + 1])
        y = ca.if_else(x >= knots_x[k], hermite, y)
    return ca.if_else(x >= knots_x[n - 1], knots_y[n - 1], y)
