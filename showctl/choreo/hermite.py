"""Quintic Hermite pieces: the polynomial matching position, velocity and acceleration at both
ends of an interval. Adjacent pieces that share knot values join C2 by construction.

On [0, h] with end values (p0, v0, a0) and (p1, v1, a1), q(τ) = Σ c_j τ^j, j = 0..5:

    c0 = p0,  c1 = v0,  c2 = a0/2,
    c3 = (20Δ − (8v1 + 12v0)h − (3a0 − a1)h²) / (2h³),
    c4 = (−30Δ + (14v1 + 16v0)h + (3a0 − 2a1)h²) / (2h⁴),
    c5 = (12Δ − 6(v1 + v0)h + (a1 − a0)h²) / (2h⁵),     Δ = p1 − p0.

It reproduces any polynomial of degree ≤ 5 exactly (a minimum-jerk move is one piece).
"""

from __future__ import annotations

import numpy as np


def quintic_hermite(
    h_s: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
) -> np.ndarray:
    """Coefficients of the Hermite pieces through knot values.

    Args:
        h_s: (K,) piece lengths, seconds (> 0).
        p, v, a: (..., K+1, A) values, first and second derivatives at the K+1 knots.
    Returns:
        (..., K, 6, A) power-basis coefficients in local time τ ∈ [0, h].
    """
    h = np.asarray(h_s, dtype=float)[:, None]  # (K, 1) broadcasts over the axis dim
    p0, p1 = p[..., :-1, :], p[..., 1:, :]
    v0, v1 = v[..., :-1, :], v[..., 1:, :]
    a0, a1 = a[..., :-1, :], a[..., 1:, :]
    d = p1 - p0
    c3 = (20 * d - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
    c5 = (12 * d - 6 * (v1 + v0) * h + (a1 - a0) * h**2) / (2 * h**5)
    return np.stack([p0, v0, a0 / 2, c3, c4, c5], axis=-2)
