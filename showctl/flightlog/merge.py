"""One flight from several logs: a distributed flight's conductor log and its agents' own logs.

``showctl fly --distributed`` writes two kinds of log. The conductor's (all N drones, assembled
from the agents' telemetry) stops where the conductor does; each agent's (its one drone, from
its own controller) goes on to its landing, also when the conductor died and the agent landed
on its own after its silence. :func:`merge_flight` joins them into one :class:`FlightLog` that
``report`` judges as it judges any run:

- **Rows.** On the conductor's tick grid (tick k at k·dt, dt = 1 / its rate): a drone's own
  row (its agent's log) where there is one, the row the conductor relayed where not. After a
  drone's agent log ends *whole* (its footer written: the agent finished), the drone keeps its
  last row (it is on the ground and stays there), as a one-process run keeps landed drones in
  its ticks.
- **Missing.** A drone's tick is missing when neither source covers it: each log's own missing
  ranges (``FlightLog.missing_s``: damage, a cut end), and the whole flight for an agent whose
  log is absent or unreadable. Missing rows keep their last known values except positions,
  which are NaN (they are not judged). The merged ``missing_s`` is the union over drones.
- **Verdict input.** A conductor log that was cut (its process died) leaves the flight's record
  incomplete even when the agents' logs cover every drone: what the conductor saw, commanded and
  judged after its end is gone. ``truncated`` then says so, and the report's verdict is
  ``incomplete``, never ``clear``.
- **Events** from every log, each once (the conductor relays the agents' events), with an
  agent's drone index mapped to the flight's.

Every source is checked to belong to the flight (its show hash and its drone); a log of another
flight is refused (:class:`~showctl.errors.LogError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from showctl.errors import LogError, ShowctlError
from showctl.flightlog.reader import FlightLog, _merge, read_log
from showctl.records import Event

CONDUCTOR_KIND = "fly-distributed"
AGENT_KIND = "agent"
POSITION_FIELDS = ("true_pose", "est_pose")
"""Per-drone fields set to NaN on a missing tick (the rest keep their last known values)."""


@dataclass(frozen=True)
class LogPart:
    """One source log of a merged flight, for the report.

    Attributes:
        path: the file.
        role: ``conductor`` or ``agent``.
        drone: the agent's drone (None for the conductor).
        start_s, end_s: show times of its first and last tick (NaN when it holds none).
        whole: the log ends with its footer and nothing in it is damaged.
        status: ``read``, ``absent`` or ``unreadable``.
        reason: what is missing or why it could not be read (empty when whole).
    """

    path: str
    role: str
    drone: str | None
    start_s: float
    end_s: float
    whole: bool
    status: str = "read"
    reason: str = ""

    def to_json_dict(self) -> dict[str, Any]:
        num = (lambda x: x if math.isfinite(x) else None)
        return {"path": self.path, "role": self.role, "drone": self.drone, "start_s": num(self.start_s),
                "end_s": num(self.end_s), "whole": self.whole, "status": self.status, "reason": self.reason}


def is_conductor_log(log: FlightLog) -> bool:
    return log.config.get("kind") == CONDUCTOR_KIND


def agent_logs_dir(log: FlightLog) -> Path:
    """Where a conductor log's agents wrote their logs: the directory its run configuration
    names (relative to the log's own folder), else ``<log without suffix>-agents`` beside it
    (the conductor's rule for naming it)."""
    named = log.config.get("agent_logs")
    if isinstance(named, str) and named and "\x00" not in named:
        p = Path(named)
        return p if p.is_absolute() else log.path.parent / p
    return Path(str(log.path.with_suffix("")) + "-agents")


def read_flight(path: str | Path, agents_dir: Path | None = None, *, with_agents: bool = True) -> FlightLog:
    """Read a flight log; a conductor log comes with its agents' logs as one flight.

    Args:
        path: a flight log (.mcap).
        agents_dir: where the agents' logs are (default: :func:`agent_logs_dir`). Ignored for
            a log that is not a conductor's.
        with_agents: False reads the conductor log alone.

    An absent or unreadable agent log is not an error: that drone's part of the flight is then
    only what the conductor relayed (its :class:`LogPart` says why).

    Raises:
        LogError: ``path`` cannot be read, or an agent log belongs to another flight.
    """
    log = read_log(path)
    if not with_agents or not is_conductor_log(log) or log.show is None:
        return log
    folder = agents_dir if agents_dir is not None else agent_logs_dir(log)
    agents: list[FlightLog] = []
    absent: list[LogPart] = []
    for name in log.drone_names:
        p = folder / f"{name}.mcap"
        if not p.is_file():
            absent.append(LogPart(str(p), "agent", name, math.nan, math.nan, False, "absent",
                                  "no such file" if not folder.is_dir() or not p.exists() else "not a regular file"))
            continue
        try:
            agents.append(read_log(p))
        except ShowctlError as exc:
            absent.append(LogPart(str(p), "agent", name, math.nan, math.nan, False, "unreadable", exc.message))
    return merge_flight(log, agents, absent=absent)


def merge_flight(conductor: FlightLog, agents: Sequence[FlightLog], absent: Sequence[LogPart] = ()) -> FlightLog:
    """The conductor's log and its agents' logs as one flight (see the module docstring).

    Args:
        conductor: the conductor's log (N drones, its show attached).
        agents: agents' logs, one drone each, any order, any subset of the drones.
        absent: parts already known to be absent or unreadable (listed in the result).

    Returns:
        A FlightLog over the flight's N drones whose ``parts`` (``config["merged_from"]``) name
        every source.

    Raises:
        LogError: the conductor log carries no show, or an agent log is of another show or
            drone, or two logs are of one drone.
    """
    show = conductor.show
    if show is None:
        raise LogError(f"{conductor.path} has no compiled show attachment: its agents' logs cannot be placed",
                       hint="report the agents' logs one by one")
    names = tuple(conductor.drone_names)
    n = len(names)
    full_hash = show.content_hash()
    by_drone: dict[int, FlightLog] = {}
    for a in agents:
        name = a.config.get("drone") if isinstance(a.config.get("drone"), str) else (
            a.drone_names[0] if a.n_drones == 1 else None)
        if a.config.get("kind") != AGENT_KIND or a.n_drones != 1 or name not in names:
            raise LogError(f"{a.path} is not an agent log of this flight's drones ({', '.join(names[:5])}"
                           f"{', ...' if n > 5 else ''})", hint="give the agents' logs of the conductor's run")
        if a.config.get("show_hash") not in (None, full_hash):
            raise LogError(f"{a.path} was flown with another show (hash {str(a.config.get('show_hash'))[:12]}, "
                           f"the conductor's {full_hash[:12]})", hint="give the agents' logs of the conductor's run")
        i = names.index(name)
        if i in by_drone:
            raise LogError(f"two agent logs of drone {name}: {by_drone[i].path} and {a.path}")
        by_drone[i] = a

    dt_s = _tick_period_s(conductor, list(by_drone.values()))
    kc = np.rint(conductor.t_s / dt_s).astype(np.int64)
    ka = {i: np.rint(a.t_s / dt_s).astype(np.int64) for i, a in by_drone.items()}
    all_k = [kc, *ka.values()]
    nonempty = [k for k in all_k if k.size]
    if not nonempty:
        parts = _parts(conductor, by_drone, absent)
        return replace(conductor, config={**conductor.config, "merged_from": [p.to_json_dict() for p in parts]},
                       parts=parts)
    grid = np.arange(min(int(k.min()) for k in nonempty), max(int(k.max()) for k in nonempty) + 1, dtype=np.int64)
    t_grid = grid * dt_s
    T = grid.size

    arrays: dict[str, np.ndarray] = {}
    for field, col in conductor.arrays.items():
        arrays[field] = np.empty((T, *col.shape[1:]), dtype=col.dtype)
    missing_cell = np.zeros((T, n), dtype=bool)
    deadline = np.zeros(T, dtype=bool)
    if kc.size:
        np.logical_or.at(deadline, np.searchsorted(grid, kc), conductor.deadline_missed)
    for i in range(n):
        agent = by_drone.get(i)
        # this drone's rows from both sources, its own first where both have a tick
        k_own = ka.get(i, np.zeros(0, dtype=np.int64))
        take_c = ~np.isin(kc, k_own) if k_own.size else np.ones(kc.size, dtype=bool)
        keys = np.concatenate([k_own, kc[take_c]])
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        keys, first = np.unique(keys, return_index=True)
        if keys.size == 0:
            for field in arrays:
                arrays[field][:, i] = _blank(arrays[field].dtype)
            missing_cell[:, i] = True
            continue
        # forward-fill onto the grid (back-fill before the first row)
        at = np.clip(np.searchsorted(keys, grid, side="right") - 1, 0, keys.size - 1)
        src = order[first][at]  # index into the concatenation [own rows, conductor rows kept]
        own = src < k_own.size
        c_rows = np.flatnonzero(take_c)
        for field, out in arrays.items():
            c_col = conductor.arrays[field][:, i]
            if agent is not None and k_own.size:
                a_col = agent.arrays[field][:, 0].astype(out.dtype, copy=False)
                out[own, i] = a_col[src[own]]
            out[~own, i] = c_col[c_rows[src[~own] - k_own.size]]
        have = np.isin(grid, keys)
        # not covered by either source: inside both sources' uncovered ranges
        c_gaps = list(conductor.missing_s)
        a_gaps = list(agent.missing_s) if agent is not None else [(-math.inf, math.inf)]
        gaps = _intersect(c_gaps, a_gaps)
        lost = np.zeros(T, dtype=bool)
        for a_s, b_s in gaps:
            lost |= (t_grid > a_s + 1e-9) & (t_grid < b_s - 1e-9)
        lost &= ~have
        missing_cell[:, i] = lost
    for field in POSITION_FIELDS:
        if field in arrays and np.issubdtype(arrays[field].dtype, np.floating):
            arrays[field][missing_cell] = np.nan

    missing = _cells_to_ranges(t_grid, missing_cell.any(axis=1), dt_s)
    parts = _parts(conductor, by_drone, absent)
    reasons = []
    c_end = float(conductor.t_s[-1]) if conductor.n_ticks else math.nan
    if conductor.truncated:
        told = f"the conductor's log is incomplete ({conductor.truncation_reason})"
        if any(not math.isfinite(b) for _, b in conductor.missing_s):
            told = (f"the conductor's record of the flight ends at {c_end:.2f} s (its log was cut: "
                    f"{conductor.truncation_reason}); what it saw, commanded and judged after that is lost")
        reasons.append(told)
    covered = [names[i] for i in by_drone]
    if conductor.truncated and covered:
        reasons.append(f"the agents' own logs carry {len(covered)} of {n} drones on"
                       + (f" to {max(float(a.t_s[-1]) for a in by_drone.values() if a.n_ticks):.2f} s"
                          if any(a.n_ticks for a in by_drone.values()) else ""))
    for p in parts:
        if p.role == "agent" and not p.whole and p.status == "read":
            reasons.append(f"{p.drone}'s own log is incomplete ({p.reason})")
    if missing:
        reasons.append("ticks of some drones are in no log: " + ", ".join(span_text(a, b) for a, b in missing[:5]))

    notes = list(conductor.notes)
    for i, a in by_drone.items():
        notes.extend(f"{names[i]}'s log: {x}" for x in a.notes)
    absent_names = [p.drone for p in parts if p.role == "agent" and p.status != "read"]
    if absent_names:
        notes.append(f"no agent log for {', '.join(absent_names[:5])}{', ...' if len(absent_names) > 5 else ''}: "
                     "their part is what the conductor relayed")

    events = _events(conductor, by_drone)
    return FlightLog(
        path=conductor.path, show=show,
        config={**conductor.config, "merged_from": [p.to_json_dict() for p in parts]},
        info=conductor.info, drone_names=names, tick=grid, t_s=t_grid, deadline_missed=deadline, arrays=arrays,
        events=events, schema_names=conductor.schema_names, topics=conductor.topics,
        truncated=bool(reasons), truncation_reason="; ".join(reasons),
        n_skipped=conductor.n_skipped + sum(a.n_skipped for a in by_drone.values()),
        skip_reason=conductor.skip_reason or next((a.skip_reason for a in by_drone.values() if a.skip_reason), ""),
        missing_s=missing, notes=notes, parts=parts,
    )


def _tick_period_s(conductor: FlightLog, agents: list[FlightLog]) -> float:
    rate = conductor.config.get("rate_hz")
    if isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0:
        return 1.0 / float(rate)
    for log in (conductor, *agents):
        if log.n_ticks > 1:
            d = np.diff(log.t_s)
            d = d[d > 0]
            if d.size:
                return float(np.min(d))
    return 1.0 / 40.0


def _blank(dtype: np.dtype) -> Any:
    if np.issubdtype(dtype, np.floating):
        return np.nan
    if np.issubdtype(dtype, np.bool_):
        return False
    return -1


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Intersection of two unions of open ranges."""
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if lo < hi:
                out.append((lo, hi))
    return _merge(out)


def _cells_to_ranges(t_s: np.ndarray, missing: np.ndarray, dt_s: float) -> list[tuple[float, float]]:
    """Runs of missing ticks as (after_s, before_s) ranges; open (inf) when a run reaches the end."""
    out = []
    idx = np.flatnonzero(missing)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], idx[-1:]])
    last = t_s.size - 1
    for s, e in zip(starts, ends):
        a = float(t_s[s] - dt_s) if s > 0 else -math.inf
        b = float(t_s[e] + dt_s) if e < last else math.inf
        out.append((a, b))
    return out


def span_text(a: float, b: float) -> str:
    """A missing show-time range in words: ``3.25–3.50 s``, ``before 0.00 s``, ``after 12.00 s``,
    ``all of it`` (the report's words too)."""
    if not math.isfinite(a) and not math.isfinite(b):
        return "all of it"
    if not math.isfinite(a):
        return f"before {b:.2f} s"
    if not math.isfinite(b):
        return f"after {a:.2f} s"
    return f"{a:.2f}–{b:.2f} s"


def _whole(log: FlightLog) -> bool:
    return not log.truncated and not log.missing_s


def _parts(conductor: FlightLog, by_drone: dict[int, FlightLog], absent: Sequence[LogPart]) -> list[LogPart]:
    def span(log: FlightLog) -> tuple[float, float]:
        return (float(log.t_s[0]), float(log.t_s[-1])) if log.n_ticks else (math.nan, math.nan)

    parts = [LogPart(str(conductor.path), "conductor", None, *span(conductor), _whole(conductor),
                     reason=conductor.truncation_reason)]
    names = conductor.drone_names
    given = {p.drone: p for p in absent}
    for i, name in enumerate(names):
        if i in by_drone:
            a = by_drone[i]
            parts.append(LogPart(str(a.path), "agent", name, *span(a), _whole(a), reason=a.truncation_reason))
        elif name in given:
            parts.append(given[name])
        else:
            parts.append(LogPart("", "agent", name, math.nan, math.nan, False, "absent", "not given"))
    return parts


def _events(conductor: FlightLog, by_drone: dict[int, FlightLog]) -> list[Event]:
    """Every log's events once, in time order; an agent's drone index 0 becomes its index."""
    seen: set[tuple] = set()
    out: list[Event] = []

    def add(e: Event) -> None:
        key = (round(float(e.t_s), 4), int(e.kind), tuple(e.drones), e.message)
        if key not in seen:
            seen.add(key)
            out.append(e)

    for e in conductor.events:
        add(e)
    for i, a in by_drone.items():
        for e in a.events:
            add(replace(e, drones=tuple(i for _ in e.drones)))
    out.sort(key=lambda e: e.t_s)
    return out


__all__ = ["LogPart", "agent_logs_dir", "is_conductor_log", "merge_flight", "read_flight", "span_text"]
