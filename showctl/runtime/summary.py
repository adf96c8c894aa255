"""Running summary of a closed-loop run: what `simulate` prints and `validate --rehearse` judges."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from showctl.records import LPStatus


@dataclass
class RunSummary:
    """Figures of one run (judged on true positions where known).

    Attributes:
        min_separation_m: smallest distance between any two airborne drones; with its time and pair.
        hard_separation_ok: min_separation_m ≥ the stage's hard minimum separation.
        d_safe_violation_m: worst shortfall below the controller's d_safe (Δd; 0 if never).
        fence_excursion_m: worst distance outside the hard outer fence (0 if never).
        inner_fence_excursion_m: worst distance outside the controller's inner fence.
        tracking_rms_m / tracking_max_m: per drone, |p − p_d| over the show.
        localization_losses: per drone, number of times the pose went stale.
        status_counts: LP status name → number of drone-ticks.
        solve_p50_ms / solve_p99_ms: LP build + solve time per drone per tick.
        realtime_factor: show seconds per wall second.
    """

    drone_names: list[str]
    ticks: int = 0
    duration_s: float = 0.0
    min_separation_m: float = float("inf")
    min_separation_t_s: float = float("nan")
    min_separation_pair: tuple[str, str] | None = None
    min_separation_limit_m: float = 0.0
    d_safe_m: float = 0.0
    d_safe_violation_m: float = 0.0
    fence_excursion_m: float = 0.0
    fence_excursion_t_s: float = float("nan")
    fence_excursion_drone: str | None = None
    inner_fence_excursion_m: float = 0.0
    tracking_rms_m: list[float] = field(default_factory=list)
    tracking_max_m: list[float] = field(default_factory=list)
    localization_losses: list[int] = field(default_factory=list)
    status_counts: dict[str, int] = field(default_factory=dict)
    solve_p50_ms: float = float("nan")
    solve_p99_ms: float = float("nan")
    solve_max_ms: float = float("nan")
    deadline_misses: int = 0
    realtime_factor: float = float("nan")
    wall_s: float = float("nan")
    landed: int = 0
    events: int = 0
    max_height_m: list[float] = field(default_factory=list)
    """Per drone, the greatest height above the ground it reached (judged pose): a drone that
    never left the ground did not fly the show."""
    tracking_limit_m: float = float("nan")
    """The stage's tracking bound the verdict judges ``tracking_max_m`` against."""
    max_late_tick_share: float = float("nan")
    """The stage's bound on the share of late ticks (``Stage.max_late_tick_share``; NaN: the
    verdict's default)."""

    @property
    def hard_separation_ok(self) -> bool:
        return self.min_separation_m >= self.min_separation_limit_m

    @property
    def fence_ok(self) -> bool:
        return self.fence_excursion_m <= 0.0

    @property
    def hard_limits_ok(self) -> bool:
        """Neither hard limit broken (min separation, outer fence); d_safe is the controller's aim."""
        return self.hard_separation_ok and self.fence_ok

    def as_dict(self) -> dict:
        d = asdict(self)
        d["hard_separation_ok"] = self.hard_separation_ok
        d["fence_ok"] = self.fence_ok
        d["hard_limits_ok"] = self.hard_limits_ok
        for k, v in list(d.items()):
            if isinstance(v, float) and not np.isfinite(v):
                d[k] = None
        return d


class SummaryAccumulator:
    """Accumulates a :class:`RunSummary` tick by tick, in O(N) memory per tick."""

    def __init__(self, drone_names: list[str], min_sep_m: float, d_safe_m: float) -> None:
        n = len(drone_names)
        self.s = RunSummary(drone_names=list(drone_names), min_separation_limit_m=min_sep_m, d_safe_m=d_safe_m)
        self._sq = np.zeros(n)
        self._count = np.zeros(n)
        self._max = np.zeros(n)
        self._losses = np.zeros(n, dtype=np.int64)
        self._status = np.zeros(len(LPStatus), dtype=np.int64)
        self._solve: list[np.ndarray] = []
        self._height = np.full(n, -np.inf)

    def add(self, t_s: float, pair_min: tuple[float, int, int] | None, tracking_m: np.ndarray,
            tracked: np.ndarray, fence_out_m: np.ndarray, inner_out_m: np.ndarray,
            status: np.ndarray, solve_s: np.ndarray, lost_now: np.ndarray, deadline_missed: bool,
            height_m: np.ndarray | None = None) -> None:
        s = self.s
        s.ticks += 1
        s.duration_s = t_s
        if pair_min is not None and pair_min[0] < s.min_separation_m:
            s.min_separation_m = pair_min[0]
            s.min_separation_t_s = t_s
            s.min_separation_pair = (s.drone_names[pair_min[1]], s.drone_names[pair_min[2]])
        if pair_min is not None:
            s.d_safe_violation_m = max(s.d_safe_violation_m, s.d_safe_m - pair_min[0])
        tr = np.where(tracked & np.isfinite(tracking_m), tracking_m, 0.0)
        self._sq += tr**2
        self._count += tracked
        self._max = np.maximum(self._max, tr)
        if fence_out_m.size and np.max(fence_out_m) > s.fence_excursion_m:
            k = int(np.argmax(fence_out_m))
            s.fence_excursion_m = float(fence_out_m[k])
            s.fence_excursion_t_s = t_s
            s.fence_excursion_drone = s.drone_names[k]
        if inner_out_m.size:
            s.inner_fence_excursion_m = max(s.inner_fence_excursion_m, float(np.max(inner_out_m)))
        self._status += np.bincount(status, minlength=len(LPStatus))[: len(LPStatus)]
        run = status != int(LPStatus.NOT_RUN)
        if run.any():
            self._solve.append(solve_s[run].astype(np.float32))
        self._losses += lost_now
        if height_m is not None:
            self._height = np.fmax(self._height, height_m)
        s.deadline_misses += int(deadline_missed)

    def finish(self, wall_s: float, landed: int, events: int) -> RunSummary:
        s = self.s
        s.tracking_rms_m = np.sqrt(self._sq / np.maximum(self._count, 1)).tolist()
        s.tracking_max_m = self._max.tolist()
        s.max_height_m = np.where(np.isfinite(self._height), self._height, np.nan).tolist()
        s.localization_losses = self._losses.tolist()
        s.status_counts = {LPStatus(i).name: int(c) for i, c in enumerate(self._status) if c}
        if self._solve:
            allt = np.concatenate(self._solve) * 1e3
            s.solve_p50_ms = float(np.percentile(allt, 50))
            s.solve_p99_ms = float(np.percentile(allt, 99))
            s.solve_max_ms = float(allt.max())
        if s.min_separation_m == float("inf"):
            pass  # a single drone has no pair: the limit holds trivially
        s.wall_s = wall_s
        s.realtime_factor = s.duration_s / wall_s if wall_s > 0 else float("nan")
        s.landed = landed
        s.events = events
        return s


def closest_pair(pos_m: np.ndarray) -> tuple[np.ndarray, tuple[float, int, int] | None]:
    """Each drone's nearest-neighbour distance (N,) m and the closest pair (distance, i, j), i < j,
    of positions (N, 3) m; rows that are not finite take no part (inf, and no pair without two)."""
    pos = np.asarray(pos_m, dtype=float)
    n = pos.shape[0]
    nearest = np.full(n, np.inf)
    ok = np.flatnonzero(np.isfinite(pos).all(axis=1))
    if ok.size < 2:
        return nearest, None
    from scipy.spatial import cKDTree

    d, j = cKDTree(pos[ok]).query(pos[ok], k=2)
    nearest[ok] = d[:, 1]
    k = int(np.argmin(d[:, 1]))
    a, b = int(ok[k]), int(ok[j[k, 1]])
    return nearest, (float(d[k, 1]), min(a, b), max(a, b))
