"""Generate C for a CasADi Function, compile it with gcc, call it without copies.

CasADi's code generator writes the model's Functions (residual, Jacobian,
outputs, a fixed step) as plain C.  ``CompiledFunction`` compiles that once per
content hash into a cache folder and calls it through ctypes on numpy buffers,
so a backend that calls the model from Python (scikits-odes IDA) pays neither
CasADi's virtual machine nor a numpy <-> DM conversion per call.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

CACHE_DIR = Path(os.environ.get("CRASHDAE_CACHE", Path.home() / ".cache" / "crashdae"))
CFLAGS = ["-O1", "-fPIC", "-shared"]


def generate_c(fn: ca.Function, directory: Path) -> Path:
    """Write ``fn`` as a self-contained C file (CasADi code generation)."""
    cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False, "casadi_real": "double",
                                              "casadi_int": "long long int"})
    cg.add(fn)
    directory.mkdir(parents=True, exist_ok=True)
    return Path(cg.generate(str(directory) + os.sep))


def compile_c(source: Path, library: Path) -> None:
    try:
        subprocess.run(["gcc", *CFLAGS, "-o", str(library), str(source), "-lm"], check=True,
                       capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError("gcc not found: install it (apt-get install gcc) to compile models") from None
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"gcc failed on {source.name}: {exc.stderr.strip()[-500:]}") from None


class CompiledFunction:
    """A CasADi Function compiled to a shared library, called on numpy arrays.

    Inputs are passed dense (column-major, as CasADi stores them); outputs come
    back as their structural nonzeros (CasADi's compressed-column order).
    """

    def __init__(self, fn: ca.Function, cache_dir: Path = CACHE_DIR):
        self.fn = fn
        with tempfile.TemporaryDirectory() as tmp:
            src = generate_c(fn, Path(tmp))
            code = src.read_bytes()
            digest = hashlib.sha1(code + " ".join(CFLAGS).encode()).hexdigest()[:16]
            lib = Path(cache_dir) / f"{fn.name()}_{digest}.so"
            if not lib.exists():
                lib.parent.mkdir(parents=True, exist_ok=True)
                part = lib.with_suffix(f".{os.getpid()}.tmp")
                compile_c(src, part)
                part.replace(lib)
        self.library = lib
        self._dll = ctypes.CDLL(str(lib))
        self._eval = getattr(self._dll, fn.name())
        self._eval.restype = ctypes.c_int
        sz_arg, sz_res, sz_iw, sz_w = fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w()
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1), dtype=np.float64)
        self.inputs = [np.zeros(fn.sparsity_in(i).nnz()) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.sparsity_out(i).nnz()) for i in range(fn.n_out())]
        self._arg = (ctypes.c_void_p * max(sz_arg, 1))()
        self._res = (ctypes.c_void_p * max(sz_res, 1))()
        for i, a in enumerate(self.inputs):
            self._arg[i] = a.ctypes.data
        for i, r in enumerate(self.outputs):
            self._res[i] = r.ctypes.data
        self._iw_p = self._iw.ctypes.data_as(ctypes.c_void_p)
        self._w_p = self._w.ctypes.data_as(ctypes.c_void_p)

    def __call__(self, *args) -> list[np.ndarray]:
        """Evaluate; returns the output buffers (overwritten by the next call)."""
        for buf, value in zip(self.inputs, args):
            buf[:] = value
        flag = self._eval(self._arg, self._res, self._iw_p, self._w_p, ctypes.c_int(0))
        if flag:
            raise RuntimeError(f"compiled {self.fn.name()} returned {flag}")
        return self.outputs
