"""One event rule for every backend (crashdae/solve/events.py, mirrored by
codegen/c/driver.c): armed once positive, fires once on the way down to zero."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from crashdae import cases
from crashdae.core.dae import Event
from crashdae.core.result import SolverError
from crashdae.solve.events import EventTracker, terminal_events
from crashdae.solve.native import NativeSolver
from crashdae.workflows.run import simulate

BACKENDS = ("native", "idas", "ida", "fixed")
#: event times: the adaptive backends (rtol 1e-8 and 1e-6 on ~0.1 s) within 1e-6 s of each
#: other; the fixed step's cubic crossing within two of its 1e-5 s steps
ADAPTIVE_EVENT_TOL_S, FIXED_EVENT_TOL_S = 1e-6, 2e-5


def _events(name="a", terminal=False):
    return [Event(name, "", terminal)]


def test_an_event_fires_once_after_it_was_positive():
    ev = [Event("a", "", False), Event("b", "", True)]
    tracker = EventTracker(ev, {"b"}, [-1.0, 2.0])       # a starts below zero: not armed
    assert tracker.fire([-0.5, 1.0]) == []
    assert tracker.fire([0.5, 0.0]) == [1]               # b reaches zero: fires
    assert tracker.record(1, 0.2).terminal
    assert tracker.fire([0.0, -1.0]) == [0]              # a, armed at 0.5, comes down
    tracker.record(0, 0.3)
    assert tracker.fire([1.0, 1.0]) == [] and tracker.fire([-1.0, -1.0]) == []   # once each
    assert [h.name for h in tracker.hits_until(0.25)] == ["b"]
    assert list(tracker.fired_once) == [True, True]


def test_ida_root_tolerance_counts_a_rounding_error_above_zero_as_zero():
    strict = EventTracker(_events(), set(), [1.0])
    loose = EventTracker(_events(), set(), [1.0], root_tol=1e-12)
    assert strict.fire([1e-13]) == [] and loose.fire([1e-13]) == [0]


@settings(max_examples=200, deadline=None)
@given(rows=arrays(float, st.tuples(st.integers(0, 30), st.just(3)),
                   elements=st.sampled_from([-1.0, -1e-13, 0.0, 1e-13, 0.5, 2.0])),
       start=arrays(float, 3, elements=st.sampled_from([-1.0, 0.0, 1.0])),
       root_tol=st.sampled_from([0.0, 1e-12]))
def test_firings_over_a_grid_equal_firing_point_by_point(rows, start, root_tol):
    """The vectorised pass over quiet stretches is the same rule as ``fire``."""
    ev = [Event(name, "", False) for name in "abc"]
    one, grid = (EventTracker(ev, set(), start, root_tol) for _ in range(2))
    expected = [(k, fired) for k, g in enumerate(rows) if (fired := one.fire(g))]
    assert list(grid.firings(rows)) == expected
    assert list(grid.fired_once) == list(one.fired_once)


def test_an_unknown_terminal_event_is_refused():
    model = cases.load("models/airbags/design1.toml").model()
    assert terminal_events(model, None) == {e.name for e in model.events if e.terminal}
    with pytest.raises(ValueError, match="unknown event"):
        terminal_events(model, {"no_such_event"})


@pytest.mark.parametrize("source, options, overrides", [
    ("models/airbags/design1.toml", {}, []),                              # terminal event
    ("models/eh101.toml", {"test": "2"}, ["scenario.t_end_s=0.03"]),      # recorded only
], ids=["bag design1", "crash test 2"])
def test_the_four_backends_report_the_same_events(source, options, overrides):
    hits = {}
    for backend in BACKENDS:
        run = simulate(cases.load(source, options, overrides), solver=backend)
        hits[backend] = [(e.name, e.terminal, e.t) for e in run.result.events]
        terminal = [name for name, is_terminal, _ in hits[backend] if is_terminal]
        assert run.result.end_reason == (terminal[0] if terminal else "t_end"), backend
    assert hits["native"], "the case has an event"
    for backend in BACKENDS[1:]:
        assert [h[:2] for h in hits[backend]] == [h[:2] for h in hits["native"]], backend
        tol = FIXED_EVENT_TOL_S if backend == "fixed" else ADAPTIVE_EVENT_TOL_S
        assert np.allclose([h[2] for h in hits[backend]], [h[2] for h in hits["native"]],
                           rtol=0, atol=tol), (backend, hits)


def test_a_failed_sundials_set_up_call_ends_the_native_run_naming_it():
    """codegen/c/driver.c checks every set-up flag: a negative rtol (past the Python
    check) makes IDASVtolerances fail, and the run stops before stepping."""
    case = cases.load("models/airbags/design1.toml")
    model = case.model()
    solver = NativeSolver(model)
    solver.rtol = -1.0
    with pytest.raises(SolverError, match=r"SUNDIALS set-up IDASVtolerances returned -?\d+"):
        solver.solve(case.parameters(model), 0.01)


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_event_is_reported_after_the_end_time(backend):
    """Test 2 rebounds at 23 ms: a run to 20 ms reports no rebound, and ends at 20 ms
    (IDAS's last chunk and IDA's last step may pass t_end)."""
    run = simulate(cases.load("models/eh101.toml", {"test": "2"}, ["scenario.t_end_s=0.02"]),
                   solver=backend)
    assert run.result.events == [] and run.result.t_end == pytest.approx(0.02, abs=1e-12)


def test_with_the_root_tolerance_an_event_arms_only_above_it():
    """A function starting at zero that creeps up by rounding errors over IDA's first
    tiny steps (bag_left with atol 1e-19 fired at t = 0) does not arm."""
    tracker = EventTracker(_events(), set(), [0.0], root_tol=1e-12)
    assert tracker.fire([1e-16]) == [] and tracker.fire([1e-15]) == []
    assert tracker.fire([0.5]) == [] and tracker.fire([1e-13]) == [0]


def test_ida_does_not_end_a_bag_run_at_its_first_steps_with_a_tiny_atol():
    s = simulate(cases.load("models/airbags/design1.toml", {}, ["simulation.atol=1e-19"]),
                 solver="ida").summary()
    assert s["end_reason"] == "max_compression" and s["end_time_s"] > 0.1
