"""``showctl agent``: one drone's controller in its own process, sharing its state over Zenoh.

Before the start the agent asks the conductor (queryable ``showctl/sync``) for its show hash and
wall clock, a few times, keeping the answer with the shortest round trip: it refuses to fly when
the hash differs from its own compiled show's (``CompiledShow.content_hash()``) or when the clock
offset exceeds ``max_clock_offset_s`` (exit code 2). It then publishes its state (status READY) until
the conductor announces the start (a show-time-0 wall time in the conductor's clock) and flies its
own part of the show with a :class:`~showctl.runtime.fly.FlySession` on a one-drone fleet (for
virtual drones, its own simulator: the drones are independent bodies), the peers' states coming
from the :class:`~showctl.runtime.zenoh_bus.ZenohBus`.

Each tick it publishes its telemetry (the drone's TickRecord row, link, battery, new events) for
the conductor's dashboard and log. Operator actions arrive on the control key. If the conductor
falls silent for longer than ``conductor_lost_after_s`` the agent lands its drone in place.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from showctl.compiled import CompiledShow
from showctl.errors import ConfigError, ShowctlError
from showctl.records import DroneMode, EventKind
from showctl.runtime.fly import FlyOptions, FlySession, OperatorAction, show_clock, sub_show, virtual_fleet
from showctl.runtime.zenoh_bus import (DOWN_STATUS, SYNC_KEY, ZenohBus, control_key, open_session, show_prefix, telemetry_key)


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
    are the ZenohBus's (peer_max_speed_mps, silent_after_s, margin_cap_m, status)."""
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
    """The agent will not fly: wrong show, clock too far off, or no conductor."""


@dataclass
class AgentConfig:
    drone: str
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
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


@dataclass
class ClockSync:
    """Result of the clock check: ``offset_s`` = conductor wall − agent wall."""

    content_hash: str
    offset_s: float
    rtt_s: float


def sync_with_conductor(session, wait_s: float, wall: Callable[[], float] = time.time, tries: int = 5) -> ClockSync:
    """Query the conductor's hash and clock (shortest round trip of ``tries`` answers)."""
    deadline = time.monotonic() + wait_s
    best: ClockSync | None = None
    got = 0
    while got < tries and time.monotonic() < deadline:
        t0 = wall()
        replies = session.get(SYNC_KEY, timeout=1.0)
        for r in replies:
            ok = getattr(r, "ok", None)
            if ok is None:
                continue
            t1 = wall()
            try:
                data = json.loads(ok.payload.to_bytes())
                cs = ClockSync(str(data["hash"]), float(data["wall_s"]) - (t0 + t1) / 2, t1 - t0)
            except (ValueError, KeyError, TypeError):
                continue
            got += 1
            if best is None or cs.rtt_s < best.rtt_s:
                best = cs
        if got == 0:
            time.sleep(0.2)
    if best is None:
        raise AgentRefused(f"no conductor answered on {SYNC_KEY} within {wait_s:.0f} s",
                           hint="start `showctl fly --distributed` first, or check --connect")
    return best


class _Control:
    """Latest control state from the conductor (written by the Zenoh thread)."""

    def __init__(self) -> None:
        self.start_wall_s: float | None = None
        self.last_heartbeat_mono: float = time.monotonic()
        self.last_seq = 0
        self.actions: list[OperatorAction] = []
        self.lock = threading.Lock()
        self.started = threading.Event()


def run_agent(show: CompiledShow, cfg: AgentConfig, log: Callable[[str], None] = lambda m: None) -> int:
    """Fly one drone of ``show`` as an agent. Returns the exit code (0 landed, 1 not, 2 refused)."""
    if cfg.drone not in show.drone_names:
        raise ConfigError(f"drone {cfg.drone!r} is not in show {show.name}", hint=f"one of {', '.join(show.drone_names)}")
    me = show.drone_names.index(cfg.drone)
    full_hash = show.content_hash()
    prefix = show_prefix(full_hash)
    session = open_session(cfg.listen, cfg.connect)
    try:
        return _run(show, cfg, me, full_hash, prefix, session, log)
    finally:
        try:
            session.close()
        except Exception:
            pass


def _run(show, cfg: AgentConfig, me: int, full_hash: str, prefix: str, session, log) -> int:
    from showctl.control import ControllerConfig, LPController

    name = show.drone_names[me]
    try:
        sync = sync_with_conductor(session, cfg.wait_s)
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
    log(f"{name}: show {full_hash[:12]} matches, clock offset {sync.offset_s * 1e3:+.2f} ms (rtt {sync.rtt_s * 1e3:.2f} ms)")

    ctl = _Control()

    def on_control(sample) -> None:
        try:
            data = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with ctl.lock:
            ctl.last_heartbeat_mono = time.monotonic()
            if data.get("start_wall_s") is not None and ctl.start_wall_s is None:
                ctl.start_wall_s = float(data["start_wall_s"])
                ctl.started.set()
            if data.get("type") == "action":
                seq = int(data.get("seq", 0))
                if seq > ctl.last_seq:
                    ctl.last_seq = seq
                    try:
                        ctl.actions.append(OperatorAction.from_json_dict(data["action"]))
                    except (ValueError, KeyError, TypeError):
                        pass

    sub_ctl = session.declare_subscriber(control_key(prefix), on_control)
    mine = sub_show(show, me)
    ccfg = ControllerConfig.from_stage(show.stage, show.profile, dt_s=1.0 / cfg.rate_hz)
    fleet = virtual_fleet(mine, cfg.faults, cfg.seed + me)
    holder: dict = {}
    bus = agent_bus(session, prefix, show.drone_names, me, peer_max_speed_mps=show.profile.max_horizontal_speed_mps,
                    silent_after_s=cfg.silent_after_s,
                    status=lambda: shared_status(holder["s"].runner) if "s" in holder else "READY")
    tel_pub = session.declare_publisher(telemetry_key(prefix, name))

    # READY: share the pose at home until the start
    state0 = fleet.read_state(0.0)
    deadline = time.monotonic() + cfg.wait_s
    k = 0
    while not ctl.started.wait(0.1):
        k += 1
        bus.put(-1e6 + k, state0.pose[0, :3], np.zeros(3), "READY")
        tel_pub.put(json.dumps({"drone": name, "index": me, "phase": "ready"}).encode())
        if time.monotonic() > deadline:
            log(f"{name}: no start from the conductor within {cfg.wait_s:.0f} s")
            fleet.close()
            return 2
    start_local = ctl.start_wall_s - sync.offset_s  # type: ignore[operator]
    clock = show_clock(start_wall_s=start_local, speedup=cfg.speedup, wall=time.time)
    opts = FlyOptions(rate_hz=cfg.rate_hz, settle_timeout_s=cfg.settle_timeout_s)
    n_sent = [0]
    conductor_lost = [False]

    def on_tick(rec, s: FlySession) -> None:
        with ctl.lock:
            actions, ctl.actions = ctl.actions, []
            silent = time.monotonic() - ctl.last_heartbeat_mono
        for a in actions:
            if a.drones is None:
                s.submit(OperatorAction(a.kind))
            elif me in a.drones:
                s.submit(OperatorAction(a.kind, (0,)))
        if silent > cfg.conductor_lost_after_s and not conductor_lost[0]:
            conductor_lost[0] = True
            s.runner._event(rec.t_s, EventKind.INFO, (0,), f"{name}: conductor silent {silent:.1f} s: landing in place")
            s.submit(OperatorAction("quit"))
        st = s.runner.last_state
        row = rec.to_json_dict()
        row["nearest_m"] = [bus.nearest_m(rec.est_pose[0, :3])]
        evs = []
        for e in s.runner.events[n_sent[0]:]:
            d = e.to_json_dict()
            d["drones"] = [me for _ in d["drones"]]
            evs.append(d)
        n_sent[0] = len(s.runner.events)
        msg = {"drone": name, "index": me, "phase": "flying", "record": row,
               "link_ok": bool(st.link_ok[0]) if st is not None else True,
               "battery_frac": float(st.battery_frac[0]) if st is not None and math.isfinite(st.battery_frac[0]) else None,
               "on_ground": bool(st.on_ground[0]) if st is not None else False, "events": evs,
               "rejected": bus.validator.n_rejected}
        tel_pub.put(json.dumps(msg).encode())

    controller = LPController(ccfg, cfg.backend)
    session_ = FlySession(mine, fleet, controller, clock, opts, bus=bus, on_tick=on_tick)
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
    tel_pub.put(json.dumps({"drone": name, "index": me, "phase": "done", "landed": bool(result.landed),
                            "rejected": bus.validator.n_rejected}).encode())
    time.sleep(0.1)
    log(f"{name}: done, {'landed' if result.landed else 'NOT landed'}; rejected messages {dict(bus.validator.rejected)}")
    return 0 if result.landed else 1
