"""Post-show analysis: pure functions from a :class:`~showctl.flightlog.FlightLog` to numbers.

Positions judged are the true positions where the log has them (simulation) and the estimated
ones otherwise (flight), per drone and tick; ``RunAnalysis.position_source`` says which. Like the
log, the judgement is at the logged ticks (40 Hz): between ticks two drones approaching at a
relative speed v can be up to v·Δt/2 closer than the closer of the two samples (5 cm at 4 m/s).

Verdict: **clear** when the minimum pairwise distance is at least ``stage.min_separation_m``, no
drone is outside the outer fence, the run itself logged no hard violation event, every drone
tracked within the stage's bound (``Stage.tracking_limit_m``) and no more than the stage's share of
ticks ran late (``Stage.max_late_tick_share``); else **violated**, each reason with its figure, the
bound and by how much; **no data** for a log without ticks; **incomplete** when nothing was violated in what
the log holds but part of it is missing (cut or damaged): a failing verdict, since the missing
ticks were not judged.

Beside it, **flown** (``showctl/runtime/verdict.py``, the verdict fly and simulate print): every
drone left the ground, tracked within the stage's tracking bound, held the hard limits, and ended
landed, none lost or released.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from showctl.flightlog.merge import span_text
from showctl.flightlog.reader import FlightLog
from showctl.records import Active, DroneMode, Event, EventKind, LPStatus

VERDICT_CLEAR = "clear"
VERDICT_VIOLATED = "violated"
VERDICT_NO_DATA = "no data"
VERDICT_INCOMPLETE = "incomplete"

DEFAULT_DEADLINE_S = 0.025
"""One control period at 40 Hz (the paper's rate, Sec. V-E: an LP must solve in < 25 ms)."""

ACTIVE_FLAGS: tuple[Active, ...] = (Active.PEER, Active.FENCE, Active.TILT, Active.LIMIT, Active.GATE, Active.AVOID)

SAFETY_EVENT_KINDS = frozenset({
    EventKind.SEPARATION_VIOLATION, EventKind.D_SAFE_VIOLATION, EventKind.FENCE_VIOLATION,
    EventKind.INNER_FENCE_VIOLATION, EventKind.LOCALIZATION_LOST, EventKind.FALLBACK,
    EventKind.DEADLINE_MISS, EventKind.LINK_LOST, EventKind.OPERATOR, EventKind.SECURITY,
})
"""Event kinds listed in the report's safety table."""

HARD_VIOLATION_KINDS = frozenset({EventKind.SEPARATION_VIOLATION, EventKind.FENCE_VIOLATION})

GROUND_TOLERANCE_M = 0.05
"""A drone this close to the ground is on it (the fence floor is not judged). Chosen: a landed
drone's estimate sits a few cm off the floor."""

_BRUTE_FORCE_MAX_DRONES = 64
"""Up to this many drones all pairs are compared vectorized; above, a k-d tree per tick."""


@dataclass(frozen=True)
class Interval:
    """A stretch of ticks where something held.

    Attributes:
        start_s / end_s: show times of the first and last tick in the stretch.
        drones: drone indices involved (the pair or drone at the worst tick).
        worst: the worst value in the stretch (a distance, m), NaN when none applies.
        worst_s: show time of the worst value.
    """

    start_s: float
    end_s: float
    drones: tuple[int, ...] = ()
    worst: float = float("nan")
    worst_s: float = float("nan")

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class SeparationResult:
    """Minimum pairwise distance over the run.

    Attributes:
        min_m: smallest distance between any two drones at any tick (NaN with < 2 drones).
        t_s: when. tick_index: index into the log's arrays. drones: the pair (i, j).
        per_tick_m: (T,) minimum pairwise distance at every tick (NaN when < 2 positions).
        per_tick_pair: (T, 2) the pair at that minimum (−1 when none).
        below_min_separation: stretches with the minimum below ``min_separation_m``.
        below_d_safe: stretches below the controller's ``d_safe_m`` (expected up to Δd).
        closest_pairs: up to 10 distinct pairs by closest approach: (i, j, min_m, t_s).
    """

    min_m: float
    t_s: float
    tick_index: int
    drones: tuple[int, int]
    per_tick_m: np.ndarray
    per_tick_pair: np.ndarray
    below_min_separation: list[Interval]
    below_d_safe: list[Interval]
    closest_pairs: list[tuple[int, int, float, float]]


@dataclass(frozen=True)
class FenceResult:
    """Signed distance to the outer fence (positive inside), worst drone per tick.

    Attributes:
        min_m: smallest signed distance of any drone at any tick (negative: outside).
        t_s, drone: when and who.
        per_tick_m: (T,) the worst drone's signed distance at each tick.
        per_tick_drone: (T,) that drone (−1 when no position).
        inner_per_tick_m: (T,) the same against the inner (controller's) fence.
        outside: stretches with a drone outside the outer fence (worst = deepest excursion, m).
    """

    min_m: float
    t_s: float
    drone: int
    per_tick_m: np.ndarray
    per_tick_drone: np.ndarray
    inner_per_tick_m: np.ndarray
    outside: list[Interval]
    face: str = ""
    """The face of the closest approach (``x_min`` … ``z_max``; ``z_min`` is the floor), "" when none."""


@dataclass(frozen=True)
class TrackingResult:
    """Distance between flown and desired position per drone, m.

    Attributes:
        rms_m / max_m: (N,) over the ticks where both are known (NaN when never).
        max_t_s: (N,) when each drone's maximum happened.
    """

    rms_m: np.ndarray
    max_m: np.ndarray
    max_t_s: np.ndarray


@dataclass(frozen=True)
class SolveTimeResult:
    """LP build-and-solve wall time over all (tick, drone) where a controller ran.

    Attributes:
        samples_s: (K,) the solve times.
        p50_s / p99_s / max_s / mean_s: their distribution (NaN when K = 0).
        deadline_s: the control period the LP must finish within.
        n_over_deadline: solves slower than the deadline.
        n_tick_deadline_misses: ticks the runner flagged as finished late.
    """

    samples_s: np.ndarray
    p50_s: float
    p99_s: float
    max_s: float
    mean_s: float
    deadline_s: float
    n_over_deadline: int
    n_tick_deadline_misses: int


@dataclass(frozen=True)
class LocalizationResult:
    """Localization per drone.

    Attributes:
        share_localized: (N,) share of ticks with a fresh pose.
        losses: stretches without a fresh pose, one drone each (worst = longest pose age, s).
    """

    share_localized: np.ndarray
    losses: list[Interval]


@dataclass(frozen=True)
class ActivityResult:
    """Share of the ticks a drone's LP ran with each constraint family active.

    Attributes:
        flags: the families (columns).
        share: (N, F) shares in [0, 1] (NaN for a drone whose LP never ran).
        ticks_run: (N,) ticks each drone's LP ran.
    """

    flags: tuple[str, ...]
    share: np.ndarray
    ticks_run: np.ndarray


@dataclass(frozen=True)
class Landing:
    """How one drone's flight ended.

    Attributes:
        drone: its index.
        state: ``landed`` (flew, ended on the ground), ``never flew``, ``in the air`` (the log
            ends with it flying), ``lost``, ``stopped`` (motors cut), ``released`` (its autopilot
            took over), ``no data``.
        t_s: show time of the touch-down (NaN unless landed).
        xy_m: (x, y) where it came down, ENU m (NaN unless landed).
        cause: what started its descent: ``end of the show``, or the message of the last event
            about it (or everyone) before it began (an operator's land, a lost conductor, ...).
    """

    drone: int
    state: str
    t_s: float
    xy_m: tuple[float, float]
    cause: str


def landings(t_s: np.ndarray, pos: np.ndarray, mode: np.ndarray, events: list[Event], ground_z_m: float,
             show_end_s: float) -> list[Landing]:
    """Each drone's end of flight from its modes and positions.

    Args:
        t_s: (T,) show times, s.
        pos: (T, N, 3) judged positions, ENU m (NaN where unknown).
        mode: (T, N) ``DroneMode`` values.
        events: the run's events (for the cause of each descent).
        ground_z_m: the stage's ground height, m.
        show_end_s: the show's last choreographed time, s (a descent from then on is its end).
    """
    T, N = mode.shape if mode.ndim == 2 else (0, 0)
    out: list[Landing] = []
    nan_xy = (math.nan, math.nan)
    down_modes = [int(DroneMode.LANDED), int(DroneMode.GROUND)]
    named = {int(DroneMode.LOST): "lost", int(DroneMode.STOPPED): "stopped", int(DroneMode.RELEASED): "released"}
    for i in range(N):
        z = pos[:, i, 2] - ground_z_m
        known = np.isfinite(z)
        if not known.any():
            out.append(Landing(i, "no data", math.nan, nan_xy, ""))
            continue
        last = int(np.flatnonzero(known)[-1])
        m_last = int(mode[last, i])
        flew = bool(np.nanmax(z) > 0.3)
        if m_last in named:
            out.append(Landing(i, named[m_last], math.nan, nan_xy, ""))
            continue
        if not (m_last in down_modes and z[last] < 0.3):
            out.append(Landing(i, "in the air" if flew else "never flew", math.nan, nan_xy, ""))
            continue
        if not flew:
            out.append(Landing(i, "never flew", math.nan, nan_xy, ""))
            continue
        # the touch-down: the first tick of the final stretch on the ground in a down mode
        on = np.isin(mode[: last + 1, i], down_modes) & (z[: last + 1] < 0.3)
        k = last
        while k > 0 and on[k - 1]:
            k -= 1
        # the descent began at the last tick before the touch-down not in LANDING (or the ground)
        j = k
        while j > 0 and int(mode[j - 1, i]) == int(DroneMode.LANDING):
            j -= 1
        t_desc = float(t_s[j])
        cause = "end of the show" if t_desc >= show_end_s - 0.5 else ""
        if not cause:
            relevant = [e for e in events if e.t_s <= t_desc + 1e-6 and (not e.drones or i in e.drones)
                        and (e.kind in (EventKind.OPERATOR, EventKind.LINK_LOST, EventKind.LOCALIZATION_LOST)
                             or (e.kind == EventKind.INFO and "land" in e.message))]
            # the chain that led to it: the last such event and those just before it (a silent
            # conductor, then the agent's own land), oldest first
            if relevant:
                t_last = relevant[-1].t_s
                chain = list(dict.fromkeys(e.message for e in relevant if e.t_s >= t_last - 0.5))
                cause = "; ".join(chain)
            else:
                cause = "a descent before the show's end"
        out.append(Landing(i, "landed", float(t_s[k]), (float(pos[k, i, 0]), float(pos[k, i, 1])), cause))
    return out


@dataclass(frozen=True)
class EventGroup:
    """The events of one kind about the same drones (a drone, a pair, or the fleet).

    Attributes:
        drones: the drones the events name (``()``: the fleet, e.g. a late control tick).
        kind: what happened.
        count: how many times.
        first_s / last_s: show times of the first and the last.
        value_min / value_max: the range of the events' values (a distance, a delay; NaN when none).
        limit: the first event's limit (NaN when none).
        message: the first event's message.
    """

    drones: tuple[int, ...]
    kind: EventKind
    count: int
    first_s: float
    last_s: float
    value_min: float
    value_max: float
    limit: float
    message: str


def event_groups(events: list[Event]) -> list[EventGroup]:
    """Events grouped by the drones they name and their kind: the fleet's first, then drone by
    drone (by index; a pair after its first drone's own), kinds in their enum order."""
    groups: dict[tuple[tuple[int, ...], EventKind], list[Event]] = {}
    for e in sorted(events, key=lambda e: e.t_s):
        groups.setdefault((tuple(e.drones), e.kind), []).append(e)
    out = []
    for (drones, kind), evs in groups.items():
        vals = np.array([e.value for e in evs], dtype=float)
        ok = vals[np.isfinite(vals)]
        out.append(EventGroup(drones, kind, len(evs), evs[0].t_s, evs[-1].t_s,
                              float(ok.min()) if ok.size else math.nan, float(ok.max()) if ok.size else math.nan,
                              float(evs[0].limit), evs[0].message))
    out.sort(key=lambda g: (len(g.drones) > 0, g.drones, int(g.kind)))
    return out


@dataclass(frozen=True)
class RunAnalysis:
    """Everything the report says about one run."""

    path: str
    show_name: str
    show_hash: str
    drone_names: tuple[str, ...]
    n_ticks: int
    start_s: float
    end_s: float
    truncated: bool
    truncation_reason: str
    n_skipped_messages: int
    position_source: str
    min_separation_m: float
    d_safe_m: float
    verdict: str
    verdict_reasons: list[str]
    notes: list[str]
    separation: SeparationResult
    fence: FenceResult
    tracking: TrackingResult
    solve: SolveTimeResult
    localization: LocalizationResult
    activity: ActivityResult
    status_counts: dict[str, int]
    fallbacks_per_drone: np.ndarray
    events: list[Event]
    safety_events: list[Event]
    t_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    positions_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0, 3)))
    desired_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0, 3)))
    localized: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0), dtype=bool))
    fence_box_m: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    inner_box_m: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    music_bpm: float | None = None
    _music: Any = field(repr=False, default=None)
    flown: bool = False
    flown_reasons: list[str] = field(default_factory=list)
    missing_s: list[tuple[float, float]] = field(default_factory=list)
    """Show-time ranges (after_s, before_s) whose ticks are missing from the log (``-inf`` /
    ``inf`` for a range open at the start / end); empty when the log is whole."""
    landings: list[Landing] = field(default_factory=list)
    """How each drone's flight ended (N)."""
    parts: list[Any] = field(default_factory=list)
    """The source logs of a flight read from several (a conductor's and its agents':
    :class:`~showctl.flightlog.merge.LogPart`); empty for one log."""
    tracking_limit_m: float = math.nan
    """The stage's tracking bound (``Stage.tracking_limit_m``) the verdict judged, m."""
    max_late_tick_share: float = math.nan
    """The stage's bound on the share of late ticks (``Stage.max_late_tick_share``)."""

    @property
    def fence_margin_m(self) -> float:
        """How far the controller's inner fence lies inside the outer one, m (NaN when unknown)."""
        if not (self.fence_box_m and self.inner_box_m):
            return math.nan
        return float(self.inner_box_m[0][0] - self.fence_box_m[0][0])

    @property
    def late_tick_share(self) -> float:
        """Ticks that finished after their deadline, as a share of the logged ticks (NaN: none logged)."""
        return self.solve.n_tick_deadline_misses / self.n_ticks if self.n_ticks else math.nan

    @property
    def n_drones(self) -> int:
        return len(self.drone_names)

    @property
    def event_groups(self) -> list[EventGroup]:
        """The safety events grouped by drone and kind (:func:`event_groups`)."""
        return event_groups(self.safety_events)

    @property
    def is_clear(self) -> bool:
        return self.verdict == VERDICT_CLEAR

    def name(self, i: int) -> str:
        """A drone's name from its index."""
        return self.drone_names[i] if 0 <= i < len(self.drone_names) else f"#{i}"

    def when(self, t_s: float) -> str:
        """Show time as text: seconds, with bar:beat when the show has music."""
        if not math.isfinite(t_s):
            return "—"
        if self._music is not None:
            return f"{t_s:.2f} s ({self._music.format(t_s)})"
        return f"{t_s:.2f} s"

    def to_json_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (per-drone tables included, per-tick series left out)."""
        sep, fen, trk, sol = self.separation, self.fence, self.tracking, self.solve
        names = self.drone_names

        def pair(p: tuple[int, ...]) -> list[str]:
            return [self.name(i) for i in p]

        def interval(iv: Interval) -> dict[str, Any]:
            return {"start_s": iv.start_s, "end_s": iv.end_s, "drones": pair(iv.drones),
                    "worst": _num(iv.worst), "worst_s": _num(iv.worst_s)}

        return {
            "log": {"path": self.path, "show": self.show_name, "show_hash": self.show_hash,
                    "n_drones": self.n_drones, "n_ticks": self.n_ticks, "start_s": _num(self.start_s),
                    "end_s": _num(self.end_s), "truncated": self.truncated,
                    "truncation_reason": self.truncation_reason, "skipped_messages": self.n_skipped_messages,
                    "missing_s": [[_num(a), _num(b)] for a, b in self.missing_s],
                    "position_source": self.position_source},
            "verdict": self.verdict,
            "verdict_reasons": list(self.verdict_reasons),
            "flown": self.flown,
            "flown_reasons": list(self.flown_reasons),
            "notes": list(self.notes),
            "limits": {"min_separation_m": self.min_separation_m, "d_safe_m": self.d_safe_m,
                       "deadline_s": sol.deadline_s, "tracking_limit_m": _num(self.tracking_limit_m),
                       "max_late_tick_share": _num(self.max_late_tick_share)},
            "separation": {"min_m": _num(sep.min_m), "t_s": _num(sep.t_s), "drones": pair(sep.drones),
                           "below_min_separation": [interval(i) for i in sep.below_min_separation],
                           "below_d_safe": [interval(i) for i in sep.below_d_safe],
                           "closest_pairs": [{"drones": pair((i, j)), "min_m": _num(d), "t_s": _num(t)}
                                             for i, j, d, t in sep.closest_pairs]},
            "fence": {"min_m": _num(fen.min_m), "t_s": _num(fen.t_s), "face": fen.face or None,
                      "drone": self.name(fen.drone) if fen.drone >= 0 else None,
                      "outside": [interval(i) for i in fen.outside]},
            "tracking": {"rms_m": _nums(trk.rms_m), "max_m": _nums(trk.max_m), "max_t_s": _nums(trk.max_t_s),
                         "drones": list(names)},
            "solve_time": {"n": int(sol.samples_s.size), "p50_s": _num(sol.p50_s), "p99_s": _num(sol.p99_s),
                           "max_s": _num(sol.max_s), "mean_s": _num(sol.mean_s), "deadline_s": sol.deadline_s,
                           "over_deadline": sol.n_over_deadline,
                           "tick_deadline_misses": sol.n_tick_deadline_misses},
            "localization": {"share_localized": _nums(self.localization.share_localized), "drones": list(names),
                             "losses": [interval(i) for i in self.localization.losses]},
            "constraint_activity": {"flags": list(self.activity.flags), "drones": list(names),
                                    "share": [_nums(row) for row in self.activity.share],
                                    "ticks_run": [int(x) for x in self.activity.ticks_run]},
            "lp_status_counts": dict(self.status_counts),
            "fallbacks_per_drone": {n: int(c) for n, c in zip(names, self.fallbacks_per_drone)},
            "landings": [{"drone": self.name(x.drone), "state": x.state, "t_s": _num(x.t_s),
                          "xy_m": [_num(v) for v in x.xy_m], "cause": x.cause} for x in self.landings],
            "logs": [p.to_json_dict() for p in self.parts],
            "events": [e.to_json_dict() for e in self.events],
            "safety_event_groups": [{"drones": pair(g.drones), "kind": g.kind.name, "count": g.count,
                                     "first_s": _num(g.first_s), "last_s": _num(g.last_s),
                                     "value_min": _num(g.value_min), "value_max": _num(g.value_max),
                                     "limit": _num(g.limit), "message": g.message} for g in self.event_groups],
        }


def _num(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _nums(a: np.ndarray) -> list[float | None]:
    return [_num(float(x)) for x in np.asarray(a, dtype=float).ravel()]


# --- building blocks (pure, vectorized) ---------------------------------------------------------
def judged_positions(log: FlightLog) -> tuple[np.ndarray, str]:
    """(T, N, 3) positions to judge: true where finite, else estimated; and which they were.

    Returns:
        positions and ``"true"``, ``"estimated"`` or ``"mixed"``.
    """
    true = np.asarray(log.arrays["true_pose"], dtype=float)[..., :3]
    est = np.asarray(log.arrays["est_pose"], dtype=float)[..., :3]
    ok = np.all(np.isfinite(true), axis=-1, keepdims=True)
    pos = np.where(ok, true, est)
    if ok.size == 0 or ok.all():
        source = "true"
    elif not ok.any():
        source = "estimated"
    else:
        source = "mixed"
    return pos, source


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Stretches of True in a (T,) mask as (first, last) indices, inclusive."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def min_pairwise_distance(positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum distance between any two drones at each tick, and the pair.

    Args:
        positions_m: (T, N, 3); drones with a non-finite position at a tick are left out of it.
    Returns:
        (T,) minimum distances (NaN when fewer than two positions) and (T, 2) drone pairs (−1).
    """
    p = np.asarray(positions_m, dtype=float)
    n_t, n = p.shape[0], p.shape[1]
    dmin = np.full(n_t, np.nan)
    pair = np.full((n_t, 2), -1, dtype=np.int64)
    if n < 2 or n_t == 0:
        return dmin, pair
    if n <= _BRUTE_FORCE_MAX_DRONES:
        iu, ju = np.triu_indices(n, k=1)
        block = max(1, 4_000_000 // (3 * iu.size))  # ≈ 100 MB of temporaries at most
        for s in range(0, n_t, block):
            seg = p[s:s + block]
            d2 = np.zeros((seg.shape[0], iu.size))  # squared distances (B, M), axis by axis
            for a in range(3):
                diff = seg[:, iu, a] - seg[:, ju, a]
                d2 += diff * diff
            d2[np.isnan(d2)] = np.inf
            k = np.argmin(d2, axis=1)
            best = d2[np.arange(d2.shape[0]), k]
            ok = np.isfinite(best)
            dmin[s:s + block] = np.where(ok, np.sqrt(best), np.nan)
            pair[s:s + block] = np.where(ok[:, None], np.stack([iu[k], ju[k]], axis=1), -1)
        return dmin, pair
    # Many drones: one k-d tree per tick, nearest neighbour of every drone (O(N log N) a tick).
    finite = np.all(np.isfinite(p), axis=-1)
    for t in range(n_t):
        idx = np.flatnonzero(finite[t])
        if idx.size < 2:
            continue
        pts = p[t, idx]
        dist, nb = cKDTree(pts).query(pts, k=2)
        k = int(np.argmin(dist[:, 1]))
        dmin[t] = dist[k, 1]
        a, b = int(idx[k]), int(idx[nb[k, 1]])
        pair[t] = (min(a, b), max(a, b))
    return dmin, pair


def _below(t_s: np.ndarray, values: np.ndarray, limit: float, who: np.ndarray) -> list[Interval]:
    """Stretches where ``values < limit``, with the worst (smallest) value of each."""
    out = []
    v = np.where(np.isfinite(values), values, np.inf)
    for a, b in runs(v < limit):
        k = a + int(np.argmin(v[a:b + 1]))
        w = who[k]
        drones = tuple(int(x) for x in np.atleast_1d(w) if x >= 0)
        out.append(Interval(float(t_s[a]), float(t_s[b]), drones, float(values[k]), float(t_s[k])))
    return out


def _closest_pairs(t_s: np.ndarray, dmin: np.ndarray, pair: np.ndarray, n: int, top: int = 10):
    ok = np.isfinite(dmin) & (pair[:, 0] >= 0)
    if not ok.any():
        return []
    codes = pair[ok, 0] * n + pair[ok, 1]
    d, t = dmin[ok], t_s[ok]
    order = np.lexsort((d, codes))  # by pair, then distance: first of each pair is its minimum
    codes, d, t = codes[order], d[order], t[order]
    first = np.concatenate([[True], codes[1:] != codes[:-1]])
    codes, d, t = codes[first], d[first], t[first]
    best = np.argsort(d, kind="stable")[:top]
    return [(int(codes[k] // n), int(codes[k] % n), float(d[k]), float(t[k])) for k in best]


def separation(t_s: np.ndarray, positions_m: np.ndarray, min_separation_m: float, d_safe_m: float) -> SeparationResult:
    """Minimum pairwise distance over time against the two distances."""
    dmin, pair = min_pairwise_distance(positions_m)
    n = positions_m.shape[1]
    if np.isfinite(dmin).any():
        k = int(np.nanargmin(dmin))
        min_m, when, drones = float(dmin[k]), float(t_s[k]), (int(pair[k, 0]), int(pair[k, 1]))
    else:
        k, min_m, when, drones = -1, float("nan"), float("nan"), (-1, -1)
    return SeparationResult(
        min_m=min_m, t_s=when, tick_index=k, drones=drones, per_tick_m=dmin, per_tick_pair=pair,
        below_min_separation=_below(t_s, dmin, min_separation_m, pair),
        below_d_safe=_below(t_s, dmin, d_safe_m, pair),
        closest_pairs=_closest_pairs(t_s, dmin, pair, max(n, 1)),
    )


def _worst_per_tick(sd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) smallest value over drones ignoring NaN, and which drone (−1 when all NaN)."""
    if sd.shape[1] == 0:
        return np.full(sd.shape[0], np.nan), np.full(sd.shape[0], -1, dtype=np.int64)
    v = np.where(np.isfinite(sd), sd, np.inf)
    k = np.argmin(v, axis=1)
    best = v[np.arange(v.shape[0]), k]
    ok = np.isfinite(best)
    return np.where(ok, best, np.nan), np.where(ok, k, -1)


_BOX_FACES = ("x_min", "y_min", "z_min", "x_max", "y_max", "z_max")
"""The faces of :func:`_box_faces`' last axis, in order (index 2 is the floor)."""


def _box_faces(p: np.ndarray, lo, hi, skip_floor: np.ndarray, floor_outside_only: np.ndarray | None = None) -> np.ndarray:
    """(T, N, 6) signed distance to each face of a box (positive inside; :data:`_BOX_FACES`).

    The floor face is left out (+inf) where ``skip_floor``, and where ``floor_outside_only`` unless
    the drone is below it (then it is an excursion, judged)."""
    faces = np.concatenate([p - np.asarray(lo), np.asarray(hi) - p], axis=-1)
    floor = faces[..., 2]
    if floor_outside_only is not None:
        with np.errstate(invalid="ignore"):
            floor = np.where(floor_outside_only & (floor >= 0), np.inf, floor)
    faces[..., 2] = np.where(skip_floor, np.inf, floor)
    return faces


def _box_distance(p: np.ndarray, lo, hi, skip_floor: np.ndarray, floor_outside_only: np.ndarray | None = None) -> np.ndarray:
    """(T, N) signed distance to a box (positive inside), the floor face left out where ``skip_floor``."""
    return _box_faces(p, lo, hi, skip_floor, floor_outside_only).min(axis=-1)


def fence(t_s: np.ndarray, positions_m: np.ndarray, stage: Any, mode: np.ndarray | None = None) -> FenceResult:
    """Signed distance of the worst drone to the outer (and inner) fence at every tick.

    The ground is not a fence: the outer floor is not judged for a drone on the ground (within
    :data:`GROUND_TOLERANCE_M` of ``stage.ground_z_m``) or before take-off or handed to its autopilot
    to land (mode GROUND or LANDED), and the inner floor is not judged below the floor-release
    height, as the runner does. An outer floor that is the ground (at most 5 cm above it), and any
    outer floor below the floor-release height (take-off and touch-down), counts only when a drone
    is under it: coming down to land is not a drone nearing the fence (the report said "closest to
    outer fence 0.050 m" of every touch-down, then 1.000 m at the top of every take-off). Excursions
    are judged as before: only distances above zero are left out.
    """
    p = np.asarray(positions_m, dtype=float)
    with np.errstate(invalid="ignore"):
        grounded = p[..., 2] - stage.ground_z_m <= GROUND_TOLERANCE_M
        low = p[..., 2] - stage.ground_z_m < stage.floor_release_height_m
    if mode is not None:
        grounded |= np.isin(np.asarray(mode), [int(DroneMode.GROUND), int(DroneMode.LANDED)])
    g, inner_box = stage.geofence, stage.inner_fence
    floor_is_ground = g.min_m[2] <= stage.ground_z_m + GROUND_TOLERANCE_M
    faces = _box_faces(p, g.min_m, g.max_m, grounded, low | floor_is_ground)  # (T, N, 6), NaN where no position
    sd = faces.min(axis=-1)
    per_tick, who = _worst_per_tick(sd)
    band = grounded | low
    inner, _ = _worst_per_tick(_box_distance(p, inner_box.min_m, inner_box.max_m, band))
    face = ""
    if np.isfinite(per_tick).any():
        k = int(np.nanargmin(per_tick))
        min_m, when, drone = float(per_tick[k]), float(t_s[k]), int(who[k])
        face = _BOX_FACES[int(np.argmin(faces[k, drone]))]
    else:
        min_m, when, drone = float("nan"), float("nan"), -1
    return FenceResult(min_m, when, drone, per_tick, who, inner, _below(t_s, per_tick, 0.0, who), face)


def tracking(t_s: np.ndarray, positions_m: np.ndarray, desired_m: np.ndarray,
             mode: np.ndarray | None = None) -> TrackingResult:
    """RMS and maximum distance between flown and desired position per drone.

    Only ticks where the drone flies the show (mode SHOW) count, as in the runner's summary: on the
    ground, holding or landing the desired position is not what the drone is asked to be at.
    """
    err = np.linalg.norm(positions_m - desired_m, axis=-1)  # (T, N)
    ok = np.isfinite(err)
    if mode is not None:
        ok &= np.asarray(mode) == int(DroneMode.SHOW)
    count = ok.sum(axis=0)
    e0 = np.where(ok, err, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt((e0 ** 2).sum(axis=0) / count)
    rms[count == 0] = np.nan
    em = np.where(ok, err, -np.inf)
    if err.shape[0]:
        k = np.argmax(em, axis=0)
        mx = em[k, np.arange(err.shape[1])]
        when = t_s[k].astype(float)
    else:
        mx = np.full(err.shape[1], -np.inf)
        when = np.full(err.shape[1], np.nan)
    bad = count == 0
    mx = np.where(bad, np.nan, mx)
    when = np.where(bad, np.nan, when)
    return TrackingResult(rms, mx, when)


def solve_times(log: FlightLog, deadline_s: float) -> SolveTimeResult:
    """Distribution of LP solve times where a controller ran, and the deadline misses."""
    st = np.asarray(log.arrays["solve_time_s"], dtype=float)
    ran = (np.asarray(log.arrays["status"]) != LPStatus.NOT_RUN) & np.isfinite(st)
    s = st[ran]
    if s.size:
        p50, p99 = np.percentile(s, [50, 99])
        mx, mean = float(s.max()), float(s.mean())
    else:
        p50 = p99 = mx = mean = float("nan")
    return SolveTimeResult(s, float(p50), float(p99), mx, mean, float(deadline_s),
                           int(np.count_nonzero(s > deadline_s)), int(np.count_nonzero(log.deadline_missed)))


def localization(t_s: np.ndarray, localized: np.ndarray, pose_age_s: np.ndarray) -> LocalizationResult:
    """Share localized per drone and every stretch of lost localization (vectorized)."""
    loc = np.asarray(localized, dtype=bool)
    n_t, n = loc.shape
    share = loc.mean(axis=0) if n_t else np.full(n, np.nan)
    lost = ~loc.T  # (N, T): np.nonzero then walks drone by drone, ticks in order
    d = np.diff(np.pad(lost.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    sd, st = np.nonzero(d == 1)
    _, et = np.nonzero(d == -1)
    age = np.asarray(pose_age_s, dtype=float)
    losses = []
    for drone, a, b in zip(sd.tolist(), st.tolist(), (et - 1).tolist()):
        seg = age[a:b + 1, drone]
        worst = float(np.nanmax(seg)) if np.isfinite(seg).any() else float("nan")
        losses.append(Interval(float(t_s[a]), float(t_s[b]), (drone,), worst, float("nan")))
    losses.sort(key=lambda iv: (iv.start_s, iv.drones))
    return LocalizationResult(share, losses)


def constraint_activity(status: np.ndarray, active: np.ndarray) -> ActivityResult:
    """Share of the ticks each drone's LP ran with each Active flag set."""
    ran = np.asarray(status) != LPStatus.NOT_RUN
    act = np.asarray(active, dtype=np.int64)
    ticks_run = ran.sum(axis=0)
    flags = np.array([int(f) for f in ACTIVE_FLAGS], dtype=np.int64)
    share = (act[..., None] & flags) != 0  # (T, N, F)
    counts = (share & ran[..., None]).sum(axis=0)  # (N, F)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = counts / ticks_run[:, None]
    frac[ticks_run == 0] = np.nan
    return ActivityResult(tuple(f.name for f in ACTIVE_FLAGS), frac.astype(float), ticks_run)


def deadline_from_config(config: dict[str, Any]) -> float:
    """The control period the run was configured with.

    Looks for ``deadline_s``, ``dt_s`` or ``rate_hz`` at the top of the configuration, then in its
    ``controller`` section; the paper's 25 ms (40 Hz) when none is given.
    """
    for section in (config, config.get("controller") if isinstance(config.get("controller"), dict) else {}):
        for key in ("deadline_s", "dt_s", "control_dt_s"):
            v = section.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
                return float(v)
        for key in ("rate_hz", "control_rate_hz"):
            v = section.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
                return 1.0 / float(v)
    return DEFAULT_DEADLINE_S


# --- the whole run ---------------------------------------------------------------------------------
def analyze(log: FlightLog) -> RunAnalysis:
    """Analyse one run.

    Raises:
        LogError: the log carries no compiled show (no stage to judge against).
    """
    from showctl.errors import LogError

    if log.show is None:
        raise LogError(f"{log.path} has no compiled show attachment: nothing to judge against",
                       hint="the log was cut before its first record; re-run or report another log")
    show = log.show
    stage = show.stage
    t_s = np.asarray(log.t_s, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pos, source = judged_positions(log)
        desired = np.asarray(log.arrays["desired_pose"], dtype=float)[..., :3]
        sep = separation(t_s, pos, stage.min_separation_m, stage.d_safe_m)
        mode = np.asarray(log.arrays["mode"])
        fen = fence(t_s, pos, stage, mode)
        trk = tracking(t_s, pos, desired, mode)
        sol = solve_times(log, deadline_from_config(log.config))
        loc = localization(t_s, log.arrays["localized"], log.arrays["pose_age_s"])
        act = constraint_activity(log.arrays["status"], log.arrays["active"])
    status = np.asarray(log.arrays["status"])
    counts = {s.name: int(np.count_nonzero(status == s)) for s in LPStatus}
    fallback = np.isin(status, [s.value for s in LPStatus if s.is_fallback])
    per_drone_fb = fallback.sum(axis=0) if status.size else np.zeros(log.n_drones, dtype=np.int64)
    events = sorted(log.events, key=lambda e: e.t_s)
    safety = [e for e in events if e.kind in SAFETY_EVENT_KINDS]

    names = log.drone_names
    music = show.music

    def when(t: float) -> str:
        return f"{t:.2f} s" + (f" ({music.format(t)})" if music is not None else "")

    reasons: list[str] = []
    notes: list[str] = list(getattr(log, "notes", []) or [])  # what the reader repaired or worked around
    if log.n_ticks == 0:
        verdict = VERDICT_NO_DATA
        reasons.append("the log holds no ticks")
    else:
        if math.isfinite(sep.min_m) and sep.min_m < stage.min_separation_m:
            i, j = sep.drones
            reasons.append(f"minimum separation {sep.min_m:.3f} m < {stage.min_separation_m:.3f} m "
                           f"between {names[i]} and {names[j]} at {when(sep.t_s)}")
        if math.isfinite(fen.min_m) and fen.min_m < 0:
            reasons.append(f"{names[fen.drone]} {-fen.min_m:.3f} m outside the outer fence at {when(fen.t_s)}")
        hard = [e for e in events if e.kind in HARD_VIOLATION_KINDS]
        if hard:
            reasons.append(f"the run logged {len(hard)} hard violation event(s), first at {when(hard[0].t_s)}: "
                           f"{hard[0].message or hard[0].kind.name}")
        reasons += _bound_reasons(trk, sol, log.n_ticks, stage, names, when)
        verdict = VERDICT_VIOLATED if reasons else VERDICT_CLEAR
        no_pos = ~np.all(np.isfinite(pos), axis=-1)
        if no_pos.any():
            worst = int(np.argmax(no_pos.sum(axis=0)))
            notes.append(f"{int(no_pos.any(axis=0).sum())} drone(s) had no position at some ticks "
                         f"(most: {names[worst]}, {int(no_pos[:, worst].sum())} ticks); those ticks are not judged")
        if source != "true":
            notes.append(f"positions judged: {source} (no ground truth for some or all drones)")
        if log.n_drones < 2:
            notes.append("fewer than two drones: no separation to judge")
    missing = list(getattr(log, "missing_s", []) or [])
    if log.truncated or missing:
        last = when(float(t_s[-1])) if t_s.size else "its start"
        gaps = "; ".join(span_text(a, b) for a, b in missing[:5]) + (f"; {len(missing) - 5} more" if len(missing) > 5 else "")
        merged = bool(getattr(log, "parts", None))
        if merged:  # several logs of one flight: what is missing is said by the merge
            if verdict != VERDICT_CLEAR:  # else the verdict's reason says it
                notes.append(f"the flight's record is incomplete: {log.truncation_reason}")
        else:
            notes.append(f"the log is truncated or damaged (it ends {last}{'; ticks lost ' + gaps if gaps else ''}; "
                         f"{log.truncation_reason}); the verdict covers the recorded part only")
        if verdict == VERDICT_CLEAR:
            verdict = VERDICT_INCOMPLETE
            if merged and not gaps:
                reasons.append("nothing was violated in what the logs hold, but the flight's record is incomplete: "
                               + log.truncation_reason)
            else:
                reasons.append("nothing was violated in what the log holds, but part of the flight is missing"
                               + (f" ({gaps})" if gaps else f" (after {last})"))
    flown, flown_reasons = _flown(log, pos, trk, sep, fen, stage, mode)
    if log.n_skipped:
        notes.append(f"{log.n_skipped} malformed message(s) skipped, first: {log.skip_reason}")
    if log.info.get("show_hash") and log.info["show_hash"] != show.content_hash():
        notes.append("the show attached to the log does not match the hash the writer recorded")

    ends = landings(t_s, pos, mode, events, stage.ground_z_m, show.end_s) if log.n_ticks else []
    g = stage.geofence
    inner = stage.inner_fence
    return RunAnalysis(
        path=str(log.path), show_name=show.name, show_hash=show.content_hash(), drone_names=tuple(names),
        n_ticks=log.n_ticks, start_s=float(t_s[0]) if t_s.size else float("nan"),
        end_s=float(t_s[-1]) if t_s.size else float("nan"), truncated=log.truncated,
        truncation_reason=log.truncation_reason, n_skipped_messages=log.n_skipped, position_source=source,
        min_separation_m=stage.min_separation_m, d_safe_m=stage.d_safe_m, verdict=verdict,
        verdict_reasons=reasons, notes=notes, separation=sep, fence=fen, tracking=trk, solve=sol,
        localization=loc, activity=act, status_counts=counts, fallbacks_per_drone=per_drone_fb,
        events=events, safety_events=safety, t_s=t_s, positions_m=pos, desired_m=desired,
        localized=np.asarray(log.arrays["localized"], dtype=bool),
        fence_box_m=(tuple(g.min_m), tuple(g.max_m)), inner_box_m=(tuple(inner.min_m), tuple(inner.max_m)),
        music_bpm=None if music is None else music.bpm, _music=music, flown=flown, flown_reasons=flown_reasons,
        missing_s=[(float(a), float(b)) for a, b in missing], landings=ends,
        parts=list(getattr(log, "parts", []) or []), tracking_limit_m=float(stage.tracking_limit_m),
        max_late_tick_share=float(stage.max_late_tick_share),
    )


def _bound_reasons(trk: TrackingResult, sol: SolveTimeResult, n_ticks: int, stage: Any, names, when) -> list[str]:
    """The stage's bounds on the run itself: tracking (``Stage.tracking_limit_m``) and late ticks
    (``Stage.max_late_tick_share``), each with the figure, the bound and by how much it was missed."""
    from showctl.runtime.verdict import late_ticks_reason

    out = []
    limit = stage.tracking_limit_m
    mx = np.asarray(trk.max_m, dtype=float)
    worse = [int(i) for i in np.argsort(-np.nan_to_num(mx, nan=-np.inf)) if math.isfinite(mx[i]) and mx[i] > limit]
    if worse:
        listed = ", ".join(f"{names[i]} {mx[i]:.2f} m at {when(float(trk.max_t_s[i]))}" for i in worse[:5])
        more = f" and {len(worse) - 5} more" if len(worse) > 5 else ""
        out.append(f"tracking error over the stage's bound {limit:.2f} m by {mx[worse[0]] - limit:.2f} m: "
                   f"{listed}{more}")
    late = late_ticks_reason(sol.n_tick_deadline_misses, n_ticks, stage.max_late_tick_share)
    if late:
        out.append(f"{late} (deadline {sol.deadline_s * 1e3:g} ms)")
    return out


def _flown(log, pos, trk, sep, fen, stage, mode) -> tuple[bool, list[str]]:
    """The fly/simulate verdict from a log (see :mod:`showctl.runtime.verdict`)."""
    from showctl.runtime.summary import RunSummary
    from showctl.runtime.verdict import flight_verdict

    names = list(log.drone_names)
    if log.n_ticks == 0:
        return False, ["the log holds no ticks"]
    z = pos[..., 2] - stage.ground_z_m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        height = np.nanmax(np.where(np.isfinite(z), z, -np.inf), axis=0)
    last = np.asarray(mode)[-1]
    lost = [n for n, m in zip(names, last) if m == int(DroneMode.LOST)]
    released = [n for n, m in zip(names, last) if m == int(DroneMode.RELEASED)]
    stopped = [n for n, m in zip(names, last) if m == int(DroneMode.STOPPED)]
    down = np.isin(last, [int(DroneMode.LANDED), int(DroneMode.GROUND)]) & (pos[-1, :, 2] - stage.ground_z_m < 0.3)
    pair = sep.drones if len(sep.drones) == 2 else None
    s = RunSummary(drone_names=names, min_separation_m=float(sep.min_m) if math.isfinite(sep.min_m) else float("inf"),
                   min_separation_pair=None if pair is None else (names[pair[0]], names[pair[1]]),
                   min_separation_limit_m=stage.min_separation_m,
                   fence_excursion_m=max(0.0, -float(fen.min_m)) if math.isfinite(fen.min_m) else 0.0,
                   fence_excursion_drone=names[fen.drone] if math.isfinite(fen.min_m) and fen.min_m < 0 else None,
                   tracking_max_m=np.nan_to_num(np.asarray(trk.max_m, dtype=float)).tolist(),
                   max_height_m=np.where(np.isfinite(height), height, np.nan).tolist(),
                   tracking_limit_m=stage.tracking_limit_m, ticks=int(log.n_ticks),
                   deadline_misses=int(np.count_nonzero(log.deadline_missed)))
    v = flight_verdict(s, [n for n, d in zip(names, down) if d], lost, released, (), stopped,
                       max_late_tick_share=stage.max_late_tick_share)
    reasons = list(v.reasons)
    if log.truncated or getattr(log, "missing_s", None):
        reasons.append("the log is incomplete: the missing part was not judged")
    return not reasons, reasons


__all__ = [
    "ACTIVE_FLAGS", "ActivityResult", "EventGroup", "FenceResult", "Interval", "Landing", "LocalizationResult", "RunAnalysis",
    "SeparationResult", "SolveTimeResult", "TrackingResult", "VERDICT_CLEAR", "VERDICT_INCOMPLETE", "VERDICT_NO_DATA",
    "VERDICT_VIOLATED", "analyze", "constraint_activity", "deadline_from_config", "event_groups", "fence",
    "judged_positions", "landings", "localization", "min_pairwise_distance", "runs", "separation", "solve_times",
    "tracking",
]
