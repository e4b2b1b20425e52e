"""KRASH three-region spring fitted to a bag's force-displacement curve.

The KRASH spring of the paper's Fig 9 (loading branch) is piecewise linear
and continuous through the origin:

    f(s) = F1 s / S1                               0  <= s <= S1
         = F1 + (F2 - F1) (s - S1) / (S3 - S1)     S1 <  s <= S3
         = F2 + Kx (s - S3)                        S3 <  s

(S2 = S1 and S4 = S3 in the paper's Tables 2-4.)  Fit used here, reading the
dotted line of the paper's Fig 10 as drawn through the curve: the breakpoint
forces lie on the AIRBAGSIM curve, F1 = F(S1) and F2 = F(S3); S1, S3 and Kx
minimise the squared force error over the loading branch 0 <= s <= s_max,
sampled uniformly in s (Kx in closed form for given S1, S3; S1, S3 by a grid
search refined with Nelder-Mead).  A bag represented by n springs gives each
spring 1/n of the force (sub-bags of X^2/n at equal pressure, paper), so the
forces and Kx scale by 1/n and the breakpoints do not change.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class KrashSpring:
    S1_m: float
    S3_m: float
    F1_N: float
    F2_N: float
    Kx_N_per_m: float
    rms_error_N: float

    def force(self, s):
        s = np.asarray(s, float)
        return np.interp(s, [0, self.S1_m, self.S3_m], [0, self.F1_N, self.F2_N]) + \
            np.where(s > self.S3_m, self.Kx_N_per_m * (s - self.S3_m), 0.0)

    def per_spring(self, n: int) -> "KrashSpring":
        """The same bag represented by n springs (paper Table 1)."""
        return KrashSpring(self.S1_m, self.S3_m, self.F1_N / n, self.F2_N / n,
                           self.Kx_N_per_m / n, self.rms_error_N / n)

    def as_dict(self) -> dict:
        return asdict(self)


def loading_branch(displacement, force, samples: int = 2001):
    """Resample the curve up to maximum displacement, uniformly in s."""
    s, f = np.asarray(displacement, float), np.asarray(force, float)
    end = int(np.argmax(s)) + 1
    s, f = s[:end], f[:end]
    grid = np.linspace(0.0, s[-1], samples)
    return grid, np.interp(grid, s, f)


def fit_krash_spring(displacement, force) -> KrashSpring:
    from scipy.optimize import minimize     # 0.8 s to import: only for a fit
    s, f = loading_branch(displacement, force)
    s_max = s[-1]

    def fit(S1, S3):
        if not (0 < S1 < S3 < s_max):
            return np.inf, None
        F1, F2 = np.interp([S1, S3], s, f)
        tail = np.clip(s - S3, 0, None)
        resid = f - np.interp(s, [0, S1, S3], [0, F1, F2])
        Kx = float(tail @ resid / (tail @ tail))
        err = resid - Kx * tail
        return float(err @ err), (F1, F2, Kx)

    grid = np.linspace(0.02, 0.98, 49) * s_max
    start = min(((fit(a, b)[0], (a, b)) for a in grid for b in grid if a < b),
                key=lambda item: item[0])[1]
    best = minimize(lambda q: fit(*q)[0], start, method="Nelder-Mead",
                    options={"xatol": 1e-6 * s_max, "fatol": 1e-9 * float(f @ f), "maxiter": 2000})
    S1, S3 = map(float, best.x)
    sse, (F1, F2, Kx) = fit(S1, S3)
    return KrashSpring(S1, S3, float(F1), float(F2), Kx, float(np.sqrt(sse / len(s))))


def force_at(displacement, force, points):
    """The bag's force (loading branch) at given displacements."""
    s, f = loading_branch(displacement, force)
    return np.interp(points, s, f)
