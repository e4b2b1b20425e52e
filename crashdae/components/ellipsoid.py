"""Ellipsoidal airbag geometry under a flat impactor (paper eqs 6-12, Fig 2).

The bag is an ellipsoid of revolution with horizontal semi-axis X and vertical
semi-axis Y.  A flat plate pressing it by s (the impactor displacement) flattens
both poles by s/2 (eq 8, symmetric about the mid-plane), so the remaining
rigid volume is the ellipsoid between the heights -y and +y, y = Y - s/2.
"""
from __future__ import annotations

import casadi as ca

AREA_MODELS = ("exact", "linearised")


def half_height(Y, s):
    """y = Y - s/2, paper eq 8."""
    return Y - s / 2


def rigid_volume(X, Y, s):
    """V_r(s) = 2 pi X^2 (y - y^3 / (3 Y^2)), paper eqs 10-12.

    Integral of eq 11 over the remaining slab |height| <= y; V_r(0) = 4/3 pi X^2 Y
    (eq 10).  Its derivative is dV_r/ds = -A(s) with the exact area below.
    """
    y = half_height(Y, s)
    return 2 * ca.pi * X**2 * (y - y**3 / (3 * Y**2))


def contact_area(X, Y, s, model: str = "exact"):
    """Flat contact area between plate and bag.

    ``exact``: A = pi X^2 (1 - y^2 / Y^2), paper eqs 6-8 (the ellipse's circular
    cross-section at height y).  ``linearised``: A = pi X^2 s / Y, paper eq 9,
    the first-order term of the exact form in s; it overestimates the area
    (by s/(4Y) relative) and is not consistent with the volume of eq 12, so
    the energy audit does not close with it.
    """
    if model == "exact":
        y = half_height(Y, s)
        return ca.pi * X**2 * (1 - y**2 / Y**2)
    if model == "linearised":
        return ca.pi * X**2 * s / Y
    raise ValueError(f"unknown area model {model!r} (expected one of {AREA_MODELS})")
