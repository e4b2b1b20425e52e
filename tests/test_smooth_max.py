"""The optimiser's smooth maximum (analysis/smooth_max.py): its bounds, its gradient,
and that ripple on a plateau does not count as many peaks."""
import numpy as np
from hypothesis import given, settings, strategies as st

from crashdae.analysis.smooth_max import local_peaks, smooth_max

T = np.linspace(0.0, 0.25, 2501)


def two_bumps(p):
    """Two separate peaks whose heights p[0], p[1] swap as the parameters cross."""
    a, b = p
    return a * np.exp(-((T - 0.08) / 0.01) ** 2) + b * np.exp(-((T - 0.17) / 0.01) ** 2)


def ks(p, scale=1.0, sharpness=100.0):
    def sensitivity(name, t):
        # d signal / dp at t, exactly (the signal is linear in p)
        return np.array([np.exp(-((t - 0.08) / 0.01) ** 2), np.exp(-((t - 0.17) / 0.01) ** 2)])
    return smooth_max({"s": (T, two_bumps(p))}, sensitivity, scale, sharpness)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 2.0), st.floats(0.5, 2.0))
def test_ks_bounds_the_maximum_from_above_by_at_most_scale_ln_n_over_rho(a, b):
    found = ks((a, b))
    true_max = two_bumps((a, b)).max()
    # the peaks are refined by parabolas on a 1e-4 s grid: 1e-6 of the height
    assert found.peak == np.float64(found.peak)
    assert abs(found.peak - true_max) <= 1e-3 * true_max
    assert true_max - 1e-3 * true_max <= found.value <= true_max + np.log(2) / 100.0 + 1e-3


def test_ks_gradient_is_smooth_where_the_peaks_swap_and_matches_differences():
    h = 1e-6
    for a in (0.99, 1.0, 1.01):          # the first peak below, equal to, above the second
        p = np.array([a, 1.0])
        g = ks(p).grad
        fd = [(ks(p + h * e).value - ks(p - h * e).value) / (2 * h) for e in np.eye(2)]
        assert np.allclose(g, fd, rtol=1e-4, atol=1e-6)
        assert abs(g.sum() - 1.0) < 1e-3          # the weights of a convex combination
    # at the tie both peaks weigh equally: no jump of the gradient from one to the other
    assert np.allclose(ks((1.0, 1.0)).grad, [0.5, 0.5], atol=1e-3)


def test_ripple_on_a_plateau_is_one_peak():
    v = np.where(T > 0.1, 1.0, T / 0.1) + 1e-9 * np.sin(2e4 * T)
    peaks = local_peaks("v", T, v)
    found = smooth_max({"v": (T, v)}, lambda n, t: np.ones(1), 1.0, 100.0)
    assert len(peaks) > 1                     # the ripple makes separate maxima ...
    assert found.value - 1.0 < 1e-6           # ... but they count once: no ln(N) / rho


def test_a_constant_signal_has_its_value():
    found = smooth_max({"c": (T, np.full(len(T), 3.0))}, lambda n, t: np.array([1.0]), 1.0, 100.0)
    assert abs(found.value - 3.0) < 1e-12
    assert np.allclose(found.grad, [1.0])
