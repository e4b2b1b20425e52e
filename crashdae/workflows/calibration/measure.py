"""The calibration targets measured on runs, with their derivatives.

Each target (``targets.py``) is a smooth function of the trajectory wherever it
is defined, so it has a derivative from the forward sensitivities s = dy/dp
(``solve/forward.py``), read at the continuous times the measure picks:

* a maximum M of a signal sigma, refined by the parabola through three samples
  (as the crash peaks): dM/dp = sum L_k(t*) s_sigma(t_k), dt*/dp =
  -sum L_k'(t*) s_sigma(t_k) / P'' (``analysis/derivatives.py``);
* the first time t_c a signal crosses a level c (fixed, or a fraction f of M):
  sigma(t_c) = c, so dt_c/dp = (dc/dp - s_sigma(t_c)) / sigma'(t_c);
* a ratio max|sigma| / M over a window: quotient rule on the sample of the
  window's maximum.

Without sensitivities (``Signals(run)``) the same numbers come without
derivatives; both runs of a cross-run target (the Test 3 delay against Test 2)
share the parameter order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.analysis.derivatives import Trajectory, _lagrange, _vertex


@dataclass
class Measured:
    value: float | None
    grad: np.ndarray | None = None      # d value / d parameter, in ``Signals.names`` order


class Signals:
    """A run's output signals, and with ``trajectory`` their sensitivities to the
    parameters ``names`` (those the trajectory lacks have derivative 0)."""

    def __init__(self, run, trajectory: Trajectory | None = None, names=(),
                 differentiable: bool | None = None):
        self.run, self.traj, self.names = run, trajectory, tuple(names)
        self.t = run.result.t
        self._diff = trajectory is not None if differentiable is None else differentiable
        if trajectory is not None:
            own = list(trajectory.names)
            self._index = [(own.index(n), j) for j, n in enumerate(self.names) if n in own]

    @property
    def differentiable(self) -> bool:
        """Derivatives wanted (with no trajectory: none of the parameters acts, all 0)."""
        return self._diff

    def series(self, name: str) -> np.ndarray:
        return np.asarray(self.run.result[name])

    def _full(self, vec) -> np.ndarray:
        out = np.zeros(len(self.names))
        for i, j in self._index:
            out[j] = vec[i]
        return out

    def at(self, name: str, t: float) -> tuple[float, np.ndarray, float]:
        """(sigma, d sigma/dp, sigma') at t (sensitivities only)."""
        if self.traj is None:
            i = min(int(np.searchsorted(self.t, t)), len(self.t) - 1)
            x = self.series(name)
            j = max(i, 1)
            return float(x[i]), np.zeros(len(self.names)), float(
                (x[j] - x[j - 1]) / (self.t[j] - self.t[j - 1]))
        v, s, rate, _ = self.traj.sensitivity_at(name, float(t))
        return v, self._full(s), rate

    def zero(self) -> np.ndarray | None:
        return np.zeros(len(self.names)) if self.differentiable else None


def maximum(sig: Signals, name: str, sign: float = 1.0,
            until: float | None = None) -> tuple[Measured, Measured]:
    """The maximum of sign*sigma (up to time ``until``) and its time, refined by the
    parabola through the three samples around it (both with derivatives)."""
    n = len(sig.t) if until is None else int(np.searchsorted(sig.t, until, side="right"))
    x = sign * sig.series(name)[:n]
    t = sig.t[:n]
    i = int(np.argmax(x))
    vertex = _vertex(t[i - 1:i + 2], -x[i - 1:i + 2]) if 0 < i < len(t) - 1 else None
    if vertex is None:          # on the window's edge, or no parabola: the sample
        grad = sign * sig.at(name, t[i])[1] if sig.differentiable else None
        return Measured(float(x[i]), grad), Measured(float(t[i]), sig.zero())
    t_star, curvature = vertex            # of -x: P'' > 0
    w, dw = _lagrange(t[i - 1:i + 2], t_star)
    value = float(w @ x[i - 1:i + 2])
    if not sig.differentiable:
        return Measured(value), Measured(t_star)
    s3 = np.array([sign * sig.at(name, tk)[1] for tk in t[i - 1:i + 2]])
    return Measured(value, w @ s3), Measured(t_star, (dw @ s3) / curvature)


def crossing(sig: Signals, name: str, level: Measured, after: float = -np.inf,
             upward: bool = True, absolute: bool = False) -> Measured:
    """First time after ``after`` that sigma (or |sigma|) crosses ``level`` (upward:
    from below), interpolated between samples; its derivative (dc/dp - s_sigma) / sigma'."""
    x, t = sig.series(name), sig.t
    if absolute:
        x = np.abs(x)
    c = level.value
    beyond = (x > c) if upward else (x < c)
    idx = np.flatnonzero(beyond & (t > after))
    if not len(idx):
        return Measured(None)
    i = int(idx[0])
    if i == 0 or t[i - 1] < after:
        t_c = float(t[i])
    else:
        t_c = float(t[i - 1] + (c - x[i - 1]) / (x[i] - x[i - 1]) * (t[i] - t[i - 1]))
    if not sig.differentiable:
        return Measured(t_c)
    v, s, rate = sig.at(name, t_c)
    if absolute:
        s, rate = np.sign(v) * s, np.sign(v) * rate
    if rate == 0:
        return Measured(t_c)
    dc = level.grad if level.grad is not None else sig.zero()
    return Measured(t_c, (dc - s) / rate)


def window_abs_max_ratio(sig: Signals, name: str, after: float, peak: Measured) -> Measured:
    """max |sigma| over t > after, divided by ``peak``."""
    x, t = sig.series(name), sig.t
    idx = np.flatnonzero(t > after)
    if not len(idx):
        return Measured(None)
    j = int(idx[np.argmax(np.abs(x[idx]))])
    value = abs(float(x[j])) / peak.value
    if not sig.differentiable:
        return Measured(value)
    s = np.sign(x[j]) * sig.at(name, t[j])[1]
    return Measured(value, s / peak.value - value * peak.grad / peak.value)


def difference(a: Measured, b: Measured) -> Measured:
    if a.value is None or b.value is None:
        return Measured(None)
    grad = None if a.grad is None or b.grad is None else a.grad - b.grad
    return Measured(a.value - b.value, grad)
