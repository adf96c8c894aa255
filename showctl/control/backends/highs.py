"""HiGHS through highspy: one Highs object reused between LPs, presolve off (faster here)."""

from __future__ import annotations

import numpy as np

from showctl.control.backends.base import Backend, standard_form
from showctl.control.problem import LPProblem, LPSolution


def _quiet_highs(highspy):
    """A Highs object, created with stdout muted: HiGHS prints a banner from C++ on creation,
    which would corrupt ``--json`` output."""
    import os
    import sys

    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no real stdout (embedded): nothing to protect
        return highspy.Highs()
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return h


class HighsBackend(Backend):
    """Dual simplex on a reused model.

    Args:
        presolve: HiGHS presolve ("off" measured faster for these small LPs).
        tolerance: primal and dual feasibility tolerance.
    """

    name = "highs"

    def __init__(self, presolve: str = "off", tolerance: float = 1e-9) -> None:
        import highspy

        self._hs = highspy
        self._h = _quiet_highs(highspy)
        self._h.setOptionValue("output_flag", False)
        self._h.setOptionValue("presolve", presolve)
        self._h.setOptionValue("primal_feasibility_tolerance", tolerance)
        self._h.setOptionValue("dual_feasibility_tolerance", tolerance)
        self._optimal = highspy.HighsModelStatus.kOptimal
        self._rowwise = int(highspy.MatrixFormat.kRowwise)
        self._minimize = int(highspy.ObjSense.kMinimize)

    def solve(self, problem: LPProblem) -> LPSolution:
        sf = standard_form(problem)
        h = self._h
        h.clearModel()
        status = h.passModel(
            sf.n_col, sf.n_row, sf.indices.size, self._rowwise, self._minimize, 0.0,
            sf.c, sf.col_lo, sf.col_hi, sf.row_lo, sf.row_hi, sf.indptr, sf.indices, sf.data,
            np.zeros(sf.n_col, dtype=np.int32),
        )
        if status == self._hs.HighsStatus.kError:
            return LPSolution(False, np.full(4, np.nan), np.nan, "model error")
        h.run()
        ms = h.getModelStatus()
        if ms != self._optimal:
            return LPSolution(False, np.full(4, np.nan), np.nan, h.modelStatusToString(ms))
        x = np.asarray(h.getSolution().col_value[:4], dtype=float)
        return LPSolution(True, x, float(h.getInfo().objective_function_value), "optimal")
