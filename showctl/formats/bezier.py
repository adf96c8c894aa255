"""Bézier segments ↔ power-basis pieces, and resampling a trajectory into cubic Hermite segments.

Skybrush stores a trajectory as timed Bézier segments of degree ≤ 3; showctl stores power-basis
polynomials in local time (``showctl.trajectory``). Both are affine-invariant, so control points
can be converted between world frames point by point.

Conventions: a segment of duration T with control points P_0..P_n (n ≤ 3) is
B(s) = Σ_i C(n, i) s^i (1 − s)^(n−i) P_i with s = τ / T, τ the local time in seconds.
"""

from __future__ import annotations

from math import comb

import numpy as np

from showctl.errors import ShapeError
from showctl.trajectory import Trajectory, derivative_coeffs

MAX_SEGMENTS_PER_PIECE = 100_000
"""Guard against a runaway subdivision (a piece needing more is a corrupt trajectory)."""


def bezier_to_power(points: np.ndarray, duration_s: np.ndarray | float) -> np.ndarray:
    """Power-basis coefficients in local time of Bézier segments.

    Args:
        points: (..., n+1, A) control points P_0..P_n, including both end points, n in 0..3.
        duration_s: (...) segment durations T > 0.
    Returns:
        (..., n+1, A) coefficients c_j with B(τ/T) = Σ_j c_j τ^j.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or not 1 <= p.shape[-2] <= 4:
        raise ShapeError(f"a Bézier segment needs 1..4 control points, got shape {p.shape}")
    t = np.asarray(duration_s, dtype=float)
    if not np.all(t > 0):
        raise ShapeError("segment durations must be positive")
    n = p.shape[-2] - 1
    out = np.zeros_like(p)
    for j in range(n + 1):
        # Bernstein → monomial: c_j = C(n, j) Σ_i (−1)^(j−i) C(j, i) P_i  (in s), then / T^j.
        acc = sum(((-1) ** (j - i)) * comb(j, i) * p[..., i, :] for i in range(j + 1))
        out[..., j, :] = comb(n, j) * acc / (t[..., None] ** j)
    return out


def power_to_bezier(coeffs: np.ndarray, duration_s: float) -> np.ndarray:
    """Control points of a power-basis piece of degree ≤ 3 over [0, T] (exact inverse).

    Args:
        coeffs: (n+1, A) c_j in local time, n ≤ 3.
        duration_s: T > 0.
    Returns:
        (n+1, A) control points P_0..P_n.
    """
    c = np.asarray(coeffs, dtype=float)
    if c.ndim != 2 or not 1 <= c.shape[0] <= 4:
        raise ShapeError(f"only degree ≤ 3 pieces convert exactly, got shape {c.shape}")
    n = c.shape[0] - 1
    a = c * (duration_s ** np.arange(n + 1))[:, None]  # coefficients in s
    # monomial → Bernstein: P_i = Σ_{j ≤ i} C(i, j) / C(n, j) a_j
    return np.stack([sum(comb(i, j) / comb(n, j) * a[j] for j in range(i + 1)) for i in range(n + 1)])


def hermite_controls(
    p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, duration_s: np.ndarray
) -> np.ndarray:
    """Inner control points of the cubic Bézier with the given end positions and velocities.

    Args:
        p0, v0, p1, v1: (..., A) positions (m) and velocities (m/s) at the segment ends.
        duration_s: (...) segment durations T.
    Returns:
        (..., 2, A): P_1 = p0 + v0·T/3, P_2 = p1 − v1·T/3.
    """
    t3 = np.asarray(duration_s, dtype=float)[..., None] / 3.0
    return np.stack([p0 + v0 * t3, p1 - v1 * t3], axis=-2)


def _hermite_eval(p0, v0, p1, v1, h, s):
    """Cubic Hermite at fractions s: p0, v0, p1, v1 (M, A); h (M,); s (S,) → (M, S, A)."""
    s = s[None, :, None]
    s2, s3 = s * s, s * s * s
    h = h[:, None, None]
    return (
        (2 * s3 - 3 * s2 + 1) * p0[:, None]
        + (s3 - 2 * s2 + s) * h * v0[:, None]
        + (-2 * s3 + 3 * s2) * p1[:, None]
        + (s3 - s2) * h * v1[:, None]
    )


def _poly_eval(coeffs: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Horner: coeffs (M, D+1, A), tau (M, S) → (M, S, A)."""
    out = np.broadcast_to(coeffs[:, -1, None, :], tau.shape + (coeffs.shape[2],)).copy()
    for j in range(coeffs.shape[1] - 2, -1, -1):
        out = out * tau[..., None] + coeffs[:, j, None, :]
    return out


def cubic_segments(
    trajectory: Trajectory, tolerance_m: float = 2.5e-4, axes: slice = slice(0, 3)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a trajectory into cubic Bézier segments that match position and velocity at every
    knot and stay within ``tolerance_m`` of the curve.

    Knots include every piece boundary, so a velocity jump between pieces is kept where it is.
    Pieces of degree ≤ 3 come out exact in one segment. Higher-degree pieces are subdivided
    evenly: the count starts from the cubic-Hermite error bound h⁴/384·max|f⁗| and doubles until
    the error, checked at interior sample points, is within tolerance.

    Args:
        trajectory: the curve (frame of its coefficients; positions are axes 0..2).
        tolerance_m: maximum distance between the curve and the segments at the checked points.
        axes: which coefficient columns to resample (default x, y, z).
    Returns:
        times_s (M+1,), knot points (M+1, A) and inner control points (M, 2, A).
    """
    if not tolerance_m > 0:
        raise ShapeError("tolerance_m must be positive")
    c = trajectory.coeffs[:, :, axes]  # (K, D+1, A)
    dur = np.diff(trajectory.breaks_s)  # (K,)
    k = c.shape[0]
    # Bound on |f''''| per piece from samples of the 4th derivative (×1.5 for between samples).
    c4 = derivative_coeffs(c, 4)
    s_probe = np.linspace(0.0, 1.0, 17)
    m4 = np.abs(_poly_eval(c4, dur[:, None] * s_probe[None, :])).max(axis=(1, 2)) * 1.5 * np.sqrt(3)
    with np.errstate(divide="ignore"):
        h_max = np.where(m4 > 0, (384.0 * tolerance_m / np.where(m4 > 0, m4, 1.0)) ** 0.25, np.inf)
    counts = np.maximum(1, np.ceil(dur / h_max)).astype(np.int64) if k else np.zeros(0, np.int64)
    counts = np.minimum(counts, MAX_SEGMENTS_PER_PIECE)
    c1 = derivative_coeffs(c, 1)
    s_check = np.linspace(0.0, 1.0, 9)[1:-1]
    while True:
        piece = np.repeat(np.arange(k), counts)  # (M,)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        j = np.arange(piece.size) - first[piece]
        h = dur[piece] / counts[piece]
        tau0 = j * h
        tau1 = (j + 1) * h
        tau1 = np.where(j + 1 == counts[piece], dur[piece], tau1)  # end exactly on the break
        cp, cv = c[piece], c1[piece]
        p0 = _poly_eval(cp, tau0[:, None])[:, 0]
        v0 = _poly_eval(cv, tau0[:, None])[:, 0]
        p1 = _poly_eval(cp, tau1[:, None])[:, 0]
        v1 = _poly_eval(cv, tau1[:, None])[:, 0]
        hh = tau1 - tau0
        approx = _hermite_eval(p0, v0, p1, v1, hh, s_check)
        exact = _poly_eval(cp, tau0[:, None] + hh[:, None] * s_check[None, :])
        err = np.linalg.norm(approx - exact, axis=-1).max(axis=1)  # (M,)
        bad = np.zeros(k, dtype=bool)
        np.logical_or.at(bad, piece, err > tolerance_m)
        if not bad.any() or np.all(counts[bad] >= MAX_SEGMENTS_PER_PIECE):
            break
        counts = np.where(bad, np.minimum(counts * 2, MAX_SEGMENTS_PER_PIECE), counts)
    times = np.concatenate([trajectory.breaks_s[piece] + tau0, [trajectory.end_s]])
    knots = np.concatenate([p0, p1[-1:]], axis=0)
    # Each knot is the start of the next segment; a tiny position mismatch at a piece joint
    # (continuity to 1e-9) is resolved in favour of the starting piece.
    controls = hermite_controls(p0, v0, p1, v1, hh)
    return times, knots, controls


GRID_S = 1e-3
"""Segment boundaries of a ``.skyc`` lie on the whole-millisecond grid."""
MAX_SEGMENT_S = 60.0
"""Longest segment written: Skybrush's upload format counts a segment's duration in milliseconds
in 16 bits (65.535 s)."""


def _eval_side(trajectory: Trajectory, t_s: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity (T, 3) at times t, at a break from the piece after it (``right``) or
    before it (``left``); held (zero velocity) outside the curve's span."""
    b = trajectory.breaks_s
    near = np.clip(np.searchsorted(b, t_s), 1, b.size - 1)
    near = np.where(np.abs(b[near - 1] - t_s) < np.abs(b[near] - t_s), near - 1, near)
    t_s = np.where(np.abs(b[near] - t_s) < 1e-9, b[near], t_s)  # a knot on a break (to rounding) is that break
    k = np.clip(np.searchsorted(b, t_s, side=side) - 1, 0, trajectory.n_pieces - 1)
    tau = np.clip(t_s - b[k], 0.0, b[k + 1] - b[k])
    c = trajectory.coeffs[k][:, :, :3]
    p = _poly_eval(c, tau[:, None])[:, 0]
    v = _poly_eval(derivative_coeffs(c, 1), tau[:, None])[:, 0]
    v[(t_s < b[0]) | (t_s > b[-1])] = 0.0
    return p, v


def cubic_segments_ms(
    trajectory: Trajectory, tolerance_m: float = 2.5e-4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`cubic_segments`, with every knot on the whole-millisecond grid.

    Skybrush converts a ``.skyc`` for upload into segments whose durations are whole
    milliseconds; knots off that grid make the show drift by the rounding of every segment. Here
    the knots of :func:`cubic_segments` are rounded to the nearest millisecond, the end positions
    and velocities taken from the curve there, and any segment that then misses the tolerance at
    its checked points is split at a millisecond near its middle (again, until it fits or is 2 ms
    long). A knot rounded before the curve's start (after its end) lies on its hold.

    Returns:
        times_s (M+1,) whole milliseconds, knot points (M+1, 3) and inner control points (M, 2, 3).
    """
    times, _, _ = cubic_segments(trajectory, tolerance_m)
    ms = np.unique(np.round(times / GRID_S).astype(np.int64))
    if ms.size < 2:
        ms = np.array([ms[0], ms[0] + 1])
    max_ms = int(round(MAX_SEGMENT_S / GRID_S))
    s_check = np.linspace(0.0, 1.0, 9)[1:-1]
    while True:
        long_ = np.diff(ms) > max_ms
        if long_.any():
            ms = np.unique(np.concatenate([ms, (ms[:-1][long_] + ms[1:][long_]) // 2]))
            continue
        t = ms * GRID_S
        h = np.diff(t)
        # A segment starts on the piece after its knot and ends on the piece before its end knot,
        # so a velocity jump of an imported curve stays at its joint.
        p0, v0 = _eval_side(trajectory, t[:-1], "right")
        p1, v1 = _eval_side(trajectory, t[1:], "left")
        approx = _hermite_eval(p0, v0, p1, v1, h, s_check)  # (M, S, 3)
        exact = trajectory.evaluate((t[:-1, None] + h[:, None] * s_check[None, :]).ravel())[:, :3]
        err = np.linalg.norm(approx - exact.reshape(approx.shape), axis=-1).max(axis=1)
        bad = (err > tolerance_m) & (np.diff(ms) >= 2)
        if not bad.any():
            return t, np.concatenate([p0, p1[-1:]]), hermite_controls(p0, v0, p1, v1, h)
        ms = np.unique(np.concatenate([ms, (ms[:-1][bad] + ms[1:][bad]) // 2]))
