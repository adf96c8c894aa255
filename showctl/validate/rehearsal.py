"""Closed-loop rehearsal: the paper's tuning method (Section V-C) as a measurement.

Fly the show N times in the simulator with the LP controllers, under a sensor/fault preset and
different seeds; for each run take the worst violation of the controller's d_safe (Δd) and of its
inner fence; over the runs report the worst and the 99th percentile (N ≥ 100), the inflation to
fly with (Δd: d_safe − Δd must stay ≥ the hard minimum separation, so inflation ≥ Δd) and whether
the hard limits held in every run. ``tune_a_max`` finds the largest a_max whose Δd stays under a
bound (the violation grows with a_max: Fig. 9).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from showctl.compiled import CompiledShow

PERCENTILE_MIN_RUNS = 100


@dataclass
class RehearsalRun:
    seed: int
    d_safe_violation_m: float
    inner_fence_excursion_m: float
    min_separation_m: float
    fence_excursion_m: float
    hard_limits_ok: bool
    tracking_max_m: float


@dataclass
class RehearsalResult:
    faults: str
    n_runs: int
    a_max_mps2: tuple[float, float, float]
    d_safe_m: float
    min_separation_m: float
    runs: list[RehearsalRun] = field(default_factory=list)

    def _p99(self, values: list[float]) -> float | None:
        """The 99th percentile, None with too few runs for one to mean anything."""
        return None if len(self.runs) < PERCENTILE_MIN_RUNS else float(np.percentile(values, 99))

    @property
    def worst_d_safe_violation_m(self) -> float:
        return max(r.d_safe_violation_m for r in self.runs)

    @property
    def p99_d_safe_violation_m(self) -> float | None:
        return self._p99([r.d_safe_violation_m for r in self.runs])

    @property
    def worst_inner_fence_m(self) -> float:
        return max(r.inner_fence_excursion_m for r in self.runs)

    @property
    def p99_inner_fence_m(self) -> float | None:
        return self._p99([r.inner_fence_excursion_m for r in self.runs])

    @property
    def recommended_inflation_m(self) -> float:
        """Δd: the worst measured violation of d_safe (Section V-C)."""
        return self.worst_d_safe_violation_m

    @property
    def hard_limits_held(self) -> bool:
        return all(r.hard_limits_ok for r in self.runs)

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "faults": self.faults, "n_runs": self.n_runs, "a_max_mps2": list(self.a_max_mps2),
            "d_safe_m": self.d_safe_m, "min_separation_m": self.min_separation_m,
            "worst_d_safe_violation_m": self.worst_d_safe_violation_m,
            "p99_d_safe_violation_m": self.p99_d_safe_violation_m,
            "worst_inner_fence_excursion_m": self.worst_inner_fence_m,
            "p99_inner_fence_excursion_m": self.p99_inner_fence_m,
            "recommended_inflation_m": self.recommended_inflation_m,
            "hard_limits_held": self.hard_limits_held,
            "runs": [asdict(r) for r in self.runs],
        }


def _one_run(args: tuple[dict, str, int, tuple[float, float, float] | None]) -> RehearsalRun:
    show_dict, faults, seed, a_max = args
    from showctl.runtime.simulation import SimulationConfig, simulate_show

    show = CompiledShow.from_dict(show_dict)
    res = simulate_show(show, SimulationConfig(faults=faults, seed=seed, a_max_mps2=a_max))
    s = res.summary
    return RehearsalRun(seed, float(max(0.0, s.d_safe_violation_m)), float(s.inner_fence_excursion_m),
                        float(s.min_separation_m), float(s.fence_excursion_m), bool(s.hard_limits_ok),
                        float(max(s.tracking_max_m) if s.tracking_max_m else 0.0))


def rehearse(
    show: CompiledShow, n_runs: int, faults: str = "stage", seed: int = 0, processes: int | None = None,
    a_max_mps2: tuple[float, float, float] | None = None, progress: Callable[[], None] | None = None,
) -> RehearsalResult:
    """Fly ``show`` ``n_runs`` times (seeds seed … seed + n − 1) in parallel processes."""
    a = tuple(show.stage.a_max_mps2) if a_max_mps2 is None else tuple(a_max_mps2)
    result = RehearsalResult(faults, n_runs, a, show.stage.d_safe_m, show.stage.min_separation_m)  # type: ignore[arg-type]
    data = show.to_dict()
    jobs = [(data, faults, seed + k, a_max_mps2) for k in range(n_runs)]
    workers = max(1, min(processes or os.cpu_count() or 1, n_runs))
    if workers == 1:
        for job in jobs:
            result.runs.append(_one_run(job))
            if progress:
                progress()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for run in pool.map(_one_run, jobs):
                result.runs.append(run)
                if progress:
                    progress()
    result.runs.sort(key=lambda r: r.seed)
    return result


def tune_a_max(
    show: CompiledShow, bound_m: float, n_runs: int, faults: str = "stage", seed: int = 0,
    candidates: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0), processes: int | None = None,
    progress: Callable[[], None] | None = None,
) -> tuple[float | None, list[tuple[float, float]]]:
    """The largest a_max (same on all axes) among ``candidates`` whose worst Δd ≤ ``bound_m``.

    The candidates are tried in increasing order and the search stops at the first that fails
    (Δd grows with a_max). Returns (best or None, [(a_max, Δd), …]).
    """
    tried: list[tuple[float, float]] = []
    best = None
    for a in sorted(candidates):
        res = rehearse(show, n_runs, faults, seed, processes, (a, a, a), progress)
        tried.append((a, res.worst_d_safe_violation_m))
        if res.worst_d_safe_violation_m <= bound_m and res.hard_limits_held:
            best = a
        else:
            break
    return best, tried
