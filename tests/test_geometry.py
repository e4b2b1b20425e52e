"""Ellipsoid cap formulas (paper eqs 6-12)."""
import casadi as ca
import numpy as np
import pytest

from crashdae.components import ellipsoid

X, Y = 0.6, 0.5


def _fn(expr_of_s):
    s = ca.SX.sym("s")
    return ca.Function("f", [s], [expr_of_s(s)]), s


def test_initial_volume_is_the_ellipsoid():
    f, _ = _fn(lambda s: ellipsoid.rigid_volume(X, Y, s))
    assert float(f(0)) == pytest.approx(4 / 3 * np.pi * X**2 * Y, rel=1e-14)   # eq 10
    assert float(f(2 * Y)) == pytest.approx(0, abs=1e-14)                    # fully flat


def test_volume_derivative_is_minus_contact_area():
    s = ca.SX.sym("s")
    dV = ca.Function("dV", [s], [ca.jacobian(ellipsoid.rigid_volume(X, Y, s), s)])
    A = ca.Function("A", [s], [ellipsoid.contact_area(X, Y, s, "exact")])
    for val in np.linspace(0, 2 * Y, 11):
        assert float(dV(val)) == pytest.approx(-float(A(val)), rel=1e-12, abs=1e-12)


def test_linearised_area_is_first_order_of_exact():
    s = ca.SX.sym("s")
    exact = ca.Function("e", [s], [ellipsoid.contact_area(X, Y, s, "exact")])
    lin = ca.Function("l", [s], [ellipsoid.contact_area(X, Y, s, "linearised")])
    for val in (1e-4, 1e-3, 0.1, 0.5):
        # exact = pi X^2 (s/Y - s^2/(4Y^2)): relative gap s/(4Y)
        assert float(lin(val)) / float(exact(val)) - 1 == pytest.approx(
            (val / (4 * Y)) / (1 - val / (4 * Y)), rel=1e-10)
    with pytest.raises(ValueError):
        ellipsoid.contact_area(X, Y, s, "cubic")
