"""The occupant's spine: Dynamic Response Index (DRI) and lumbar load (issue 12).

The DRI model (Stech and Payne, 1969; the criterion of MIL-S-58095A crashworthy
aircrew seats and STANAG 4569) is one degree of freedom: the upper body on the
spine, a spring and damper, driven by the acceleration of the seat pan,

    X'' + 2 zeta omega X' + omega^2 X = a_seat(t),     omega = 52.9 rad/s, zeta = 0.224

with X the spinal compression (m) and a_seat the seat pan's acceleration, headward
positive (an aircraft hitting the ground pushes the seat up: a_seat > 0).  DRI(t) =
omega^2 X / g; the criterion is its maximum over the run.

The lumbar load estimate is the force the spine passes to the upper body in the
same model, F = m_upper (omega^2 X + 2 zeta omega X'): the upper body's mass times
its acceleration relative to free fall (docs/models/occupants.md gives the mass and
why this approximates the load an ATD's lumbar load cell reads).

Two states per occupant, integrated with the aircraft to the solver's accuracy,
exported to C and differentiated like every other state.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.core.dae import DAE

OMEGA_RAD_S = 52.9          # Stech and Payne's lumped spinal natural frequency
ZETA = 0.224                # and damping ratio
G_DRI = 9.806               # the g of the DRI's definition (m/s^2)


@dataclass
class Spine:
    compression: ca.SX      # X (m)
    rate: ca.SX             # X' (m/s)
    dri: ca.SX              # omega^2 X / g
    lumbar_load: ca.SX      # N, compressive positive


def add_spine(dae: DAE, occupant: str, seat_accel_mps2, upper_body_mass=None) -> Spine:
    """The DRI spine of ``occupant`` driven by ``seat_accel_mps2`` (headward positive);
    outputs ``<occupant>_dri`` and, with ``upper_body_mass`` (kg), ``<occupant>_lumbar_load_N``.
    The spine starts at rest, unloaded: the seat's 1 g before contact is not counted
    (as the criterion is applied to the crash pulse)."""
    x = dae.state(f"{occupant}.spine_compression_m", 0.0, scale=0.01, unit="m")
    v = dae.state(f"{occupant}.spine_rate_mps", 0.0, scale=1.0, unit="m/s")
    dae.derivative(x, v)
    dae.derivative(v, seat_accel_mps2 - 2 * ZETA * OMEGA_RAD_S * v - OMEGA_RAD_S ** 2 * x)
    dri = OMEGA_RAD_S ** 2 * x / G_DRI
    dae.output(f"{occupant}_dri", dri)
    load = ca.SX(0)
    if upper_body_mass is not None:
        load = upper_body_mass * (OMEGA_RAD_S ** 2 * x + 2 * ZETA * OMEGA_RAD_S * v)
        dae.output(f"{occupant}_lumbar_load_N", load)
    return Spine(x, v, dri, load)
