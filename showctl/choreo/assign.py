"""Formation assignment: which drone flies to which point (CAPT's minimum total squared distance).

With straight paths flown on one common time profile, the assignment minimising Σ|p_i − q_σ(i)|²
gives paths that do not cross (Turpin, Michael, Kumar: CAPT); scipy's Hungarian solver finds it.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


TIE_REL = 1e-9
"""Relative size of the tie-break penalty (times the mean squared distance)."""


def assignment(start_m: np.ndarray, points_m: np.ndarray, prefer: np.ndarray | None = None) -> np.ndarray:
    """Column index of the point each drone takes.

    Args:
        start_m: (n, 3) current positions.
        points_m: (M, 3) formation points, M ≥ n.
        prefer: (n,) point index each drone would rather take among equally good assignments
            (−1: none), e.g. its place the last time it flew this formation. Exact ties are
            common in symmetric formations; without this a palindrome of formations need not
            bring every drone back to its own place.
    Returns:
        (n,) indices into ``points_m``, distinct, minimising Σ|start_i − points_σ(i)|²
        (to within a relative 1e-9, the tie-break).
    """
    cost = cdist(start_m, points_m, "sqeuclidean")
    if prefer is not None and np.any(prefer >= 0):
        eps = TIE_REL * max(float(cost.mean()), 1e-12)
        penalty = np.full(cost.shape, eps)
        rows = np.flatnonzero(prefer >= 0)
        penalty[rows, prefer[rows]] = 0.0
        penalty[prefer < 0, :] = 0.0
        cost = cost + penalty
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(start_m.shape[0], dtype=np.int64)
    out[rows] = cols
    return out


def assign_targets(start_m: np.ndarray, points_m: np.ndarray, prefer: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) target of each drone under :func:`assignment`."""
    return points_m[assignment(start_m, points_m, prefer)]


def total_squared_distance(start_m: np.ndarray, end_m: np.ndarray) -> float:
    """Σ|start_i − end_i|² (m²)."""
    return float(np.sum((end_m - start_m) ** 2))
