"""The generated C as the native backend compiles it (cut into parts, the cold
Functions' parts apart, null tests dropped) computes bitwise what CasADi's own
code computes: the same operations in the same order (codegen/chunks.py,
codegen/generate.py)."""
import ctypes
import functools
import shutil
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
                                                        make_vars):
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
    cold = (src / "model_cold0.c").read_text() + (src / "model_cold1.c").read_text()
    internal = dict(chunks._EXPORTED.findall((src / "model.c").read_text()))
    assert f"model_{internal['cd_jacobian']}_part0(" in cold
    assert f"model_{internal['cd_residual']}_part0(" not in cold
    build_library(src, tmp_path / "cache", make_vars)
    ours = ctypes.CDLL(str(src / LIBRARY))
    theirs = _casadi_library(generate.model_functions(model, record), tmp_path / "casadi")
    rng = np.random.default_rng(7)
    for name in ("cd_derived", "cd_residual", "cd_jacobian", "cd_outputs", "cd_events"):
        a, b = LibraryFunction(ours, name), LibraryFunction(theirs, name)
        inputs = [rng.uniform(0.5, 1.5, buf.size) for buf in a.inputs]
        got, want = a(*inputs), b(*inputs)
        for g, w in zip(got, want):
            assert np.array_equal(g, w, equal_nan=True), name
