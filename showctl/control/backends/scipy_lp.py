"""scipy.optimize.linprog(method="highs"): the reference backend (slow, independent wrapper)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import csr_matrix

from showctl.control.backends.base import Backend, standard_form
from showctl.control.problem import LPProblem, LPSolution


class ScipyBackend(Backend):
    name = "scipy"

    def __init__(self, tolerance: float = 1e-9) -> None:
        self._options = {"primal_feasibility_tolerance": tolerance, "dual_feasibility_tolerance": tolerance}

    def solve(self, problem: LPProblem) -> LPSolution:
        sf = standard_form(problem)
        a = csr_matrix((sf.data, sf.indices, sf.indptr), shape=(sf.n_row, sf.n_col))
        # linprog takes A_ub x ≤ b_ub: split the two-sided rows.
        up = np.isfinite(sf.row_hi)
        lo = np.isfinite(sf.row_lo)
        from scipy.sparse import vstack

        a_ub = vstack([a[up], -a[lo]]).tocsr()
        b_ub = np.concatenate([sf.row_hi[up], -sf.row_lo[lo]])
        bounds = list(zip(np.where(np.isfinite(sf.col_lo), sf.col_lo, None),
                          np.where(np.isfinite(sf.col_hi), sf.col_hi, None)))
        res = linprog(sf.c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs", options=self._options)
        if res.status != 0 or res.x is None:
            return LPSolution(False, np.full(4, np.nan), np.nan, res.message)
        return LPSolution(True, np.asarray(res.x[:4], float), float(res.fun), "optimal")
