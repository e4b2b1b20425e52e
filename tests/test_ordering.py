"""The fill-reducing orders CasADi's CSparse is given (solve/ordering.py): the idas
backend's keeps a semi-explicit DAE's states first and cuts the LU's fill."""
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from crashdae import crash
from crashdae.solve.ordering import semi_explicit_order


def _lu_entries(pattern, order):
    """Entries of L + U of a matrix of this pattern factored in ``order`` (SuperLU with
    its column ordering off, as CSparse factors; random values, a dominant diagonal,
    threshold pivoting at 0.1)."""
    rows, cols = pattern.get_triplet()
    n = pattern.size1()
    values = np.random.default_rng(0).standard_normal(len(rows))
    A = (sp.csc_matrix((values, (rows, cols)), shape=(n, n)) + 10 * sp.eye(n))[order][:, order]
    lu = sla.splu(A.tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.1)
    return lu.L.nnz + lu.U.nnz


def test_the_semi_explicit_order_keeps_the_states_first_and_cuts_the_fill():
    model = crash.load("models/eh101.toml", 3, "design1", "gas", seats="stroking").model()
    pattern = model.iteration_pattern
    # the pattern is the implicit iteration matrix's (dF/dy + cj dF/dy'), found
    # without building the Jacobian
    assert pattern == model.residual_jac_fn.sparsity_out(0)
    states, algebraics = semi_explicit_order(pattern, model.nx)
    assert sorted(states) == list(range(model.nx))
    assert sorted(algebraics) == list(range(model.nz))
    order = np.concatenate([states, model.nx + algebraics])
    natural = _lu_entries(pattern, np.arange(model.nx + model.nz))
    ordered = _lu_entries(pattern, order)
    assert ordered < natural / 2, (ordered, natural)       # measured 9,833 against 49,230
