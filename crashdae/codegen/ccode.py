"""Calling a Function of a compiled model library from Python without copies.

The model library (``solve/native.py``: the CasADi-generated C of ``crashdae
export`` built once per model structure) exports every model Function under its
cd_* name with CasADi's calling convention.  ``LibraryFunction`` binds one of
them and calls it on numpy buffers: the ``ida`` backend evaluates residual,
iteration matrix and events this way, with neither CasADi's virtual machine nor
a numpy <-> DM conversion per call.
"""
from __future__ import annotations

import ctypes
import statistics
import time

import numpy as np

_int_p = ctypes.POINTER(ctypes.c_longlong)


def _nnz(sparsity: _int_p) -> int:
    """Nonzeros of CasADi's compressed pattern [nrow, ncol, colind..., row...] (dense: [.., 1])."""
    nrow, ncol = sparsity[0], sparsity[1]
    return nrow * ncol if ncol > 0 and sparsity[2] == 1 else sparsity[2 + ncol]


def _pattern(dll, name: str, kind: str, i: int) -> _int_p:
    fn = getattr(dll, f"{name}_sparsity_{kind}")
    fn.restype = _int_p
    return fn(ctypes.c_longlong(i))


def _call_int(dll, name: str) -> int:
    fn = getattr(dll, name)
    fn.restype = ctypes.c_longlong
    return int(fn())


class LibraryFunction:
    """Function ``name`` of a loaded library, called on numpy arrays.

    Inputs are passed dense (column-major, as CasADi stores them); outputs come
    back as their structural nonzeros (CasADi's compressed-column order).
    """

    def __init__(self, dll: ctypes.CDLL, name: str):
        self.name = name
        self._eval = getattr(dll, name)
        self._eval.restype = ctypes.c_int
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(dll, f"{name}_work")(*[ctypes.byref(s) for s in sizes])
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sizes)
        n_in, n_out = (_call_int(dll, f"{name}_n_{kind}") for kind in ("in", "out"))
        self.inputs = [np.zeros(_nnz(_pattern(dll, name, "in", i))) for i in range(n_in)]
        self.outputs = [np.zeros(_nnz(_pattern(dll, name, "out", i))) for i in range(n_out)]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1), dtype=np.float64)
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
        return self.evaluate_in_place()

    def per_call_us(self, *args, calls: int = 500) -> float:
        """Median over 5 batches of one call on ``args`` set once (the ctypes call
        itself, about 0.5 us, included)."""
        self(*args)
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(calls):
                self.evaluate_in_place()
            times.append((time.perf_counter() - t0) / calls * 1e6)
        return statistics.median(times)

    def evaluate_in_place(self) -> list[np.ndarray]:
        """Evaluate on the input buffers as they are (``inputs``): no copies."""
        flag = self._eval(self._arg, self._res, self._iw_p, self._w_p, ctypes.c_int(0))
        if flag:
            raise RuntimeError(f"compiled {self.name} returned {flag}")
        return self.outputs
