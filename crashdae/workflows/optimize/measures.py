"""What one load case gives the optimiser: its measures and their exact gradients.

A load case is solved once with the IDAS forward sensitivities of the design
variables (workflows/sensitivity.py, the compiled model's sensitivity module); each
measure is then read off the stored states and sensitivities of that one run:

* ``dri.<occupant>``, ``lumbar_N.<occupant>``: the KS smooth maximum over the run of
  the occupant's DRI and lumbar load (analysis/smooth_max.py), scaled by its limit;
* ``stroke_margin_m.<occupant>``: minus the KS maximum of minus the seat's stroke
  margin (stroking seats; negative once the seat bottoms on its structure);
* ``bag_clearance``: 1 - KS over every gas bag part of its crush fraction (how far the
  airframe closed on it, over its height 2Y, not levelled off) / BOTTOMED_AT: < 0 once
  a bag part bottomed;
* ``rebound_energy_fraction``: e^2, e the largest upward vertical momentum over the
  impact momentum: the share of the impact's kinetic energy the aircraft gets back
  as a rigid body;
* ``engine_peak_g``: the KS maximum of the engine's deceleration (g, paper's sign);
* ``volume_m3``, ``gas_mass_kg``: the bags' total gas volume and mass at t = 0.

A time maximum's derivative is that of its peak (the parabola's vertex: P'(t*) = 0,
so the peak's motion does not enter); KS joins peaks and signals smoothly.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from crashdae.analysis.criteria import LUMBAR_LIMIT_N, PEAK_LIMIT_G
from crashdae.analysis.derivatives import Trajectory
from crashdae.analysis.smooth_max import smooth_max
from crashdae.cases.eh101.schema import OCCUPANTS
from crashdae.components.airbag import BOTTOMED_AT
from crashdae.solve.forward import sensitivity_system
from crashdae.workflows.optimize.spec import STANAG_DRI_LIMIT
from crashdae.workflows.sensitivity import sensitivities


@dataclass
class Measure:
    value: float
    grad: list[float]               # by design variable
    peak: float | None = None       # the largest peak itself (KS measures)
    where: str = ""                 # which signal, when


def evaluate_case(case, keys: list[str], limits: dict, sharpness: float,
                  error_control: bool = True) -> dict:
    """Solve ``case`` with the sensitivities of ``keys`` and read every measure:
    {"measures": name -> Measure as dict, "summary": the run's summary, "wall_s",
    "solver_wall_s"}.  ``error_control``: the sensitivities take part in IDAS's error
    test: without it they go wrong inside a seat's or a bag's bottoming (a passenger's
    stroke margin's gradient 0.42 against 1.545 by differences in one measured case)."""
    t0 = time.perf_counter()
    sens = sensitivities(case, params=keys, error_control=error_control)
    run, result = sens.run, sens.run.result
    inside = [k for k in keys if k not in sens.absent]
    reader = _Reader(result, sensitivity_system(run.model, tuple(inside)), keys, inside)
    out = _occupant_measures(reader, limits, sharpness)
    bags = [n for n in run.model.output_names if n.endswith(".crush_fraction")]
    if bags:
        km = reader.ks_max(bags, BOTTOMED_AT, sharpness)
        out["bag_clearance"] = Measure(1 - km.value / BOTTOMED_AT, list(-km.grad / BOTTOMED_AT),
                                       km.peak, km.where)
    out["rebound_energy_fraction"] = _rebound(reader, sharpness)
    eng = reader.ks_max(["engine_accel_g"], limits.get("engine_peak_max_g") or PEAK_LIMIT_G, sharpness, sign=-1)
    out["engine_peak_g"] = Measure(eng.value, list(eng.grad), eng.peak, eng.where)
    out.update(_design_measures(reader, run.model))
    stats = result.stats
    return {"measures": {k: vars(m) for k, m in out.items()}, "summary": run.summary(),
            "wall_s": time.perf_counter() - t0, "solver_wall_s": stats.get("solver_wall_s")}


def _occupant_measures(reader: "_Reader", limits: dict, sharpness: float) -> dict:
    out = {}
    for occ in OCCUPANTS:
        dri = reader.ks_max([f"{occ}_dri"], limits.get("dri_max") or STANAG_DRI_LIMIT, sharpness)
        out[f"dri.{occ}"] = Measure(dri.value, list(dri.grad), dri.peak, dri.where)
        lum = reader.ks_max([f"{occ}_lumbar_load_N"], limits.get("lumbar_max_N") or LUMBAR_LIMIT_N, sharpness)
        out[f"lumbar_N.{occ}"] = Measure(lum.value, list(lum.grad), lum.peak, lum.where)
        margin = f"{occ}_seat.stroke_margin_m"
        if margin in reader.model.output_names:
            m = reader.ks_max([margin], 0.1, sharpness, sign=-1)
            out[f"stroke_margin_m.{occ}"] = Measure(-m.value, list(-m.grad), -m.peak, m.where)
    return out


def _rebound(reader: "_Reader", sharpness: float) -> Measure:
    """e^2: e the largest upward vertical momentum over the impact's (momentum is
    positive upward; the impact's does not depend on the bags)."""
    impact = -float(reader.samples("vertical_momentum_Ns")[1][0])
    e = reader.ks_max(["vertical_momentum_Ns"], impact, sharpness)
    up, grad = max(e.value, 0.0) / impact, (e.grad / impact if e.value > 0 else 0 * e.grad)
    return Measure(up**2, list(2 * up * grad), e.peak / impact, e.where)


def _design_measures(reader: "_Reader", model) -> dict:
    """Total gas volume and mass of the bags at t = 0 (gas mass: orifice-vented bags,
    the only ones with a gas mass)."""
    out = {}
    for measure, suffix in (("volume_m3", ".volume_m3"), ("gas_mass_kg", ".gas_mass_kg")):
        names = [n for n in model.output_names if n.startswith("bag[") and n.endswith(suffix)
                 and n.count(".") == 1]
        if names:
            v, s = reader.at_start(names)
            out[measure] = Measure(float(v.sum()), list(s.sum(axis=0)))
    return out


class _Reader:
    """Signals of one run (recorded on the output grid, else on the stored-state points)
    and their sensitivities by design variable (0 for a variable that does not enter
    the model), at the peaks that weigh only."""

    def __init__(self, result, system, keys, inside):
        self.result, self.model = result, system.model
        self.trajectory = Trajectory(result, system)
        self.columns = np.array([keys.index(k) for k in inside], dtype=int)
        self.n_keys = len(keys)

    def samples(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        if name in self.result.signals:
            return self.result.t, np.asarray(self.result[name])
        return self.result.states.t, np.asarray(self.result.states[name])

    def sensitivity(self, name: str, t: float) -> np.ndarray:
        full = np.zeros(self.n_keys)
        full[self.columns] = self.trajectory.sensitivity_at(name, t)[1]
        return full

    def ks_max(self, names, scale, sharpness, sign=1.0):
        self.result.states.fetch([n for n in names if n not in self.result.signals])
        signals = {n: (t, sign * v) for n in names for t, v in [self.samples(n)]}
        return smooth_max(signals, lambda n, t: sign * self.sensitivity(n, t), scale, sharpness)

    def at_start(self, names):
        """Values (k,) and sensitivities (k, n_keys) of signals at t = 0, in one call."""
        st, S = self.result.states, self.result.sensitivities
        y = np.hstack([st.x[:1], st.z[:1]])
        v, s = self.trajectory.system.signal_sensitivities(tuple(names), st.t[:1], y, S.s[:1], st.p)
        full = np.zeros((len(names), self.n_keys))
        full[:, self.columns] = s[0]
        return v[0], full
