"""COIN-OR CLP (the paper's open-source solver) through cylp, dual simplex."""

from __future__ import annotations

import numpy as np

from showctl.control.backends.base import Backend, standard_form
from showctl.control.problem import LPProblem, LPSolution


class ClpBackend(Backend):
    name = "clp"

    def __init__(self) -> None:
        from cylp.cy import CyClpSimplex  # noqa: F401  (import check; a model is built per LP)
        from scipy.sparse import csr_matrix

        self._csr = csr_matrix

    def solve(self, problem: LPProblem) -> LPSolution:
        from cylp.cy import CyClpSimplex
        from cylp.py.modeling.CyLPModel import CyLPArray, CyLPModel

        sf = standard_form(problem)
        a = self._csr((sf.data, sf.indices, sf.indptr), shape=(sf.n_row, sf.n_col))
        model = CyLPModel()
        x = model.addVariable("x", sf.n_col)
        big = 1e30
        lo_r = np.where(np.isfinite(sf.row_lo), sf.row_lo, -big)
        hi_r = np.where(np.isfinite(sf.row_hi), sf.row_hi, big)
        model.addConstraint(CyLPArray(lo_r) <= a * x <= CyLPArray(hi_r))
        model.addConstraint(CyLPArray(np.where(np.isfinite(sf.col_lo), sf.col_lo, -big)) <= x
                            <= CyLPArray(np.where(np.isfinite(sf.col_hi), sf.col_hi, big)))
        model.objective = CyLPArray(sf.c) * x
        s = CyClpSimplex(model)
        s.logLevel = 0
        status = s.dual()
        if status != "optimal":
            # CLP's dual simplex sometimes declares a feasible LP infeasible when the hard box is
            # pinned to a point (stale pose); the primal simplex from scratch settles it
            s2 = CyClpSimplex(model)
            s2.logLevel = 0
            status = s2.primal()
            s = s2
        if status != "optimal":
            return LPSolution(False, np.full(4, np.nan), np.nan, str(status))
        xv = np.asarray(s.primalVariableSolution["x"], float)
        return LPSolution(True, xv[:4], float(s.objectiveValue), "optimal")
