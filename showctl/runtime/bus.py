"""The shared state message and the in-process bus that carries it between controllers.

Every drone shares one :class:`StateMessage` per tick: its estimated position *and velocity*
(the paper shares positions only; the velocity is there from the start so that controllers can
bound relative closing speeds — lp-controller.md, known limits), the measurement time, and its
status. The same message goes over Zenoh between processes (``showctl agent``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from showctl.control.inputs import SharedStates


@dataclass(frozen=True)
class StateMessage:
    """What one drone tells the others.

    Attributes:
        drone: the drone's name.
        index: the drone's index in the show.
        t_s: show time the position was measured.
        position_m: (3,) estimated position, ENU.
        velocity_mps: (3,) estimated velocity, ENU.
        status: the drone's mode (records.DroneMode name).
        seq: message counter (increasing per drone).
    """

    drone: str
    index: int
    t_s: float
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    status: str = "SHOW"
    seq: int = 0

    def is_valid(self) -> bool:
        vals = (self.t_s, *self.position_m, *self.velocity_mps)
        return all(math.isfinite(v) for v in vals) and self.index >= 0


class InProcessBus:
    """All drones of one process share through arrays (no copies per drone).

    Args:
        n_drones: number of drones.
        peer_max_speed_mps: speed assumed for a silent peer when growing its margin.
        silent_after_s: a peer whose last message is older than this gets a growing margin,
            min(peer_max_speed × (age − silent_after), margin_cap_m).
        margin_cap_m: the largest margin.
    """

    def __init__(self, n_drones: int, peer_max_speed_mps: float = 3.5, silent_after_s: float = 0.2,
                 margin_cap_m: float = 3.0) -> None:
        self.n = n_drones
        self.positions_m = np.full((n_drones, 3), np.nan)
        self.velocities_mps = np.zeros((n_drones, 3))
        self.intents_mps = np.zeros((n_drones, 3))
        self.has_intent = np.zeros(n_drones, dtype=bool)
        self.stamps_s = np.full(n_drones, -np.inf)
        self.peer_max_speed_mps = peer_max_speed_mps
        self.silent_after_s = silent_after_s
        self.margin_cap_m = margin_cap_m

    def publish(self, mask: np.ndarray, positions_m: np.ndarray, velocities_mps: np.ndarray,
                stamps_s: np.ndarray, intents_mps: np.ndarray | None = None) -> None:
        """Drones in ``mask`` (N,) share their rows (finite rows only): estimated position and
        velocity, and optionally the velocity their controller commanded (intent)."""
        ok = mask & np.isfinite(positions_m).all(axis=1) & np.isfinite(stamps_s)
        self.positions_m[ok] = positions_m[ok]
        self.velocities_mps[ok] = np.where(np.isfinite(velocities_mps[ok]), velocities_mps[ok], 0.0)
        self.stamps_s[ok] = stamps_s[ok]
        if intents_mps is not None:
            good = ok & np.isfinite(intents_mps).all(axis=1)
            self.intents_mps[good] = intents_mps[good]
            self.has_intent[good] = True
            self.has_intent[ok & ~good] = False

    def snapshot(self, t_s: float) -> SharedStates:
        """What a controller sees at ``t_s``: every drone that has shared, with its age margin."""
        have = np.isfinite(self.positions_m).all(axis=1)
        ids = np.flatnonzero(have)
        age = t_s - self.stamps_s[ids]
        margin = np.clip(self.peer_max_speed_mps * (age - self.silent_after_s), 0.0, self.margin_cap_m)
        intents = np.where(self.has_intent[ids, None], self.intents_mps[ids], self.velocities_mps[ids])
        return SharedStates(ids, self.positions_m[ids], self.stamps_s[ids], self.velocities_mps[ids],
                            margin if np.any(margin > 0) else None, intents)
