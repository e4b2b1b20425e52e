"""A stroking crashworthy seat: an energy absorber between the seat frame and the
bucket with its occupant (issue 12).

The absorber is a crush element (``components/crush.py``) on its deflection delta (the
bucket's downward travel relative to the frame, the occupant's static weight
included):

* loading: a load-stroke curve through (0, 0) and the points (delta_i, F_i); a
  fixed-load absorber is two points of equal load, (elastic deflection, F_L) and
  (available stroke, F_L).  Beyond the last point (the stroke used up) the seat
  bottoms with the stiffness k_b of its structure;
* unloading: with the first segment's elastic slope F_1 / delta_1 from the
  permanent set (an absorber does not spring back; the set is the stroke used).

The absorber always carries its occupant, so its contact is not smoothed.  Returns
the force on the bucket (up) and the power absorbed, whose integral (the
absorber's work, elastic and dissipated) enters the energy audit.  Values and
sources: docs/models/occupants.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.components.crush import crush_force


@dataclass
class Seat:
    force: ca.SX            # N on the bucket, upward
    absorbed_power: ca.SX   # W into the absorber
    stroke: ca.SX           # m, the absorber's deflection


def add_stroking_seat(dae, name: str, stroke, stroke_rate, *, stroke_points, force_points,
                      bottoming_stiffness, plastic_time_s) -> Seat:
    """The absorber ``name`` on ``stroke`` (m, positive as the bucket moves down the
    frame) and its rate; outputs ``<name>.force_N``, ``.stroke_used_m`` and
    ``.stroke_margin_m`` (available stroke, the last point, minus the stroke)."""
    force, power = crush_force(dae, name, stroke, stroke_rate, list(stroke_points),
                               list(force_points), contact_eps=None,
                               unloading_slope=force_points[0] / stroke_points[0],
                               plastic_time_s=plastic_time_s, end_slope=bottoming_stiffness)
    dae.output(f"{name}.force_N", force)
    dae.output(f"{name}.stroke_used_m", stroke)
    dae.output(f"{name}.stroke_margin_m", stroke_points[-1] - stroke)
    return Seat(force, power, stroke)
