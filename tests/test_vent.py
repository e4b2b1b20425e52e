"""Orifice flow law: regimes, continuity, limits; blowdown of a rigid vessel; the
opening of burst and timed vents."""
import casadi as ca
import numpy as np
import pytest

from crashdae.components import vent
from crashdae.core.dae import DAE
from crashdae.solve.idas import IdasSolver

GAMMA, PA = 1.4, 101325.0


def mdot(P, rho=1.2, area=1e-3, cd=1.0, reg=1e-9):
    return float(vent.orifice_mass_flow(P, rho, PA, area, cd, GAMMA, reg))


def test_choked_above_critical_ratio_and_continuous():
    r_crit = float(vent.critical_pressure_ratio(GAMMA))
    assert r_crit == pytest.approx(0.5283, abs=1e-4)
    P_star = PA / r_crit
    below, above = mdot(P_star * (1 - 1e-9)), mdot(P_star * (1 + 1e-9))
    assert below == pytest.approx(above, rel=1e-6)
    # choked: mass flow ~ sqrt(P rho) psi*, psi* = sqrt(gamma (2/(gamma+1))^((g+1)/(g-1)))
    psi_c = np.sqrt(GAMMA * (2 / (GAMMA + 1)) ** ((GAMMA + 1) / (GAMMA - 1)))
    assert mdot(3 * PA) == pytest.approx(1e-3 * np.sqrt(3 * PA * 1.2) * psi_c, rel=1e-9)


def test_small_overpressure_is_bernoulli():
    dp = 50.0
    assert mdot(PA + dp) == pytest.approx(1e-3 * np.sqrt(2 * 1.2 * dp), rel=2e-3)


def test_no_inflow_and_regularised_zero():
    assert mdot(PA * 0.9) == 0.0
    assert mdot(PA) == 0.0
    # regularisation makes the slope at dP = 0 finite: linear below dP_reg
    reg = 1.0
    assert mdot(PA + 1e-3, reg=reg) / mdot(PA + 2e-3, reg=reg) == pytest.approx(0.5, rel=1e-2)


def _vessel(volume_m3, p0_Pa, rho0, area_m2, cd):
    """A rigid vessel of gas venting through the orifice: m' = -mdot, P = P0 (m/m0)^gamma
    (eq 13 at fixed volume); the vent law is the one the bags use."""
    dae = DAE("vessel")
    mu = dae.state("mass_fraction", 1.0)
    p_ratio = dae.algebraic("pressure_ratio", 1.0)
    dae.constraint("gas", p_ratio - mu**GAMMA)
    mdot = vent.orifice_mass_flow(p0_Pa * p_ratio, rho0 * mu, PA, area_m2, cd, GAMMA, 1.0)
    dae.derivative(mu, -mdot / (rho0 * volume_m3))
    dae.output("pressure_Pa", p0_Pa * p_ratio)
    return dae.build()


def test_a_rigid_vessel_blows_down_through_a_choked_orifice_as_the_closed_form():
    """Choked isentropic blowdown: rho/rho0 = (1 + (gamma-1)/2 k t)^(-2/(gamma-1)),
    k = Cd A psi* sqrt(P0/rho0) / V, P/P0 = (rho/rho0)^gamma (docs/theory.md).  Within
    0.1% (the issue's bound) while choked; the regularisation's share is below 1e-5
    (delta^2 / (2 psi*^2) with delta^2 = 2 Pa / P) and the solver's 1e-10."""
    V, P0, rho0, A, cd = 0.2, 4 * PA, 4 * 1.2, 2e-3, 0.6      # choked until t = 0.47 s
    model = _vessel(V, P0, rho0, A, cd)
    result = IdasSolver(model, rtol=1e-10, atol=1e-12).solve(model.parameter_vector(), 1.0)
    psi_c = np.sqrt(GAMMA * (2 / (GAMMA + 1)) ** ((GAMMA + 1) / (GAMMA - 1)))
    k = cd * A * psi_c * np.sqrt(P0 / rho0) / V
    closed = P0 * (1 + (GAMMA - 1) / 2 * k * result.t) ** (-2 * GAMMA / (GAMMA - 1))
    choked = closed >= PA / vent.critical_pressure_ratio(GAMMA)
    assert choked.sum() > 100 and not choked[-1], "the run covers the choked phase and beyond"
    np.testing.assert_allclose(result["pressure_Pa"][choked], closed[choked], rtol=1e-3)


def test_the_vent_opening_is_a_latch_that_starts_at_the_burst_pressure():
    """A burst membrane: closed (no flow) until the gauge pressure reaches p_b, then open
    with time constant tau and open for good once the pressure falls back."""
    phi, g, t = ca.SX.sym("phi"), ca.SX.sym("g"), ca.SX.sym("t")
    rate = ca.Function("rate", [phi, g, t], [vent.opening_rate(phi, g, 2e4, t, vent.NEVER_S, 1e-3)])
    assert float(rate(0, 2e4, 0)) == 0.0                          # at p_b: not yet
    assert float(rate(0, 2e4 * (1 + vent.BURST_WIDTH), 0)) == pytest.approx(1e3)   # 1/tau
    assert float(rate(0.5, 1e4, 0)) == 0.0                        # below p_b: holds, no closing
    timed = ca.Function("timed", [phi, t], [vent.opening_rate(phi, 0, 0, t, 0.01, 1e-3)])
    assert float(timed(0, 0.01)) == 0.0 and float(timed(0, 0.011)) == pytest.approx(1e3)
    assert bool(vent.starts_open(0, vent.NEVER_S)) and not bool(vent.starts_open(1.0, vent.NEVER_S))


def test_the_valve_table_is_monotone_c1_and_passes_through_its_points():
    """Fritsch-Carlson cubic Hermite (components/vent.py: monotone_table): through the
    knots, monotone between monotone knots (no overshoot), C1 at the knots, constant
    outside."""
    gx, gy = [10e3, 20e3, 40e3, 80e3], [0.0, 0.002, 0.02, 0.021]
    x = ca.SX.sym("x")
    y = vent.monotone_table(x, gx, gy)
    f = ca.Function("f", [x], [y, ca.jacobian(y, x)])
    value = lambda v: float(f(v)[0])
    slope = lambda v: float(f(v)[1])
    for a, b in zip(gx, gy):
        assert value(a) == pytest.approx(b, abs=1e-15)
    grid = np.linspace(0, 1e5, 2001)
    ys = np.array([value(v) for v in grid])
    assert np.all(np.diff(ys) >= -1e-15) and ys.max() <= max(gy) + 1e-15
    assert value(0) == gy[0] and value(1e5) == gy[-1]
    for a in gx:
        assert slope(a - 1e-3) == pytest.approx(slope(a + 1e-3), rel=1e-3, abs=1e-12)
