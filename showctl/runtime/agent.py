"""``showctl agent``: one drone's controller in its own process, sharing its state over Zenoh.

Before the start the agent asks the conductor (queryable ``showctl/sync``) for its show hash, wall
clock and the run's epoch, a few times, with a fresh random nonce each time, and keeps the answer
with the shortest round trip among those **signed by the conductor's key and carrying its nonce**
(anyone may answer a Zenoh query; no one else can sign for the conductor, and an old answer does
not carry a new nonce). It refuses to fly (exit code 2) when the hash differs from its own compiled
show's (``CompiledShow.content_hash()``), when the clock offset exceeds ``max_clock_offset_s``, or
when its keys are missing, too open or not the bundle's. It then publishes its state (status READY)
and a signed READY telemetry until the conductor announces the start (a show-time-0 wall time in
the conductor's clock) and flies its own part of the show with a
:class:`~showctl.runtime.fly.FlySession` on a one-drone fleet (for virtual drones, its own
simulator: the drones are independent bodies), the peers' states coming from the
:class:`~showctl.runtime.zenoh_bus.ZenohBus`.

Each tick it publishes its telemetry (the drone's TickRecord row, link, battery, new events) for
the conductor's dashboard and log, and writes its own flight log (``--log``: an MCAP file with its
drone's ticks and events, its landing included, so a conductor that dies leaves the landing on
record). Operator actions arrive on the control key (:class:`ControlReceiver`: only messages
signed by the conductor in this run's epoch, inside the anti-replay window; each counts as a
heartbeat). Over mutual TLS (a ``tls/`` endpoint) its peers' states are taken on the transport's
word with audits (``ZenohBus(transport_origin=True)``); over plain TCP (loopback only) every state
of a peer within the verify radius is verified. If the conductor falls silent for longer than ``conductor_lost_after_s`` the agent lands
its drone in place. Everything it signs (state, telemetry) carries its drone's key; rejected
messages are counted by key and reason and raise SECURITY events (its log, the conductor's).
"""

from __future__ import annotations

import json
import math
import os
import secrets
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from showctl.compiled import CompiledShow
from showctl.errors import ConfigError, ShowctlError
from showctl.records import DroneMode, EventKind
from showctl.runtime.fly import FlyOptions, FlySession, OperatorAction, show_clock, sub_show, virtual_fleet
from showctl.runtime.zenoh_bus import (DOWN_STATUS, FUTURE_BOUND_S, SYNC_KEY, ZenohBus, control_key, make_verifier,
                                       open_session, show_prefix, telemetry_key, verify_radius_m)


class _AgentBus:
    """The runner's bus for one agent: the :class:`ZenohBus` (the peers' states, and this drone's
    out) plus this drone's own last shared state, kept as the simulator's bus keeps every drone's.

    ``snapshot`` hands the controller the same shared set a drone sees in the simulator — its own
    row included (id 0, the agent's one-drone show; the peers are show index + 1) — so that the LP
    splits it into the drone and its peers by the one rule (``control.inputs.own_rows``) and takes
    the velocity the peers see from the drone's own shared intent, as in simulation. (The bare
    ZenohBus left the own row out: the agent's avoidance and reciprocal rows used v_e instead.)
    Everything else is the ZenohBus's."""

    def __init__(self, bus: ZenohBus, peer_max_speed_mps: float, silent_after_s: float) -> None:
        from showctl.runtime.bus import InProcessBus

        self.bus = bus
        self._own = InProcessBus(1, peer_max_speed_mps=peer_max_speed_mps, silent_after_s=silent_after_s)

    def publish(self, mask, positions_m, velocities_mps, stamps_s, intents_mps=None) -> None:
        self._own.publish(np.asarray(mask, bool)[:1], positions_m[:1], velocities_mps[:1], stamps_s[:1],
                          None if intents_mps is None else intents_mps[:1])
        self.bus.publish(mask, positions_m, velocities_mps, stamps_s, intents_mps)

    def snapshot(self, t_s: float):
        from showctl.control.inputs import with_own_row

        return with_own_row(self._own.snapshot(t_s), self.bus.snapshot(t_s))

    def __getattr__(self, name):
        return getattr(self.bus, name)


def agent_bus(session, prefix: str, drone_names, own: int, **options) -> _AgentBus:
    """The bus an agent's runner uses (:class:`_AgentBus` round a :class:`ZenohBus`); ``options``
    are the ZenohBus's (peer_max_speed_mps, silent_after_s, margin_cap_m, status, sealer, verifier,
    now_s, verify_radius_m, far_verify_period_s)."""
    bus = ZenohBus(session, prefix, drone_names, own, **options)
    return _AgentBus(bus, bus.peer_max_speed_mps, bus.silent_after_s)


def shared_status(runner) -> str:
    """The status this agent's drone shares: its DroneMode's name, or :data:`DOWN_STATUS` once it
    is on the ground with its show over (handed over to land or stopped, and touching down)."""
    mode = DroneMode(int(runner.mode[0]))
    st = runner.last_state
    on_ground = st is not None and bool(np.asarray(st.on_ground)[0])
    if mode in (DroneMode.LANDED, DroneMode.STOPPED) and on_ground:
        return DOWN_STATUS
    return mode.name


class AgentRefused(ShowctlError):
    """The agent will not fly: wrong show, clock too far off, no conductor, or bad keys."""


@dataclass
class AgentConfig:
    drone: str
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    """Zenoh endpoints to listen on for the peers; empty: the connect endpoint's scheme on
    127.0.0.1 (loopback) or on every interface, at a free port (:func:`default_listen`)."""
    faults: str = "lab"
    seed: int = 0
    speedup: float = 1.0
    max_clock_offset_s: float = 0.05
    backend: str = "vertex"
    settle_timeout_s: float = 20.0
    wait_s: float = 30.0
    silent_after_s: float = 0.3
    """A peer older than this gets a growing margin."""
    conductor_lost_after_s: float = 3.0
    """Wall seconds without a conductor heartbeat before this drone lands in place."""
    rate_hz: float = 40.0
    key_dir: Path | None = None
    """The key directory with this drone's keys (``showctl keys make``); required."""
    log_path: Path | None = None
    """This agent's own MCAP flight log (None: none)."""
    far_verify_period_s: float = 1.0
    """Peers beyond the verify radius are verified at most once per this many seconds."""


def default_listen(connect: list[str]) -> list[str]:
    """Where an agent listens for its peers when not told: the first connect endpoint's scheme, on
    127.0.0.1 when that endpoint is loopback, else on every interface; a free port."""
    from showctl.security.transport import is_loopback

    if not connect:
        return []
    scheme = str(connect[0]).split("/", 1)[0]
    return [f"{scheme}/{'127.0.0.1' if is_loopback(connect[0]) else '[::]'}:0"]


@dataclass
class ClockSync:
    """Result of the clock check: ``offset_s`` = conductor wall − agent wall.

    Attributes:
        content_hash: the conductor's show hash (its signature verified over it).
        offset_s: conductor wall − agent wall, s.
        rtt_s: the round trip of the kept answer.
        epoch: the run's epoch (the conductor's).
    """

    content_hash: str
    offset_s: float
    rtt_s: float
    epoch: int = 0


def sync_with_conductor(session, bundle, show_hash: str, wait_s: float, wall: Callable[[], float] = time.time,
                        tries: int = 5, rejections=None) -> ClockSync:
    """Query the conductor's hash, clock and epoch (shortest round trip of ``tries`` answers that
    are signed by the conductor's key in ``bundle`` and carry the query's nonce; any other answer
    is counted in ``rejections`` under ``showctl/sync``)."""
    import zenoh

    from showctl.security import envelope

    def reject(reason: str) -> None:
        if rejections is not None:
            rejections.add(SYNC_KEY, reason)

    own = envelope.show_hash_bytes(show_hash)
    deadline = time.monotonic() + wait_s
    best: ClockSync | None = None
    got = 0
    while got < tries and time.monotonic() < deadline:
        nonce = secrets.token_hex(16)
        t0 = wall()
        replies = session.get(SYNC_KEY, payload=json.dumps({"nonce": nonce}).encode(), timeout=1.0,
                              target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
        for r in replies:
            ok = getattr(r, "ok", None)
            if ok is None:
                continue
            t1 = wall()
            env = envelope.parse(SYNC_KEY, ok.payload.to_bytes())
            if env is None:
                reject("unsigned or malformed")
                continue
            try:
                data = json.loads(env.payload)
                claimed = str(data["hash"])
                signed_for = own if envelope.verify(bundle.conductor, env, own) else \
                    (envelope.show_hash_bytes(claimed) if envelope.verify(bundle.conductor, env,
                                                                          envelope.show_hash_bytes(claimed)) else None)
                if signed_for is None:
                    reject("bad signature")
                    continue
                if data.get("nonce") != nonce:
                    reject("wrong nonce (an old answer)")
                    continue
                if int(data.get("epoch", -1)) != env.epoch:
                    reject("schema")
                    continue
                cs = ClockSync(signed_for.hex(), float(data["wall_s"]) - (t0 + t1) / 2, t1 - t0, env.epoch)
            except (ValueError, KeyError, TypeError):
                reject("schema")
                continue
            if not math.isfinite(cs.offset_s):
                reject("schema")
                continue
            got += 1
            if best is None or cs.epoch != best.epoch or cs.rtt_s < best.rtt_s:
                best = cs  # a new epoch: the conductor started again, its last answers count
        if got == 0:
            time.sleep(0.2)
    if best is None:
        raise AgentRefused(f"no conductor answered on {SYNC_KEY} within {wait_s:.0f} s with a reply signed by its key",
                           hint="start `showctl fly --distributed` first, or check --connect and --key-dir")
    return best


class ControlReceiver:
    """The conductor's control messages as one agent takes them (Zenoh's callback thread).

    Only messages signed by the conductor for the control key, in this run's epoch, inside the
    anti-replay window and stamped no more than ``future_bound_s`` ahead of the conductor's clock
    (as this agent estimates it) count — as a heartbeat, a start (the first start time signed is
    kept) and operator actions. Everything else is rejected and counted by the verifier.

    Args:
        verifier: the agent's :class:`~showctl.security.verifier.Verifier` (epoch set).
        key_expr: the control key.
        offset_s: conductor wall − agent wall (the sync).
        wall / mono: the agent's wall and monotonic clocks (injected).
    """

    def __init__(self, verifier, key_expr: str, offset_s: float = 0.0, wall: Callable[[], float] = time.time,
                 mono: Callable[[], float] = time.monotonic, future_bound_s: float = FUTURE_BOUND_S) -> None:
        self.verifier = verifier
        self.key_expr = key_expr
        self.offset_s = offset_s
        self._wall = wall
        self._mono = mono
        self.future_bound_s = future_bound_s
        self.start_wall_s: float | None = None
        self.last_heartbeat_mono: float = mono()
        self.actions: list[OperatorAction] = []
        self.accepted = 0
        self.lock = threading.Lock()
        self.started = threading.Event()

    def on_sample(self, sample) -> None:
        self.feed(str(sample.key_expr), sample.payload.to_bytes())

    def feed(self, key_expr: str, data: bytes) -> bool:
        """Take one message; True when it was the conductor's and counted."""
        v = self.verifier
        env = v.precheck(key_expr, data)
        if env is None:
            return False
        try:
            msg = json.loads(env.payload)
            kind = msg["type"]
            wall_s = float(msg["wall_s"])
            start = msg.get("start_wall_s")
            start = None if start is None else float(start)
            action = OperatorAction.from_json_dict(msg["action"]) if kind == "action" else None
            if kind not in ("start", "heartbeat", "action") or not math.isfinite(wall_s) or \
                    (start is not None and not math.isfinite(start)):
                raise ValueError(kind)
        except (ValueError, KeyError, TypeError, AttributeError):
            v.reject(key_expr, "schema")
            return False
        if wall_s - self.offset_s > self._wall() + self.future_bound_s:
            v.reject(key_expr, "timestamp ahead of the conductor's clock")
            return False
        if not v.verify(env):
            return False
        with self.lock:
            self.accepted += 1
            self.last_heartbeat_mono = self._mono()
            if start is not None and self.start_wall_s is None:
                self.start_wall_s = start
                self.started.set()
            if action is not None:
                self.actions.append(action)
        return True

    def take_actions(self) -> tuple[list[OperatorAction], float]:
        """The actions received since the last call, and the seconds since the last heartbeat."""
        with self.lock:
            actions, self.actions = self.actions, []
            return actions, self._mono() - self.last_heartbeat_mono


def run_agent(show: CompiledShow, cfg: AgentConfig, log: Callable[[str], None] = lambda m: None) -> int:
    """Fly one drone of ``show`` as an agent. Returns the exit code (0 landed, 1 not, 2 refused)."""
    from showctl.security.errors import KeyringError
    from showctl.security.keyring import load_keyring

    if cfg.drone not in show.drone_names:
        raise ConfigError(f"drone {cfg.drone!r} is not in show {show.name}", hint=f"one of {', '.join(show.drone_names)}")
    me = show.drone_names.index(cfg.drone)
    if cfg.key_dir is None:
        log(f"{cfg.drone}: refused: an agent needs its keys (--key-dir DIR, made by `showctl keys make`)")
        return 2
    try:
        keyring = load_keyring(cfg.key_dir, cfg.drone)
    except KeyringError as exc:
        log(f"{cfg.drone}: refused: {exc}")
        return 2
    full_hash = show.content_hash()
    prefix = show_prefix(full_hash)
    listen = cfg.listen or default_listen(cfg.connect)
    session = open_session(listen, cfg.connect, keyring, prefix, show.drone_names)
    log(f"{cfg.drone}: agent pid {os.getpid()}, keys {keyring.root} (signing key of {cfg.drone}"
        f"{', TLS certificate' if keyring.has_tls else ''})")
    try:
        return _run(show, cfg, me, full_hash, prefix, session, keyring, log)
    finally:
        try:
            session.close()
        except Exception:
            pass


def _run(show, cfg: AgentConfig, me: int, full_hash: str, prefix: str, session, keyring, log) -> int:
    from showctl.control import ControllerConfig, LPController
    from showctl.security.envelope import Sealer
    from showctl.security.transport import is_tls

    name = show.drone_names[me]
    verifier = make_verifier(keyring, full_hash, show.drone_names)
    try:
        sync = sync_with_conductor(session, keyring.bundle, full_hash, cfg.wait_s, rejections=verifier.rejections)
    except AgentRefused as exc:
        log(f"{name}: refused: {exc}")
        return 2
    if sync.content_hash != full_hash:
        log(f"{name}: refused: show hash mismatch (agent {full_hash[:12]}, conductor {sync.content_hash[:12]})")
        return 2
    if abs(sync.offset_s) > cfg.max_clock_offset_s:
        log(f"{name}: refused: clock offset {sync.offset_s * 1e3:.1f} ms to the conductor exceeds "
            f"{cfg.max_clock_offset_s * 1e3:.0f} ms (sync the clocks, e.g. chrony)")
        return 2
    log(f"{name}: show {full_hash[:12]} matches, clock offset {sync.offset_s * 1e3:+.2f} ms (rtt {sync.rtt_s * 1e3:.2f} ms), "
        f"signed by the conductor, epoch {sync.epoch:016x}")
    verifier.epoch = sync.epoch
    sealer = Sealer(keyring.signing_key, full_hash, sync.epoch)

    ctl = ControlReceiver(verifier, control_key(prefix), sync.offset_s)
    sub_ctl = session.declare_subscriber(control_key(prefix), ctl.on_sample)
    mine = sub_show(show, me)
    ccfg = ControllerConfig.from_stage(show.stage, show.profile, dt_s=1.0 / cfg.rate_hz)
    writer = None
    if cfg.log_path is not None:
        from showctl.flightlog.writer import FlightLogWriter

        try:
            writer = FlightLogWriter(cfg.log_path, mine, {"kind": "agent", "drone": name, "show_hash": full_hash,
                                                          "faults": cfg.faults, "seed": cfg.seed + me,
                                                          "speedup": cfg.speedup, "epoch": f"{sync.epoch:016x}"},
                                     display_rate_hz=0.0, background=True)  # the Foxglove scene is the conductor's
        except ShowctlError as exc:
            log(f"{name}: refused: {exc}")
            sub_ctl.undeclare()
            return 2
    fleet = virtual_fleet(mine, cfg.faults, cfg.seed + me)
    holder: dict = {}
    vmax = show.profile.max_horizontal_speed_mps
    bus = agent_bus(session, prefix, show.drone_names, me, peer_max_speed_mps=vmax,
                    silent_after_s=cfg.silent_after_s,
                    status=lambda: shared_status(holder["s"].runner) if "s" in holder else "READY",
                    sealer=sealer, verifier=verifier,
                    verify_radius_m=verify_radius_m(ccfg.d_safe_m, vmax, ccfg.avoidance_horizon_s,
                                                    cfg.far_verify_period_s),
                    far_verify_period_s=cfg.far_verify_period_s,
                    transport_origin=keyring.has_tls and any(is_tls(e) for e in cfg.connect))
    tkey = telemetry_key(prefix, name)
    tel_pub = session.declare_publisher(tkey)

    def tel(msg: dict) -> None:
        tel_pub.put(sealer.seal(tkey, json.dumps(msg).encode()))

    def log_alarms() -> list:
        alarms = verifier.rejections.alarms()
        for a in alarms:
            log(f"{name}: {a.message()}")
        return alarms

    # READY: share the pose at home until the start, and say so signed (the conductor's preflight
    # counts this drone ready only on it)
    state0 = fleet.read_state(0.0)
    deadline = time.monotonic() + cfg.wait_s
    k = 0
    while not ctl.started.wait(0.1):
        k += 1
        bus.put(-1e6 + k, state0.pose[0, :3], np.zeros(3), "READY")
        tel({"drone": name, "index": me, "phase": "ready", "rejected": verifier.n_rejected})
        log_alarms()
        if time.monotonic() > deadline:
            log(f"{name}: no start from the conductor within {cfg.wait_s:.0f} s")
            fleet.close()
            if writer is not None:
                writer.close()
            return 2
    start_local = ctl.start_wall_s - sync.offset_s  # type: ignore[operator]
    clock = show_clock(start_wall_s=start_local, speedup=cfg.speedup, wall=time.time)
    bus.set_clock(clock.now_s)
    opts = FlyOptions(rate_hz=cfg.rate_hz, settle_timeout_s=cfg.settle_timeout_s)
    n_sent = [0]
    conductor_lost = [False]

    def on_tick(rec, s: FlySession) -> None:
        actions, silent = ctl.take_actions()
        for a in actions:
            if a.drones is None:
                s.submit(OperatorAction(a.kind))
            elif me in a.drones:
                s.submit(OperatorAction(a.kind, (0,)))
        if silent > cfg.conductor_lost_after_s and not conductor_lost[0]:
            conductor_lost[0] = True
            s.runner._event(rec.t_s, EventKind.INFO, (0,), f"{name}: conductor silent {silent:.1f} s: landing in place")
            s.submit(OperatorAction("quit"))
        for a in log_alarms():
            s.runner._event(rec.t_s, EventKind.SECURITY, (0,), a.message(name),
                            security={"key": a.key_expr, "reason": a.reason, "new": a.new, "total": a.total})
        st = s.runner.last_state
        row = rec.to_json_dict()
        row["nearest_m"] = [bus.nearest_m(rec.est_pose[0, :3])]
        evs = []
        for e in s.runner.events[n_sent[0]:]:
            d = e.to_json_dict()
            d["drones"] = [me for _ in d["drones"]]
            evs.append(d)
        n_sent[0] = len(s.runner.events)
        tel({"drone": name, "index": me, "phase": "flying", "record": row,
             "link_ok": bool(st.link_ok[0]) if st is not None else True,
             "battery_frac": float(st.battery_frac[0]) if st is not None and math.isfinite(st.battery_frac[0]) else None,
             "on_ground": bool(st.on_ground[0]) if st is not None else False, "events": evs,
             "rejected": verifier.n_rejected})

    controller = LPController(ccfg, cfg.backend)
    session_ = FlySession(mine, fleet, controller, clock, opts, writer=writer, bus=bus, on_tick=on_tick)
    holder["s"] = session_

    def on_signal(signum, frame):
        session_.submit(OperatorAction("quit"))

    olds = []
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            olds.append((sig, signal.signal(sig, on_signal)))
    log(f"{name}: show time 0 at conductor wall {ctl.start_wall_s:.3f}")
    try:
        result = session_.run()
        # the last word to the peers: the run ends on the tick its drone touched down, whose
        # state went out as LANDED; DOWN tells them it will not move again (no growing margin
        # once this agent has exited)
        st = session_.runner.last_state
        if result.landed and st is not None and np.isfinite(st.pose[0, :3]).all():
            for _ in range(3):
                bus.bus.put_last_word(st.pose[0, :3], DOWN_STATUS)
                time.sleep(0.02)
    finally:
        for sig, old in olds:
            signal.signal(sig, old)
        fleet.close()
        bus.close()
        try:
            sub_ctl.undeclare()
        except Exception:
            pass
    # the last word: landed or not
    tel({"drone": name, "index": me, "phase": "done", "landed": bool(result.landed), "rejected": verifier.n_rejected})
    time.sleep(0.1)
    log(f"{name}: done, {'landed' if result.landed else 'NOT landed'}; rejected messages "
        f"{verifier.rejections.by_reason()}; signatures checked {verifier.n_verified}, peers' states taken on the "
        f"TLS origin {verifier.taken_unverified}, far peers' states left unverified {bus.bus.deferred}"
        + (f"; flight log {cfg.log_path}" if cfg.log_path is not None else ""))
    return 0 if result.landed else 1
