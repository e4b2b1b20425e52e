"""CasADi Functions evaluated straight into numpy arrays, and compiled where tcc is.

A CasADi call returns DM matrices, and numpy reads a DM element by element through
a Python list: 40 ns a number, 0.67 s of a 4.98 s crash run on the idas backend
(docs/performance.md item 54).  ``InPlace`` evaluates through ``Function.buffer()``
into arrays it owns.  ``compiled`` hands a Function's evaluation to CasADi's JIT
with tcc (the compiler the first use of a structure runs on, codegen/first_use.py):
the same operations in the same order, so the same bits as CasADi's virtual
machine (tests/test_evaluate.py), at 0.07 s of compile for the EH101's outputs.
"""
from __future__ import annotations

import shutil
import tempfile
import threading
from functools import lru_cache

import casadi as ca
import numpy as np

#: tcc at -O0: compiled in tens of milliseconds, and IEEE arithmetic as written (no
#: contraction into fused multiply-adds), which keeps the virtual machine's bits
JIT_COMPILER = "tcc"


@lru_cache(maxsize=1)
def jit_options() -> dict:
    """CasADi's options that compile a Function with tcc; {} where tcc is missing or
    fails on a one-line function (the virtual machine then evaluates: the same bits)."""
    if shutil.which(JIT_COMPILER) is None:
        return {}
    options = {"jit": True, "compiler": "shell", "jit_cleanup": True, "jit_temp_suffix": True,
               "jit_options": {"compiler": JIT_COMPILER, "linker": JIT_COMPILER,
                               "flags": ["-O0"], "verbose": False,
                               "directory": tempfile.gettempdir()}}
    x = ca.SX.sym("x")
    try:
        works = float(ca.Function("probe", [x], [2 * x], options)(1.5)) == 3.0
    except RuntimeError:
        works = False
    return options if works else {}


def compiled(fn: ca.Function) -> ca.Function:
    """``fn`` (an SX Function) with the same inputs and outputs, its evaluation compiled
    where tcc is.  Outputs are made dense: ``InPlace`` writes every entry."""
    ins = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    outs = [ca.densify(o) for o in fn.call(ins)]
    return ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out(), jit_options())


class InPlace:
    """``fn`` evaluated on numpy arrays: inputs in CasADi's column-major order (a
    matrix of n columns is an array of shape (n, rows)), outputs returned the same
    way, written by CasADi into memory of ours.  Dense outputs only.  A buffer holds
    the pointers of one evaluation: each thread gets its own."""

    def __init__(self, fn: ca.Function, outputs: tuple[int, ...]):
        self.fn, self.outputs = fn, outputs
        self._local = threading.local()
        self._shapes = {i: (fn.size2_out(i), fn.size1_out(i)) for i in outputs}
        for i in outputs:
            if fn.nnz_out(i) != fn.numel_out(i):
                raise ValueError(f"{fn.name()}: output {fn.name_out(i)} is not dense")

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """The chosen outputs for inputs ``args`` (``fn``'s first inputs, in order; the
        ones after them must be empty, as an integrator's ``u`` and adjoint seeds).
        Raises CasADi's RuntimeError where the evaluation fails (a solver's flag)."""
        if any(self.fn.nnz_in(i) for i in range(len(args), self.fn.n_in())):
            raise ValueError(f"{self.fn.name()}: every non-empty input must be given")
        if not hasattr(self._local, "buffer"):
            self._local.buffer, self._local.evaluate = self.fn.buffer()
        buffer = self._local.buffer
        keep = []                      # the inputs' memory, alive until the evaluation
        for i, a in enumerate(args):
            a = np.ascontiguousarray(a, dtype=float).reshape(-1)
            if a.size != self.fn.nnz_in(i):
                raise ValueError(f"{self.fn.name()}: input {self.fn.name_in(i)} has "
                                 f"{a.size} numbers, not {self.fn.nnz_in(i)}")
            keep.append(a)
            if a.size:
                buffer.set_arg(i, memoryview(a))
        outs = []
        for i in self.outputs:
            out = np.empty(self._shapes[i])
            if out.size:
                buffer.set_res(i, memoryview(out.reshape(-1)))
            outs.append(out)
        self._local.evaluate()
        return outs

    def stats(self) -> dict:
        """The statistics of this thread's last evaluation (an integrator's counts)."""
        return self._local.buffer.stats()
