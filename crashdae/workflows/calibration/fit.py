"""Calibration of the baseline aircraft on the paper's no-airbag evidence.

The unknowns are x = log(multiplier) of the ``parameters.PARAMETERS`` within their
ranges.  Each target gives one residual in units of its tolerance, so that a
target is met exactly when |r| <= 1:

* a Tables 6-7 peak: r = (peak / paper - 1) / PEAK_TOL;
* a Test 3 timeline value: r = (value - target) / tolerance; a one-sided target
  has r = 0 on its allowed side.

A peak that lies on the before-rebound cut at the start point is a value of the
cut, not of the structure (``CrashRun.cut_dependence``): it is left out of the
objective and reported as a check.  The Jacobian dr/dx comes from the forward
sensitivities of the three runs (``crashdae.sensitivity``, ``measure.py``); the fit
is scipy's bounded trust-region least squares.  Identifiability is judged on the
singular values of that scaled Jacobian at the optimum (``identifiability``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from crashdae.cases import eh101
from crashdae.workflows.run import prepare, simulate
from crashdae.analysis.derivatives import Trajectory
from crashdae.workflows.calibration.measure import Signals
from crashdae.cases.eh101.calibration_ranges import BY_KEY
from crashdae.workflows.calibration.targets import PEAK_TARGETS, PEAK_TOL, TEST3, gear_timeline
from crashdae.solve.forward import sensitivity_system
from crashdae.workflows.sensitivity import sensitivities

TESTS = (1, 2, 3)
#: a direction in log-parameter space along which a factor e moves the targets by
#: less than this (in tolerances) is not determined by the data
IDENTIFIABLE_SIGMA = 0.1
#: Test 3's sensitivities are stored on every 2nd output point (2e-5 s): the oleo peak
#: sits on the failure transient, across which the cubic through points 1e-4 s apart
#: (the plan's default) was 10% off with failure_time_s = 1e-4 s.  Since the failure
#: was sharpened to 1e-5 s (= the output step) the maximum is a cusp the output grid
#: does not resolve, and the derivatives of the rows that read it are off by up to
#: 60% (tests/test_calibration_fit.py, UNRESOLVED_ROWS): known, not fixed
TIMELINE_KEEP_EVERY = 2
#: and take part in IDAS's error test: without it, s read at the contact onset
#: (oleo_onset_s) depends on which other parameters are integrated (0.013-0.022
#: against 0.0186 by central differences); with it, 0.5% (2x the steps)
TIMELINE_ERROR_CONTROL = True
#: residual of a target whose value is not reached in the run (e.g. no load drop)
MISSING_RESIDUAL = 10.0
#: the note of a peak that lies on the before-rebound cut
ON_CUT = "on the before-rebound cut"


@dataclass
class Row:
    name: str
    value: float | None
    target: float
    tolerance: float        # absolute, in the value's unit
    residual: float
    fitted: bool
    note: str = ""

    @property
    def met(self) -> bool:
        return abs(self.residual) <= 1.0


@dataclass
class Evaluation:
    x: np.ndarray
    rows: list[Row]
    jacobian: np.ndarray | None          # all rows x free parameters
    runs: dict
    seconds: float

    @property
    def fitted(self) -> np.ndarray:
        return np.array([r.fitted for r in self.rows])

    @property
    def residuals(self) -> np.ndarray:
        return np.array([r.residual for r in self.rows])[self.fitted]

    @property
    def cost(self) -> float:
        return 0.5 * float(self.residuals @ self.residuals)


@dataclass
class Problem:
    """The calibration on ``aircraft_file`` of the free ``keys`` from ``start`` (a value
    per key; the other [calibration] keys hold their ``start`` values too)."""

    aircraft_file: str
    keys: tuple[str, ...]
    start: dict[str, float]
    solver: str = "native"
    rtol: float | None = None                       # None: the scenarios' tolerances
    excluded: set = field(default_factory=set)     # peak rows not fitted (on the cut)
    evaluations: int = 0
    sensitivity_runs: int = 0
    prepared: set = field(default_factory=set, repr=False)     # tests built for many runs

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.log([BY_KEY[k].low for k in self.keys]),
                np.log([BY_KEY[k].high for k in self.keys]))

    def x0(self) -> np.ndarray:
        return np.log([self.start[k] for k in self.keys])

    def values(self, x) -> dict[str, float]:
        out = dict(self.start)
        out.update({k: float(np.exp(v)) for k, v in zip(self.keys, x)})
        return out

    def case(self, test: int, x):
        overrides = [f"{k}={v!r}" for k, v in self.values(x).items()]
        return eh101.load_case(self.aircraft_file, test, "none", overrides=overrides)

    def evaluate(self, x, jacobian: bool = False) -> Evaluation:
        t0 = time.perf_counter()
        signals, peak_grads, runs = {}, {}, {}
        for test in TESTS:
            case = self.case(test, x)
            if test not in self.prepared:          # many runs of each test follow
                prepare(case, self.solver, self.rtol)
                self.prepared.add(test)
            if jacobian:
                signals[test], peak_grads[test] = self._differentiated(test, case)
            else:
                signals[test] = Signals(simulate(case, solver=self.solver,
                                                       rtol=self.rtol))
            runs[test] = signals[test].run
        self.evaluations += 1
        rows, grads = self._peak_rows(runs, peak_grads, jacobian)
        timeline = gear_timeline(signals[3], signals[2])
        for tgt in TEST3:
            m = timeline[tgt.key]
            d = tgt.deviation(m.value)
            free = d is not None and not (tgt.one_sided and d <= 0)
            rows.append(Row(f"test3.{tgt.key}", m.value, tgt.target, tgt.tolerance,
                            MISSING_RESIDUAL if d is None else d / tgt.tolerance, True,
                            "not reached in the run" if d is None else ""))
            if jacobian:
                g = m.grad if free and m.grad is not None else np.zeros(len(self.keys))
                grads.append(g / tgt.tolerance)
        J = None
        if jacobian:
            # d r / d log(m) = m d r / d m
            J = np.array(grads) * np.exp(np.asarray(x))[None, :]
        return Evaluation(np.asarray(x, float), rows, J, runs, time.perf_counter() - t0)

    def _differentiated(self, test, case):
        params = [k for k in self.keys if test in BY_KEY[k].tests]
        sens = inside = None
        if params:
            sens = sensitivities(case, params, solver=self.solver, rtol=self.rtol,
                                 keep_every=TIMELINE_KEEP_EVERY if test == 3 else None,
                                 error_control=TIMELINE_ERROR_CONTROL and test == 3)
            self.sensitivity_runs += 1
            inside = tuple(k for k in params if k not in sens.absent)
        if not inside:          # no free parameter acts on this test: derivatives 0
            run = sens.run if sens else simulate(case, solver=self.solver, rtol=self.rtol)
            return Signals(run, None, self.keys, differentiable=True), {
                r: np.zeros(len(self.keys)) for r in ("pilot", "passenger", "engine")}
        run = sens.run
        grads = {}
        signals = Signals(run, Trajectory(run.result, sensitivity_system(run.model, inside)),
                          self.keys)
        vector = lambda g: np.array([g.get(k, 0.0) for k in self.keys])
        for role in ("pilot", "passenger", "engine"):
            d = sens.results[f"peaks_g.{role}"]
            if d.grad is not None:
                grads[role] = vector(d.grad)
            elif d.value is not None and "cut" in d.note:
                grads[role] = self._cut_value_derivative(signals, sens, role)
            else:
                grads[role] = None
        return signals, grads

    @staticmethod
    def _cut_value_derivative(signals, sens, role):
        """A peak on the before-rebound cut is the signal at the rebound time t_r, as a
        continuous function: d sigma(t_r)/dp = s_sigma(t_r) + sigma'(t_r) dt_r/dp (the
        reported sample differs from it by at most sigma' x one output step)."""
        t_r = sens.results["t_rebound_s"]
        if t_r.grad is None:
            return None
        _, s, rate = signals.at(f"{role}_accel_g", t_r.value)
        return s + rate * np.array([t_r.grad.get(k, 0.0) for k in signals.names])

    def _peak_rows(self, runs, peak_grads, jacobian):
        rows, grads = [], []
        for (test, role), paper in PEAK_TARGETS.items():
            run = runs[test]
            value = run.peaks()[role][0]
            name = f"test{test}.{role}_peak_g"
            on_cut = run.cut_dependence()[role]["on_cut"]
            note = ON_CUT if on_cut else ""
            fitted = name not in self.excluded
            rows.append(Row(name, value, float(paper), abs(paper) * PEAK_TOL,
                            (value / paper - 1) / PEAK_TOL, fitted, note))
            if jacobian:
                g = peak_grads[test][role]
                if fitted and g is None:
                    raise RuntimeError(f"{name} has no derivative at this point ({note or 'tie'})")
                grads.append(np.zeros(len(self.keys)) if g is None else g / paper / PEAK_TOL)
        return rows, grads


def exclude_cut_values(problem: Problem, start: Evaluation) -> list[str]:
    """Leave out of the objective the peaks that lie on the cut at the start point."""
    names = [r.name for r in start.rows if r.note == ON_CUT]
    problem.excluded = set(names)
    for r in start.rows:
        r.fitted = r.name not in problem.excluded
    return names


@dataclass
class Identifiability:
    keys: tuple[str, ...]
    singular_values: np.ndarray
    vectors: np.ndarray                  # rows: right singular vectors
    undetermined: list[str]              # the parameter dominating each weak direction

    def lines(self) -> list[str]:
        out = ["| direction | singular value | largest components |", "|---|---:|---|"]
        for i, (s, v) in enumerate(zip(self.singular_values, self.vectors)):
            top = np.argsort(-np.abs(v))[:3]
            comp = ", ".join(f"{self.keys[j].split('.')[-1]} {v[j]:+.2f}" for j in top)
            out.append(f"| {i + 1} | {s:.3g} | {comp} |")
        return out


def identifiability(evaluation: Evaluation, keys) -> Identifiability:
    """SVD of the fitted rows' Jacobian (residuals in tolerances, per log-multiplier):
    a singular value below IDENTIFIABLE_SIGMA marks a direction the targets do not
    determine; its largest component names the parameter to fix."""
    J = evaluation.jacobian[evaluation.fitted]
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    weak = []
    for sv, v in zip(s, vt):
        if sv < IDENTIFIABLE_SIGMA:
            for j in np.argsort(-np.abs(v)):
                if keys[j] not in weak:
                    weak.append(keys[j])
                    break
    return Identifiability(tuple(keys), s, vt, weak)


@dataclass
class FitResult:
    start: Evaluation
    end: Evaluation
    iterations: int
    message: str
    seconds: float
    history: list = field(default_factory=list)      # (evaluation no., cost)


def fit(problem: Problem, x0=None, max_nfev: int = 60, progress=print,
        reuse: Evaluation | None = None) -> FitResult:
    """Bounded trust-region least squares (scipy, 'trf') on the fitted residuals with
    the sensitivity Jacobian; evaluations are shared between residuals and Jacobian.
    ``reuse``: an evaluation of this problem with its Jacobian (the previous fit's
    end), the fit's start instead of evaluating ``x0`` again."""
    from scipy.optimize import least_squares
    cache: dict[bytes, Evaluation] = {}
    given = {} if reuse is None else {np.asarray(reuse.x, float).tobytes(): reuse}
    history = []

    def get(x, jac):
        key = np.asarray(x, float).tobytes()
        ev = cache.get(key)
        if ev is None or (jac and ev.jacobian is None):
            reused = given.pop(key, None)
            ev = cache[key] = problem.evaluate(x, jacobian=jac) if reused is None else reused
            history.append((len(history) + 1, ev.cost))
            if progress:
                progress(f"  evaluation {len(history):3d}: cost {ev.cost:10.4f}  "
                         f"met {sum(r.met for r in ev.rows)}/{len(ev.rows)}  "
                         + (f"({ev.seconds:.1f} s)" if reused is None
                            else "(the previous fit's end)"))
        return ev

    t0 = time.perf_counter()
    x0 = reuse.x if reuse is not None else problem.x0() if x0 is None else np.asarray(x0, float)
    start = get(x0, True)
    lo, hi = problem.bounds()
    sol = least_squares(lambda x: get(x, False).residuals,
                        np.clip(x0, lo + 1e-12, hi - 1e-12),
                        jac=lambda x: get(x, True).jacobian[get(x, True).fitted],
                        bounds=(lo, hi), method="trf", x_scale=1.0, max_nfev=max_nfev,
                        xtol=1e-4, ftol=1e-6)
    end = get(sol.x, True)
    return FitResult(start, end, int(sol.nfev), sol.message, time.perf_counter() - t0, history)
