"""Minimum separation of every pair over the whole show, proven between samples.

The proof (docs/validate.md, "How separation is proven"):

1. **Speed bounds.** For every drone, V_i bounds its speed over the whole show: the largest norm
   of the Bernstein coefficients of its velocity on each piece, each piece cut in
   :data:`SUBDIVISIONS` parts (a polynomial lies in the convex hull of its Bernstein
   coefficients, and the norm is convex). V = max_i V_i.
2. **Samples.** Sample times t_0 … t_K cover the show; in each window of :data:`WINDOW_S` the
   step h_w ≤ ``dt_s`` is chosen so that V_w h_w ≤ ``slack_m``, V_w the largest speed bound of a
   piece flown in the window (so fast moves are sampled densely and holds sparsely). Between two
   samples, |d_ij(t)| ≥ |d_ij(t_k)| − w (t − t_k) and ≥ |d_ij(t_k+1)| − w (t_k+1 − t), where w
   bounds the pair's relative speed on the interval, so on the interval

       min |d_ij| ≥ LB = (|d_ij(t_k)| + |d_ij(t_k+1)| − w h) / 2.

3. **Candidates.** At every sample a cKDTree lists the pairs closer than r = floor + slack. A pair
   listed at neither end of an interval has both distances above r and w h ≤ 2 V_w h_w ≤ 2 slack,
   so LB > floor:
   it is proven clear without being looked at again.
4. **Exact minimum.** For candidate intervals, a tighter w uses the pair's relative velocity at
   both ends and acceleration bounds of the pieces flown (w = (|Δv_k| + |Δv_k+1| + (A_i + A_j) h)/2
   within single pieces). Intervals whose LB is below the floor (may violate, or come closer than
   d_safe) or below the smallest sampled distance (may hold the minimum) get the exact minimum: on each common piece
   |d_ij|² is a polynomial, minimised via the real roots of its derivative.

The reported minimum is exact (to :data:`REPORT_TOL_M`) whenever it is below ``floor``; otherwise
it is a proven lower bound (no pair came within r at any sample).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from showctl.trajectory import TrajectorySet
from showctl.validate.pieces import PieceTable
from showctl.validate.polynomials import bernstein_norm_bound, poly_max_unit, poly_mul, to_unit

SUBDIVISIONS = 4
"""Each piece is cut in this many equal parts for its Bernstein speed and acceleration bounds."""
REPORT_TOL_M = 1e-4
"""Intervals that can only lower the reported minimum by less than this are not refined."""
_CHUNK_POINTS = 400_000
"""Samples × drones evaluated at once (memory: about 32 bytes per point)."""


@dataclass(frozen=True)
class SeparationEvent:
    """One stretch of time in which a pair is closer than the limit.

    Attributes:
        i, j: drone indices (i < j).
        t_min_s: time of the closest approach; d_min_m: its exact distance.
        t_first_s, t_last_s: the sample interval span the event covers.
    """

    i: int
    j: int
    t_min_s: float
    d_min_m: float
    t_first_s: float
    t_last_s: float


@dataclass(frozen=True)
class SeparationResult:
    """Proven separation of a show.

    Attributes:
        min_distance_m: the smallest distance of any pair (exact when ``exact``, else a lower bound).
        t_s, pair: when and between which drones (None when not exact).
        exact: whether ``min_distance_m`` is the true minimum (within REPORT_TOL_M).
        events: stretches closer than the limit.
        near_events: stretches closer than the floor but never below the limit (proven too).
        stats: work counts (samples, sample step, radius, candidate and refined intervals).
    """

    min_distance_m: float
    t_s: float | None
    pair: tuple[int, int] | None
    exact: bool
    events: list[SeparationEvent]
    stats: dict[str, float] = field(default_factory=dict)
    near_events: list[SeparationEvent] = field(default_factory=list)
    """Stretches closer than ``floor`` (e.g. the controller's d_safe) but not below the limit."""
    closest_sampled_m: float | None = None
    """The smallest distance seen at a sample among candidate pairs (an upper bound of the minimum)."""


def speed_bounds(pieces: PieceTable, order: int = 1) -> np.ndarray:
    """Upper bound of |d^order p/dt^order| (x, y, z) on every piece, from Bernstein coefficients.

    Returns:
        (P,) m/s for order 1, m/s² for order 2.
    """
    c = to_unit(pieces.derivative(order)[:, :, :3], pieces.length_s)
    return bernstein_norm_bound(c, SUBDIVISIONS)


def check_separation(
    trajectories: TrajectorySet,
    limit_m: float,
    *,
    floor_m: float | None = None,
    dt_s: float = 0.5,
    slack_m: float = 0.4,
    pieces: PieceTable | None = None,
) -> SeparationResult:
    """Prove that no pair comes closer than ``limit_m``, or find every stretch where one does.

    Args:
        trajectories: the show's N trajectories.
        limit_m: the separation judged (events are stretches below it).
        floor_m: the search floor (≥ limit): the minimum is reported exactly when it is below
            this; defaults to ``limit_m``. A larger floor costs more candidates.
        dt_s: largest sample step, seconds.
        slack_m: the search radius is floor + slack; the step adapts to the speed bound so that
            V_w h_w ≤ slack in every window (fast moves sampled densely, holds sparsely).
        pieces: the show's piece table (built when None).
    Returns:
        :class:`SeparationResult`.
    """
    pt = pieces if pieces is not None else PieceTable.from_set(trajectories)
    n = trajectories.n_drones
    floor = max(limit_m, floor_m if floor_m is not None else limit_m)
    t0, t1 = trajectories.start_s, trajectories.end_s
    piece_v = speed_bounds(pt, 1)
    drone_v = np.maximum.reduceat(piece_v, pt.first)
    times = sample_times(pt, piece_v, t0, t1, dt_s, slack_m)
    n_int = times.size - 1
    radius = floor + slack_m * (1 + 1e-9) + 1e-12
    stats: dict[str, float] = {
        "samples": float(times.size), "max_sample_step_s": float(np.diff(times).max()), "radius_m": radius,
    }
    if n < 2:
        return SeparationResult(np.inf, None, None, True, [], stats)

    # --- candidates: pairs within r at a sample; intervals on both sides of it -------------
    cand_iv, cand_i, cand_j, cand_da, cand_db = [], [], [], [], []
    chunk = max(2, _CHUNK_POINTS // n)
    for k0 in range(0, n_int, chunk):
        k1 = min(n_int, k0 + chunk)  # samples k0..k1, intervals k0..k1−1
        pos = pt.sample(times[k0 : k1 + 1], 0)
        found = []
        for k in range(k1 - k0 + 1):
            pr = cKDTree(pos[k], balanced_tree=False, compact_nodes=False).query_pairs(
                radius, output_type="ndarray"
            )
            if pr.size:
                found.append(np.column_stack([np.full(len(pr), k), pr]))
        if not found:
            continue
        f = np.concatenate(found)
        ivs = np.concatenate([f[:, 0] - 1, f[:, 0]])
        ij = np.concatenate([f[:, 1:], f[:, 1:]])
        ok = (ivs >= 0) & (ivs < k1 - k0)
        key = np.unique((ivs[ok].astype(np.int64) * n + ij[ok, 0]) * n + ij[ok, 1])
        iv_local, rest = np.divmod(key, n * n)
        i, j = np.divmod(rest, n)
        cand_iv.append(iv_local + k0)
        cand_i.append(i)
        cand_j.append(j)
        cand_da.append(np.linalg.norm(pos[iv_local, i] - pos[iv_local, j], axis=1))
        cand_db.append(np.linalg.norm(pos[iv_local + 1, i] - pos[iv_local + 1, j], axis=1))
    if not cand_iv:
        stats.update(candidates=0.0, refined=0.0)
        return SeparationResult(floor, None, None, False, [], stats)
    iv = np.concatenate(cand_iv)
    i = np.concatenate(cand_i)
    j = np.concatenate(cand_j)
    da = np.concatenate(cand_da)
    db = np.concatenate(cand_db)
    ta, tb = times[iv], times[iv + 1]

    # --- tighter relative-speed bound per candidate interval ----------------------------------
    w = _relative_speed_bound(pt, i, j, ta, tb, piece_v, speed_bounds(pt, 2), drone_v)
    lb = (da + db - w * (tb - ta)) / 2.0
    sampled_min = np.minimum(da, db)
    upper = float(sampled_min.min())
    refine = (lb < floor) | (lb < upper - REPORT_TOL_M)
    stats.update(candidates=float(iv.size), refined=float(refine.sum()))

    r_idx = np.flatnonzero(refine)
    dmin, tmin = exact_pair_minimum(pt, i[r_idx], j[r_idx], ta[r_idx], tb[r_idx])
    best_d, best_t, best_pair = upper, None, None
    k_best = int(np.argmin(sampled_min))
    best_t = float(ta[k_best] if da[k_best] <= db[k_best] else tb[k_best])
    best_pair = (int(i[k_best]), int(j[k_best]))
    if r_idx.size and dmin.min() < best_d:
        m = int(np.argmin(dmin))
        best_d, best_t, best_pair = float(dmin[m]), float(tmin[m]), (int(i[r_idx[m]]), int(j[r_idx[m]]))
    exact = best_d <= floor
    args = (i[r_idx], j[r_idx], iv[r_idx], ta[r_idx], tb[r_idx], dmin, tmin)
    events = _group_events(*args, limit_m)
    near = [e for e in _group_events(*args, floor) if e.d_min_m >= limit_m] if floor > limit_m else []
    if not exact:
        return SeparationResult(floor, None, None, False, events, stats, near, upper)
    return SeparationResult(best_d, best_t, best_pair, True, events, stats, near, upper)


WINDOW_S = 1.0
"""Sampling adapts its step window by window of this length."""


def sample_times(
    pt: PieceTable, piece_v: np.ndarray, t0: float, t1: float, dt_s: float, slack_m: float
) -> np.ndarray:
    """Sample times whose step h_w in each window w satisfies V_w h_w ≤ slack_m and h_w ≤ dt_s.

    V_w is the largest speed bound of any piece flown in window w (0 when nothing moves).

    Returns:
        (K+1,) increasing times from t0 to t1.
    """
    n_w = max(1, int(np.ceil((t1 - t0) / WINDOW_S)))
    edges = np.linspace(t0, t1, n_w + 1)
    w_len = (t1 - t0) / n_w
    first = np.clip(((pt.start_s - t0) / w_len).astype(np.int64), 0, n_w - 1)
    last = np.clip(np.ceil((pt.end_s - t0) / w_len).astype(np.int64) - 1, first, n_w - 1)
    counts = last - first + 1
    win = np.repeat(first, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    v_w = np.zeros(n_w)
    np.maximum.at(v_w, win, np.repeat(piece_v, counts))
    h = np.minimum(dt_s, slack_m / np.maximum(v_w, 1e-12))
    steps = np.maximum(1, np.ceil(w_len / h - 1e-9).astype(np.int64))
    # Window w gets steps[w] equal sub-steps: t = edge_w + m·w_len/steps[w], m = 0..steps[w]−1.
    m = np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)
    t = np.repeat(edges[:-1], steps) + m * np.repeat(w_len / steps, steps)
    return np.append(t, t1)


def _relative_speed_bound(
    pt: PieceTable,
    i: np.ndarray,
    j: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    piece_v: np.ndarray,
    piece_a: np.ndarray,
    drone_v: np.ndarray,
) -> np.ndarray:
    """w ≥ max |v_i − v_j| on [ta, tb] (m/s), for M pair intervals.

    Within one piece per drone the velocity is a polynomial: |Δv(t)| ≤ |Δv(ta)| + (A_i + A_j)(t − ta)
    and ≤ |Δv(tb)| + (A_i + A_j)(tb − t), so max ≤ (|Δv(ta)| + |Δv(tb)| + (A_i + A_j) h)/2.
    Across a break (where an imported curve may jump in velocity, or a drone starts or stops)
    the whole-show bound V_i + V_j is used.
    """
    mid = (ta + tb) / 2
    ki, kj = pt.locate(i, mid), pt.locate(j, mid)
    inside_i = (pt.start_s[ki] <= ta) & (pt.start_s[ki] + pt.length_s[ki] >= tb)
    inside_j = (pt.start_s[kj] <= ta) & (pt.start_s[kj] + pt.length_s[kj] >= tb)
    inside_i &= (ta >= pt.drone_start_s[i]) & (tb <= pt.drone_end_s[i])
    inside_j &= (ta >= pt.drone_start_s[j]) & (tb <= pt.drone_end_s[j])
    dv_a = pt.at(ki, ta - pt.start_s[ki], 1) - pt.at(kj, ta - pt.start_s[kj], 1)
    dv_b = pt.at(ki, tb - pt.start_s[ki], 1) - pt.at(kj, tb - pt.start_s[kj], 1)
    tight = (
        np.linalg.norm(dv_a, axis=1) + np.linalg.norm(dv_b, axis=1) + (piece_a[ki] + piece_a[kj]) * (tb - ta)
    ) / 2
    loose = drone_v[i] + drone_v[j]
    return np.where(inside_i & inside_j, np.minimum(tight, loose), loose)


def exact_pair_minimum(
    pt: PieceTable, i: np.ndarray, j: np.ndarray, ta: np.ndarray, tb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact min over t ∈ [ta, tb] of |p_i(t) − p_j(t)| for M pairs, and where it is attained.

    The interval is cut at every break of either drone; on each cut |Δp|² is one polynomial of
    degree 2D, maximised (negated) by :func:`poly_max_unit`.

    Returns:
        d_min (M,) metres, t_min (M,) seconds.
    """
    m = i.size
    best = np.full(m, np.inf)
    best_t = ta.astype(float).copy()
    a = ta.astype(float).copy()
    active = np.arange(m)
    for _ in range(10_000):  # one round per break inside an interval; bounded by the pieces
        if active.size == 0:
            break
        ci, ui = pt.segment(i[active], a[active])
        cj, uj = pt.segment(j[active], a[active])
        b = np.minimum(np.minimum(ui, uj), tb[active])
        seg = np.maximum(b - a[active], 0.0)
        rel = to_unit(ci - cj, np.where(seg > 0, seg, 1.0))  # (M, D+1, 3) over u ∈ [0, 1]
        sq = sum(poly_mul(rel[:, :, ax], rel[:, :, ax]) for ax in range(3))
        neg_max, u = poly_max_unit(-sq)
        d = np.sqrt(np.maximum(-neg_max, 0.0))
        t = a[active] + u * seg
        better = d < best[active]
        best[active[better]] = d[better]
        best_t[active[better]] = t[better]
        a[active] = b
        active = active[b < tb[active]]
    return best, best_t


def _group_events(
    i: np.ndarray,
    j: np.ndarray,
    iv: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    dmin: np.ndarray,
    tmin: np.ndarray,
    limit_m: float,
) -> list[SeparationEvent]:
    """Consecutive violating intervals of the same pair → one event (worst point kept)."""
    bad = dmin < limit_m
    if not bad.any():
        return []
    i, j, iv, ta, tb, dmin, tmin = (x[bad] for x in (i, j, iv, ta, tb, dmin, tmin))
    order = np.lexsort((iv, j, i))
    i, j, iv, ta, tb, dmin, tmin = (x[order] for x in (i, j, iv, ta, tb, dmin, tmin))
    new = np.ones(i.size, dtype=bool)
    new[1:] = (i[1:] != i[:-1]) | (j[1:] != j[:-1]) | (iv[1:] != iv[:-1] + 1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], i.size)
    events = []
    for s0, s1 in zip(starts, ends):  # one iteration per event, not per pair or sample
        w = s0 + int(np.argmin(dmin[s0:s1]))
        events.append(
            SeparationEvent(int(i[w]), int(j[w]), float(tmin[w]), float(dmin[w]), float(ta[s0]), float(tb[s1 - 1]))
        )
    return events
