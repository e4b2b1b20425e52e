"""Events: which fire and when (one tracker for every Python backend), and their timing
on a grid of solution points (IDAS's dense output, the fixed step's steps)."""
from __future__ import annotations

import numpy as np

from crashdae.core.result import EventHit


def crossing_time(ts, values, k, t_before, value_before) -> float:
    """Time where an event value crosses zero between grid points k-1 and k.

    ``ts``/``values``: the grid and the event's values on it; ``t_before``/
    ``value_before``: the point before ts[0].  Root of the cubic through the
    four grid points around the crossing (O(h^4): on a 1e-5 s grid far below
    the solution's own accuracy), falling back to the linear crossing if the
    cubic has no root in the bracket.
    """
    tt = np.concatenate([[t_before], ts])
    vv = np.concatenate([[value_before], values])
    j = k + 1                                    # bracket (tt[j-1], tt[j]]
    lo = max(0, min(j - 2, len(tt) - 4))
    t4, v4 = tt[lo:lo + 4], vv[lo:lo + 4]
    a, b = tt[j - 1], tt[j]
    linear = a + (b - a) * vv[j - 1] / (vv[j - 1] - vv[j]) if vv[j - 1] != vv[j] else b
    if len(t4) < 4:
        return float(linear)
    roots = np.roots(np.polyfit((t4 - a) / (b - a), v4, 3))     # on the unit bracket
    inside = [a + (b - a) * r.real for r in roots if abs(r.imag) < 1e-9 and 0 <= r.real <= 1]
    return float(min(inside, key=lambda r: abs(r - linear))) if inside else float(linear)


class EventTracker:
    """Which of a model's events fire, and when: the one rule every Python backend
    uses (codegen/c/driver.c mirrors it for the native one).

    An event is armed once its function is positive and fires the first time it
    then comes down to zero; it fires once.  Of terminal events that fire at the
    same point, the first in the model's order ends the run.  ``root_tol``: how
    far above zero still counts as zero, relative to max(1, |g before|); SUNDIALS
    IDA stops on the root it located, where g can be left a rounding error above
    zero.  With it, an event arms only once clearly above that band (a function
    that starts at zero and creeps up by rounding errors over IDA's first tiny
    steps must not fire).
    """

    def __init__(self, events, terminal: set[str], g_start=None, root_tol: float = 0.0):
        self.events, self.terminal, self.root_tol = events, terminal, root_tol
        self._fired = np.zeros(len(events), bool)
        self.hits: list[EventHit] = []
        if g_start is not None:
            self.arm(g_start)

    def arm(self, g_start) -> None:
        """Arm the events positive at the run's first point (values ``g_start``)."""
        self._g = np.array(g_start, float)
        self._armed = self._g > 0

    @property
    def fired_once(self) -> np.ndarray:
        """Which events have fired (IDA holds their functions at 1 after that)."""
        return self._fired

    def fire(self, g) -> list[int]:
        """Indices of the events that fire at the point where they take values ``g``
        (called at every grid point: the common case, nothing fires, is kept short)."""
        g = np.asarray(g, float)
        band = self.root_tol * np.maximum(1, np.abs(self._g)) if self.root_tol else 0.0
        if self.root_tol:
            self._g = g.copy()
        zero = g <= band
        fired = zero & self._armed
        self._armed |= g > band
        if not fired.any():
            return []
        fired &= ~self._fired
        self._fired |= fired
        return list(np.flatnonzero(fired))

    def firings(self, rows):
        """(row index, events that fire there) for each row of ``rows`` (values at
        successive grid points) at which any fires; the stretches where none fires
        are passed in one vectorised step (same rule as ``fire``)."""
        rows = np.asarray(rows, float)
        k = 0
        while k < len(rows):
            k += self._pass_quiet(rows[k:])
            if k < len(rows):
                yield k, self.fire(rows[k])
                k += 1

    def _pass_quiet(self, rows) -> int:
        """How many leading rows fire nothing; the tracker's state moves past them."""
        if self.root_tol:
            band = self.root_tol * np.maximum(1, np.abs(np.vstack([self._g[None], rows[:-1]])))
        else:
            band = 0.0
        zero = rows <= band
        armed_after = self._armed | np.logical_or.accumulate(rows > band, axis=0)
        armed_before = np.vstack([self._armed[None], armed_after[:-1]])
        fires = (zero & armed_before & ~self._fired).any(axis=1)
        n = int(np.argmax(fires)) if fires.any() else len(rows)
        if n:
            self._armed, self._g = armed_after[n - 1].copy(), rows[n - 1].copy()
        return n

    def is_terminal(self, i: int) -> bool:
        return self.events[i].name in self.terminal

    def record(self, i: int, t: float) -> EventHit:
        """Event i's hit at time t."""
        e = self.events[i]
        hit = EventHit(e.name, float(t), e.name in self.terminal, e.doc)
        self.hits.append(hit)
        return hit

    def hits_until(self, t_last: float) -> list[EventHit]:
        """The hits up to the solution's last point, in time order."""
        return sorted((h for h in self.hits if h.t <= t_last), key=lambda h: h.t)


def terminal_events(model, terminal: set[str] | None) -> set[str]:
    """The names of the events that end a run: the model's own choice unless given;
    a name the model does not have is refused."""
    if terminal is None:
        return {e.name for e in model.events if e.terminal}
    unknown = set(terminal) - {e.name for e in model.events}
    if unknown:
        raise ValueError(f"unknown event(s) {sorted(unknown)}")
    return set(terminal)
