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

from functools import lru_cache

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
    t, x = np.asarray(t, float), np.asarray(x, float)
    dt = float(np.median(np.diff(t)))
    if not 10 * cfc * 2.0775 * dt < 1:
        raise ValueError(f"sampling step {dt:g} s too coarse for CFC {cfc:g}")
    tu = np.arange(t[0], t[-1] + dt / 2, dt)
    xu = np.interp(tu, t, x)
    b, a = cfc_coefficients(cfc, dt)
    y = two_pole(b, a, xu)[::-1]
    return tu, two_pole(b, a, y)[::-1]


#: samples per block of the recursion's blocked evaluation (two_pole)
BLOCK = 256


def two_pole(b, a, x) -> np.ndarray:
    """y[i] = b0 x[i] + b1 x[i-1] + b2 x[i-2] - a1 y[i-1] - a2 y[i-2] (a0 = 1), started
    from x held at x[0] before the first sample and y at its steady value (no start
    transient: what scipy's lfilter gives with zi = lfilter_zi(b, a) x[0]).

    The recursion is linear, so it is evaluated by blocks of BLOCK samples in
    numpy: within a block, the forced response is a product with the lower-
    triangular Toeplitz matrix of the impulse response, and the two values
    carried from the previous block add their free responses.  Exact up to
    rounding; no Python loop over samples (scipy.signal takes 1-2 s to import)."""
    x = np.asarray(x, float)
    n = len(x)
    if n == 0:
        return x.copy()
    x_past = np.concatenate([[x[0], x[0]], x])
    u = b[0] * x_past[2:] + b[1] * x_past[1:-1] + b[2] * x_past[:-2]
    k = min(BLOCK, n)
    toeplitz, free1, free2 = _block_operators(float(a[1]), float(a[2]), k)
    blocks = -(-n // k)
    forced = np.concatenate([u, np.zeros(blocks * k - n)]).reshape(blocks, k) @ toeplitz.T
    # the two values carried into each block, block by block (scalars: cheap)
    carried1, carried2 = np.empty(blocks), np.empty(blocks)
    y1 = y2 = x[0] * np.sum(b) / np.sum(a)          # steady state of a constant x[0]
    last, before = (k - 1, k - 2) if k > 1 else (0, 0)
    for i in range(blocks):
        carried1[i], carried2[i] = y1, y2
        y1, y2 = (forced[i, last] + free1[last] * y1 + free2[last] * y2,
                  forced[i, before] + free1[before] * carried1[i] + free2[before] * carried2[i]
                  if k > 1 else y1)
    y = forced + np.outer(carried1, free1) + np.outer(carried2, free2)
    return y.ravel()[:n]


@lru_cache(maxsize=16)
def _block_operators(a1: float, a2: float, k: int):
    """The lower-triangular Toeplitz matrix of the impulse response over k samples, and
    the free responses (two_pole)."""
    h, free1, free2 = _responses((1.0, a1, a2), k)
    toeplitz = np.tril(h[np.subtract.outer(np.arange(k), np.arange(k)).clip(0)])
    return toeplitz, free1, free2


def _responses(a, k: int):
    """The first k samples of the impulse response of 1 / (1 + a1 z^-1 + a2 z^-2), and
    the free responses to y[-1] = 1 and to y[-2] = 1."""
    def run(y_1, y_2, impulse):
        y = [y_2, y_1]
        for i in range(k):
            y.append((impulse if i == 0 else 0.0) - a[1] * y[-1] - a[2] * y[-2])
        return np.array(y[2:])
    return run(0.0, 0.0, 1.0), run(1.0, 0.0, 0.0), run(0.0, 1.0, 0.0)
