"""Inputs of one control step for a batch of drones, and what the other drones shared."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showctl.errors import ShapeError


@dataclass(frozen=True)
class SharedStates:
    """What the drones shared with each other (the paper shares positions only).

    Attributes:
        ids: (M,) integer ids of the sharing drones (the runner uses the drone index).
        positions_m: (M, 3) last shared positions.
        stamps_s: (M,) show time each position was measured.
        velocities_mps: (M, 3) shared velocities, or None (the paper's model does not use them).
        intents_mps: (M, 3) the velocity each peer's controller commanded for its next step, or None.
        margin_m: (M,) extra distance to keep from each peer (for example a margin that grows
            with the age of a silent peer's last message), or None for none.
    """

    ids: np.ndarray
    positions_m: np.ndarray
    stamps_s: np.ndarray
    velocities_mps: np.ndarray | None = None
    margin_m: np.ndarray | None = None
    intents_mps: np.ndarray | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        m = ids.size
        pos = np.asarray(self.positions_m, dtype=float)
        if pos.shape != (m, 3):
            raise ShapeError(f"shared positions must be ({m}, 3), got {pos.shape}")
        stamps = np.asarray(self.stamps_s, dtype=float)
        if stamps.shape != (m,):
            raise ShapeError(f"shared stamps must be ({m},), got {stamps.shape}")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "positions_m", pos)
        object.__setattr__(self, "stamps_s", stamps)
        if self.velocities_mps is not None:
            vel = np.asarray(self.velocities_mps, dtype=float)
            if vel.shape != (m, 3):
                raise ShapeError(f"shared velocities must be ({m}, 3), got {vel.shape}")
            object.__setattr__(self, "velocities_mps", vel)
        if self.intents_mps is not None:
            it = np.asarray(self.intents_mps, dtype=float)
            if it.shape != (m, 3):
                raise ShapeError(f"shared intents must be ({m}, 3), got {it.shape}")
            object.__setattr__(self, "intents_mps", it)
        if self.margin_m is not None:
            mar = np.asarray(self.margin_m, dtype=float)
            if mar.shape != (m,):
                raise ShapeError(f"shared margins must be ({m},), got {mar.shape}")
            object.__setattr__(self, "margin_m", mar)

    @property
    def n(self) -> int:
        return int(self.ids.size)

    @staticmethod
    def empty() -> SharedStates:
        return SharedStates(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))


@dataclass(frozen=True)
class ControlInputs:
    """One control step's inputs for N drones (each drone's LP uses only its own row and `shared`).

    Attributes:
        t_s: show time of the step.
        ids: (N,) ids of these drones (rows of `shared` with the same id are the drone itself and
            are left out of its LP).
        pose: (N, 4) estimated pose x_e = [x y z ψ] (m, rad).
        velocity: (N, 4) estimated velocity v_e = [ẋ ẏ ż ψ̇] (m/s, rad/s).
        pose_stamp_s: (N,) show time the pose was measured (localization's own timestamp).
        desired_pose: (N, 4) x_d from the trajectory.
        desired_velocity: (N, 4) v_d = ẋ_d, exact.
        shared: positions the other drones shared.
        desired_acceleration: (N, 4) ẍ_d, exact, or None (used by the acceleration feed-forward).
    """

    t_s: float
    ids: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    pose_stamp_s: np.ndarray
    desired_pose: np.ndarray
    desired_velocity: np.ndarray
    shared: SharedStates
    desired_acceleration: np.ndarray | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        n = ids.size
        object.__setattr__(self, "ids", ids)
        for name, shape in (
            ("pose", (n, 4)),
            ("velocity", (n, 4)),
            ("pose_stamp_s", (n,)),
            ("desired_pose", (n, 4)),
            ("desired_velocity", (n, 4)),
        ):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ShapeError(f"{name} must have shape {shape} for {n} drones, got {arr.shape}")
            object.__setattr__(self, name, arr)
        if self.desired_acceleration is not None:
            acc = np.asarray(self.desired_acceleration, dtype=float)
            if acc.shape != (n, 4):
                raise ShapeError(f"desired_acceleration must have shape {(n, 4)}, got {acc.shape}")
            object.__setattr__(self, "desired_acceleration", acc)
        if not isinstance(self.shared, SharedStates):
            raise ShapeError("shared must be a SharedStates")

    @property
    def n(self) -> int:
        return int(self.ids.size)

    @staticmethod
    def for_single(
        pose, velocity, desired_pose, desired_velocity, peers_m=None, t_s: float = 0.0,
        pose_age_s: float = 0.0,
    ) -> ControlInputs:
        """Convenience: one drone (id 0) with peers (ids 1..) given as an (m, 3) array."""
        peers = np.zeros((0, 3)) if peers_m is None else np.asarray(peers_m, float).reshape(-1, 3)
        shared = SharedStates(np.arange(1, peers.shape[0] + 1), peers, np.full(peers.shape[0], t_s))
        return ControlInputs(
            t_s=t_s,
            ids=np.array([0]),
            pose=np.asarray(pose, float).reshape(1, 4),
            velocity=np.asarray(velocity, float).reshape(1, 4),
            pose_stamp_s=np.array([t_s - pose_age_s]),
            desired_pose=np.asarray(desired_pose, float).reshape(1, 4),
            desired_velocity=np.asarray(desired_velocity, float).reshape(1, 4),
            shared=shared,
        )


@dataclass(frozen=True)
class PeerFaults:
    """Shared rows whose data is not finite: each is a localization fault of that peer.

    Attributes:
        ids: (K,) the peers' ids.
        reasons: K texts ("peer 3: shared position not finite (localization fault); left out").
        dropped: (K,) bool, True when the row is left out of every LP (no finite position, stamp or
            margin: the peer cannot be placed); False when only its velocity or intent is not
            finite (the peer is then treated as sharing none: the paper's static peer).
    """

    ids: np.ndarray
    reasons: tuple[str, ...]
    dropped: np.ndarray

    @property
    def n(self) -> int:
        return int(self.ids.size)


def finite_peers(shared: SharedStates) -> tuple[SharedStates, PeerFaults]:
    """The shared states every drone's LP is built from, and the faults found in them.

    One rule for every path (pruned or not, any backend): a row without a finite position, stamp
    or margin is left out; a row whose velocity or intent is not finite stays, as a peer that
    shares no velocity. Both are reported as localization faults of that peer. Vectorized; when
    every row is finite ``shared`` itself is returned.
    """
    m = shared.n
    pos_ok = np.isfinite(shared.positions_m).all(axis=1) & np.isfinite(shared.stamps_s)
    if shared.margin_m is not None:
        pos_ok &= np.isfinite(shared.margin_m)
    vel_ok = np.ones(m, dtype=bool)
    if shared.velocities_mps is not None:
        vel_ok &= np.isfinite(shared.velocities_mps).all(axis=1)
    if shared.intents_mps is not None:
        vel_ok &= np.isfinite(shared.intents_mps).all(axis=1)
    bad = ~(pos_ok & vel_ok)
    if not bad.any():
        return shared, PeerFaults(np.zeros(0, np.int64), (), np.zeros(0, bool))
    idx = np.flatnonzero(bad)
    reasons = []
    for k in idx:
        what = [name for name, arr in (("position", shared.positions_m), ("stamp", shared.stamps_s),
                                       ("margin", shared.margin_m), ("velocity", shared.velocities_mps),
                                       ("intent", shared.intents_mps))
                if arr is not None and not np.isfinite(arr[k]).all()]
        tail = "left out of every LP" if not pos_ok[k] else "treated as sharing no velocity"
        reasons.append(f"peer {int(shared.ids[k])}: shared {', '.join(what)} not finite (localization fault); {tail}")
    faults = PeerFaults(shared.ids[idx].copy(), tuple(reasons), ~pos_ok[idx])
    if pos_ok.all():
        return shared, faults
    keep = np.flatnonzero(pos_ok)

    def take(x):
        return None if x is None else x[keep]

    return SharedStates(shared.ids[keep], shared.positions_m[keep], shared.stamps_s[keep], take(shared.velocities_mps),
                        take(shared.margin_m), take(shared.intents_mps)), faults


def own_rows(shared: SharedStates, ids: np.ndarray) -> np.ndarray:
    """(N,) the row of ``shared`` that is each drone's own (same id), −1 where it shares none.

    The one rule that splits a drone's shared set into itself and its peers, wherever the set
    comes from (the simulator's bus, an agent's :func:`with_own_row`): every row whose id is not
    the drone's own is a peer; its own row, when there, says how the peers see it (its shared
    intent, build._own_shared_velocity)."""
    ids = np.asarray(ids, dtype=np.int64)
    if shared.n == 0:
        return np.full(ids.size, -1, dtype=np.int64)
    order = np.argsort(shared.ids, kind="stable")
    k = np.clip(np.searchsorted(shared.ids[order], ids), 0, shared.n - 1)
    row = order[k]
    return np.where(shared.ids[row] == ids, row, -1)


def with_own_row(own: SharedStates, peers: SharedStates) -> SharedStates:
    """One shared set from a drone's own last shared state and its peers' (rows concatenated, own
    first): what a ``showctl agent``, which hears only the others over Zenoh, hands its controller so
    that it sees the set the simulator's bus gives every drone. Absent velocities, intents or
    margins are taken as the buses take them (velocity 0, intent = velocity, margin 0)."""
    parts = (own, peers)

    def cat(name, width, default):
        arrs = [getattr(p, name) for p in parts]
        if all(a is None for a in arrs):
            return None
        return np.concatenate([default(p) if a is None else a for p, a in zip(parts, arrs)]).reshape(-1, *width)

    vel = cat("velocities_mps", (3,), lambda p: np.zeros((p.n, 3)))
    intents = cat("intents_mps", (3,), lambda p: p.velocities_mps if p.velocities_mps is not None else np.zeros((p.n, 3)))
    margin = cat("margin_m", (), lambda p: np.zeros(p.n))
    return SharedStates(np.concatenate([own.ids, peers.ids]), np.concatenate([own.positions_m, peers.positions_m]),
                        np.concatenate([own.stamps_s, peers.stamps_s]), vel, margin, intents)
