"""KRASH external crush springs: compression-only ground contact.

A spring hangs below a mass point with free length L0; its deflection is
delta = L0 - h (h the point's height above the flat ground).  Loading follows
a piecewise-linear curve through the origin given as points, extended beyond
the last point with the last segment's slope.  Two unloading laws:

* ``elastic``: back along the loading curve (tyres, the paper's airbag springs);
* a separate unloading slope k_u (belly panels): F = min(f(delta), k_u (delta - delta_p)),
  with the permanent set delta_p growing while the elastic trial force exceeds
  the curve, delta_p' = max(k_u (delta - delta_p) - f(delta), 0) / (k_u tau).
  On the loading branch the force is exactly f(delta); tau (s) only delays the
  switch to unloading (regularisation scale, stated in the model file).

Contact onset is smoothed: delta_c = (delta + sqrt(delta^2 + eps^2)) / 2, within
eps/2 of max(delta, 0) (eps in m, stated in the model file); an element that is
always in contact (a seat's absorber, preloaded by its occupant) takes eps = None
and delta_c = delta.  The force is
continuous everywhere (kinks only), so adaptive BDF needs no restarts.
"""
from __future__ import annotations

import casadi as ca


def smooth_ramp(x, eps):
    """(x + sqrt(x^2 + eps^2)) / 2: a C-infinity max(x, 0), error <= eps/2."""
    return (x + ca.sqrt(x**2 + eps**2)) / 2


def smooth_ramp_slope(x, eps):
    """d smooth_ramp / dx = (1 + x / sqrt(x^2 + eps^2)) / 2."""
    return (1 + x / ca.sqrt(x**2 + eps**2)) / 2


def piecewise_linear(x, points_x, points_f, end_slope=None):
    """Continuous piecewise-linear f(x) through (0, 0) and the given points.

    Written as a sum of ramps so that it is defined for every x >= 0: below
    the first point the first slope, beyond the last the last segment's slope
    (or ``end_slope``).  ``points_x`` must increase; (0, 0) is implied.
    """
    xs = [0] + list(points_x)
    fs = [0] + list(points_f)
    slopes = [(fs[i + 1] - fs[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
    if end_slope is not None:
        slopes.append(end_slope)
        xs_kinks = xs[1:]
    else:
        xs_kinks = xs[1:-1]
    f = slopes[0] * x
    for i, xk in enumerate(xs_kinks):
        f = f + (slopes[i + 1] - slopes[i]) * ca.fmax(x - xk, 0)
    return f


def crush_force(dae, name, deflection, deflection_rate, curve_x, curve_f, *, contact_eps,
                unloading_slope=None, plastic_time_s=None, end_slope=None):
    """Force (N, >= 0, pushing the mass point up) of one crush spring.

    Returns (force, absorbed_power): the force on the mass point, and the power
    flowing into the spring, whose integral is the work it has absorbed
    (elastic + dissipated).
    """
    delta_c = deflection if contact_eps is None else smooth_ramp(deflection, contact_eps)
    f_load = piecewise_linear(delta_c, curve_x, curve_f, end_slope)
    if unloading_slope is None:
        force = f_load
    else:
        delta_p = dae.state(f"{name}.permanent_set_m", 0.0, scale=1e-3, unit="m")
        trial = unloading_slope * (delta_c - delta_p)
        dae.derivative(delta_p, ca.fmax(trial - f_load, 0) / (unloading_slope * plastic_time_s))
        force = ca.fmax(ca.fmin(f_load, trial), 0)
    # generalised force conjugate to the real deflection: F d(delta_c)/d(delta),
    # so that the work done on the spring is exactly int F d(delta_c)
    if contact_eps is not None:
        force = force * smooth_ramp_slope(deflection, contact_eps)
    return force, force * deflection_rate
