"""Fill-reducing orders of the iteration matrix for CasADi's CSparse linear solver.

CasADi's ``csparse`` plugin factors a matrix in the order it is given (no column
ordering of its own).  In the model's order the crash's iteration matrix (459 x 459,
4,509 nonzeros on test 3 with design-1 gas bags and stroking seats) fills its LU
factors with about 49,000 entries; in the approximate minimum degree order of the
pattern of J + J^T (what KLU uses in the C driver) with about 6,300, and with the
states kept before the algebraic unknowns, as a semi-explicit DAE must, with about
9,800 (a test pattern with random values, threshold 0.1; docs/performance.md item 55).
"""
from __future__ import annotations

import casadi as ca
import numpy as np


def fill_reducing_order(sparsity: ca.Sparsity) -> tuple[list[int], list[int]]:
    """A symmetric permutation of the iteration matrix (approximate minimum degree of
    the pattern of J + J^T) and its inverse (the Python fixed step's order)."""
    order = [int(i) for i in (sparsity + sparsity.T).amd()]
    return order, [int(i) for i in np.argsort(order)]


def semi_explicit_order(sparsity: ca.Sparsity, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """The same order restricted to each block of a semi-explicit DAE: the states'
    permutation (of 0..nx-1) and the algebraic unknowns' (of 0..nz-1), each in the
    order the minimum degree order visits them, so that the states stay first."""
    order, _ = fill_reducing_order(sparsity)
    states = np.array([i for i in order if i < nx], dtype=int)
    algebraics = np.array([i - nx for i in order if i >= nx], dtype=int)
    return states, algebraics

