"""The backend interface, the registry, and the standard form every general LP solver takes."""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from showctl.control.problem import BatchSolution, LPBatch, LPProblem, LPSolution
from showctl.errors import BackendNotFound

INF = np.inf


class Backend(ABC):
    """Solves the per-drone LPs. Backends that solve one LP at a time implement :meth:`solve`;
    batched backends override :meth:`solve_batch` and set ``batched = True`` (benchmarks then
    report the batch's time divided by its LPs)."""

    name: str = "?"
    batched: bool = False

    @abstractmethod
    def solve(self, problem: LPProblem) -> LPSolution:
        """Solve one LP. Must not raise for a well-formed problem; failures are ``ok=False``."""

    def solve_batch(self, batch: LPBatch) -> BatchSolution:
        n = batch.n
        ok = np.zeros(n, dtype=bool)
        v = np.full((n, 4), np.nan)
        obj = np.full(n, np.nan)
        status: list[str] = []
        times = np.zeros(n)
        for i in range(n):
            t0 = time.perf_counter()
            try:
                sol = self.solve(batch.problem(i))
            except Exception as exc:  # a backend bug must never take the drone down
                sol = LPSolution(False, np.full(4, np.nan), np.nan, f"error: {exc}")
            times[i] = time.perf_counter() - t0
            ok[i], v[i], obj[i] = sol.ok, sol.v, sol.objective
            status.append(sol.status)
        return BatchSolution(ok, v, obj, status, times)


@dataclass(frozen=True)
class StandardForm:
    """min c·x s.t. row_lo ≤ A x ≤ row_hi, col_lo ≤ x ≤ col_hi, with A row-wise (CSR arrays).

    Columns: v (4), t (4) for |v − v_pid| (5)–(6), ε (m). Rows: 4 of v − t ≤ v_pid, 4 of
    v + t ≥ v_pid, 2 of the body-frame box (B v)_0,1, m soft rows a·v + ε ≥ b.
    """

    c: np.ndarray
    col_lo: np.ndarray
    col_hi: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray

    @property
    def n_col(self) -> int:
        return self.c.size

    @property
    def n_row(self) -> int:
        return self.row_lo.size

    def dense(self) -> np.ndarray:
        a = np.zeros((self.n_row, self.n_col))
        for r in range(self.n_row):
            s, e = self.indptr[r], self.indptr[r + 1]
            a[r, self.indices[s:e]] = self.data[s:e]
        return a


def standard_form(p: LPProblem) -> StandardForm:
    """The LP of one drone in the row-wise standard form general solvers take."""
    m = p.n_soft
    n_col = 8 + m
    c = np.concatenate([np.zeros(4), np.ones(4), np.full(m, p.omega)])
    col_lo = np.concatenate([[-INF, -INF, p.lo[2], p.lo[3]], np.zeros(4 + m)])
    col_hi = np.concatenate([[INF, INF, p.hi[2], p.hi[3]], np.full(4 + m, INF)])
    k = np.arange(4)
    # rows 0–3: v_k − t_k; rows 4–7: v_k + t_k; rows 8–9: B_0,1 · v_h; rows 10..: a·v + ε
    idx_l1 = np.stack([k, 4 + k], axis=1)
    data_l1_minus = np.tile([1.0, -1.0], (4, 1))
    data_l1_plus = np.ones((4, 2))
    idx_box = np.tile([0, 1], (2, 1))
    data_box = p.box_rot[:2, :2]
    idx_soft = np.concatenate(
        [np.tile([0, 1, 2], (m, 1)), (8 + np.arange(m))[:, None]], axis=1
    )
    data_soft = np.concatenate([p.soft_a, np.ones((m, 1))], axis=1)
    indices = np.concatenate(
        [idx_l1.ravel(), idx_l1.ravel(), idx_box.ravel(), idx_soft.ravel()]
    ).astype(np.int32)
    data = np.concatenate(
        [data_l1_minus.ravel(), data_l1_plus.ravel(), data_box.ravel(), data_soft.ravel()]
    )
    lengths = np.concatenate([np.full(10, 2), np.full(m, 4)])
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    row_lo = np.concatenate([np.full(4, -INF), p.v_pid, p.lo[:2], p.soft_b])
    row_hi = np.concatenate([p.v_pid, np.full(4, INF), p.hi[:2], np.full(m, INF)])
    return StandardForm(c, col_lo, col_hi, row_lo, row_hi, indptr, indices, data)


# --- registry -----------------------------------------------------------------------------

@dataclass(frozen=True)
class BackendSpec:
    module: str
    cls: str
    requires: str | None
    install_hint: str
    description: str


BACKENDS: dict[str, BackendSpec] = {
    "highs": BackendSpec("showctl.control.backends.highs", "HighsBackend", "highspy",
                         "pip install highspy", "HiGHS dual simplex through highspy, one reused model"),
    "scipy": BackendSpec("showctl.control.backends.scipy_lp", "ScipyBackend", "scipy",
                         "pip install scipy", "scipy.optimize.linprog(method='highs'), the reference"),
    "vertex": BackendSpec("showctl.control.backends.vertex", "VertexBackend", None,
                          "", "exact vertex enumeration for this LP's 3-D structure, batched over drones"),
    "clp": BackendSpec("showctl.control.backends.clp", "ClpBackend", "cylp",
                       "pip install 'showctl[clp]'  (cylp, the paper's open-source solver CLP)",
                       "COIN-OR CLP dual simplex through cylp"),
}
"""Known backends by name (more register themselves by adding an entry)."""


def register_backend(name: str, spec: BackendSpec) -> None:
    BACKENDS[name] = spec


def get_backend(name: str, **options) -> Backend:
    """A new backend instance by name.

    Raises:
        BackendNotFound: unknown name, or its package is not installed (with the install hint).
    """
    spec = BACKENDS.get(name)
    if spec is None:
        raise BackendNotFound(f"unknown LP backend {name!r}", hint=f"choose one of: {', '.join(sorted(BACKENDS))}")
    if spec.requires is not None:
        try:
            importlib.import_module(spec.requires)
        except ImportError:
            raise BackendNotFound(
                f"LP backend {name!r} needs the package {spec.requires!r}, which is not installed",
                hint=spec.install_hint,
            ) from None
    module = importlib.import_module(spec.module)
    return getattr(module, spec.cls)(**options)


def available_backends() -> list[str]:
    """Names of the backends whose packages are installed."""
    out = []
    for name, spec in BACKENDS.items():
        if spec.requires is None:
            out.append(name)
            continue
        try:
            importlib.import_module(spec.requires)
            out.append(name)
        except ImportError:
            pass
    return out
