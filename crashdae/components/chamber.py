"""A control volume of ideal gas: a bag chamber whose gas leaves, and may enter.

States: the mass fraction mu = m / m0 and, for a chamber that gas can enter (a passage
from another chamber, an inflator), the entropy ratio theta = sigma / sigma0 of the
entropy function sigma = P / rho^gamma.  The gas law closes it (algebraic P, V):

    0 = P - P0 theta (mu V0 / V)^gamma                          (eq 13 when theta = 1)

Energy balance of a control volume, U = P V / (gamma - 1), enthalpy h = gamma/(gamma-1) P/rho:
    dU = sum h_in dm_in - h dm_out - P dV
gives, with P = sigma rho^gamma (docs/theory.md, "Chambers"),
    mu'    = (sum mdot_in - mdot_out) / m0
    theta' = theta (gamma - 1) sum (h_in - h) mdot_in / (P V)
Gas leaving does not change sigma: a chamber with outflow only is isentropic, theta = 1,
and carries no theta state.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.core.dae import DAE


@dataclass
class Chamber:
    """One chamber's gas: its symbols and derived quantities."""

    prefix: str
    pressure: ca.SX        # Pa absolute
    volume: ca.SX          # m^3
    mass_fraction: ca.SX   # mu = m / m0 (state)
    entropy_ratio: ca.SX   # theta (state, or 1 without inflow)
    initial_mass: ca.SX    # m0, kg
    gamma: ca.SX

    @property
    def density(self):
        return self.mass_fraction * self.initial_mass / self.volume

    @property
    def enthalpy(self):
        """Specific enthalpy h = gamma/(gamma-1) P/rho (J/kg)."""
        return self.gamma / (self.gamma - 1) * self.pressure / self.density


def add_chamber(dae: DAE, prefix: str, P, V, P0, V0, m0, gamma, *, inflow: bool,
                start=(1.0, 1.0)) -> Chamber:
    """The chamber's states and gas law (residual scaled by P0); its derivatives are set
    by :func:`set_flows` once every flow is known.  ``start``: (mu, theta) at t = 0 (the
    reference state P0, V0, m0 itself by default)."""
    mu = dae.state(f"{prefix}.gas_mass_fraction", start[0], unit="m/m0")
    theta = dae.state(f"{prefix}.entropy_ratio", start[1], unit="sigma/sigma0") if inflow else 1
    dae.constraint(f"{prefix}.gas", gas_law_residual(P, V, P0, V0, gamma, mu, theta if inflow else None))
    return Chamber(prefix, P, V, mu, theta, m0, gamma)


def gas_law_residual(P, V, P0, V0, gamma, mass_fraction=None, entropy_ratio=None):
    """0 = (P - P0 theta (mu V0 / V)^gamma) / P0 (eq 13; mu, theta = 1 where None: a
    sealed, isentropic gas)."""
    compressed = V0 / V if mass_fraction is None else mass_fraction * V0 / V
    scale = P0 if entropy_ratio is None else P0 * entropy_ratio
    return (P - scale * compressed ** gamma) / P0


def set_flows(dae: DAE, chamber: Chamber, outflow, inflows=()) -> None:
    """mu' and theta' from the mass flow leaving (kg/s, >= 0) and the flows entering,
    ``inflows`` = [(mdot_in >= 0, h_in), ...]."""
    mdot_in = sum((m for m, _ in inflows), ca.SX(0))
    dae.derivative(chamber.mass_fraction, (mdot_in - outflow) / chamber.initial_mass
                   if inflows else -outflow / chamber.initial_mass)
    if inflows:
        if isinstance(chamber.entropy_ratio, (int, float)):
            raise ValueError(f"{chamber.prefix}: gas enters a chamber declared without inflow")
        heat = sum(((h - chamber.enthalpy) * m for m, h in inflows), ca.SX(0))
        dae.derivative(chamber.entropy_ratio, chamber.entropy_ratio * (chamber.gamma - 1) * heat
                       / (chamber.pressure * chamber.volume))
    elif not isinstance(chamber.entropy_ratio, (int, float)):
        dae.derivative(chamber.entropy_ratio, 0)
