"""The LP of one drone (and a batch of them) in structured form, and its solution.

For one drone the LP is (lp-controller.md, eqs. 3–20 with u eliminated)::

    minimize    Σ_k |v_k − v_pid,k| + ω Σ_j ε_j                       (4)–(6), (9)/(13)
    subject to  a_j · v_trans + ε_j ≥ b_j,   ε_j ≥ 0                   soft: peers, fence
                lo_k ≤ (B v_trans)_k ≤ hi_k   for k = 0, 1, 2          hard: (14), (16)–(20)
                lo_3 ≤ ψ̇ ≤ hi_3                                        hard: (14), (16)

B is orthonormal: the world-to-body rotation R(ψ_e)ᵀ on the horizontal axes for attitude
platforms (the tilt box is a box in the body frame), the identity for velocity platforms.
The auxiliary Δv of (5)–(6) and the slacks are the backends' business; every backend is judged
by :meth:`LPProblem.objective` and :meth:`LPProblem.hard_violation` of the v it returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from showctl.records import Active


@dataclass(frozen=True)
class LPProblem:
    """One drone's LP.

    Attributes:
        v_pid: (4,) tracking target (m/s, rad/s).
        omega: slack weight ω.
        box_rot: (3, 3) orthonormal B.
        lo, hi: (4,) hard bounds on [B v_trans, ψ̇].
        box_kind: (4,) :class:`Active` flag reported when that axis' bound binds.
        gated: True when c = 0 in eq. (14) (stale pose): the box is pinned to one point.
        soft_a: (m, 3); soft_b: (m,); soft_kind: (m,) Active.PEER or Active.FENCE;
        soft_ref: (m,) peer id or fence-plane index.
    """

    v_pid: np.ndarray
    omega: float
    box_rot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    box_kind: np.ndarray
    gated: bool
    soft_a: np.ndarray
    soft_b: np.ndarray
    soft_kind: np.ndarray
    soft_ref: np.ndarray

    @property
    def n_soft(self) -> int:
        return int(self.soft_b.size)

    def slacks(self, v: np.ndarray) -> np.ndarray:
        """(m,) the smallest slacks v needs: max(0, b − a·v)."""
        return np.maximum(0.0, self.soft_b - self.soft_a @ np.asarray(v, float)[:3])

    def objective(self, v: np.ndarray) -> float:
        """The LP objective at v with optimal slacks."""
        v = np.asarray(v, float)
        return float(np.abs(v - self.v_pid).sum() + self.omega * self.slacks(v).sum())

    def box_values(self, v: np.ndarray) -> np.ndarray:
        """(4,) [B v_trans, ψ̇]."""
        v = np.asarray(v, float)
        return np.concatenate([self.box_rot @ v[:3], v[3:4]])

    def hard_violation(self, v: np.ndarray) -> float:
        """Largest violation of a hard bound by v (0 when feasible)."""
        bv = self.box_values(v)
        return float(max(0.0, np.max(self.lo - bv), np.max(bv - self.hi)))


@dataclass(frozen=True)
class LPBatch:
    """N drones' LPs, with the soft rows of all drones stacked (rows of drone i in
    ``soft_offsets[i]:soft_offsets[i+1]``).

    Shapes: v_pid (N, 4); box_rot (N, 3, 3); lo, hi, box_kind (N, 4); gated (N,) bool;
    soft_a (R, 3); soft_b, soft_kind, soft_ref (R,); soft_offsets (N+1,).
    """

    v_pid: np.ndarray
    omega: float
    box_rot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    box_kind: np.ndarray
    gated: np.ndarray
    soft_a: np.ndarray
    soft_b: np.ndarray
    soft_kind: np.ndarray
    soft_ref: np.ndarray
    soft_offsets: np.ndarray
    n_candidates: np.ndarray = field(default=None)  # type: ignore[assignment]
    """(N,) soft rows built before exact pruning (for the record and benchmarks)."""
    speed_cap: np.ndarray = field(default=None)  # type: ignore[assignment]
    """(N,) the fastest translational speed the hard box allows."""
    speed_searched: np.ndarray = field(default=None)  # type: ignore[assignment]
    """(N,) the speed the peer search assumed (exact when the optimum is no faster; −1 when the
    sidestep reference was faster than the search, which forces the full search)."""
    warm: np.ndarray = field(default=None)  # type: ignore[assignment]
    """(R,) bool or None: rows a solver may start from (the controller marks the rows that were
    tight at the drone's previous optimum). A hint only: it never changes the optimum."""

    @property
    def n(self) -> int:
        return int(self.v_pid.shape[0])

    def problem(self, i: int) -> LPProblem:
        a, b = self.soft_offsets[i], self.soft_offsets[i + 1]
        return LPProblem(
            v_pid=self.v_pid[i],
            omega=self.omega,
            box_rot=self.box_rot[i],
            lo=self.lo[i],
            hi=self.hi[i],
            box_kind=self.box_kind[i],
            gated=bool(self.gated[i]),
            soft_a=self.soft_a[a:b],
            soft_b=self.soft_b[a:b],
            soft_kind=self.soft_kind[a:b],
            soft_ref=self.soft_ref[a:b],
        )

    def subset(self, index: np.ndarray) -> LPBatch:
        """The LPs of the drones in ``index`` (a new batch)."""
        index = np.asarray(index, dtype=np.int64)
        counts = np.diff(self.soft_offsets)[index]
        starts = np.zeros(index.size, dtype=np.int64)
        np.cumsum(counts[:-1], out=starts[1:])
        total = int(counts.sum())
        rows = np.repeat(self.soft_offsets[index] - starts, counts) + np.arange(total, dtype=np.int64)
        return LPBatch(
            v_pid=self.v_pid[index], omega=self.omega, box_rot=self.box_rot[index],
            lo=self.lo[index], hi=self.hi[index], box_kind=self.box_kind[index],
            gated=self.gated[index], soft_a=self.soft_a[rows], soft_b=self.soft_b[rows],
            soft_kind=self.soft_kind[rows], soft_ref=self.soft_ref[rows],
            soft_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            n_candidates=None if self.n_candidates is None else self.n_candidates[index],
            speed_cap=None if self.speed_cap is None else self.speed_cap[index],
            speed_searched=None if self.speed_searched is None else self.speed_searched[index],
            warm=None if self.warm is None else self.warm[rows],
        )

    def with_drones(self, index: np.ndarray, other: LPBatch) -> LPBatch:
        """This batch with the LPs of drones ``index`` replaced by those of ``other`` (one per index)."""
        index = np.asarray(index, dtype=np.int64)
        n = self.n
        counts = np.diff(self.soft_offsets)
        src_start = self.soft_offsets[:-1].copy()
        src_start[index] = self.soft_a.shape[0] + other.soft_offsets[:-1]
        counts = counts.copy()
        counts[index] = np.diff(other.soft_offsets)
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        rows = np.repeat(src_start - offsets[:-1], counts) + np.arange(offsets[-1], dtype=np.int64)

        def per_drone(name):
            mine, theirs = getattr(self, name), getattr(other, name)
            if mine is None or theirs is None:
                return None
            out = mine.copy()
            out[index] = theirs
            return out

        def per_row(name):
            mine, theirs = getattr(self, name), getattr(other, name)
            if mine is None and theirs is None:
                return None
            if mine is None:
                mine = np.zeros(self.soft_b.size, dtype=theirs.dtype)
            if theirs is None:
                theirs = np.zeros(other.soft_b.size, dtype=mine.dtype)
            return np.concatenate([mine, theirs])[rows]

        return LPBatch(
            v_pid=per_drone("v_pid"), omega=self.omega, box_rot=per_drone("box_rot"), lo=per_drone("lo"),
            hi=per_drone("hi"), box_kind=per_drone("box_kind"), gated=per_drone("gated"),
            soft_a=per_row("soft_a"), soft_b=per_row("soft_b"), soft_kind=per_row("soft_kind"),
            soft_ref=per_row("soft_ref"), soft_offsets=offsets, n_candidates=per_drone("n_candidates"),
            speed_cap=per_drone("speed_cap"), speed_searched=per_drone("speed_searched"), warm=per_row("warm"),
        )


@dataclass
class LPSolution:
    """What a backend returns for one LP.

    Attributes:
        ok: True when the backend proved optimality.
        v: (4,) the optimal v (NaN when not ok).
        objective: objective value reported (recomputed by the controller from v).
        status: backend's status text.
    """

    ok: bool
    v: np.ndarray
    objective: float
    status: str = "optimal"


@dataclass
class BatchSolution:
    """Solutions for a batch: ok (N,), v (N, 4), objective (N,), status texts, solve time per LP."""

    ok: np.ndarray
    v: np.ndarray
    objective: np.ndarray
    status: list[str]
    solve_time_s: np.ndarray


ACTIVE_TOL = 1e-6
"""A constraint counts as active when within this of its bound (m/s or m)."""


def active_flags(problem: LPProblem, v: np.ndarray, tol: float = ACTIVE_TOL) -> int:
    """The :class:`Active` families binding at v."""
    flags = Active.NONE
    if problem.gated:
        flags |= Active.GATE
    bv = problem.box_values(v)
    at = (bv <= problem.lo + tol) | (bv >= problem.hi - tol)
    for k in np.flatnonzero(at):
        flags |= Active(int(problem.box_kind[k]))
    if problem.n_soft:
        tight = problem.soft_a @ np.asarray(v, float)[:3] - problem.soft_b <= tol
        for kind in np.unique(problem.soft_kind[tight]):
            flags |= Active(int(kind))
    return int(flags)
