"""Structural components: beam element, crush springs, CFC filter, peak reading."""
import casadi as ca
import numpy as np
import pytest

from crashdae.analysis.filters import cfc_coefficients, cfc_filter, two_pole
from crashdae.analysis.peaks import negative_peak
from crashdae.core.dae import DAE
from crashdae.components.crush import piecewise_linear, smooth_ramp
from crashdae.components.frame import Frame

EA, EI, GJ, L = 2e8, 4e6, 2e6, 0.8


def beam_hessian(direction):
    dae = DAE("beam")
    fr = Frame(dae)
    a = fr.add_node("a", [0, 0, 0], 100.0, 1.0, 0.0)
    b = fr.add_node("b", list(np.asarray(direction, float) * L), 100.0, 1.0, 0.0)
    fr.add_beam("a", "b", EA, EI, GJ, 0.0)
    q = ca.vertcat(a.q, b.q)
    U = fr.strain_energy[0]
    return np.array(ca.Function("H", [q], [ca.hessian(U, q)[0]])(np.zeros(6)))


def test_beam_along_x_is_the_textbook_frame_element():
    K = beam_hessian([1, 0, 0])
    # dofs: u_a, w_a, th_a, u_b, w_b, th_b
    assert K[0, 0] == pytest.approx(EA / L) and K[0, 3] == pytest.approx(-EA / L)
    assert K[1, 1] == pytest.approx(12 * EI / L**3)
    assert K[2, 2] == pytest.approx(4 * EI / L)
    assert K[2, 5] == pytest.approx(2 * EI / L)
    assert abs(K[1, 2]) == pytest.approx(6 * EI / L**2)


@pytest.mark.parametrize("direction", [[1, 0, 0], [0, 0, 1], [0, 1, 0], [0.6, 0.48, 0.64]])
def test_rigid_motions_are_strain_free(direction):
    K = beam_hessian(direction)
    d = np.asarray(direction, float) * L
    translate_x = np.array([1, 0, 0, 1, 0, 0])
    translate_z = np.array([0, 1, 0, 0, 1, 0])
    pitch = np.array([0, 0, 1, d[2], -d[0], 1])     # rotation about y through node a
    for mode in (translate_x, translate_z, pitch):
        assert np.max(np.abs(K @ mode)) < 1e-6 * np.max(np.abs(K))


def test_lateral_beam_couples_vertical_shear_and_pitch_torsion():
    K = beam_hessian([0, 1, 0])
    assert K[1, 1] == pytest.approx(12 * EI / L**3)
    assert K[2, 2] == pytest.approx(GJ / L)


def test_piecewise_linear_curve_and_contact_smoothing():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [piecewise_linear(x, [0.1, 0.3], [1e4, 5e4], end_slope=1e6)])
    assert float(f(0.05)) == pytest.approx(5e3)
    assert float(f(0.2)) == pytest.approx(3e4)
    assert float(f(0.4)) == pytest.approx(5e4 + 1e6 * 0.1)
    r = ca.Function("r", [x], [smooth_ramp(x, 1e-3)])
    assert float(r(0)) == pytest.approx(5e-4)
    assert float(r(0.1)) == pytest.approx(0.1, abs=3e-6)
    assert float(r(-0.1)) == pytest.approx(0, abs=3e-6)


def test_cfc_filter_passes_low_and_stops_high_frequencies():
    t = np.arange(0, 0.5, 1e-5)
    low = np.sin(2 * np.pi * 10 * t)
    high = np.sin(2 * np.pi * 2000 * t)
    _, y_low = cfc_filter(t, low, 60)
    _, y_high = cfc_filter(t, high, 60)
    mid = slice(len(t) // 4, 3 * len(t) // 4)
    assert np.max(np.abs(y_low[mid])) == pytest.approx(1, abs=0.01)    # J211 pass band
    assert np.max(np.abs(y_high[mid])) < 0.01
    with pytest.raises(ValueError):
        cfc_filter(np.arange(0, 1, 1e-2), np.zeros(100), 180)


@pytest.mark.parametrize("n", [1, 2, 3, 255, 256, 257, 1000])
@pytest.mark.parametrize("cfc, dt", [(60, 1e-5), (180, 1e-4), (1000, 1e-5)])
def test_two_pole_recursion_equals_scipy_lfilter_started_at_rest(n, cfc, dt):
    """The blocked numpy evaluation against scipy's sample-by-sample lfilter from the
    steady state of x[0]: the same recursion, so they differ only by rounding, which
    the filter's poles near 1 (|z| = 0.9945 at CFC 60, 1e-5 s) amplify by about
    1 / (1 - |z|)^2 = 3e4: 1e-10 of the signal's size bounds it."""
    from scipy.signal import lfilter, lfilter_zi
    x = np.cumsum(np.random.default_rng(n).normal(size=n)) + 3.0
    b, a = cfc_coefficients(cfc, dt)
    expected, _ = lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])
    assert np.max(np.abs(two_pole(b, a, x) - expected)) <= 1e-10 * np.max(np.abs(x))


def test_negative_peak_refined_between_samples():
    t = np.linspace(0, 1, 11)
    x = (t - 0.43) ** 2 - 5
    value, when = negative_peak(t, x)
    assert when == pytest.approx(0.43, abs=1e-9) and value == pytest.approx(-5, abs=1e-9)
    value, when = negative_peak(t, x, t_end=0.3)
    assert when == pytest.approx(0.3)


def test_beam_load_limit_caps_the_axial_force():
    """Two masses pulled apart: the axial force saturates at the load limit and
    the plastic work appears in the balance."""
    from crashdae.solve.idas import IdasSolver
    dae = DAE("pull")
    fr = Frame(dae)
    fr.add_node("a", [0, 0, 0], 1e6, 1e3, 0.0)
    b = fr.add_node("b", [0, 0, 1.0], 10.0, 1.0, 5.0)        # moving away at 5 m/s
    N = fr.add_beam("a", "b", 1e7, 1e5, 1e5, 0.0, load_limit=2e4, plastic_time_s=1e-5)
    dae.output("N", N)
    U = sum(fr.strain_energy)
    W = dae.integral("plastic_work", sum(fr.plastic_power), scale=1.0)
    dae.output("total", U + W + 10.0 * b.dw**2 / 2 + 1e6 * fr.nodes["a"].dw**2 / 2)
    fr.close(0.0)
    m = dae.build()
    r = IdasSolver(m, 1e-8, 1e-10, None, 50, 2e-3).solve(m.parameter_vector(), 0.004, set())
    # elastic, the force would peak at sqrt(k m) v0 = 5e4 N; the Perzyna
    # regularisation lets it exceed the limit by at most k tau v0 = 500 N
    assert 2e4 < r["N"].max() <= 2e4 + 1e7 * 1e-5 * 5.0
    plateau = r.t[r["N"] > 0.97 * 2e4]
    assert plateau[-1] - plateau[0] > 1e-3            # yielding for over a millisecond
    assert r["plastic_work"][-1] > 0
    total = r["total"]
    assert abs(total[-1] - total[0]) < 1e-6 * total[0]
