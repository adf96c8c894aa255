"""The shared state message over Zenoh, between processes and machines (``showctl agent``).

Key expressions (``<show>`` = the first 12 hex digits of ``CompiledShow.content_hash()``)::

    showctl/<show>/drone/<name>/state       StateMessage, JSON, every tick (what peers avoid)
    showctl/<show>/drone/<name>/telemetry   the drone's TickRecord row + link/battery/events (conductor)
    showctl/<show>/conductor/control        start time, heartbeats and operator actions (conductor → agents)
    showctl/sync                            queryable: the conductor's show hash, wall clock and epoch

In a run every message is signed (:mod:`showctl.security.envelope`): the conductor signs the control
key and its sync replies, each drone's agent its own state and telemetry, each signature covering
the key, the show hash, the run's epoch (drawn by the conductor), the sequence number and the
payload. A receiver checks, cheapest first: the envelope, the epoch, the stream's anti-replay
window, its verification budget, the signature (:class:`~showctl.security.verifier.Verifier`); then
the payload (:class:`StateValidator`): JSON with exactly the schema's fields, finite numbers, the
drone's name equal to the one in the key and known to the show with the same index, its sequence
number the envelope's, its show time at most :data:`FUTURE_BOUND_S` ahead of the receiver's show
clock and newer than the drone's last accepted state. Every rejection is counted by key and reason.

Signatures are verified in Zenoh's callback thread, never in the control loop's. Over plain TCP an
agent verifies every state of the peers within its ``verify_radius_m`` (the ones it may have to
avoid), the others once per ``far_verify_period_s`` or when their status changes; over mutual TLS
with the show's access control it takes a peer's states on the transport's word and audits them
(:class:`ZenohBus`, ``transport_origin``).

With a ``tls/`` endpoint the session also runs Zenoh's mutual TLS and access control
(:mod:`showctl.security.transport`, :func:`open_session`).

:class:`ZenohBus` is the runner's bus in an agent: it publishes its own drone's state and gives
the controller the peers' last states, with a margin that grows with a silent peer's age
(``peer_max_speed × (age − silent_after)``, capped) — a peer that stopped talking keeps its last
position as an obstacle; a peer whose last word was :data:`DOWN_STATUS` keeps it with no margin.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from showctl.control.inputs import SharedStates
from showctl.errors import ConfigError
from showctl.runtime.bus import StateMessage

SYNC_KEY = "showctl/sync"

DOWN_STATUS = "DOWN"
"""The status a drone shares once it is on the ground with its show over (landed, or stopped and
down): it cannot move again, so a peer keeps it as an obstacle without a growing margin even
after its agent has exited. (A silent peer still in the air may be anywhere its speed allows.)"""

FUTURE_BOUND_S = 0.5
"""A state or telemetry stamped more than this (show seconds) ahead of the receiver's show clock is
rejected: the clocks agree within the agents' 50 ms offset check, delivery takes milliseconds, and
one message stamped far ahead could otherwise hide every later true state as "not newer" (a
forged t_s = 1e9 hid a drone from its peers before issue 20)."""

NOT_NEWER = "not newer"


def show_prefix(content_hash: str) -> str:
    """``showctl/<first 12 hex digits>``: the key space of one show."""
    return f"showctl/{content_hash[:12]}"


def state_key(prefix: str, name: str) -> str:
    return f"{prefix}/drone/{name}/state"


def telemetry_key(prefix: str, name: str) -> str:
    return f"{prefix}/drone/{name}/telemetry"


def control_key(prefix: str) -> str:
    return f"{prefix}/conductor/control"


def key_owner(prefix: str, drone_names: Sequence[str]) -> Callable[[str], str | None]:
    """Who signs a key expression of the show: "conductor" for the control key and the sync
    replies, the drone for its state and telemetry, None for anything else."""
    names = set(drone_names)
    ctl = control_key(prefix)

    def owner(key: str) -> str | None:
        key = str(key)
        if key == ctl or key == SYNC_KEY:
            return "conductor"
        parts = key.split("/")
        if key.startswith(prefix + "/") and len(parts) == 5 and parts[2] == "drone" and parts[4] in ("state", "telemetry"):
            return parts[3] if parts[3] in names else None
        return None

    return owner


def make_verifier(keyring, show_hash: str, drone_names: Sequence[str], epoch: int | None = None,
                  clock: Callable[[], float] = time.monotonic):
    """A :class:`~showctl.security.verifier.Verifier` for this show's keys (``keyring.bundle``)."""
    from showctl.security.verifier import Verifier

    return Verifier(keyring.bundle, show_hash, key_owner(show_prefix(show_hash), drone_names), epoch, clock=clock)


def zenoh_config(listen: Sequence[str] = (), connect: Sequence[str] = (), multicast: bool = False,
                 tls: dict | None = None, access_control: dict | None = None):
    """A peer-mode Zenoh config; multicast scouting off unless asked (tests stay on loopback).
    ``tls`` is ``transport/link/tls``, ``access_control`` Zenoh's ACL
    (:mod:`showctl.security.transport`)."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "true" if multicast else "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))  # never Zenoh's default: every interface
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if tls is not None:
        c.insert_json5("transport/link/tls", json.dumps(tls))
    if access_control is not None:
        c.insert_json5("access_control", json.dumps(access_control))
    return c


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = (), keyring=None, prefix: str | None = None,
                 drone_names: Sequence[str] = ()):
    """Open a Zenoh session (ConfigError with the endpoint on failure).

    With a ``tls/`` endpoint among ``listen`` and ``connect``, ``keyring`` gives this party's
    certificate and the show's CA (mutual TLS), and ``prefix`` with ``drone_names`` the show's
    access control (:func:`showctl.security.transport.access_control`)."""
    import zenoh

    from showctl.security import transport

    tls = acl = None
    if any(transport.is_tls(e) for e in (*listen, *connect)):
        if keyring is None:
            raise ConfigError("a tls/ endpoint needs keys (certificates from the show's CA)",
                              hint="give --key-dir DIR (made by `showctl keys make`)")
        tls = transport.tls_config(keyring)
        if prefix is not None:
            acl = transport.access_control(prefix, drone_names)
    try:
        return zenoh.open(zenoh_config(listen, connect, tls=tls, access_control=acl))
    except Exception as exc:  # zenoh raises its own ZError
        raise ConfigError(f"cannot open a Zenoh session (listen {list(listen)}, connect {list(connect)}): {exc}",
                          hint="endpoints look like tls/127.0.0.1:7447 or tcp/127.0.0.1:7447") from None


class _StateWire(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    drone: str
    index: int
    t_s: float
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    status: str
    seq: int
    intent_mps: tuple[float, float, float] | None = None
    """The velocity the drone's controller commanded for its next step (issue 9), optional."""


def encode_state(msg: StateMessage, intent_mps=None) -> bytes:
    """StateMessage (and optionally the controller's intent, (3,) m/s) → JSON bytes."""
    d = {"drone": msg.drone, "index": msg.index, "t_s": msg.t_s, "position_m": list(msg.position_m),
         "velocity_mps": list(msg.velocity_mps), "status": msg.status, "seq": msg.seq}
    if intent_mps is not None:
        d["intent_mps"] = [float(x) for x in intent_mps]
    return json.dumps(d).encode()


def name_from_key(key: str) -> str | None:
    parts = str(key).split("/")
    if len(parts) >= 5 and parts[-3] == "drone":
        return parts[-2]
    return None


class StateValidator:
    """Checks incoming state payloads; keeps counts of what was accepted and rejected.

    Args:
        drone_names: the show's drones (index i ↔ name i).
        now_s: the receiver's show time (None: no bound on how far ahead a stamp may be).
        future_bound_s: how far ahead of ``now_s()`` a stamp may be (:data:`FUTURE_BOUND_S`).

    Order is judged by show time only (strictly newer than the drone's last accepted state);
    sequence numbers are the signed envelope's window's (:mod:`showctl.security.window`), so a
    huge seq can lock no one out.
    """

    def __init__(self, drone_names: Sequence[str], now_s: Callable[[], float] | None = None,
                 future_bound_s: float = FUTURE_BOUND_S) -> None:
        self.names = tuple(drone_names)
        self._index = {n: i for i, n in enumerate(self.names)}
        self.last_t_s = np.full(len(self.names), -np.inf)
        self.now_s = now_s
        self.future_bound_s = future_bound_s
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self._lock = threading.Lock()

    @property
    def n_rejected(self) -> int:
        return sum(self.rejected.values())

    def check(self, key: str, payload: bytes) -> StateMessage | None:
        """The message if valid (and then it becomes the drone's latest), else None (counted)."""
        got = self.check_with_intent(key, payload)
        return None if got is None else got[0]

    def check_with_intent(self, key: str, payload: bytes) -> tuple[StateMessage, np.ndarray | None] | None:
        """Like :meth:`check`, with the shared intent ((3,) m/s or None)."""
        reason, msg, intent = self.inspect(key, payload)
        if reason:
            with self._lock:
                self.rejected[reason] += 1
            return None
        assert msg is not None
        if not self.take_if_newer(msg):
            with self._lock:
                self.rejected[NOT_NEWER] += 1
            return None
        return msg, intent

    def inspect(self, key: str, payload: bytes) -> tuple[str, StateMessage | None, np.ndarray | None]:
        """The payload's checks without counting: (reason or '', message, intent)."""
        try:
            data = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return "not JSON", None, None
        if not isinstance(data, dict):
            return "schema", None, None
        try:
            w = _StateWire.model_validate(_json_floats(data))
        except ValidationError:
            return "schema", None, None
        msg = StateMessage(w.drone, w.index, w.t_s, w.position_m, w.velocity_mps, w.status, w.seq)
        intent = None if w.intent_mps is None else np.array(w.intent_mps, dtype=float)
        if not msg.is_valid() or (intent is not None and not np.isfinite(intent).all()):
            return "non-finite", None, None
        if name_from_key(key) != msg.drone:
            return "name does not match key", None, None
        if self._index.get(msg.drone) != msg.index:
            return "unknown drone or index", None, None
        if self.now_s is not None and msg.t_s > self.now_s() + self.future_bound_s:
            return "timestamp ahead of the show clock", None, None
        return "", msg, intent

    def take_if_newer(self, msg: StateMessage) -> bool:
        """Make ``msg`` the drone's latest if it is newer than the last one (True), else False."""
        with self._lock:
            i = msg.index
            if not msg.t_s > self.last_t_s[i]:
                return False
            self.last_t_s[i] = msg.t_s
            self.accepted += 1
        return True

    # before issue 20 the checks were private; kept for callers of the old name
    _check = inspect


def _json_floats(d: dict[str, Any]) -> dict[str, Any]:
    """JSON has one number type: let integers stand for floats where floats are expected (strict
    mode would refuse ``1`` for a float), and turn the non-standard NaN/Infinity into floats."""
    out = dict(d)
    for k in ("t_s",):
        if isinstance(out.get(k), int) and not isinstance(out.get(k), bool):
            out[k] = float(out[k])
    for k in ("position_m", "velocity_mps", "intent_mps"):
        v = out.get(k)
        if isinstance(v, list):
            out[k] = tuple(float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in v)
    return out


class PeerTable:
    """The latest valid state of every drone, by show index (thread-safe)."""

    def __init__(self, n_drones: int) -> None:
        self.positions_m = np.full((n_drones, 3), np.nan)
        self.velocities_mps = np.zeros((n_drones, 3))
        self.stamps_s = np.full(n_drones, -np.inf)
        self.status = ["" for _ in range(n_drones)]
        self.intents_mps = np.zeros((n_drones, 3))
        self.has_intent = np.zeros(n_drones, dtype=bool)
        self.lock = threading.Lock()

    def update(self, msg: StateMessage, intent_mps: np.ndarray | None = None) -> None:
        with self.lock:
            i = msg.index
            self.has_intent[i] = intent_mps is not None
            if intent_mps is not None:
                self.intents_mps[i] = intent_mps
            self.positions_m[i] = msg.position_m
            self.velocities_mps[i] = msg.velocity_mps
            self.stamps_s[i] = msg.t_s
            self.status[i] = msg.status


def verify_radius_m(d_safe_m: float, max_speed_mps: float, horizon_s: float, far_verify_period_s: float) -> float:
    """Within this distance a peer's every state is verified: the safe distance plus what two
    drones at full speed close in the avoidance horizon and one far-verification period
    (``d_safe + 2 v_max (horizon + period)``); beyond it a peer cannot become one the LP has to
    avoid before its next verified state."""
    return float(d_safe_m + 2.0 * max_speed_mps * (horizon_s + far_verify_period_s))


class ZenohBus:
    """The runner's bus for one agent: own state out, the peers' states in.

    Args:
        session: an open Zenoh session.
        prefix: the show's key prefix (:func:`show_prefix`).
        drone_names: all the show's drones.
        own: this agent's drone index in the show.
        peer_max_speed_mps / silent_after_s / margin_cap_m: the silent-peer margin
            ``clip(peer_max_speed × (age − silent_after), 0, cap)``.
        status: returns this drone's status text (DroneMode name) at publish time.
        sealer: signs this drone's states (:class:`~showctl.security.envelope.Sealer`); None
            sends them unsigned (in-process tests only).
        verifier: checks the peers' signed states; None accepts unsigned ones (tests only).
        now_s: the show clock the stamps are bounded by (:data:`FUTURE_BOUND_S`); None: none.
        verify_radius_m: peers whose last verified or claimed position is within this distance of
            this drone are verified at every message (:func:`verify_radius_m`); inf: all.
        far_verify_period_s: the others, at most once per this many seconds (and whenever their
            status changes); what is not verified is dropped (counted in :attr:`deferred`).
        transport_origin: the session runs mutual TLS with the show's access control, so only a
            drone's own certificate can put on its state key: a peer's states are then taken
            without their signature checked (the window still applies), except audits — its first
            state, every status change, and one state per ``far_verify_period_s`` within the verify
            radius (``audit_far_s`` beyond it). A failed audit (bad signature: that drone's TLS key
            or the CA's is in other hands) raises the alarm and every later state of that peer is
            verified (:attr:`suspects`).
        audit_far_s: the audit period of peers beyond the verify radius (transport origin).
        mono: the monotonic clock of those periods (injected).
    """

    def __init__(self, session, prefix: str, drone_names: Sequence[str], own: int, peer_max_speed_mps: float = 3.5,
                 silent_after_s: float = 0.2, margin_cap_m: float = 3.0,
                 status: Callable[[], str] | None = None, sealer=None, verifier=None,
                 now_s: Callable[[], float] | None = None, verify_radius_m: float = math.inf,
                 far_verify_period_s: float = 1.0, transport_origin: bool = False, audit_far_s: float = 10.0,
                 mono: Callable[[], float] = time.monotonic) -> None:
        self.session = session
        self.prefix = prefix
        self.names = tuple(drone_names)
        self.own = int(own)
        self.peer_max_speed_mps = peer_max_speed_mps
        self.silent_after_s = silent_after_s
        self.margin_cap_m = margin_cap_m
        self.status = status or (lambda: "SHOW")
        self.sealer = sealer
        self.verifier = verifier
        self.validator = StateValidator(self.names, now_s)
        self.peers = PeerTable(len(self.names))
        self.verify_radius_m = float(verify_radius_m)
        self.far_verify_period_s = float(far_verify_period_s)
        self._mono = mono
        self._verified_mono = np.full(len(self.names), -math.inf)
        self._verified_status = ["" for _ in self.names]
        self._verified_pos = np.full((len(self.names), 3), np.nan)
        self.transport_origin = bool(transport_origin)
        self.audit_far_s = float(audit_far_s)
        self.suspects = np.zeros(len(self.names), dtype=bool)
        """Peers whose audit failed: every later state of theirs is verified."""
        self._own_pos = np.full(3, np.nan)
        self.deferred = 0
        """Far peers' states dropped unverified (not rejections: the next verified one follows
        within ``far_verify_period_s``)."""
        self._seq = 0
        self._last_t = -math.inf
        self._key = state_key(prefix, self.names[self.own])
        self._pub = session.declare_publisher(self._key)
        self._sub = session.declare_subscriber(f"{prefix}/drone/*/state", self._on_sample)

    def set_clock(self, now_s: Callable[[], float] | None) -> None:
        """The show clock that bounds the peers' stamps (set when the show clock starts)."""
        self.validator.now_s = now_s

    @property
    def n_rejected(self) -> int:
        """Rejected states (payload and, when signed, envelope and signature)."""
        return self.validator.n_rejected + (self.verifier.n_rejected if self.verifier is not None else 0)

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        if key == self._key:  # this drone's own states, delivered back by the local session
            return
        data = sample.payload.to_bytes()
        if self.verifier is None:
            got = self.validator.check_with_intent(key, data)
        else:
            got = self._check_signed(key, data)
        if got is not None and got[0].index != self.own and got[0].status != "READY":
            self.peers.update(*got)  # READY (before the start) is for the conductor only

    def _check_signed(self, key: str, data: bytes):
        v = self.verifier
        env = v.precheck(key, data)
        if env is None:
            return None
        reason, msg, intent = self.validator.inspect(key, env.payload)
        if not reason and msg is not None and msg.seq != env.seq:
            reason = "seq does not match the envelope"
        if reason:
            v.reject(key, reason)
            return None
        assert msg is not None
        i = msg.index
        if i != self.own and self.transport_origin and not self.suspects[i] and not self._audit_due(i, msg):
            if not v.take_unverified(env):
                return None
        elif i != self.own and not self.suspects[i] and not self.transport_origin and not self._wanted(i, msg):
            self.deferred += 1
            return None
        else:
            why = v.verify_reason(env)
            if why:
                if why == "bad signature" and self.transport_origin:
                    self.suspects[i] = True  # the transport's word is no longer enough for this peer
                return None
            self._verified_mono[i] = self._mono()
            self._verified_status[i] = msg.status
            self._verified_pos[i] = msg.position_m
        if not self.validator.take_if_newer(msg):
            v.reject(key, NOT_NEWER)
            return None
        return msg, intent

    def _audit_due(self, i: int, msg: StateMessage) -> bool:
        """Transport origin: check this state's signature now? Its first, a status change, and
        one per period (``far_verify_period_s`` within the verify radius, ``audit_far_s`` beyond)."""
        last = self._verified_mono[i]
        if not math.isfinite(last) or msg.status != self._verified_status[i]:
            return True
        since = self._mono() - last
        if since < self.far_verify_period_s:  # the near period is the shorter: not due either way
            return False
        own, r = self._own_pos, self.verify_radius_m
        # near when it says so or when its last verified state did: a state claiming to be far
        # does not stretch its own audit period
        near = not np.isfinite(own).all() or np.linalg.norm(np.asarray(msg.position_m) - own) <= r or \
            np.linalg.norm(self._verified_pos[i] - own) <= r
        return near or since >= self.audit_far_s

    def _wanted(self, i: int, msg: StateMessage) -> bool:
        """Verify this state now? Always for a peer near this drone (claimed or last verified
        position within the radius), on a status change, and once per period for the others."""
        if not math.isfinite(self.verify_radius_m):
            return True
        own = self._own_pos
        with self.peers.lock:
            last = self.peers.positions_m[i].copy()
            last_status = self.peers.status[i]
        if not np.isfinite(own).all() or msg.status != last_status:
            return True
        r = self.verify_radius_m
        if np.linalg.norm(np.asarray(msg.position_m) - own) <= r or not np.isfinite(last).all() \
                or np.linalg.norm(last - own) <= r:
            return True
        return self._mono() - self._verified_mono[i] >= self.far_verify_period_s

    def put(self, t_s: float, position_m, velocity_mps, status: str | None = None, intent_mps=None) -> None:
        """Publish this drone's state (skipped when not finite or not newer than the last)."""
        pos = tuple(float(x) for x in position_m)
        vel = tuple(float(x) if math.isfinite(x) else 0.0 for x in velocity_mps)
        if not (math.isfinite(t_s) and all(math.isfinite(x) for x in pos)) or t_s <= self._last_t:
            return
        self._seq += 1
        self._last_t = t_s
        self._own_pos = np.array(pos)
        msg = StateMessage(self.names[self.own], self.own, float(t_s), pos, vel, status or self.status(), self._seq)  # type: ignore[arg-type]
        if intent_mps is not None and not np.isfinite(np.asarray(intent_mps, float)).all():
            intent_mps = None
        payload = encode_state(msg, intent_mps)
        self._pub.put(payload if self.sealer is None else self.sealer.seal(self._key, payload, seq=self._seq))

    def put_last_word(self, position_m, status: str) -> None:
        """Publish a final state at rest (e.g. :data:`DOWN_STATUS` after touch-down), stamped just
        after the last one so that peers accept it as newer."""
        t = self._last_t + 1e-3 if math.isfinite(self._last_t) else 0.0
        self.put(t, position_m, (0.0, 0.0, 0.0), status)

    # --- the runner's bus interface ------------------------------------------------------------
    def publish(self, mask: np.ndarray, positions_m: np.ndarray, velocities_mps: np.ndarray, stamps_s: np.ndarray,
                intents_mps: np.ndarray | None = None) -> None:
        """Row 0 is this drone (the agent's one-drone show); ``intents_mps`` (1, 3) optional."""
        if bool(np.asarray(mask)[0]):
            self.put(float(stamps_s[0]), positions_m[0], velocities_mps[0],
                     intent_mps=None if intents_mps is None else intents_mps[0])

    def snapshot(self, t_s: float) -> SharedStates:
        """The peers (ids = show index + 1, so they never clash with the agent's own id 0)."""
        with self.peers.lock:
            have = np.isfinite(self.peers.positions_m).all(axis=1)
            have[self.own] = False
            ids = np.flatnonzero(have)
            pos = self.peers.positions_m[ids].copy()
            vel = self.peers.velocities_mps[ids].copy()
            stamps = self.peers.stamps_s[ids].copy()
            intents = np.where(self.peers.has_intent[ids, None], self.peers.intents_mps[ids], vel)
            down = np.array([self.peers.status[i] == DOWN_STATUS for i in ids], dtype=bool)
        age = t_s - stamps
        margin = np.clip(self.peer_max_speed_mps * (age - self.silent_after_s), 0.0, self.margin_cap_m)
        # a drone down on the ground cannot move: its agent exiting (the end of its part of the
        # show) must not grow it into an obstacle the others flee from (seen: a drone 2 m beside a
        # finished one climbed to 3.4 m while "landing")
        margin[down] = 0.0
        return SharedStates(ids + 1, pos, stamps, vel, margin if np.any(margin > 0) else None, intents)

    def nearest_m(self, position_m: np.ndarray) -> float:
        """Distance from ``position_m`` to the nearest peer's last position (inf when none)."""
        with self.peers.lock:
            p = self.peers.positions_m.copy()
        p[self.own] = np.nan
        ok = np.isfinite(p).all(axis=1)
        if not ok.any() or not np.isfinite(position_m).all():
            return math.inf
        return float(np.min(np.linalg.norm(p[ok] - np.asarray(position_m)[:3], axis=1)))

    def close(self) -> None:
        for h in (self._sub, self._pub):
            try:
                h.undeclare()
            except Exception:
                pass
