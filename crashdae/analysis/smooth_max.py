"""A smooth, differentiable maximum of signals over a run (the optimiser's measures).

The largest value of a signal over time, max_t sigma(t, p), is differentiable where
its peak is unique (Danskin: d/dp = dsigma/dp at t*), but it has a kink where two
separate peaks of one signal, or the peaks of two signals (28 bag parts, two
occupants), swap places.  A gradient optimiser that meets such a kink sees its
gradient jump and may stall.  Here the maximum is taken in two steps:

1. every local peak of every signal on its samples (the parabola's vertex through
   three samples, its derivative sum_k L_k(t*) s(t_k); a peak at either end of the
   run is the sample there, its derivative s at that point), each differentiable on
   its own;
2. the Kreisselmeier-Steinhauser (KS) aggregate of the peaks v_i, scaled by ``scale``:

       KS = m + ln(sum_i exp(rho (v_i - m) / scale)) scale / rho,   m = max_i v_i
       dKS/dp = sum_i w_i dv_i/dp,   w = softmax(rho v / scale)

KS is smooth where the peaks swap, and bounds the maximum from above:
m <= KS <= m + scale ln(N) / rho, with N the number of peaks within a few
scale / rho of the top (peaks far below weigh exp(-rho (m - v) / scale), nothing;
maxima closer than PEAK_SEPARATION_S, or on one plateau (no dip deeper than
PLATEAU_REL between them), are one peak, so ripple does not add to N).
So a constraint KS <= limit is conservative by at most scale ln(N) / rho; with
rho = 100 and the limit as scale, 0.7% of the limit when two peaks tie, 0 when one
peak stands alone.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

#: the KS sharpness on values divided by their scale (module docstring)
DEFAULT_SHARPNESS = 100.0


#: two maxima closer than this are one peak (ripple on a plateau would otherwise count
#: many times, and KS's bound scale ln(N) / rho grows with N)
PEAK_SEPARATION_S = 5e-3
#: neighbouring peaks of one signal with no dip deeper than this (times the scale)
#: between them are one plateau (a body in free flight keeps its momentum: rounding
#: ripple makes many equal maxima)
PLATEAU_REL = 1e-6
#: peaks whose KS weight is below this are left out of the gradient (and of nothing else)
NEGLIGIBLE_WEIGHT = 1e-12


@dataclass
class SmoothMax:
    """KS of the peaks: value, its gradient (by parameter), the largest peak itself and
    where it is (signal, time)."""

    value: float
    grad: np.ndarray
    peak: float
    signal: str
    t_s: float

    @property
    def where(self) -> str:
        """The largest peak's signal and time, as text."""
        return f"{self.signal} at {self.t_s:.5g} s"


@dataclass
class Peak:
    """A local peak: its value and time, and the sample times and weights its value is
    made of (value = weights @ samples there; so is its derivative)."""

    signal: str
    value: float
    t_s: float
    sample_times: np.ndarray
    weights: np.ndarray


def local_peaks(name: str, t: np.ndarray, v: np.ndarray) -> list[Peak]:
    """The separate peaks of the samples v (n,) at t (the highest sample within
    PEAK_SEPARATION_S around it): interior ones refined by the parabola through three
    samples, and either end sample where the signal is highest there."""
    n = len(v)
    if n < 3:
        i = int(np.argmax(v))
        return [Peak(name, float(v[i]), float(t[i]), t[i:i + 1], np.ones(1))]
    half = max(1, int(round(PEAK_SEPARATION_S / 2 / max(t[1] - t[0], 1e-300))))
    highest = np.lib.stride_tricks.sliding_window_view(
        np.pad(v, half, constant_values=-np.inf), 2 * half + 1).max(axis=1)
    inner = np.flatnonzero((v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:]) & (v[1:-1] >= highest[1:-1])) + 1
    peaks = [_vertex(name, t[i - 1:i + 2], v[i - 1:i + 2]) for i in inner]
    peaks += [Peak(name, float(v[i]), float(t[i]), t[i:i + 1], np.ones(1))
              for i, j in ((0, 1), (n - 1, n - 2)) if v[i] >= v[j]]
    return peaks


def _plateaus_merged(peaks: list[Peak], t: np.ndarray, v: np.ndarray, tolerance: float) -> list[Peak]:
    """Neighbouring peaks between which the signal never dips by more than ``tolerance``
    are one plateau: only the first of them is kept.  Peaks with a real dip between them
    stay separate, however close their heights (merging by height alone would make KS
    jump where two heights cross)."""
    kept: list[Peak] = []
    for pk in sorted(peaks, key=lambda q: q.t_s):
        if kept:
            last = kept[-1]
            between = v[(t >= last.t_s) & (t <= pk.t_s)]
            if len(between) and min(last.value, pk.value) - between.min() <= tolerance:
                continue
        kept.append(pk)
    return kept


def _vertex(name, t3, v3) -> Peak:
    """The parabola through three samples: its vertex, value = sum_k L_k(t*) v_k (P'(t*)
    = 0: the vertex's motion does not enter the derivative)."""
    h = t3 - t3[1]
    c = np.polyfit(h, v3, 2)
    tv = float(np.clip(-c[1] / (2 * c[0]), h[0], h[2])) if c[0] < 0 else 0.0
    w = np.array([np.prod([(tv - h[j]) / (h[i] - h[j]) for j in range(3) if j != i])
                  for i in range(3)])
    return Peak(name, float(w @ v3), float(t3[1] + tv), t3, w)


def smooth_max(signals: dict[str, tuple[np.ndarray, np.ndarray]],
               sensitivity: Callable[[str, float], np.ndarray], scale: float,
               sharpness: float = DEFAULT_SHARPNESS) -> SmoothMax:
    """KS over the local peaks of every signal (name -> (t, values)); ``sensitivity(name,
    t)`` gives d signal/dp at t (asked only at the samples of the peaks that weigh)."""
    peaks = [pk for name, (t, v) in signals.items()
             for pk in _plateaus_merged(local_peaks(name, t, v), t, v, PLATEAU_REL * scale)]
    values = np.array([pk.value for pk in peaks])
    top = int(np.argmax(values))
    m = values[top]
    e = np.exp(sharpness * (values - m) / scale)
    w = e / e.sum()
    grad = 0.0
    for weight, pk in zip(w, peaks):
        if weight > NEGLIGIBLE_WEIGHT:
            samples = np.array([sensitivity(pk.signal, float(tk)) for tk in pk.sample_times])
            grad = grad + weight * (pk.weights @ samples)
    return SmoothMax(float(m + np.log(e.sum()) * scale / sharpness), np.asarray(grad),
                     float(m), peaks[top].signal, peaks[top].t_s)
