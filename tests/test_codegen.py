"""The generated C as the native backend compiles it (cut into parts, the cold
Functions' parts apart, null tests dropped) computes bitwise what CasADi's own
code computes: the same operations in the same order (codegen/chunks.py,
codegen/generate.py)."""
import ctypes
import ctypes.util
import functools
import itertools
import platform
import shutil
import struct
import subprocess

import casadi as ca
import numpy as np
import pytest

from crashdae import cases
from crashdae.codegen import chunks, generate
from crashdae.codegen.ccode import LibraryFunction
from crashdae.codegen.library import LIBRARY, build_library

#: a chunk small enough that the bag's Functions are cut into many parts
SMALL_CHUNK = 40


def _casadi_library(functions, folder):
    """CasADi's C as it comes (null tests and all), compiled into a shared library."""
    folder.mkdir()
    cg = ca.CodeGenerator("casadi.c", {"with_header": False, "casadi_real": "double",
                                       "casadi_int": "long long int"})
    for fn in functions:
        cg.add(fn)
    cg.generate(str(folder) + "/")
    subprocess.run(["cc", "-O1", "-fPIC", "-shared", "-o", str(folder / "casadi.so"),
                    str(folder / "casadi.c"), "-lm"], check=True)
    return ctypes.CDLL(str(folder / "casadi.so"))


#: the shipped build (derived parameters by tcc where installed), gcc alone, and the
#: bench's variant with the cold parts by tcc too (codegen/c/Makefile)
BUILDS = [(), ("DERIVED_CC=cc",), ("COLD_CC=tcc",)]


@pytest.mark.parametrize("make_vars", BUILDS, ids=["shipped", "cc only", "cold by tcc"])
def test_cut_cold_and_unchecked_code_is_bitwise_casadis(models, tmp_path, monkeypatch,
                                                        make_vars, with_driver):
    if any("tcc" in v for v in make_vars) and shutil.which("tcc") is None:
        pytest.skip("tcc is not installed")
    model = cases.load(models / "airbags" / "design1.toml", {}, []).model()
    record = tuple(model.output_names)
    monkeypatch.setattr(chunks, "split_functions",
                        functools.partial(chunks.split_functions, chunk=SMALL_CHUNK))
    src = generate.write_sources(model, record, tmp_path / "ours")
    code = "".join((src / name).read_text() for name in generate.STRUCTURE_FILES
                   if name.startswith("model"))
    assert "!=0) res[" not in code and "]? arg[" not in code
    assert not [call for call in generate._COMPARISONS if call in code]     # fmax inlined
    assert all(inline in code for inline in generate._COMPARISONS.values())
    cold = (src / "model_cold0.c").read_text() + (src / "model_cold1.c").read_text()
    internal = dict(chunks.EXPORTED.findall((src / "model.c").read_text()))
    assert f"model_{internal['cd_jacobian']}_part0(" in cold
    assert f"model_{internal['cd_residual']}_part0(" not in cold
    build_library(src, with_driver(tmp_path / "cache"), make_vars)
    ours = ctypes.CDLL(str(src / LIBRARY))
    theirs = _casadi_library(generate.model_functions(model, record), tmp_path / "casadi")
    rng = np.random.default_rng(7)
    for name in ("cd_derived", "cd_residual", "cd_jacobian", "cd_outputs", "cd_events"):
        a, b = LibraryFunction(ours, name), LibraryFunction(theirs, name)
        inputs = [rng.uniform(0.5, 1.5, buf.size) for buf in a.inputs]
        got, want = a(*inputs), b(*inputs)
        for g, w in zip(got, want):
            assert np.array_equal(g, w, equal_nan=True), name


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the rule is x86-64 glibc's")
def test_inline_fmax_and_fmin_are_libms_bit_for_bit(tmp_path):
    """generate._COMPARISONS (CasADi's casadi_fmax and casadi_fmin without the call into
    libm) against libm's fmax and fmin on signed zeros, infinities, NaN and equal and
    unequal numbers: the same bits in every order."""
    bodies = {f"ours_{name}": inline for name, inline in
              zip(("fmax", "fmin"), generate._COMPARISONS.values())}
    src = tmp_path / "cmp.c"
    src.write_text("".join(f"double {fn}(double x, double y) {{ {body} }}\n"
                           for fn, body in bodies.items()))
    subprocess.run(["cc", "-O1", "-fPIC", "-shared", "-o", str(tmp_path / "cmp.so"), str(src)],
                   check=True)
    ours, libm = ctypes.CDLL(str(tmp_path / "cmp.so")), ctypes.CDLL(ctypes.util.find_library("m"))
    for lib, name in ((ours, "ours_fmax"), (ours, "ours_fmin"), (libm, "fmax"), (libm, "fmin")):
        getattr(lib, name).restype = ctypes.c_double
        getattr(lib, name).argtypes = (ctypes.c_double, ctypes.c_double)
    values = [0.0, -0.0, 1.0, -1.0, 2.5, 1e-308, 5e-324, np.inf, -np.inf, np.nan]
    bits = lambda v: struct.pack("<d", v)
    for x, y in itertools.product(values, repeat=2):
        for name in ("fmax", "fmin"):
            got, want = getattr(ours, f"ours_{name}")(x, y), getattr(libm, name)(x, y)
            assert bits(got) == bits(want) or (np.isnan(got) and np.isnan(want)), (name, x, y)
