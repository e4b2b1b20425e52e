"""The recorded outputs at four points at once (codegen/lanes.py) give each point the
scalar cd_outputs' values bit for bit: every statement form on signed zeros,
infinities and NaN, and the EH101 library's outputs at the states of a crash run.
(The native runs' recording through them: tests/test_export.py's AVX2 test and the
digests of tools/digests.py.)"""
import ctypes
import itertools
import platform
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from crashdae import crash
from crashdae.codegen import first_use, generate, lanes
from crashdae.codegen.ccode import LibraryFunction
from crashdae.codegen.library import host_flags
from crashdae.solve import plan_solver
from crashdae.workflows.run import plan_of, prepare

needs_avx2 = pytest.mark.skipif(
    platform.machine() != "x86_64" or "-mavx2" not in host_flags(),
    reason="the lanes are compiled only for AVX2 (codegen/lanes.py)")


def _build(folder: Path, sources: list[Path]) -> ctypes.CDLL:
    """``sources`` compiled with the native library's flags into one shared library."""
    objects = []
    for src in sources:
        obj = src.with_suffix(".o")
        subprocess.run(["cc", *host_flags(), "-fPIC", "-c", "-o", str(obj), str(src)], check=True)
        objects.append(str(obj))
    so = folder / "lanes_test.so"
    subprocess.run(["cc", "-shared", "-o", str(so), *objects, "-lm"], check=True)
    return ctypes.CDLL(str(so))


def _lanes(dll, t, y, p, q, n_out):
    """cd_outputs_lanes on the points t[k], y[k] (LANES at a time): outputs per point."""
    n = lanes.LANES
    assert ctypes.c_int.in_dll(dll, "cd_outputs_lanes_n").value == n
    pad = -len(t) % n                  # the last lanes repeat the first point (as driver.c)
    t = np.concatenate([t, t[:1].repeat(pad)])
    y = np.ascontiguousarray(np.vstack([y, y[:1].repeat(pad, axis=0)]))
    w = np.zeros(ctypes.c_long.in_dll(dll, "cd_outputs_lanes_work").value)
    out = np.empty((len(t), n_out))
    rows = lambda a, k: (ctypes.c_void_p * n)(*[a[k + l].ctypes.data for l in range(n)])
    f = dll.cd_outputs_lanes
    f.argtypes = [ctypes.c_void_p] * 6
    for k in range(0, len(t), n):
        f(t[k:k + n].ctypes.data, rows(y, k), p.ctypes.data, q.ctypes.data, rows(out, k),
          w.ctypes.data)
    return out[:len(t) - pad]


def _forms():
    """cd_outputs(t, x[3], z[1], p[2], q[1]) using every form lane_code knows."""
    t, x, z, p, q = (ca.SX.sym(n, k) for n, k in (("t", 1), ("x", 3), ("z", 1), ("p", 2),
                                                  ("q", 1)))
    a, b, c = x[0], x[1], z[0]
    outs = [a * b, a + b, a - b, a / b, -a, a * a, ca.fabs(a), ca.sqrt(a), ca.power(a, b),
            ca.tanh(a), ca.exp(a), ca.log(a), ca.fmax(a, b), ca.fmin(a, b),
            ca.if_else(c, a, b), ca.logic_not(a), a < b, a <= b, a == b, a != b,
            ca.logic_and(a, b), ca.logic_or(a, b), -2.5 * a + p[0], t * q[0] + p[1] * x[2],
            ca.floor(a), ca.atan2(a, b), ca.fabs(b) + 3.0]
    return ca.Function("cd_outputs", [t, x, z, p, q], [ca.vertcat(*outs)],
                       ["t", "x", "z", "p", "q"], ["outputs"])


def test_every_form_of_a_statement_has_a_vector_form():
    body = [f"  w[{i}]={rhs};" for i, rhs in enumerate(
        ["arg[1][0]", "(w[0]*w[1])", "(-w[2])", "(w[0]<=w[1])", "(!w[3])", "(w[0]?w[1]:0.)",
         "casadi_fmax(w[0],w[1])", "pow(w[0],w[1])", "-2.5000000000000000e+00", "arg[4][7]"])]
    code = lanes.lane_code(body + ["  res[0][3]=w[2];", "  return 0;"])
    assert code[0] == "  w[0]=cd_in(X,0);" and code[-2] == "  w[9]=cd_all(Q[7]);"
    assert code[-1] == "  cd_out(R,3,w[2]);"
    assert lanes.lane_code(["  w[0]=casadi_log1p_of_something(w[1]);"]) is None
    assert lanes.lane_code(["  casadi_copy(w, 3, res[0]);"]) is None


@needs_avx2
def test_lanes_are_the_scalar_code_bit_for_bit_on_every_form(tmp_path):
    generate.generate_c(tmp_path, "model.c", [_forms()], cut=True)
    dll = _build(tmp_path, [tmp_path / "model.c", *(tmp_path / f for f in lanes.FILES)])
    scalar = LibraryFunction(dll, "cd_outputs")
    special = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, -3.0, 1e-308, 5e-324, np.inf, -np.inf, np.nan]
    pairs = np.array(list(itertools.product(special, repeat=2)))     # (x0, x1) of every pair
    n = len(pairs)
    rng = np.random.default_rng(3)
    y = np.column_stack([pairs, rng.uniform(-2, 2, n), rng.choice(special, n)])   # x, z
    t = rng.uniform(0, 1, n)
    p, q = np.array([0.25, -1.5]), np.array([7.0])
    got = _lanes(dll, t, y, p, q, scalar.outputs[0].size)
    want = np.array([scalar(t[k], y[k, :3], y[k, 3:], p, q)[0].copy() for k in range(n)])
    assert np.isnan(want).any() and (np.signbit(want) & (want == 0)).any()
    mismatch = np.argwhere(got.view(np.int64) != want.view(np.int64))
    assert not len(mismatch), [(pairs[k], j, got[k, j], want[k, j]) for k, j in mismatch[:5]]


@needs_avx2
def test_the_eh101_library_records_its_outputs_in_lanes_bit_for_bit():
    """The optimised crash library (gas bags, stroking seats: 193 signals) has the lanes,
    and its cd_outputs_on (the ida backend's recording: four points a call, the rest
    one by one) gives the scalar cd_outputs' values at the 2,501 kept states of test 1
    and at the same states with every unknown perturbed."""
    case = crash.load("models/eh101.toml", 1, "design1", seats="stroking")
    prepare(case, "native")                   # the optimised build, waited for
    states = crash.simulate(case, solver="native").result.states
    model = case.model()
    folder = plan_solver("native", model, plan_of(case, model), 1e-5).lib.directory
    assert not folder.name.endswith(first_use.QUICK)
    lib = ctypes.CDLL(str(folder / "libcrashdae_model.so"))
    assert ctypes.c_int.in_dll(lib, "cd_outputs_lanes_n").value == lanes.LANES
    p = np.asarray(states.p, float)
    q = LibraryFunction(lib, "cd_derived")(p)[0].copy()
    scalar = LibraryFunction(lib, "cd_outputs")
    y = np.column_stack([states.x, states.z])
    y = np.vstack([y, y * (1 + 1e-3 * np.random.default_rng(5).standard_normal(y.shape))])
    t = np.concatenate([states.t, states.t])
    nx = states.x.shape[1]
    want = np.array([scalar(t[k], y[k, :nx], y[k, nx:], p, q)[0].copy() for k in range(len(t))])
    assert want.shape == (2 * 2501, 193)         # 5,002 points: 2 are left for one by one
    got = np.empty_like(want)
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)
    y = np.ascontiguousarray(y)
    assert lib.cd_outputs_on(ptr(p), ctypes.c_long(len(t)), ptr(t), ptr(y), ptr(got)) == 0
    assert np.array_equal(got.view(np.int64), want.view(np.int64))
