"""CasADi Functions evaluated into numpy arrays and compiled by tcc (core/evaluate.py),
as the idas backend uses them: the same bits as CasADi's virtual machine."""
import shutil
import threading

import casadi as ca
import numpy as np
import pytest

from crashdae import bag
from crashdae.core import evaluate
from crashdae.core.evaluate import InPlace, compiled
from crashdae.solve import idas as idas_backend

CASE = "models/airbags/design1.toml"


def outputs_at_points(case, n=40):
    """The bag model's outputs function and its inputs at n points of a run."""
    run = bag.simulate(case)
    m, st = case.model(), run.result.states
    k = np.linspace(0, len(st.t) - 1, n).astype(int)
    return m.output_subset_fn(tuple(m.output_names)), st.t[k], st.x[k], st.z[k], st.p


@pytest.mark.skipif(shutil.which("tcc") is None, reason="tcc is what compiles")
def test_compiled_outputs_are_the_virtual_machines_bit_for_bit():
    fn, t, x, z, p = outputs_at_points(bag.load_case(CASE))
    assert evaluate.jit_options()["jit_options"]["compiler"] == "tcc"
    vm = np.array(fn(ca.DM(t).T, x.T, z.T, p)).T
    on_grid = InPlace(compiled(fn).map("on_grid", "serial", len(t), [3], []), (0,))
    out, = on_grid(t, x, z, p)
    assert out.shape == vm.shape and np.isfinite(vm).all()
    assert np.array_equal(out.view(np.int64), vm.view(np.int64))


def test_in_place_checks_sizes_and_keeps_one_buffer_per_thread():
    x = ca.SX.sym("x", 3)
    f = InPlace(ca.Function("f", [x], [ca.densify(ca.vertcat(ca.sum1(x), 0))]), (0,))
    with pytest.raises(ValueError, match="input i0 has 2 numbers, not 3"):
        f(np.ones(2))
    results = {}

    def evaluate_many(k):
        results[k] = [f(np.full(3, k + i))[0].ravel().tolist() for i in range(200)]

    threads = [threading.Thread(target=evaluate_many, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert all(results[k] == [[3.0 * (k + i), 0.0] for i in range(200)] for k in range(4))
    with pytest.raises(ValueError, match="not dense"):
        InPlace(ca.Function("g", [x], [ca.vertcat(x[0], ca.SX(1, 1))]), (0,))


def test_the_idas_backend_gives_the_same_run_with_and_without_tcc(monkeypatch):
    """Compiled (tcc present) or not, the idas run is the same to the bit, and a run
    repeated in one process reports the same counts (each call's, not a running sum)."""
    case = bag.load_case(CASE, ["simulation.rtol=1e-7"])
    idas_backend.idas_solver.cache_clear()
    first, again = bag.simulate(case), bag.simulate(case)
    monkeypatch.setattr(idas_backend, "compiled", lambda fn: fn)
    idas_backend.idas_solver.cache_clear()
    try:
        plain = bag.simulate(case)
    finally:
        idas_backend.idas_solver.cache_clear()
    for run in (again, plain):
        assert np.array_equal(run.result.states.x, first.result.states.x)
        assert np.array_equal(run.result.t, first.result.t)
        assert list(run.result.signals.recorded) == list(first.result.signals.recorded)
        for name in first.result.signals.recorded:
            assert np.array_equal(run.result.signals[name], first.result.signals[name]), name
        counts = {k: v for k, v in run.result.stats.items() if k != "wall_s"}
        assert counts == {k: v for k, v in first.result.stats.items() if k != "wall_s"}
    assert 0 < first.result.stats["jacobian_evals"] < first.result.stats["steps"]


def test_a_compiler_that_fails_leaves_the_virtual_machine(monkeypatch):
    monkeypatch.setattr(evaluate, "JIT_COMPILER", "false")     # found, and always fails
    evaluate.jit_options.cache_clear()
    try:
        assert evaluate.jit_options() == {}
        x = ca.SX.sym("x", 2)
        f, = InPlace(compiled(ca.Function("f", [x], [x * 3])), (0,))(np.array([1.0, 2.0]))
        assert f.ravel().tolist() == [3.0, 6.0]
    finally:
        evaluate.jit_options.cache_clear()
