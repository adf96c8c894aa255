"""An exact, batched solver for this LP's structure: vertex enumeration in v-space.

The LP (problem.py) minimizes the convex piecewise-linear f(v) = Σ_k |v_k − p_k| + ω Σ_j
max(0, b_j − a_j·v) over a box in rotated coordinates (lo ≤ B v ≤ hi); ψ̇ is decoupled and its
optimum is clip(p_3, lo_3, hi_3).

Why enumeration is exact: in the lifted LP (v, t, ε) a basic optimal solution has as many tight,
independent constraints as variables. Fixing each t_k and ε_j at their optimal values uses one tight
constraint each; three more independent tight constraints must fix v, and each of them is one of
v_k = p_k (both rows of |v_k − p_k| tight), a_j·v = b_j (row and ε_j ≥ 0 tight) or a face of the
box. The box is bounded, so an optimal basic solution exists: the minimum of f over the feasible
vertices of the arrangement of those planes is the LP's optimum.

Fast paths, also exact: when p itself is feasible and satisfies every soft row, v = p (objective 0).
Cutting planes keep the enumeration small: each drone starts with the rows violated where v_pid
enters the box and adds the rows its optimum violates, until none is (then the optimum of the
working set is the optimum of the whole LP). A drone whose working set grows beyond ``max_rows``
goes to the fallback backend (HiGHS) instead of enumerating its triples.

Speed: every cutting-plane round is one flat pass over the candidate vertices of all its drones
(ragged: drone g contributes the triples of its own 9 + m_g planes), so the number of numpy calls
per round does not grow with the number of drones or of distinct working-set sizes (only the
objective's soft term is evaluated per size). Triples that are parallel by construction (the lo and
hi faces of one box axis; with the yaw-only rotation of build.py also two vertical normals or three
horizontal ones) are never enumerated: their determinant is zero for every input.
"""

from __future__ import annotations

import time
from itertools import combinations

import numpy as np

from showctl.control.backends.base import Backend
from showctl.control.problem import BatchSolution, LPBatch, LPProblem, LPSolution

FEAS_TOL = 1e-9
DET_TOL = 1e-12
FIXED = 9
"""Planes every drone has, local indices 0–8: v_k = p_k (k = 0, 1, 2), B_k·v = lo_k, B_k·v = hi_k."""
_HORIZONTAL = (0, 1, 3, 4, 6, 7)
"""Fixed planes with horizontal normals when B is a yaw rotation (e_x, e_y, B_0, B_1 twice)."""
_VERTICAL = (2, 5, 8)
"""Fixed planes with normal e_z when B is a yaw rotation (v_z = p_z and the z faces)."""
_TABLES: dict[tuple[int, bool], np.ndarray] = {}
_AR9 = np.arange(FIXED)
_EYE = np.eye(3)


def triple_table(m: int, yaw_only: bool) -> np.ndarray:
    """(3, T) local plane indices of the candidate triples of a drone with m soft rows.

    Leaves out the triples whose normals are dependent for every input: the lo and hi faces of one
    axis together, and with ``yaw_only`` (B = yaw rotation: rows 0, 1 horizontal, row 2 = e_z) any
    two of the vertical planes or three horizontal fixed planes.
    """
    key = (m, yaw_only)
    tab = _TABLES.get(key)
    if tab is None:
        tri = np.array(list(combinations(range(FIXED + m), 3)), dtype=np.int64).reshape(-1, 3)
        keep = np.ones(tri.shape[0], dtype=bool)
        for k in range(3):
            keep &= ~((tri == 3 + k).any(axis=1) & (tri == 6 + k).any(axis=1))
        if yaw_only:
            n_vert = np.isin(tri, _VERTICAL).sum(axis=1)
            n_hor = np.isin(tri, _HORIZONTAL).sum(axis=1)
            keep &= (n_vert <= 1) & (n_hor <= 2)
        tab = np.ascontiguousarray(tri[keep].T)
        _TABLES[key] = tab
    return tab


def _is_yaw_only(rot: np.ndarray) -> bool:
    """B's third row is e_z and its first two rows are horizontal (build.py's boxes)."""
    return bool(np.all(rot[:, 2, 2] == 1.0) and not np.any(rot[:, 2, :2]) and not np.any(rot[:, :2, 2]))


_PLANAR_P, _PLANAR_Q = (np.array(x) for x in zip(*[(i, j) for i in range(6) for j in range(i + 1, 6)
                                                      if (i, j) not in ((2, 4), (3, 5))]))


def _solve_planar(p, rot, lo, hi):
    """Drones without soft rows and with a yaw-only B: the LP separates into ż (v_z = clip(p_z))
    and a 2-D L1 problem over the rotated rectangle, whose optimum is one of the 13 vertices of the
    lines u_x = 0, u_y = 0 and the four edges (u = v − p). Returns v (G, 3), ok (G,)."""
    g = p.shape[0]
    cs, sn = rot[:, 0, 0], rot[:, 0, 1]
    bp = np.einsum("gkj,gj->gk", rot, p)
    lo_u, hi_u = lo - bp, hi - bp
    one, zero = np.ones(g), np.zeros(g)
    # lines n·u = c: u_x = 0, u_y = 0, B_0·u = lo_0, B_1·u = lo_1, B_0·u = hi_0, B_1·u = hi_1
    nx = np.stack([one, zero, cs, -sn, cs, -sn], axis=1)
    ny = np.stack([zero, one, sn, cs, sn, cs], axis=1)
    c = np.stack([zero, zero, lo_u[:, 0], lo_u[:, 1], hi_u[:, 0], hi_u[:, 1]], axis=1)
    xp, yp, cp = nx[:, _PLANAR_P], ny[:, _PLANAR_P], c[:, _PLANAR_P]
    xq, yq, cq = nx[:, _PLANAR_Q], ny[:, _PLANAR_Q], c[:, _PLANAR_Q]
    det = xp * yq - yp * xq
    good = np.abs(det) > DET_TOL
    inv = 1.0 / np.where(good, det, 1.0)
    ux = (cp * yq - cq * yp) * inv
    uy = (xp * cq - xq * cp) * inv
    tol = FEAS_TOL * (1.0 + np.abs(lo) + np.abs(hi))
    w0 = cs[:, None] * ux + sn[:, None] * uy
    w1 = cs[:, None] * uy - sn[:, None] * ux
    feasible = (good & (w0 >= (lo_u[:, 0] - tol[:, 0])[:, None]) & (w0 <= (hi_u[:, 0] + tol[:, 0])[:, None])
                & (w1 >= (lo_u[:, 1] - tol[:, 1])[:, None]) & (w1 <= (hi_u[:, 1] + tol[:, 1])[:, None]))
    f = np.where(feasible, np.abs(ux) + np.abs(uy), np.inf)
    best = np.argmin(f, axis=1)
    idx = np.arange(g)
    ok = np.isfinite(f[idx, best])
    w = np.stack([w0[idx, best], w1[idx, best], np.clip(0.0, lo_u[:, 2], hi_u[:, 2])], axis=1)
    bvb = np.clip(w + bp, lo, hi)
    return np.einsum("gkj,gk->gj", rot, bvb), ok


def solve_ragged(p, rot, lo, hi, a_rows, b_rows, counts, omega):
    """Best feasible vertex for G drones, drone g with its own ``counts[g]`` soft rows.

    Args:
        p: (G, 3) translational v_pid; rot: (G, 3, 3) B; lo, hi: (G, 3) box.
        a_rows: (R, 3), b_rows: (R,): the soft rows, drone by drone (drone 0's first), R = Σ counts.
        counts: (G,) int.
    Returns:
        v (G, 3) pulled exactly into the box, ok (G,) (False only if no feasible vertex was found).
    """
    g = p.shape[0]
    counts = np.asarray(counts, dtype=np.int64)
    yaw_only = _is_yaw_only(rot)
    if yaw_only:
        planar = counts == 0
        if planar.any():
            v_out = np.empty((g, 3))
            ok = np.empty(g, dtype=bool)
            v_out[planar], ok[planar] = _solve_planar(p[planar], rot[planar], lo[planar], hi[planar])
            rest = ~planar
            if rest.any():
                v_out[rest], ok[rest] = solve_ragged(p[rest], rot[rest], lo[rest], hi[rest], a_rows, b_rows,
                                                     counts[rest], omega)
            return v_out, ok
    n_rows = int(counts.sum())
    rstart = np.zeros(g, dtype=np.int64)
    np.cumsum(counts[:-1], out=rstart[1:])
    # Drones sorted by working-set size: every size's candidates are one dense (G_m, T_m) block.
    order = np.argsort(counts, kind="stable")
    cnt = counts[order]
    p_s, rot_s = p[order], rot[order]
    # In u = v − p coordinates the tracking term is Σ|u_k| and its planes are u_k = 0.
    bp = np.einsum("gkj,gj->gk", rot_s, p_s)
    scale = FEAS_TOL * (1.0 + np.abs(lo[order]) + np.abs(hi[order]))
    lo_u = lo[order] - bp
    hi_u = hi[order] - bp
    rs = np.zeros(g, dtype=np.int64)
    np.cumsum(cnt[:-1], out=rs[1:])
    if n_rows:
        ridx = np.repeat(rstart[order] - rs, cnt) + np.arange(n_rows)
        a_s = np.take(a_rows, ridx, axis=0)
        row_owner = np.repeat(np.arange(g), cnt)
        b_s = np.take(b_rows, ridx) - (a_s * np.take(p_s, row_owner, axis=0)).sum(axis=1)
    # --- the planes n·u = c of every drone, drone after drone: 9 fixed, then its soft rows
    off = np.zeros(g + 1, dtype=np.int64)
    np.cumsum(cnt + FIXED, out=off[1:])
    normals = np.empty((off[-1], 3))
    consts = np.empty(off[-1])
    fixed = (off[:-1, None] + _AR9).reshape(-1)
    normals[fixed] = np.concatenate([np.broadcast_to(_EYE, (g, 3, 3)), rot_s, rot_s], axis=1).reshape(-1, 3)
    consts[fixed] = np.concatenate([np.zeros((g, 3)), lo_u, hi_u], axis=1).reshape(-1)
    if n_rows:
        sidx = np.repeat(off[:-1] + FIXED - rs, cnt) + np.arange(n_rows)
        normals[sidx] = a_s
        consts[sidx] = b_s

    nx, ny, nz = normals[:, 0].copy(), normals[:, 1].copy(), normals[:, 2].copy()
    ctx = (rot_s, lo_u - scale, hi_u + scale, yaw_only, a_s if n_rows else None, b_s if n_rows else None, rs, omega)
    if yaw_only and _n_candidates(cnt) >= SPLIT_MIN_CANDIDATES:
        # v_z fixed by a vertical plane (u_z = 0, lo_z or hi_z) and two other planes: a 2-D problem
        # per pair, solved once for the three levels; the triples without a vertical plane as usual
        fa, ua = _best(*_pair_vertices(cnt, off, nx, ny, nz, consts), *ctx)
        fb, ub = _best(*_triple_vertices(cnt, off, nx, ny, nz, consts, triple_table_b), *ctx)
        use_b = fb < fa
        fmin = np.where(use_b, fb, fa)
        u_best = np.where(use_b[:, None], ub, ua)
    else:
        fmin, u_best = _best(*_triple_vertices(cnt, off, nx, ny, nz, consts, lambda m: triple_table(m, yaw_only)), *ctx)
    ok_s = np.isfinite(fmin)
    # back to v, pulled exactly into the box (the vertex may sit FEAS_TOL outside after rounding)
    bvb = np.clip(np.einsum("gkj,gj->gk", rot_s, u_best) + bp, lo[order], hi[order])
    v_s = np.einsum("gkj,gk->gj", rot_s, bvb)
    v_out = np.empty((g, 3))
    ok = np.empty(g, dtype=bool)
    v_out[order] = v_s
    ok[order] = ok_s
    return v_out, ok


SPLIT_MIN_CANDIDATES = 10_000
"""From this many candidate triples in a round, yaw-only drones are solved by vertical level and
pair (fewer operations per candidate, twice the numpy calls): measured faster for large batches
(1000 bench LPs: 25 → 14 ms), slower for 50 drones."""
_N_TRIPLES: dict[int, int] = {}


def _n_candidates(cnt: np.ndarray) -> int:
    sizes = np.bincount(cnt)
    total = 0
    for m in np.flatnonzero(sizes).tolist():
        t = _N_TRIPLES.get(m)
        if t is None:
            t = _N_TRIPLES[m] = triple_table(m, True).shape[1]
        total += t * int(sizes[m])
    return total


_TABLES_B: dict[int, np.ndarray] = {}
_PAIRS: dict[int, np.ndarray] = {}
_LEVELS = np.array([2, 5, 8])
"""The vertical planes' local indices: u_z = 0, u_z = lo_z, u_z = hi_z (yaw-only boxes)."""


def triple_table_b(m: int) -> np.ndarray:
    """(3, T) the yaw-only triples without a vertical plane (the others are :func:`pair_table`'s)."""
    tab = _TABLES_B.get(m)
    if tab is None:
        t = triple_table(m, True)
        tab = np.ascontiguousarray(t[:, ~np.isin(t, _VERTICAL).any(axis=0)])
        _TABLES_B[m] = tab
    return tab


def pair_table(m: int) -> np.ndarray:
    """(2, P) pairs of non-vertical planes (yaw-only boxes), the parallel lo/hi faces left out."""
    tab = _PAIRS.get(m)
    if tab is None:
        planes = list(_HORIZONTAL) + list(range(FIXED, FIXED + m))
        pairs = [(i, j) for i, j in combinations(planes, 2) if (i, j) not in ((3, 6), (4, 7))]
        tab = np.array(pairs, dtype=np.int64).reshape(-1, 2).T.copy()
        _PAIRS[m] = tab
    return tab


def _layout(cnt, off, table, per):
    """Index blocks of each working-set size (drones sorted by size), and each drone's segment."""
    present = np.flatnonzero(np.bincount(cnt))
    blocks, groups, seg_len = [], [], []
    c0 = d0 = 0
    for m in present.tolist():
        gm = int(np.count_nonzero(cnt == m))
        tab = table(m)
        t = tab.shape[1]
        blocks.append((tab[:, None, :] + off[d0:d0 + gm][None, :, None]).reshape(tab.shape[0], -1))
        groups.append((m, d0, gm, c0, t * per))
        seg_len.append(np.full(gm, t))
        c0 += t * per * gm
        d0 += gm
    idx = blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=1)
    return idx, groups, np.concatenate(seg_len)


def _triple_vertices(cnt, off, nx, ny, nz, consts, table):
    """Vertices of the triples (Cramer's rule on components; np.take, much faster than fancy indexing)."""
    idx, groups, seg_len = _layout(cnt, off, table, 1)
    i1, i2, i3 = idx
    x1, y1, z1 = nx.take(i1), ny.take(i1), nz.take(i1)
    x2, y2, z2 = nx.take(i2), ny.take(i2), nz.take(i2)
    x3, y3, z3 = nx.take(i3), ny.take(i3), nz.take(i3)
    a23 = y2 * z3 - z2 * y3
    b23 = z2 * x3 - x2 * z3
    c23 = x2 * y3 - y2 * x3
    det = x1 * a23 + y1 * b23 + z1 * c23
    good = np.abs(det) > DET_TOL
    inv = 1.0 / np.where(good, det, 1.0)
    k1, k2, k3 = consts.take(i1) * inv, consts.take(i2) * inv, consts.take(i3) * inv
    ux = k1 * a23 + k2 * (y3 * z1 - z3 * y1) + k3 * (y1 * z2 - z1 * y2)
    uy = k1 * b23 + k2 * (z3 * x1 - x3 * z1) + k3 * (z1 * x2 - x1 * z2)
    uz = k1 * c23 + k2 * (x3 * y1 - y3 * x1) + k3 * (x1 * y2 - y1 * x2)
    return ux, uy, uz, good, groups, seg_len


def _pair_vertices(cnt, off, nx, ny, nz, consts):
    """Vertices where a vertical plane fixes u_z at one of its three levels and two non-vertical
    planes meet: for a pair, u_xy is affine in the level (the 2-D determinant does not depend on
    it, and equals the 3-D one of the triple), so each pair is solved once for its three levels."""
    idx, groups, seg_len = _layout(cnt, off, pair_table, 3)
    ip, iq = idx
    xp, yp, zp, cp = nx.take(ip), ny.take(ip), nz.take(ip), consts.take(ip)
    xq, yq, zq, cq = nx.take(iq), ny.take(iq), nz.take(iq), consts.take(iq)
    det = xp * yq - yp * xq
    good = np.abs(det) > DET_TOL
    inv = 1.0 / np.where(good, det, 1.0)
    levels = consts.take(np.repeat(off[:-1], seg_len)[:, None] + _LEVELS)  # (P, 3)
    ax, bx = (cp * yq - cq * yp) * inv, (zq * yp - zp * yq) * inv
    ay, by = (xp * cq - xq * cp) * inv, (xq * zp - xp * zq) * inv
    ux = (ax[:, None] + levels * bx[:, None]).reshape(-1)
    uy = (ay[:, None] + levels * by[:, None]).reshape(-1)
    return ux, uy, levels.reshape(-1), np.repeat(good, 3), groups, seg_len * 3


def _best(ux, uy, uz, good, groups, seg_len, rot_s, lo_t, hi_t, yaw_only, a_s, b_s, rs, omega):
    """Per drone, the least objective over its feasible candidates and that candidate's u.

    Candidates are laid out drone after drone (``seg_len`` each), sizes in ``groups``; lo_t, hi_t
    are the box bounds in u coordinates with the feasibility tolerance."""
    g = seg_len.size
    seg_start = np.zeros(g, dtype=np.int64)
    np.cumsum(seg_len[:-1], out=seg_start[1:])
    lo_c = np.repeat(lo_t.T, seg_len, axis=1)
    hi_c = np.repeat(hi_t.T, seg_len, axis=1)
    if yaw_only:
        cs = np.repeat(rot_s[:, 0, :2].T, seg_len, axis=1)
        w0 = cs[0] * ux + cs[1] * uy
        w1 = cs[0] * uy - cs[1] * ux
        w2 = uz
    else:
        r = np.repeat(rot_s.reshape(g, 9).T, seg_len, axis=1)
        w0 = r[0] * ux + r[1] * uy + r[2] * uz
        w1 = r[3] * ux + r[4] * uy + r[5] * uz
        w2 = r[6] * ux + r[7] * uy + r[8] * uz
    feasible = (good & (w0 >= lo_c[0]) & (w0 <= hi_c[0]) & (w1 >= lo_c[1]) & (w1 <= hi_c[1])
                & (w2 >= lo_c[2]) & (w2 <= hi_c[2]))
    f = np.abs(ux) + np.abs(uy) + np.abs(uz)
    if a_s is not None:
        u = np.stack([ux, uy, uz])
        for m, d0, gm, s, t in groups:
            if m == 0:
                continue
            e = s + t * gm
            ub = u[:, s:e].reshape(3, gm, t).transpose(1, 0, 2)  # (G_m, 3, T)
            r0 = rs[d0]
            am = a_s[r0:r0 + gm * m].reshape(gm, m, 3)
            viol = b_s[r0:r0 + gm * m].reshape(gm, m, 1) - np.matmul(am, ub)  # (G_m, m, T)
            np.maximum(viol, 0.0, out=viol)
            f[s:e] += omega * viol.sum(axis=1).reshape(-1)
    f[~feasible] = np.inf
    fmin = np.minimum.reduceat(f, seg_start)
    pos = np.arange(f.size)
    first = np.minimum.reduceat(np.where(f <= np.repeat(fmin, seg_len), pos, f.size), seg_start)
    first = np.where(np.isfinite(fmin), first, seg_start)
    return fmin, np.stack([ux.take(first), uy.take(first), uz.take(first)], axis=1)


def solve_group(p, rot, lo, hi, a, b, omega):
    """G drones that all have m soft rows (a: (G, m, 3), b: (G, m)): v (G, 3), objective (G,), ok (G,)."""
    g, m = a.shape[0], a.shape[1]
    v, ok = solve_ragged(p, rot, lo, hi, a.reshape(-1, 3), b.reshape(-1), np.full(g, m), omega)
    f = np.abs(v - p).sum(axis=1)
    if m:
        f = f + omega * np.maximum(b - np.einsum("gmj,gj->gm", a, v), 0.0).sum(axis=1)
    return v, f, ok


def _most_violated(rows: np.ndarray, resid: np.ndarray, owner: np.ndarray, k: int, local: bool = False) -> np.ndarray:
    """Of the violated ``rows``, the ``k`` most violated of each drone (all when k ≤ 0).

    ``resid`` is indexed by row (or, with ``local``, aligned with ``rows``)."""
    if k <= 0 or rows.size == 0:
        return rows
    r = resid if local else resid[rows]
    own = owner[rows]
    order = np.lexsort((r, own))  # by drone, most violated first
    own_sorted = own[order]
    first = np.flatnonzero(np.r_[True, own_sorted[1:] != own_sorted[:-1]])
    rank = np.arange(own_sorted.size) - np.repeat(first, np.diff(np.r_[first, own_sorted.size]))
    return np.sort(rows[order[rank < k]])


class VertexBackend(Backend):
    """Exact batched solver (see module docstring).

    Args:
        max_rows: drones whose working set has more soft rows than this are solved by ``fallback``
            (enumeration grows as m³/6; at 32 rows one drone's round is still faster than a HiGHS
            solve, measured with ``showctl bench lp``).
        fallback: name of the backend for those drones.
        max_rounds: cutting-plane rounds before a drone goes to the fallback.
        start_rows, add_rows: a drone's working set starts with its ``start_rows`` rows most
            violated where v_pid enters the box, and each round adds the ``add_rows`` rows its
            optimum violates most (≤ 0: all of them). The optimum rarely has more than two rows
            tight or violated, while a crowd can violate twenty at v_pid, and the enumeration
            grows as m³: small steps are much cheaper than large working sets.
    """

    name = "vertex"
    batched = True

    def __init__(self, max_rows: int = 32, fallback: str = "highs", max_rounds: int = 12,
                 start_rows: int = 2, add_rows: int = 2) -> None:
        self.max_rows = max_rows
        self.max_rounds = max_rounds
        self.start_rows = start_rows
        self.add_rows = add_rows
        self._fallback_name = fallback
        self._fallback: Backend | None = None
        self.fallback_count = 0
        """LPs handed to the fallback backend so far."""

    def _fb(self) -> Backend:
        if self._fallback is None:
            from showctl.control.backends import get_backend

            self._fallback = get_backend(self._fallback_name)
        return self._fallback

    def solve(self, problem: LPProblem) -> LPSolution:
        batch = LPBatch(
            v_pid=problem.v_pid[None], omega=problem.omega, box_rot=problem.box_rot[None],
            lo=problem.lo[None], hi=problem.hi[None], box_kind=problem.box_kind[None],
            gated=np.array([problem.gated]), soft_a=problem.soft_a, soft_b=problem.soft_b,
            soft_kind=problem.soft_kind, soft_ref=problem.soft_ref,
            soft_offsets=np.array([0, problem.n_soft], dtype=np.int64),
        )
        sol = self.solve_batch(batch)
        return LPSolution(bool(sol.ok[0]), sol.v[0], float(sol.objective[0]), sol.status[0])

    def solve_batch(self, batch: LPBatch) -> BatchSolution:
        t0 = time.perf_counter()
        n = batch.n
        p = batch.v_pid
        p3 = p[:, :3]
        rot = batch.box_rot
        lo3, hi3 = batch.lo[:, :3], batch.hi[:, :3]
        soft_a, soft_b = batch.soft_a, batch.soft_b
        counts = np.diff(batch.soft_offsets)
        owner = np.repeat(np.arange(n), counts)
        v = np.zeros((n, 4))
        ok = np.ones(n, dtype=bool)
        status = ["optimal"] * n
        v[:, 3] = np.clip(p[:, 3], batch.lo[:, 3], batch.hi[:, 3])
        yaw_cost = np.abs(v[:, 3] - p[:, 3])

        # Fast path: v_pid inside the box and satisfying every soft row is optimal (f = 0 there).
        bp = np.einsum("nkj,nj->nk", rot, p3)
        in_box = ((bp >= lo3 - FEAS_TOL) & (bp <= hi3 + FEAS_TOL)).all(axis=1)
        row_bad = np.einsum("rj,rj->r", soft_a, np.repeat(p3, counts, axis=0)) < soft_b  # (owner is sorted)
        easy = in_box & (np.bincount(owner[row_bad], minlength=n) == 0)
        v[easy, :3] = p3[easy]
        todo = np.flatnonzero(~easy)
        # Cutting planes, exact: solve with a working set of rows; if the optimum satisfies every
        # other row, it is optimal for the whole LP (the other rows only add non-negative terms, and
        # they are zero there). Start from the rows violated where v_pid enters the box.
        work = np.zeros(owner.size, dtype=bool)
        if todo.size and owner.size:
            v_ref = np.einsum("nkj,nk->nj", rot, np.clip(bp, lo3, hi3))
            resid = np.einsum("rj,rj->r", soft_a, np.repeat(v_ref, counts, axis=0)) - soft_b
            work[_most_violated(np.flatnonzero(resid < 0), resid, owner, self.start_rows)] = True
            if batch.warm is not None:
                work |= batch.warm  # the rows tight at the previous optimum: often all it needs
        wcount = np.bincount(owner[work], minlength=n)
        big: list[int] = []
        for _ in range(self.max_rounds):
            if todo.size == 0:
                break
            over = wcount[todo] > self.max_rows
            if over.any():
                big.extend(todo[over].tolist())
                todo = todo[~over]
                if todo.size == 0:
                    break
            in_todo = np.zeros(n, dtype=bool)
            in_todo[todo] = True
            sel = np.flatnonzero(work & in_todo[owner])  # rows are stored drone by drone
            vv, kk = solve_ragged(p3[todo], rot[todo], lo3[todo], hi3[todo], np.take(soft_a, sel, axis=0), np.take(soft_b, sel),
                                  wcount[todo], batch.omega)
            v[todo, :3] = vv
            ok[todo] = kk
            for i in todo[~kk]:
                status[i] = "no feasible vertex"
            # rows of these drones that their optimum violates and that are not in the working set
            cand = np.flatnonzero(in_todo[owner] & ~work)
            if cand.size == 0:
                todo = todo[:0]
                break
            resid = (np.einsum("rj,rj->r", np.take(soft_a, cand, axis=0), np.take(v[:, :3], np.take(owner, cand), axis=0))
                     - np.take(soft_b, cand))
            viol = resid < -1e-12
            new_rows = _most_violated(cand[viol], resid[viol], owner, self.add_rows, local=True)
            if new_rows.size == 0:
                todo = todo[:0]
                break
            work[new_rows] = True
            added = np.bincount(owner[new_rows], minlength=n)
            wcount += added
            todo = np.flatnonzero(added)
        big.extend(todo.tolist())  # did not settle within the rounds: the general solver decides
        for i in big:
            self.fallback_count += 1
            sol = self._fb().solve(batch.problem(int(i)))
            ok[i] = sol.ok
            status[i] = "optimal" if sol.ok else sol.status
            if sol.ok:
                v[i] = sol.v
                v[i, 3] = np.clip(p[i, 3], batch.lo[i, 3], batch.hi[i, 3])
        slack = np.maximum(0.0, soft_b - np.einsum("rj,rj->r", soft_a, np.repeat(v[:, :3], counts, axis=0)))
        obj = np.abs(v[:, :3] - p3).sum(axis=1) + batch.omega * np.bincount(owner, weights=slack, minlength=n)
        obj = obj + yaw_cost
        elapsed = time.perf_counter() - t0
        return BatchSolution(ok, v, obj, status, np.full(n, elapsed / max(n, 1)))
