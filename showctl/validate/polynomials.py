"""Batched polynomial tools for proofs over pieces: shifts, products, Bernstein bounds, exact maxima.

Every polynomial here is a row of ascending power-basis coefficients, ``c[..., j]`` of u^j, and
most functions take many rows at once (M rows, degree n) so that a whole show is handled by a few
numpy calls. Proofs run on the unit interval u ∈ [0, 1]: a piece of length L with local time
τ = L·u has unit coefficients ``c_j L^j`` (:func:`to_unit`).
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

_ROOT_REL_TOL = 1e-13
"""Leading coefficients below this fraction of a row's largest are dropped before root finding.
The dropped terms change the polynomial by at most that fraction on [0, 1] (nm for metres)."""


def _mm(a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(..., j) × (j, k) for tall arrays and tiny matrices: einsum's own loop, not BLAS threads
    (measured 5× faster here for (150000, 11) × (11, 11) on a loaded 2-core machine)."""
    return np.einsum("...j,jk->...k", a, m)


def to_unit(coeffs: np.ndarray, length_s: np.ndarray) -> np.ndarray:
    """Coefficients over u ∈ [0, 1] of a polynomial in τ ∈ [0, L], τ = L·u.

    Args:
        coeffs: (M, n+1, ...) power-basis coefficients in τ (degree on axis 1).
        length_s: (M,) interval lengths L.
    Returns:
        (M, n+1, ...) coefficients ``c_j L^j``.
    """
    c = np.asarray(coeffs, dtype=float)
    powers = np.asarray(length_s, dtype=float)[:, None] ** np.arange(c.shape[1])[None, :]
    return c * powers.reshape(powers.shape + (1,) * (c.ndim - 2))


def taylor_shift(coeffs: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Coefficients of q(s) = p(s + h): c'_m = Σ_{j≥m} C(j, m) c_j h^(j−m).

    Args:
        coeffs: (M, n+1, A) coefficients of p (degree on axis 1).
        shift: (M,) h.
    Returns:
        (M, n+1, A).
    """
    c = np.asarray(coeffs, dtype=float)
    n1 = c.shape[1]
    h = np.asarray(shift, dtype=float)
    binom = _binomial_matrix(n1)  # (m, j): C(j, m)
    expo = np.arange(n1)[None, :] - np.arange(n1)[:, None]  # j − m
    hp = np.where(expo[None] >= 0, h[:, None, None] ** np.maximum(expo, 0)[None], 0.0)
    return np.einsum("mj,Mmj,Mja->Mma", binom, hp, c)


def poly_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise product of two polynomials of the same degree n: (M, n+1) × (M, n+1) → (M, 2n+1)."""
    n1 = a.shape[-1]
    outer = (a[..., :, None] * b[..., None, :]).reshape(a.shape[:-1] + (n1 * n1,))
    return _mm(outer, _product_tensor(n1).reshape(n1 * n1, 2 * n1 - 1))


def poly_eval(coeffs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate rows at points: coeffs (M, n+1), u (M, P) → (M, P) (Horner)."""
    out = np.broadcast_to(coeffs[:, -1:], u.shape).copy()
    for j in range(coeffs.shape[1] - 2, -1, -1):
        out = out * u + coeffs[:, j : j + 1]
    return out


def bernstein(coeffs: np.ndarray) -> np.ndarray:
    """Bernstein coefficients on [0, 1]: b_k = Σ_{j≤k} C(k, j)/C(n, j) a_j.

    The polynomial lies in the convex hull of its Bernstein coefficients on [0, 1], so
    ``max_k b_k`` bounds its maximum from above (for vector-valued rows, ``max_k |b_k|`` bounds
    the norm: the norm is convex).

    Args:
        coeffs: (M, n+1, ...) unit-interval coefficients (degree on axis 1).
    Returns:
        (M, n+1, ...) Bernstein coefficients.
    """
    m = _bernstein_matrix(coeffs.shape[1])
    if coeffs.ndim == 2:
        return _mm(coeffs, m.T)
    return np.einsum("kj,Mj...->Mk...", m, coeffs)


def poly_max_unit(coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact maximum of each row over u ∈ [0, 1], and where it is attained.

    The maximum of a polynomial on a closed interval is at an end or at a real root of its
    derivative. Roots come from companion-matrix eigenvalues, batched over rows of equal
    effective degree; every root's real part, clipped into [0, 1], is evaluated (a spurious
    candidate can only lower nothing: it is a value the polynomial takes), so a true critical
    point perturbed off the real axis by rounding is still found.

    Args:
        coeffs: (M, n+1) unit-interval coefficients.
    Returns:
        max (M,) and argmax u (M,).
    """
    c = np.asarray(coeffs, dtype=float)
    m_rows, n1 = c.shape
    cand = [np.zeros((m_rows, 1)), np.ones((m_rows, 1))]
    if n1 >= 3 and m_rows:
        d = c[:, 1:] * np.arange(1, n1)[None, :]  # derivative, degree n−1
        scale = np.max(np.abs(d), axis=1, keepdims=True)
        significant = np.abs(d) > _ROOT_REL_TOL * np.where(scale > 0, scale, 1.0)
        deg = np.where(significant.any(axis=1), n1 - 2 - np.argmax(significant[:, ::-1], axis=1), 0)
        roots = np.full((m_rows, n1 - 2), 0.0)
        for m in np.unique(deg):
            if m < 1:
                continue
            rows = np.flatnonzero(deg == m)
            lead = d[rows, m]
            monic = d[rows, :m] / lead[:, None]
            comp = np.zeros((rows.size, m, m))
            if m > 1:
                comp[:, np.arange(1, m), np.arange(m - 1)] = 1.0
            comp[:, :, m - 1] = -monic
            r = np.linalg.eigvals(comp).real
            roots[rows, :m] = r
        cand.append(np.clip(roots, 0.0, 1.0))
    u = np.concatenate(cand, axis=1)
    vals = poly_eval(c, u)
    k = np.argmax(vals, axis=1)
    idx = np.arange(m_rows)
    return vals[idx, k], u[idx, k]


def halve(bern: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """de Casteljau at u = 1/2: Bernstein coefficients of the left and right halves.

    Args:
        bern: (M, n+1, ...) Bernstein coefficients on [0, 1].
    Returns:
        left, right: (M, n+1, ...) each on its own half, re-parametrised to [0, 1].
    """
    hl, hr = _halving_matrices(bern.shape[1])
    flat = bern.reshape(bern.shape[0], bern.shape[1], -1)
    return (np.einsum("rj,Mja->Mra", hl, flat).reshape(bern.shape),
            np.einsum("rj,Mja->Mra", hr, flat).reshape(bern.shape))


def bernstein_norm_bound(coeffs: np.ndarray, parts: int = 4) -> np.ndarray:
    """Upper bound of |q(u)| on [0, 1] for vector-valued rows (M, n+1, A), from ``parts`` pieces.

    On each part the curve lies in the convex hull of its Bernstein points, so the largest point
    norm bounds |q| there. Computed axis by axis as one product (M, n+1) × (n+1, S(n+1)).
    """
    n1 = coeffs.shape[1]
    t = _sub_bernstein_matrices(n1, parts).reshape(parts * n1, n1).T  # (n+1, S(n+1))
    sq = np.zeros((coeffs.shape[0], parts * n1))
    for ax in range(coeffs.shape[2]):
        b = _mm(coeffs[:, :, ax], t)
        sq += b * b
    return np.sqrt(sq.max(axis=1))


_LOWER_POINTS = np.linspace(0.0, 1.0, 5)
_HALVINGS = 3


def pruned_max_unit(coeffs: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows' maxima over [0, 1], computed exactly only where they can matter.

    Lower bounds: each row's largest value at 5 points; ``best`` is the largest of those, and
    ``cut = min(threshold, best)``. Upper bounds: Bernstein coefficients, halved up to
    :data:`_HALVINGS` times where they still exceed ``cut``. A row whose upper bound stays at or
    below ``cut`` cannot break the threshold nor hold the overall maximum: it keeps its sampled
    value with ``exact`` False (true maximum proven ≤ cut). The rest get :func:`poly_max_unit`.

    Args:
        coeffs: (M, n+1) unit-interval coefficients.
        threshold: the limit the maxima are compared with.
    Returns:
        values (M,), argmax u (M,), exact (M,) bool.
    """
    c = np.asarray(coeffs, dtype=float)
    m_rows = c.shape[0]
    if m_rows == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)
    u = np.broadcast_to(_LOWER_POINTS[None, :], (m_rows, _LOWER_POINTS.size))
    samples = poly_eval(c, u)
    k = np.argmax(samples, axis=1)
    values = samples[np.arange(m_rows), k]
    where = _LOWER_POINTS[k]
    cut = min(threshold, float(values.max()))
    b = bernstein(c)
    owner = np.flatnonzero(b.max(axis=1) > cut)
    part = b[owner]
    for _ in range(_HALVINGS):
        if owner.size == 0:
            break
        left, right = halve(part)
        part = np.concatenate([left, right])
        owner = np.concatenate([owner, owner])
        keep = part.max(axis=1) > cut
        part, owner = part[keep], owner[keep]
    need = np.zeros(m_rows, dtype=bool)
    need[owner] = True
    if need.any():
        v, uu = poly_max_unit(c[need])
        values[need], where[need] = v, uu
    exact = need | (values >= cut)
    return values, where, exact


@lru_cache(maxsize=None)
def _binomial_matrix(n1: int) -> np.ndarray:
    return np.array([[comb(j, m) for j in range(n1)] for m in range(n1)], dtype=float)


@lru_cache(maxsize=None)
def _bernstein_matrix(n1: int) -> np.ndarray:
    n = n1 - 1
    return np.array(
        [[comb(k, j) / comb(n, j) if j <= k else 0.0 for j in range(n1)] for k in range(n1)]
    )


@lru_cache(maxsize=None)
def _halving_matrices(n1: int) -> tuple[np.ndarray, np.ndarray]:
    # de Casteljau at 1/2: left_r = Σ_i C(r, i) b_i / 2^r, right mirrors it.
    hl = np.array([[comb(r, i) / 2.0**r if i <= r else 0.0 for i in range(n1)] for r in range(n1)])
    hr = hl[::-1, ::-1].copy()
    return hl, hr


@lru_cache(maxsize=None)
def _sub_bernstein_matrices(n1: int, parts: int) -> np.ndarray:
    out = []
    bern = _bernstein_matrix(n1)
    for s in range(parts):
        h, w = s / parts, 1.0 / parts
        # power coefficients on [h, h + w] re-parametrised to [0, 1]: a'_m = Σ_j C(j, m) h^(j−m) w^m a_j
        shift = np.array([[comb(j, m) * h ** (j - m) * w**m if j >= m else 0.0 for j in range(n1)] for m in range(n1)])
        out.append(bern @ shift)
    return np.array(out)


@lru_cache(maxsize=None)
def _product_tensor(n1: int) -> np.ndarray:
    t = np.zeros((n1, n1, 2 * n1 - 1))
    for j in range(n1):
        for l in range(n1):
            t[j, l, j + l] = 1.0
    return t
