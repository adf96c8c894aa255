"""Exact extremes of scalar quantities that are polynomials on each piece.

Position components (fence, ground, altitude), vertical speed, yaw rate, and the squares of
horizontal speed and acceleration are polynomials in a piece's local time, so their maximum on
each piece is exact (:func:`~showctl.validate.polynomials.pruned_max_unit`): Bernstein bounds
clear most pieces, the rest get the real roots of the derivative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showctl.validate.pieces import PieceTable
from showctl.validate.polynomials import poly_mul, pruned_max_unit, to_unit


@dataclass(frozen=True)
class PieceMaxima:
    """The maximum of one scalar quantity on every piece.

    Attributes:
        value: (P,) the maximum (exact where ``exact``; elsewhere a lower bound, and the true
            maximum is proven to be at most the threshold and the overall maximum).
        t_s: (P,) where it is attained.
        exact: (P,) bool.
    """

    value: np.ndarray
    t_s: np.ndarray
    exact: np.ndarray

    def overall(self) -> tuple[float, int]:
        """(largest value, its piece index)."""
        k = int(np.argmax(self.value))
        return float(self.value[k]), k

    def above(self, limit: float, rtol: float = 1e-6, atol: float = 1e-9) -> np.ndarray:
        """Piece indices whose proven maximum exceeds ``limit`` (beyond rounding)."""
        return np.flatnonzero(self.exact & (self.value > limit + rtol * abs(limit) + atol))


def piece_maxima(pieces: PieceTable, coeffs_tau: np.ndarray, threshold: float) -> PieceMaxima:
    """Per-piece maxima of a scalar polynomial given in each piece's local time.

    Args:
        pieces: the show's pieces (for lengths and starts).
        coeffs_tau: (P, n+1) coefficients in local time τ.
        threshold: the limit; pieces that may exceed it are solved exactly.
    """
    unit = to_unit(coeffs_tau, pieces.length_s)
    value, u, exact = pruned_max_unit(unit, threshold)
    return PieceMaxima(value, pieces.start_s + u * pieces.length_s, exact)


def axis(pieces: PieceTable, order: int, ax: int) -> np.ndarray:
    """(P, D+1) coefficients of one axis (0 x, 1 y, 2 z, 3 yaw) of the order-th derivative."""
    return pieces.derivative(order)[:, :, ax]


def horizontal_norm_sq(pieces: PieceTable, order: int) -> np.ndarray:
    """(P, 2D+1) coefficients of q_x² + q_y² for the order-th derivative (speed², accel²)."""
    c = pieces.derivative(order)
    return poly_mul(c[:, :, 0], c[:, :, 0]) + poly_mul(c[:, :, 1], c[:, :, 1])
