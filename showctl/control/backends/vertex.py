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
goes to the fallback backend (HiGHS) instead of enumerating C(9 + m, 3) triples.
"""

from __future__ import annotations

import time
from itertools import combinations

import numpy as np

from showctl.control.backends.base import Backend
from showctl.control.problem import BatchSolution, LPBatch, LPProblem, LPSolution

FEAS_TOL = 1e-9
_TRIPLES: dict[int, np.ndarray] = {}


def _triples(n_planes: int) -> np.ndarray:
    if n_planes not in _TRIPLES:
        _TRIPLES[n_planes] = np.array(list(combinations(range(n_planes), 3)), dtype=np.int64)
    return _TRIPLES[n_planes]


def _cross(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """u × w over the last axis (np.cross without its axis bookkeeping, which dominates here)."""
    out = np.empty_like(u)
    out[..., 0] = u[..., 1] * w[..., 2] - u[..., 2] * w[..., 1]
    out[..., 1] = u[..., 2] * w[..., 0] - u[..., 0] * w[..., 2]
    out[..., 2] = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    return out


def _objective(v, p, a, b, omega):
    """f at candidates. v: (G, C, 3); p: (G, 3); a: (G, m, 3); b: (G, m). Returns (G, C)."""
    f = np.abs(v - p[:, None, :]).sum(axis=2)
    if a.shape[1]:
        viol = b[:, None, :] - np.einsum("gcj,gmj->gcm", v, a)
        f = f + omega * np.maximum(viol, 0.0).sum(axis=2)
    return f


def solve_group(p, rot, lo, hi, a, b, omega):
    """Enumerate the vertices for G drones that all have m soft rows.

    Args:
        p: (G, 3) translational v_pid; rot: (G, 3, 3) B; lo, hi: (G, 3) box; a: (G, m, 3); b: (G, m).
    Returns:
        v (G, 3), objective (G,), ok (G,) (False only if no feasible vertex was found).
    """
    g, m = a.shape[0], a.shape[1]
    eye = np.broadcast_to(np.eye(3), (g, 3, 3))
    # planes n·v = c: tracking breakpoints, soft rows, box faces (B_k·v = lo_k / hi_k)
    normals = np.concatenate([eye, a, rot, rot], axis=1)  # (G, P, 3)
    consts = np.concatenate([p, b, lo, hi], axis=1)  # (G, P)
    tri = _triples(normals.shape[1])
    n1, n2, n3 = normals[:, tri[:, 0]], normals[:, tri[:, 1]], normals[:, tri[:, 2]]  # (G, C, 3)
    c1, c2, c3 = consts[:, tri[:, 0]], consts[:, tri[:, 1]], consts[:, tri[:, 2]]
    x23 = _cross(n2, n3)
    x31 = _cross(n3, n1)
    x12 = _cross(n1, n2)
    det = np.einsum("gcj,gcj->gc", n1, x23)
    good = np.abs(det) > 1e-12
    safe = np.where(good, det, 1.0)
    v = (c1[..., None] * x23 + c2[..., None] * x31 + c3[..., None] * x12) / safe[..., None]
    bv = np.einsum("gkj,gcj->gck", rot, v)
    scale = 1.0 + np.abs(lo)[:, None, :] + np.abs(hi)[:, None, :]
    inside = np.all((bv >= lo[:, None, :] - FEAS_TOL * scale) & (bv <= hi[:, None, :] + FEAS_TOL * scale), axis=2)
    feasible = good & inside
    f = _objective(v, p, a, b, omega)
    f = np.where(feasible, f, np.inf)
    best = np.argmin(f, axis=1)
    idx = np.arange(g)
    v_best = v[idx, best]
    # pull the vertex exactly into the box (it may sit FEAS_TOL outside after rounding)
    bvb = np.clip(np.einsum("gkj,gj->gk", rot, v_best), lo, hi)
    v_best = np.einsum("gkj,gk->gj", rot, bvb)
    obj = _objective(v_best[:, None, :], p, a, b, omega)[:, 0]
    return v_best, obj, np.isfinite(f[idx, best])


class VertexBackend(Backend):
    """Exact batched solver (see module docstring).

    Args:
        max_rows: drones with more soft rows than this are solved by ``fallback``.
        fallback: name of the backend for those drones.
    """

    name = "vertex"
    batched = True

    def __init__(self, max_rows: int = 8, fallback: str = "highs", max_rounds: int = 6) -> None:
        self.max_rows = max_rows
        self.max_rounds = max_rounds
        self._fallback_name = fallback
        self._fallback: Backend | None = None

    def _fb(self) -> Backend:
        if self._fallback is None:
            from showctl.control.backends import get_backend

            self._fallback = get_backend(self._fallback_name)
        return self._fallback

    def solve(self, problem: LPProblem) -> LPSolution:
        m = problem.n_soft
        if m > self.max_rows:
            return self._fb().solve(problem)
        v, obj, ok = solve_group(
            problem.v_pid[None, :3], problem.box_rot[None], problem.lo[None, :3], problem.hi[None, :3],
            problem.soft_a[None], problem.soft_b[None], problem.omega,
        )
        yaw = np.clip(problem.v_pid[3], problem.lo[3], problem.hi[3])
        full = np.concatenate([v[0], [yaw]])
        return LPSolution(bool(ok[0]), full, float(obj[0] + abs(yaw - problem.v_pid[3])), "optimal" if ok[0] else "no vertex")

    def solve_batch(self, batch: LPBatch) -> BatchSolution:
        t0 = time.perf_counter()
        n = batch.n
        p = batch.v_pid
        counts = np.diff(batch.soft_offsets)
        owner = np.repeat(np.arange(n), counts)
        v = np.zeros((n, 4))
        obj = np.zeros(n)
        ok = np.ones(n, dtype=bool)
        status = ["optimal"] * n
        v[:, 3] = np.clip(p[:, 3], batch.lo[:, 3], batch.hi[:, 3])
        yaw_cost = np.abs(v[:, 3] - p[:, 3])

        # Fast path: v_pid inside the box and satisfying every soft row is optimal (f = 0 there).
        bp = np.einsum("nkj,nj->nk", batch.box_rot, p[:, :3])
        in_box = np.all((bp >= batch.lo[:, :3] - FEAS_TOL) & (bp <= batch.hi[:, :3] + FEAS_TOL), axis=1)
        row_ok = np.einsum("rj,rj->r", batch.soft_a, p[owner, :3]) >= batch.soft_b
        all_rows_ok = np.ones(n, dtype=bool)
        np.logical_and.at(all_rows_ok, owner, row_ok)
        easy = in_box & all_rows_ok
        v[easy, :3] = p[easy, :3]
        hard = np.flatnonzero(~easy)
        # Cutting planes, exact: solve with a working set of rows; if the optimum satisfies every
        # other row, it is optimal for the whole LP (the other rows only add non-negative terms, and
        # they are zero there). Start from the rows violated where v_pid enters the box.
        bp_in = np.clip(bp, batch.lo[:, :3], batch.hi[:, :3])
        v_ref = np.einsum("nkj,nk->nj", batch.box_rot, bp_in)
        resid = np.einsum("rj,rj->r", batch.soft_a, v_ref[owner]) - batch.soft_b
        work = resid < 0
        todo = hard.copy()
        big: list[int] = []
        for _ in range(self.max_rounds):
            if todo.size == 0:
                break
            wcount = np.bincount(owner[work], minlength=n)
            over = todo[wcount[todo] > self.max_rows]
            big.extend(over.tolist())
            todo = todo[wcount[todo] <= self.max_rows]
            for m in np.unique(wcount[todo]):
                grp = todo[wcount[todo] == m]
                if m == 0:
                    rows_a = np.zeros((grp.size, 0, 3))
                    rows_b = np.zeros((grp.size, 0))
                else:
                    sel = np.flatnonzero(work & np.isin(owner, grp))
                    order = np.argsort(owner[sel], kind="stable")
                    sel = sel[order]
                    rows_a = batch.soft_a[sel].reshape(grp.size, m, 3)
                    rows_b = batch.soft_b[sel].reshape(grp.size, m)
                vv, _, kk = solve_group(
                    p[grp, :3], batch.box_rot[grp], batch.lo[grp, :3], batch.hi[grp, :3], rows_a, rows_b, batch.omega,
                )
                v[grp, :3], ok[grp] = vv, kk
                for i in grp[~kk]:
                    status[i] = "no feasible vertex"
            res_now = np.einsum("rj,rj->r", batch.soft_a, v[owner, :3]) - batch.soft_b
            new_rows = (res_now < -1e-12) & ~work & np.isin(owner, todo)
            work |= new_rows
            todo = np.unique(owner[new_rows])
        big.extend(todo.tolist())  # did not settle within the rounds: the general solver decides
        for i in big:
            sol = self._fb().solve(batch.problem(int(i)))
            ok[i] = sol.ok
            if sol.ok:
                v[i] = sol.v
                v[i, 3] = np.clip(p[i, 3], batch.lo[i, 3], batch.hi[i, 3])
            else:
                status[i] = sol.status
        slack = np.maximum(0.0, batch.soft_b - np.einsum("rj,rj->r", batch.soft_a, v[owner, :3]))
        obj = np.abs(v[:, :3] - p[:, :3]).sum(axis=1) + batch.omega * np.bincount(owner, weights=slack, minlength=n)
        obj = obj + yaw_cost
        elapsed = time.perf_counter() - t0
        return BatchSolution(ok, v, obj, status, np.full(n, elapsed / max(n, 1)))
