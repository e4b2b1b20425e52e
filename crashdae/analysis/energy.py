"""Energy audit: the model's declared energy terms must sum to a constant.

Each component declares its terms with ``DAE.energy`` (impactor kinetic and
potential energy, bag gas internal energy, work against the atmosphere,
fabric stretch work, vented energy; docs/theory.md derives them).  Their sum
is conserved exactly by the equations, so its drift measures the integration
error (and any inconsistency in the model, e.g. the linearised area of eq 9).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.core.dae import ENERGY_TOTAL
from crashdae.core.result import Result


@dataclass
class EnergyAudit:
    terms: dict[str, np.ndarray]
    total: np.ndarray
    reference_J: float

    @property
    def drift(self) -> np.ndarray:
        """Change of the total since t0, relative to the reference energy."""
        return (self.total - self.total[0]) / self.reference_J

    @property
    def max_drift(self) -> float:
        return float(np.max(np.abs(self.drift)))


def energy_audit(result: Result, energy_names: list[str], reference: str | float) -> EnergyAudit:
    """Sum the energy terms; ``reference`` is a signal name (its value at t0)
    or a number in J, e.g. the initial kinetic energy."""
    terms = {name: result[name] for name in energy_names}
    try:                                    # recorded with the outputs (core/dae.py)
        total = np.asarray(result[ENERGY_TOTAL], dtype=float)
    except KeyError:                        # a model or result without it: the same sum
        total = np.zeros(len(result.t))
        for values in terms.values():
            total += values
    ref = float(result[reference][0]) if isinstance(reference, str) else float(reference)
    if ref <= 0:
        raise ValueError(f"reference energy must be positive (got {ref})")
    return EnergyAudit(terms, total, ref)
