"""Rigid impactor on a bag (paper eqs 1-5).

States: displacement s into the bag (m, positive towards the bag) and
velocity v = ds/dt.  m dv/dt = m g - F_bag (eq 5).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.core.dae import DAE


@dataclass
class Impactor:
    displacement: ca.SX
    velocity: ca.SX
    mass: ca.SX
    gravity: ca.SX

    def apply_force(self, dae: DAE, force) -> None:
        """Close eqs 3-5 with the resisting force (N) and add its energy terms."""
        dae.derivative(self.displacement, self.velocity)                     # eq 2
        dae.derivative(self.velocity, self.gravity - force / self.mass)      # eq 5
        dae.output("accel_mps2", self.gravity - force / self.mass)
        dae.energy("impactor.kinetic_energy_J", self.mass * self.velocity**2 / 2)
        dae.energy("impactor.potential_energy_J", -self.mass * self.gravity * self.displacement)


def add_impactor(dae: DAE) -> Impactor:
    m = dae.parameter("impactor.mass_kg", 1000.0, "kg", "impactor mass m_I")
    u0 = dae.parameter("impactor.velocity_mps", 10.0, "m/s", "impact velocity u_0")
    g = dae.parameter("environment.gravity_mps2", 9.81, "m/s^2",
                      "gravity along the impact direction (0 for horizontal tests)")
    s = dae.state("displacement_m", 0.0, scale=0.1, unit="m")
    v = dae.state("velocity_mps", u0, scale=1.0, unit="m/s")
    dae.output("displacement_m", s)
    dae.output("velocity_mps", v)
    dae.event("max_compression", v, "impactor velocity reverses (maximum compression)",
              terminal=False)
    dae.event("bag_left", s / 0.1, "impactor back above the bag's initial top (s < 0, Fig 3)")
    return Impactor(s, v, m, g)


def start_before_contact(dae: DAE, imp: Impactor, lead_time) -> None:
    """Start the run ``lead_time`` before contact (an inflator fires then): the impactor
    falls freely onto the bag and reaches it at s = 0 with the file's u_0, so
    s(0) = -(u_0 t_c - g t_c^2 / 2), v(0) = u_0 - g t_c; the event ``contact`` marks s = 0."""
    u0 = dae.symbol("impactor.velocity_mps")
    dae.start_at(imp.displacement, -(u0 * lead_time - imp.gravity * lead_time**2 / 2))
    dae.start_at(imp.velocity, u0 - imp.gravity * lead_time)
    dae.event("contact", -imp.displacement / 0.1, "the impactor reaches the bag", terminal=False)
