"""Orifice flow law: regimes, continuity, limits."""
import numpy as np
import pytest

from crashdae.components import vent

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
