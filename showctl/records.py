"""The per-tick record and events: the unit the loop hands to the log, the dashboard, the report.

One :class:`TickRecord` holds arrays for *all* drones at one control tick (a 50-drone, 5-minute
run at 40 Hz is 12,000 records, not 600,000 messages). This module is a leaf: it imports numpy
only, so every stage may import it.

Shapes: N drones; poses are [x, y, z, ψ] (ENU metres, rad), velocities [ẋ, ẏ, ż, ψ̇].
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import IntEnum, IntFlag
from typing import Any

import numpy as np


class LPStatus(IntEnum):
    """Outcome of one drone's LP at one tick."""

    OPTIMAL = 0
    """The LP was solved to optimality; the command is its solution."""
    FALLBACK_NONFINITE_INPUT = 1
    """NaN or inf in the drone's inputs: braking fallback."""
    FALLBACK_SOLVER_ERROR = 2
    """The backend raised or returned no solution: braking fallback."""
    FALLBACK_NOT_OPTIMAL = 3
    """The backend reported infeasible, unbounded or a limit: braking fallback."""
    NOT_RUN = 4
    """No controller ran for this drone (landed, disarmed, lost)."""

    @property
    def is_fallback(self) -> bool:
        return self in (
            LPStatus.FALLBACK_NONFINITE_INPUT,
            LPStatus.FALLBACK_SOLVER_ERROR,
            LPStatus.FALLBACK_NOT_OPTIMAL,
        )


class Active(IntFlag):
    """Which constraint families were active (tight or violated) at the optimum."""

    NONE = 0
    PEER = 1
    """A safe-distance constraint (eq. 8–9 or 10–13)."""
    FENCE = 2
    """A geofence plane (Sec. IV-C)."""
    TILT = 4
    """A tilt bound through the dynamic model (eq. 16–20) or a velocity-mode acceleration bound."""
    LIMIT = 8
    """A vertical-speed, yaw-rate or horizontal-speed bound (eq. 16)."""
    GATE = 16
    """The localization gate (eq. 14) with c = 0: the drone hovers."""
    AVOID = 32
    """A time-horizon avoidance row (ORCA half-space; beyond the paper, ControllerConfig.avoidance)."""


class DroneMode(IntEnum):
    """What a drone is doing, as the runner sees it."""

    GROUND = 0
    SHOW = 1
    HOLD = 2
    LANDING = 3
    LANDED = 4
    LOST = 5
    STOPPED = 6
    RELEASED = 7
    """Its autopilot left the guided mode (a pilot's switch, the firmware's own failsafe): no
    longer commanded by showctl; its telemetry still feeds its peers."""


VEHICLE_STATUS_FIELDS = ("vehicle_mode", "armed", "estimator_ok", "battery_frac")
"""TickRecord's per-drone fields of the autopilot's own state (optional: unknown by default)."""


def unknown_vehicle_status(name: str, n: int) -> np.ndarray:
    """The "unknown" row of a vehicle-status field for n drones (−1, or NaN for the battery)."""
    return np.full(n, np.nan) if name == "battery_frac" else np.full(n, -1, dtype=np.int64)


@dataclass
class TickRecord:
    """Everything known at one control tick, for all N drones.

    Attributes:
        tick: tick number from 0.
        t_s: show time of the tick, seconds.
        true_pose / true_velocity: (N, 4) ground truth (simulator), NaN when unknown (flight).
        est_pose / est_velocity: (N, 4) what the controllers used.
        pose_age_s: (N,) age of the freshest localization pose at the tick.
        localized: (N,) bool, pose fresher than the controller's localization timeout.
        desired_pose / desired_velocity: (N, 4) from the compiled trajectory.
        command: (N, 4) u sent: attitude [tilt_fwd, tilt_left, ż, ψ̇] or velocity [ẋ, ẏ, ż, ψ̇].
        lp_velocity: (N, 4) the LP's v.
        status: (N,) :class:`LPStatus` values.
        active: (N,) :class:`Active` bit flags.
        objective: (N,) LP objective (NaN for fallbacks).
        max_slack: (N,) largest slack of a soft constraint (0 when none is violated).
        n_constraints: (N,) number of soft constraints built.
        solve_time_s: (N,) wall time of building and solving the drone's LP.
        mode: (N,) :class:`DroneMode` values.
        nearest_m: (N,) distance to the nearest other drone (true positions where known).
        deadline_missed: True when the tick finished after its deadline (real-time runs).
        vehicle_mode: (N,) the autopilot's own flight mode (ArduCopter custom mode, e.g. 4
            GUIDED, 9 LAND), −1 where there is no autopilot (the simulator) or none reported yet.
        armed: (N,) 1 armed, 0 disarmed, −1 unknown (as the vehicle's heartbeat says).
        estimator_ok: (N,) 1 the autopilot's estimator vouches for a position, 0 not, −1 unknown.
        battery_frac: (N,) remaining battery in [0, 1], NaN unknown.
        (The last four default to "unknown"; logs written before them read as unknown.)
    """

    tick: int
    t_s: float
    true_pose: np.ndarray
    true_velocity: np.ndarray
    est_pose: np.ndarray
    est_velocity: np.ndarray
    pose_age_s: np.ndarray
    localized: np.ndarray
    desired_pose: np.ndarray
    desired_velocity: np.ndarray
    command: np.ndarray
    lp_velocity: np.ndarray
    status: np.ndarray
    active: np.ndarray
    objective: np.ndarray
    max_slack: np.ndarray
    n_constraints: np.ndarray
    solve_time_s: np.ndarray
    mode: np.ndarray
    nearest_m: np.ndarray
    deadline_missed: bool = False
    vehicle_mode: np.ndarray | None = None
    armed: np.ndarray | None = None
    estimator_ok: np.ndarray | None = None
    battery_frac: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = int(np.asarray(self.est_pose).shape[0])
        for name in VEHICLE_STATUS_FIELDS:
            if getattr(self, name) is None:
                setattr(self, name, unknown_vehicle_status(name, n))

    @property
    def n_drones(self) -> int:
        return int(self.est_pose.shape[0])

    def array_fields(self) -> dict[str, np.ndarray]:
        """The per-drone array fields by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}

    def to_json_dict(self) -> dict[str, Any]:
        """Plain lists (NaN kept as None) for JSON logging."""
        out: dict[str, Any] = {"tick": self.tick, "t_s": self.t_s, "deadline_missed": self.deadline_missed}
        for name, arr in self.array_fields().items():
            a = np.asarray(arr)
            if a.dtype.kind == "f":
                out[name] = np.where(np.isfinite(a), a, np.nan).tolist()
                out[name] = _nan_to_none(out[name])
            elif a.dtype.kind == "b":
                out[name] = a.astype(bool).tolist()
            else:
                out[name] = a.astype(int).tolist()
        return out

    @staticmethod
    def from_json_dict(d: dict[str, Any]) -> TickRecord:
        kwargs: dict[str, Any] = {"tick": int(d["tick"]), "t_s": float(d["t_s"]),
                                  "deadline_missed": bool(d.get("deadline_missed", False))}
        for f in fields(TickRecord):
            if f.name in kwargs:
                continue
            if f.name in VEHICLE_STATUS_FIELDS and d.get(f.name) is None:
                continue  # unknown: filled in by __post_init__
            v = d[f.name]
            if f.name in ("status", "active", "n_constraints", "mode", "vehicle_mode", "armed", "estimator_ok"):
                kwargs[f.name] = np.asarray(v, dtype=np.int64)
            elif f.name == "localized":
                kwargs[f.name] = np.asarray(v, dtype=bool)
            else:
                kwargs[f.name] = np.asarray(_none_to_nan(v), dtype=float)
        return TickRecord(**kwargs)


def _nan_to_none(x: Any) -> Any:
    if isinstance(x, list):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, float) and x != x:
        return None
    return x


def _none_to_nan(x: Any) -> Any:
    if isinstance(x, list):
        return [_none_to_nan(v) for v in x]
    return float("nan") if x is None else x


class EventKind(IntEnum):
    SEPARATION_VIOLATION = 1
    """Two drones closer than the hard minimum separation."""
    D_SAFE_VIOLATION = 2
    """Two drones closer than the controller's d_safe (expected up to Δd)."""
    FENCE_VIOLATION = 3
    """A drone outside the hard outer fence."""
    INNER_FENCE_VIOLATION = 4
    LOCALIZATION_LOST = 5
    LOCALIZATION_REGAINED = 6
    FALLBACK = 7
    """The LP fell back to braking (status says why)."""
    DEADLINE_MISS = 8
    OPERATOR = 9
    """An operator action (hold, resume, land, stop)."""
    LINK_LOST = 10
    LINK_REGAINED = 11
    DRONE_LANDED = 12
    INFO = 13
    SECURITY = 14
    """Messages rejected (forged, replayed, from the future, malformed): ``data["security"]``
    holds the key, the reason and the counts (new, total)."""


@dataclass(frozen=True)
class Event:
    """Something worth telling the crew about, at a show time.

    Attributes:
        t_s: show time, seconds.
        kind: what happened.
        drones: indices of the drones involved.
        message: one line for humans.
        value: the measured quantity (distance, excursion, ...), NaN when none.
        limit: the limit it is judged against, NaN when none.
    """

    t_s: float
    kind: EventKind
    drones: tuple[int, ...] = ()
    message: str = ""
    value: float = float("nan")
    limit: float = float("nan")
    data: dict[str, Any] = field(default_factory=dict)

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "kind": self.kind.name,
            "drones": list(self.drones),
            "message": self.message,
            "value": None if self.value != self.value else self.value,
            "limit": None if self.limit != self.limit else self.limit,
            "data": self.data,
        }

    @staticmethod
    def from_json_dict(d: dict[str, Any]) -> Event:
        return Event(
            t_s=float(d["t_s"]),
            kind=EventKind[d["kind"]],
            drones=tuple(int(i) for i in d.get("drones", [])),
            message=d.get("message", ""),
            value=float("nan") if d.get("value") is None else float(d["value"]),
            limit=float("nan") if d.get("limit") is None else float(d["limit"]),
            data=dict(d.get("data", {})),
        )
