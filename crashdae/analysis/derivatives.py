"""Derivatives of a run's scalar results from its forward sensitivities.

A run's scalar results are its summary rules (``core/plan.py``: a peak, a
maximum, a value at another signal's maximum, an event time), read off the
output grid.  With s = dy/dp on the stored-state points (``solve/forward.py``;
eq. (3) there gives the sensitivity s_sigma of any signal sigma), each has the
derivative of exactly the number it reports:

* a sample (maximum, minimum, value where another signal peaks): s_sigma at
  that grid time; the derivative of the continuous peak, s_sigma(t*) (sigma' = 0
  at t*, so the motion of t* does not enter), to O(output step);
* a peak refined by the parabola P through three samples (crash peaks): P(t*)
  with P'(t*) = 0, so dP(t*)/dp = sum_k L_k(t*) s_sigma(t_k) (L_k the Lagrange
  basis) and dt*/dp = -sum_k L_k'(t*) s_sigma(t_k) / P'';
* an event time t_e, e(t_e) = 0: dt_e/dp = -s_e(t_e) / e'(t_e) (implicit
  function theorem); a signal at an event time: s_sigma(t_e) + sigma'(t_e) dt_e/dp
  (the value is read linearly between output points: O(output step^2)); the last
  sample of a run a terminal event ended moves with t_e: + sigma'(t_e) dt_e/dp;
* a value on the window's end (the last sample before rebound, the signal still
  rising): not differentiable, it jumps whenever the moving cut crosses an
  output point; said so, with the signal's rate there (docs/theory.md);
* not defined, said so and no number: an event that did not occur, a result
  the model does not have, two separate extrema equal to within ``TIE_REL``
  (the maximum switches between them: a kink).

s_sigma between stored points is the cubic through the four around the time.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crashdae.core.plan import AT_EVENT, AT_MAX_OF, EVENT_TIME, MAX, MIN_REFINED, NEG_MIN, NULL, SummaryRule
from crashdae.analysis.peaks import negative_peak
from crashdae.analysis.summary import rule_value

#: two extrema closer than this (relative) make the peak a kink: no derivative
TIE_REL = 1e-6
#: extrema this many output steps apart count as separate
TIE_SEPARATION = 10


@dataclass
class ResultDerivative:
    """One scalar result, its time, and their derivatives by parameter name."""

    value: float | None
    grad: dict[str, float] | None
    time: float | None = None
    time_grad: dict[str, float] | None = None
    note: str = ""


@dataclass
class Trajectory:
    """What the derivative rules read off a solved run."""

    result: object
    system: object          # solve/forward.SensitivitySystem
    _cache: dict = field(default_factory=dict)

    @property
    def names(self):
        return self.system.names

    def sensitivity_at(self, signal: str, t: float, reaching: bool = False
                       ) -> tuple[float, np.ndarray, float, np.ndarray]:
        """(sigma, s_sigma, sigma', s_sigma') at t, cubic through the stored points;
        ``reaching``: through the four at or before t only (as summary.value_reaching:
        the signal may have a kink at an event's time)."""
        st, S = self.result.states, self.result.sensitivities
        ts = st.t
        n = len(ts)
        i = int(np.searchsorted(ts, t))
        if reaching:
            lo = max(0, int(np.searchsorted(ts, t, side="right")) - 4)
        else:
            lo = max(0, min(i - 2, n - 4))
        idx = np.arange(lo, min(n, lo + 4))
        key = (signal, lo)
        if key not in self._cache:
            y = np.hstack([st.x[idx], st.z[idx]])
            vals, sens = self.system.signal_sensitivities((signal,), ts[idx], y, S.s[idx], st.p)
            self._cache[key] = (vals[:, 0], sens[:, 0, :])
        vals, sens = self._cache[key]
        w, dw = _lagrange(ts[idx], t)
        return float(w @ vals), w @ sens, float(dw @ vals), dw @ sens


def _lagrange(nodes: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights w, w' with p(t) = w @ f(nodes), p'(t) = w' @ f(nodes) for the
    interpolating polynomial through the nodes."""
    n = len(nodes)
    w, dw = np.ones(n), np.zeros(n)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        denom = np.prod([nodes[i] - nodes[j] for j in others])
        w[i] = np.prod([t - nodes[j] for j in others]) / denom
        dw[i] = sum(np.prod([t - nodes[k] for k in others if k != j]) for j in others) / denom
    return w, dw


def _named(names, vec) -> dict[str, float]:
    return {n: float(v) for n, v in zip(names, vec)}


def derivatives(result, system, rules: tuple[SummaryRule, ...]) -> dict[tuple[str, str], ResultDerivative]:
    """Every rule's value and derivative, by (group, key)."""
    traj = Trajectory(result, system)
    return {(rule.group, rule.key): _rule_derivative(traj, rule) for rule in rules}


def _window_end(traj: Trajectory, rule: SummaryRule) -> tuple[int, str]:
    """(last output index of the rule's window, the event that bounds it or "")."""
    r = traj.result
    t_ev = r.event_time(rule.before) if rule.before else None
    if t_ev is not None:
        return int(np.flatnonzero(r.t <= t_ev + 1e-15)[-1]), rule.before
    return len(r.t) - 1, ""


def _event_time_derivative(traj: Trajectory, event: str, t_e: float):
    _, s_e, de, _ = traj.sensitivity_at(f"event:{event}", t_e)
    if de == 0:
        return None
    return -s_e / de


def _sample_derivative(traj: Trajectory, signal: str, i: int) -> np.ndarray:
    """d/dp of the signal's sample i: s at that grid time; the last sample of a run a
    terminal event ended sits at the event time, which moves: + sigma' dt_e/dp."""
    r = traj.result
    _, s, rate, _ = traj.sensitivity_at(signal, float(r.t[i]))
    if i == len(r.t) - 1 and r.end_reason != "t_end":
        dte = _event_time_derivative(traj, r.end_reason, float(r.t[i]))
        if dte is not None:
            s = s + rate * dte
    return s


def _rule_derivative(traj: Trajectory, rule: SummaryRule) -> ResultDerivative:
    r, names = traj.result, traj.names
    if rule.kind == NULL:
        return ResultDerivative(None, None, note="not defined for this model")
    if rule.kind == EVENT_TIME:
        t_e = r.event_time(rule.before)
        if t_e is None:
            return ResultDerivative(None, None, note=f"event {rule.before} did not occur")
        d = _event_time_derivative(traj, rule.before, t_e)
        if d is None:
            return ResultDerivative(t_e, None, note=f"event {rule.before} touches zero without "
                                                    "crossing: its time has no derivative")
        return ResultDerivative(t_e, _named(names, d))
    if rule.kind == AT_EVENT:
        return _at_event_derivative(traj, rule)
    last, bound = _window_end(traj, rule)
    target = rule.of if rule.kind == AT_MAX_OF else rule.signal
    x = np.asarray(r[target])[:last + 1]
    sign = -1.0 if rule.kind in (MIN_REFINED, NEG_MIN) else 1.0
    i = int(np.argmax(sign * x))
    tie = _competing_extremum(sign * x, i)
    if tie is not None:
        return ResultDerivative(None, None, note=(
            f"not differentiable: {target} has two separate extrema equal to within "
            f"{TIE_REL:g} (t = {r.t[i]:.6g} s and {r.t[tie]:.6g} s)"))
    note = (f"on the window end (last sample before {bound})" if i == last and bound else "")
    value = _reported_value(r, rule, last)
    if rule.kind == MIN_REFINED and 0 < i < last:
        vertex = _vertex(r.t[i - 1:i + 2], x[i - 1:i + 2])
        if vertex is not None:
            # v = P(t*) of the parabola P through the three samples, P'(t*) = 0:
            # dv = sum_k L_k(t*) dx_k,  dt* = -sum_k L_k'(t*) dx_k / P''
            t_star, curvature = vertex
            w, dw = _lagrange(r.t[i - 1:i + 2], t_star)
            s3 = np.array([traj.sensitivity_at(target, float(tk))[1] for tk in r.t[i - 1:i + 2]])
            return ResultDerivative(value, _named(names, w @ s3), t_star,
                                    _named(names, -(dw @ s3) / curvature), note)
    if note:
        # the last output sample before the cut: it jumps as the cut crosses output
        # points, so it has no derivative; its rate says how it moves with the cut
        rate = traj.sensitivity_at(target, float(r.t[i]))[2]
        return ResultDerivative(value, None, float(r.t[i]), None, (
            f"not differentiable: {target} is still {'rising' if rate > 0 else 'falling'} "
            f"at the {bound} cut ({rate:.4g} per s at t = {r.t[i]:.6g} s): the value is the "
            f"last output sample before {bound}, not a peak of the signal"))
    grad = _sample_derivative(traj, rule.signal, i)
    if rule.kind == NEG_MIN:
        grad = -grad
    return ResultDerivative(value, _named(names, grad), float(r.t[i]), None, note)


def _at_event_derivative(traj: Trajectory, rule: SummaryRule) -> ResultDerivative:
    """A signal at an event's time: it moves with the time, s_sigma + sigma' dt_e/dp."""
    r, names = traj.result, traj.names
    value, t_e = rule_value(r, rule)
    if t_e is None:
        return ResultDerivative(None, None, note=f"event {rule.before} did not occur")
    dte = _event_time_derivative(traj, rule.before, t_e)
    if dte is None:
        return ResultDerivative(value, None, t_e, note=f"event {rule.before} touches zero "
                                                      "without crossing: no derivative")
    _, s, rate, _ = traj.sensitivity_at(rule.signal, t_e, reaching=True)
    return ResultDerivative(value, _named(names, s + rate * dte), t_e, _named(names, dte))


def _vertex(t3, x3):
    """(time, second derivative) of the parabola's vertex through three samples of a
    minimum, as analysis/peaks.negative_peak refines it; None where it does not."""
    c = np.polyfit(t3 - t3[1], x3, 2)
    if c[0] > 0:
        tv = -c[1] / (2 * c[0])
        if abs(tv) <= max(t3[1] - t3[0], t3[2] - t3[1]):
            return float(t3[1] + tv), float(2 * c[0])
    return None


def _competing_extremum(x: np.ndarray, i: int):
    """Index of another local maximum of x, TIE_SEPARATION samples away, as high as x[i]."""
    if len(x) < 3:
        return None
    interior = np.flatnonzero((x[1:-1] >= x[:-2]) & (x[1:-1] >= x[2:])) + 1
    far = interior[np.abs(interior - i) > TIE_SEPARATION]
    close = far[x[i] - x[far] <= TIE_REL * max(abs(x[i]), 1e-300)]
    return int(close[0]) if len(close) else None


def _reported_value(r, rule: SummaryRule, last: int) -> float:
    """The value as summary.json reports it (cases/eh101/crash.py, cases/bag/__init__.py and the C driver's rules)."""
    t = r.t[:last + 1]
    if rule.kind == MIN_REFINED:
        return negative_peak(t, np.asarray(r[rule.signal])[:last + 1])[0]
    if rule.kind == MAX:
        return float(np.max(np.asarray(r[rule.signal])[:last + 1]))
    if rule.kind == NEG_MIN:
        return float(-np.min(np.asarray(r[rule.signal])[:last + 1]))
    i = int(np.argmax(np.asarray(r[rule.of])[:last + 1]))
    return float(np.asarray(r[rule.signal])[i])
