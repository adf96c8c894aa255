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
    """One flown rehearsal run (metres; the worst over the run)."""

    seed: int
    d_safe_violation_m: float
    """How far below the controller's d_safe the closest pair came (0 when never)."""
    inner_fence_excursion_m: float
    min_separation_m: float
    """The closest any pair came."""
    fence_excursion_m: float
    hard_limits_ok: bool
    tracking_max_m: float
    """The largest tracking error of any drone."""


@dataclass
class FailedRun:
    """A rehearsal run that could not be flown: it counts as not rehearsed, never as a pass."""

    seed: int
    error: str
    """``ErrorType: message``."""


@dataclass
class RehearsalResult:
    """The runs of one rehearsal; figures are over the flown runs (None when none flew)."""

    faults: str
    n_runs: int
    a_max_mps2: tuple[float, float, float]
    d_safe_m: float
    min_separation_m: float
    runs: list[RehearsalRun] = field(default_factory=list)
    failed: list[FailedRun] = field(default_factory=list)
    seed: int = 0
    """First seed (runs use seed … seed + n_runs − 1)."""
    tracking_limit_m: float | None = None
    """The stage's tracking bound the worst tracking error is compared with."""

    def _p99(self, values: list[float]) -> float | None:
        """The 99th percentile, None with too few runs for one to mean anything."""
        return None if len(self.runs) < PERCENTILE_MIN_RUNS else float(np.percentile(values, 99))

    def _worst(self, values: list[float], pick: Callable[[list[float]], float] = max) -> float | None:
        return pick(values) if values else None

    @property
    def n_flown(self) -> int:
        return len(self.runs)

    @property
    def complete(self) -> bool:
        """Every run was flown."""
        return not self.failed and len(self.runs) == self.n_runs

    @property
    def worst_d_safe_violation_m(self) -> float | None:
        return self._worst([r.d_safe_violation_m for r in self.runs])

    @property
    def p99_d_safe_violation_m(self) -> float | None:
        return self._p99([r.d_safe_violation_m for r in self.runs])

    @property
    def worst_inner_fence_m(self) -> float | None:
        return self._worst([r.inner_fence_excursion_m for r in self.runs])

    @property
    def p99_inner_fence_m(self) -> float | None:
        return self._p99([r.inner_fence_excursion_m for r in self.runs])

    @property
    def worst_min_separation_m(self) -> float | None:
        """The closest any pair came in any flown run."""
        return self._worst([r.min_separation_m for r in self.runs], min)

    @property
    def worst_tracking_m(self) -> float | None:
        """The largest tracking error of any drone in any flown run."""
        return self._worst([r.tracking_max_m for r in self.runs])

    @property
    def recommended_inflation_m(self) -> float | None:
        """Δd: the worst measured violation of d_safe (Section V-C)."""
        return self.worst_d_safe_violation_m

    @property
    def hard_limits_held(self) -> bool:
        """The hard limits held in every flown run (see :attr:`complete` for the others)."""
        return all(r.hard_limits_ok for r in self.runs)

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "faults": self.faults, "n_runs": self.n_runs, "n_flown": self.n_flown, "seed": self.seed,
            "a_max_mps2": list(self.a_max_mps2),
            "d_safe_m": self.d_safe_m, "min_separation_m": self.min_separation_m,
            "tracking_limit_m": self.tracking_limit_m,
            "worst_d_safe_violation_m": self.worst_d_safe_violation_m,
            "p99_d_safe_violation_m": self.p99_d_safe_violation_m,
            "worst_inner_fence_excursion_m": self.worst_inner_fence_m,
            "p99_inner_fence_excursion_m": self.p99_inner_fence_m,
            "worst_min_separation_m": self.worst_min_separation_m,
            "worst_tracking_m": self.worst_tracking_m,
            "recommended_inflation_m": self.recommended_inflation_m,
            "hard_limits_held": self.hard_limits_held,
            "complete": self.complete,
            "runs": [asdict(r) for r in self.runs],
            "failed": [asdict(r) for r in self.failed],
        }


def _fly(args: tuple[dict, str, int, tuple[float, float, float] | None]) -> RehearsalRun | FailedRun:
    """One run; an error while flying it is returned as a :class:`FailedRun` (reported, not raised),
    so that one run that cannot fly neither hides the others nor passes."""
    try:
        return _one_run(args)
    except Exception as exc:  # noqa: BLE001 - any failure is a run not flown, shown with its type
        return FailedRun(args[2], f"{type(exc).__name__}: {exc}")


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
    """Fly ``show`` ``n_runs`` times (seeds seed … seed + n − 1) in parallel processes.

    ``progress`` is called once per finished run (flown or failed). A run that raises is kept in
    ``RehearsalResult.failed``.
    """
    a = tuple(show.stage.a_max_mps2) if a_max_mps2 is None else tuple(a_max_mps2)
    result = RehearsalResult(faults, n_runs, a, show.stage.d_safe_m, show.stage.min_separation_m,  # type: ignore[arg-type]
                             seed=seed, tracking_limit_m=show.stage.tracking_limit_m)
    data = show.to_dict()
    jobs = [(data, faults, seed + k, a_max_mps2) for k in range(n_runs)]
    workers = max(1, min(processes or os.cpu_count() or 1, n_runs))

    def keep(run: RehearsalRun | FailedRun) -> None:
        (result.failed if isinstance(run, FailedRun) else result.runs).append(run)  # type: ignore[arg-type]
        if progress:
            progress()

    if workers == 1:
        for job in jobs:
            keep(_fly(job))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for run in pool.map(_fly, jobs):
                keep(run)
    result.runs.sort(key=lambda r: r.seed)
    result.failed.sort(key=lambda r: r.seed)
    return result


def tune_a_max(
    show: CompiledShow, bound_m: float, n_runs: int, faults: str = "stage", seed: int = 0,
    candidates: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0), processes: int | None = None,
    progress_for: Callable[[float], Callable[[], None] | None] | None = None,
) -> tuple[float | None, list[tuple[float, float | None]]]:
    """The largest a_max (same on all axes) among ``candidates`` whose worst Δd ≤ ``bound_m``.

    The candidates are tried in increasing order and the search stops at the first that fails
    (Δd grows with a_max); a candidate with a run that could not fly fails. ``progress_for(a)`` is
    called before each candidate's rehearsal and returns its per-run callback (one progress bar
    per rehearsal). Returns (best or None, [(a_max, Δd or None), …]).
    """
    tried: list[tuple[float, float | None]] = []
    best = None
    for a in sorted(candidates):
        tick = progress_for(a) if progress_for else None
        res = rehearse(show, n_runs, faults, seed, processes, (a, a, a), tick)
        d = res.worst_d_safe_violation_m
        tried.append((a, d))
        if res.complete and d is not None and d <= bound_m and res.hard_limits_held:
            best = a
        else:
            break
    return best, tried
