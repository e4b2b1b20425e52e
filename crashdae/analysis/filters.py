"""SAE J211-1 / ISO 6487 channel frequency class (CFC) filter.

Four-pole phaseless Butterworth realised as the standard's two-pole digital
filter run forward and then backward (J211-1 Appendix C):

    w_d = 2 pi CFC 2.0775,  w_a = tan(w_d T / 2)
    a0 = w_a^2 / (1 + sqrt2 w_a + w_a^2),  a1 = 2 a0,  a2 = a0
    b1 = -2 (w_a^2 - 1) / (1 + sqrt2 w_a + w_a^2)
    b2 = (-1 + sqrt2 w_a - w_a^2) / (1 + sqrt2 w_a + w_a^2)
    y[i] = a0 x[i] + a1 x[i-1] + a2 x[i-2] + b1 y[i-1] + b2 y[i-2]

The signal is resampled to a uniform grid first (J211 needs a constant T);
each pass starts from the first sample held constant (no start transient).
"""
from __future__ import annotations

import numpy as np


def cfc_coefficients(cfc: float, dt: float):
    wd = 2 * np.pi * cfc * 2.0775
    wa = np.tan(wd * dt / 2)
    den = 1 + np.sqrt(2) * wa + wa**2
    a0 = wa**2 / den
    b1 = -2 * (wa**2 - 1) / den
    b2 = (-1 + np.sqrt(2) * wa - wa**2) / den
    return np.array([a0, 2 * a0, a0]), np.array([1.0, -b1, -b2])


def cfc_filter(t, x, cfc: float):
    """Filter x(t) with CFC ``cfc``; returns (uniform t, filtered x)."""
    from scipy.signal import lfilter, lfilter_zi     # 2.4 s to import: only where used
    t, x = np.asarray(t, float), np.asarray(x, float)
    dt = float(np.median(np.diff(t)))
    if not 10 * cfc * 2.0775 * dt < 1:
        raise ValueError(f"sampling step {dt:g} s too coarse for CFC {cfc:g}")
    tu = np.arange(t[0], t[-1] + dt / 2, dt)
    xu = np.interp(tu, t, x)
    b, a = cfc_coefficients(cfc, dt)
    zi = lfilter_zi(b, a)
    y, _ = lfilter(b, a, xu, zi=zi * xu[0])
    y = y[::-1]
    y, _ = lfilter(b, a, y, zi=zi * y[0])
    return tu, y[::-1]
