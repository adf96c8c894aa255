"""The conductor of ``showctl fly --distributed``: one agent process per drone, over Zenoh.

The conductor starts one ``showctl agent`` per drone (subprocesses, connected to its Zenoh
endpoint), answers their sync queries (show hash, wall clock and the run's epoch, signed and tied to
each query's nonce), waits until every agent is READY, then announces show time 0 (a wall time in
its clock) and keeps a heartbeat going. It publishes the operator's actions (keys) and subscribes
to the agents' telemetry (signed, verified, counted), from which it assembles one TickRecord per
tick for the dashboard and the flight log.

Security (``docs/security.md``): the conductor signs every control, heartbeat, start message and
sync reply with its Ed25519 key; it draws the run's epoch (random, 63 bits) at start. Its keys come
from ``--key-dir DIR`` (``showctl keys make``); without one, on a loopback endpoint, it makes
ephemeral keys for the run in a private temporary directory and hands each local agent its own
(refused on any other endpoint). The default endpoint is ``tls/127.0.0.1:<free port>``: mutual TLS
and the show's access control. The preflight checks every drone's keys (a public key and, with
TLS, a certificate from the show's CA valid for the show) and counts a drone ready only on a
READY telemetry signed with its key in this epoch. Rejected messages, the conductor's and those
each agent reports, raise SECURITY events in the log and on the dashboard.

A drone whose state has been silent longer than ``silent_after_s`` is shown without link; past
``lost_after_s`` it is declared lost: the conductor reports it and holds the show (every other
drone hovers; ``r`` resumes). The others keep flying safely meanwhile: their controllers keep
the silent drone's last position with a growing margin. The run ends when every drone is down
or lost; the conductor never leaves before its agents have landed (or are lost).
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from showctl.compiled import CompiledShow
from showctl.records import DroneMode, Event, EventKind, LPStatus, TickRecord
from showctl.runtime.fly import LiveTelemetry, OperatorAction, show_clock
from showctl.runtime.zenoh_bus import (FUTURE_BOUND_S, SYNC_KEY, control_key, make_verifier, name_from_key,
                                       open_session, show_prefix)


@dataclass
class ConductorConfig:
    show_path: Path
    faults: str = "lab"
    seed: int = 0
    start_in_s: float = 3.0
    speedup: float = 1.0
    listen: str | None = None
    log_path: Path | None = None
    force: bool = False
    settle_timeout_s: float = 20.0
    key_script: list[tuple[float, str]] = field(default_factory=list)
    kill_agent: str | None = None
    """Tests: ``NAME@T`` kills that agent (SIGKILL) at show time T."""
    plain: bool = True
    backend: str = "vertex"
    silent_after_s: float = 0.5
    lost_after_s: float = 2.0
    ready_timeout_s: float = 60.0
    rate_hz: float = 40.0
    extra_agent_args: list[str] = field(default_factory=list)
    key_dir: Path | None = None
    """The key directory (``showctl keys make``); None: ephemeral keys for this run (loopback only)."""
    sync_rate_hz: float = 50.0
    """Sync queries answered per second at most (each reply costs a signature)."""


def new_epoch() -> int:
    """A run's epoch: 63 random bits, never 0."""
    return secrets.randbelow((1 << 63) - 1) + 1


def resolve_endpoint(listen: str | None, key_dir: Path | None, has_tls: bool = True) -> str:
    """The conductor's endpoint: ``listen``, else ``tls/127.0.0.1:<free>`` (``tcp/`` for a key
    directory without certificates). Refused (ConfigError): a non-loopback endpoint without a key
    directory (ephemeral keys reach local agents only), and a non-loopback ``tcp/`` endpoint
    (states and commands in the clear, anyone may connect: use ``tls/``)."""
    from showctl.errors import ConfigError
    from showctl.security import transport

    endpoint = listen or f"{'tls' if has_tls else 'tcp'}/127.0.0.1:{free_port()}"
    loop = transport.is_loopback(endpoint)
    if not loop and key_dir is None:
        raise ConfigError(f"a distributed show on {endpoint} needs keys made for it",
                          hint="make them once with `showctl keys make DIR --show SHOW.yaml` and give --key-dir DIR "
                               "(ephemeral keys are made only for loopback endpoints)")
    if not loop and not transport.is_tls(endpoint):
        raise ConfigError(f"{endpoint}: a show network needs tls/ (mutual TLS and access control)",
                          hint=f"listen on tls/{endpoint.split('/', 1)[-1]}")
    return endpoint


def free_port(host: str = "127.0.0.1") -> int:
    s = socket.socket()
    s.bind((host, 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _blank_row() -> dict:
    nan4 = [[None] * 4]
    return {"true_pose": nan4, "true_velocity": nan4, "est_pose": nan4, "est_velocity": nan4, "pose_age_s": [None],
            "localized": [False], "desired_pose": nan4, "desired_velocity": nan4, "command": [[0.0] * 4],
            "lp_velocity": [[0.0] * 4], "status": [int(LPStatus.NOT_RUN)], "active": [0], "objective": [None],
            "max_slack": [0.0], "n_constraints": [0], "solve_time_s": [0.0], "mode": [int(DroneMode.GROUND)],
            "nearest_m": [None]}


def assemble_record(tick: int, t_s: float, rows: list[dict]) -> TickRecord:
    """One TickRecord from each drone's latest one-drone row (JSON dicts of TickRecord)."""
    merged: dict = {"tick": tick, "t_s": t_s, "deadline_missed": any(r.get("deadline_missed", False) for r in rows)}
    for key in _blank_row():
        merged[key] = [r[key][0] for r in rows]
    return TickRecord.from_json_dict(merged)


class _Agents:
    """Telemetry and liveness of every agent (written by Zenoh threads, read by the loop)."""

    def __init__(self, names) -> None:
        n = len(names)
        self.names = tuple(names)
        self.rows = [_blank_row() for _ in range(n)]
        self.phase = ["starting"] * n
        self.link = np.ones(n, dtype=bool)
        self.battery = np.full(n, np.nan)
        self.on_ground = np.ones(n, dtype=bool)
        self.last_state_t = np.full(n, -np.inf)
        self.events: list[Event] = []
        self.rejected_by_agents = np.zeros(n, dtype=np.int64)
        self.landed_word: list[bool | None] = [None] * n
        """The agent's last word (phase done): its drone landed, or not; None before it."""
        self.lock = threading.Lock()
        self.audited_mono = np.full(n, -np.inf)
        self.suspects = np.zeros(n, dtype=bool)
        """Drones whose telemetry failed an audit (transport origin): all of it is verified since."""

    def take_telemetry(self, key: str, data: bytes, verifier, now_s: float | None, transport_origin: bool = False,
                       mono=time.monotonic, audit_period_s: float = 1.0) -> bool:
        """One telemetry message (Zenoh's callback thread): taken only when signed by the drone of
        its key in this epoch, fresh (window), not stamped more than FUTURE_BOUND_S ahead of the
        conductor's show clock ``now_s`` (None before the start) and well formed; else counted by
        the verifier. True when taken.

        ``transport_origin`` (mutual TLS and the show's access control: only the drone's own
        certificate can put on its telemetry key): a flying row without events is taken without
        its signature checked, except one audit per ``audit_period_s``; every phase change
        (ready, done) and every message carrying events is verified. A failed audit (bad
        signature) makes that drone a suspect: all its telemetry is verified from then on."""
        env = verifier.precheck(key, data)
        if env is None:
            return False
        name = name_from_key(key)
        try:
            msg = json.loads(env.payload)
            ok = isinstance(msg, dict) and name in self.names and msg.get("drone") == name and \
                msg.get("phase") in ("ready", "flying", "done")
        except ValueError:
            ok = False
        if not ok:
            verifier.reject(key, "schema")
            return False
        rec = msg.get("record")
        t_rec = rec.get("t_s") if isinstance(rec, dict) else None
        if msg["phase"] == "flying" and not (isinstance(rec, dict) and isinstance(t_rec, (int, float))
                                             and math.isfinite(t_rec)):
            verifier.reject(key, "schema")
            return False
        if t_rec is not None and (now_s is None or t_rec > now_s + FUTURE_BOUND_S):
            verifier.reject(key, "timestamp ahead of the show clock")
            return False
        i = self.names.index(name)  # type: ignore[arg-type]
        routine = msg["phase"] == "flying" and self.phase[i] == "flying" and not msg.get("events")
        now = mono()
        if transport_origin and routine and not self.suspects[i] and now - self.audited_mono[i] < audit_period_s:
            if not verifier.take_unverified(env):
                return False
        else:
            why = verifier.verify_reason(env)
            if why:
                if why == "bad signature" and transport_origin:
                    self.suspects[i] = True
                return False
            self.audited_mono[i] = now
        with self.lock:
            ph = msg["phase"]
            try:
                self.rejected_by_agents[i] = max(self.rejected_by_agents[i], int(msg.get("rejected", 0) or 0))
            except (ValueError, TypeError):
                pass
            if ph == "ready" and self.phase[i] == "starting":
                self.phase[i] = "ready"
            elif ph == "flying":
                self.phase[i] = "flying"
                self.rows[i] = rec
                self.last_state_t[i] = max(self.last_state_t[i], float(t_rec))  # type: ignore[arg-type]
                self.link[i] = bool(msg.get("link_ok", True))
                b = msg.get("battery_frac")
                self.battery[i] = np.nan if not isinstance(b, (int, float)) else float(b)
                self.on_ground[i] = bool(msg.get("on_ground", False))
                for e in msg.get("events", []) if isinstance(msg.get("events"), list) else []:
                    try:
                        self.events.append(Event.from_json_dict(e))
                    except (KeyError, ValueError, TypeError, AttributeError):
                        pass
            elif ph == "done":
                self.phase[i] = "done"
                self.landed_word[i] = bool(msg.get("landed", False))
        return True


class _Judge:
    """The run's figures from the assembled records, as a one-process fly's runner keeps them
    (:class:`~showctl.runtime.summary.SummaryAccumulator`): separation and fence on the drones'
    positions (truth where the agents' simulators give it), tracking in the show, heights."""

    def __init__(self, show: CompiledShow) -> None:
        from showctl.runtime.summary import SummaryAccumulator

        self.stage = show.stage
        self.acc = SummaryAccumulator(list(show.drone_names), show.stage.min_separation_m, show.stage.d_safe_m)
        self.acc.s.tracking_limit_m = show.stage.tracking_limit_m
        self.acc.s.max_late_tick_share = show.stage.max_late_tick_share

    def add(self, rec: TickRecord, on_ground: np.ndarray, lost: np.ndarray) -> None:
        from showctl.runtime.runner import GROUND_TOLERANCE_M, _outside_box
        from showctl.runtime.summary import closest_pair

        stage = self.stage
        pos = np.where(np.isfinite(rec.true_pose), rec.true_pose, rec.est_pose)[:, :3]
        _, pair = closest_pair(np.where(lost[:, None], np.nan, pos))
        z = pos[:, 2] - stage.ground_z_m
        with np.errstate(invalid="ignore"):
            fence_out = _outside_box(np.nan_to_num(pos, nan=np.nan), stage.geofence.min_m, stage.geofence.max_m,
                                     skip_floor=~(z >= GROUND_TOLERANCE_M))
        fence_out = np.where(np.isfinite(fence_out) & ~on_ground, fence_out, 0.0)
        tracking = np.linalg.norm(pos - rec.desired_pose[:, :3], axis=1)
        tracked = (rec.mode == int(DroneMode.SHOW)) & np.isfinite(tracking)
        status = np.clip(np.asarray(rec.status, dtype=np.int64), 0, len(LPStatus) - 1)
        self.acc.add(rec.t_s, pair, tracking, tracked, fence_out, np.zeros(0), status, np.asarray(rec.solve_time_s),
                     np.zeros(len(pos), dtype=np.int64), bool(rec.deadline_missed), np.where(np.isfinite(z), z, np.nan))


def _conductor_keys(show: CompiledShow, cfg: ConductorConfig):
    """(conductor keyring, key directory for each agent by name, temporary directory to remove)."""
    from showctl.security.keyring import CONDUCTOR, ephemeral_keys, handout, load_keyring

    names = show.drone_names
    if cfg.key_dir is not None:
        return load_keyring(cfg.key_dir, CONDUCTOR), {n: Path(cfg.key_dir) for n in names}, None
    tmp = ephemeral_keys(names)
    try:
        keyring = load_keyring(tmp / "all", CONDUCTOR, ephemeral=True)
        agent_dirs = {n: handout(tmp / "all", n, tmp / "agents" / n) for n in names}
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return keyring, agent_dirs, tmp


def run_conductor(show: CompiledShow, cfg: ConductorConfig, console) -> int:
    """Run the distributed show; returns the exit code (0 flown: every drone took off, flew within
    its limits and its agent reported it landed; 1 otherwise; 2 refused)."""
    from showctl.security import transport
    from showctl.security.keyring import check_bundle
    from showctl.ui.text import text  # names, messages and paths shown as written

    if not cfg.force:
        from showctl.validate import validate_show

        rep = validate_show(show)
        if not rep.clear:
            for f in rep.errors[:10]:
                console.print(text("  error", "red").append_text(text(f" clearance: {f.message}")))
            console.print("preflight FAILED (static clearance; --force skips it)")
            return 2
    names = show.drone_names
    n = show.n_drones
    full_hash = show.content_hash()
    prefix = show_prefix(full_hash)
    log_dir = (cfg.log_path.with_suffix("") if cfg.log_path else Path("runs") / "agents")
    log_dir = Path(str(log_dir) + "-agents")
    taken = [log_dir / f"{name}.mcap" for name in names if (log_dir / f"{name}.mcap").exists()]
    if taken:
        console.print(text(f"preflight FAILED: the agents' flight logs exist already ({taken[0]}, ...): give a new --log"))
        return 2
    # refuse a network endpoint without keys before making any
    endpoint = resolve_endpoint(cfg.listen, cfg.key_dir) if cfg.key_dir is None else None
    keyring, agent_key_dirs, tmp_keys = _conductor_keys(show, cfg)
    try:
        if endpoint is None:
            endpoint = resolve_endpoint(cfg.listen, cfg.key_dir, keyring.has_tls)
        tls = transport.is_tls(endpoint)
        findings = check_bundle(keyring.bundle, names, tls, valid_for_s=cfg.start_in_s + show.duration_s / cfg.speedup + 600)
        if findings:
            for f in findings[:10]:
                console.print(text(f"  error keys: {f}"))
            console.print(text(f"preflight FAILED: the keys in {keyring.root} do not cover the show's drones"))
            return 2
        return _run(show, cfg, console, keyring, agent_key_dirs, endpoint, full_hash, prefix, log_dir)
    finally:
        if tmp_keys is not None:
            shutil.rmtree(tmp_keys, ignore_errors=True)


def _run(show, cfg: ConductorConfig, console, keyring, agent_key_dirs, endpoint: str, full_hash: str, prefix: str,
         log_dir: Path) -> int:
    from showctl.errors import ShowctlError
    from showctl.security import transport
    from showctl.security.envelope import Sealer
    from showctl.security.rate import TokenBucket

    names = show.drone_names
    n = show.n_drones
    epoch = new_epoch()
    sealer = Sealer(keyring.signing_key, full_hash, epoch)
    verifier = make_verifier(keyring, full_hash, names, epoch)
    session = open_session([endpoint], [], keyring, prefix, names)
    tls_origin = transport.is_tls(endpoint)  # mutual TLS + access control: the sender is its certificate
    agents = _Agents(names)
    clock_holder: list = [None]
    sync_budget = TokenBucket(cfg.sync_rate_hz, cfg.sync_rate_hz)

    def on_sync(query) -> None:
        # the reply is signed and tied to the asker's nonce: no one else can answer for the
        # conductor, and an old answer cannot be replayed to a new question
        try:
            asked = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            nonce = str(asked["nonce"])[:64]
        except (ValueError, KeyError, TypeError):
            verifier.reject(SYNC_KEY, "sync query without a nonce")
            return
        if not sync_budget.take():
            verifier.reject(SYNC_KEY, "sync queries over budget")
            return
        body = json.dumps({"hash": full_hash, "wall_s": time.time(), "n_drones": n, "show": show.name,
                           "nonce": nonce, "epoch": epoch}).encode()
        query.reply(SYNC_KEY, sealer.seal(SYNC_KEY, body))

    def on_telemetry(sample) -> None:
        clock = clock_holder[0]
        agents.take_telemetry(str(sample.key_expr), sample.payload.to_bytes(), verifier,
                              None if clock is None else clock.now_s(), transport_origin=tls_origin)

    qy = session.declare_queryable(SYNC_KEY, on_sync)
    sub_t = session.declare_subscriber(f"{prefix}/drone/*/telemetry", on_telemetry)
    ctl_key = control_key(prefix)
    ctl_pub = session.declare_publisher(ctl_key)
    start_wall: list[float | None] = [None]

    def send(payload: dict) -> None:
        payload = {**payload, "start_wall_s": start_wall[0], "wall_s": time.time()}
        ctl_pub.put(sealer.seal(ctl_key, json.dumps(payload).encode()))

    def act(action: OperatorAction) -> None:
        send({"type": "action", "action": action.to_json_dict()})

    log_dir.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    files = []
    how = "mutual TLS + access control" if transport.is_tls(endpoint) else "no TLS (loopback)"
    keys = "ephemeral keys for this run" if keyring.ephemeral else f"keys {keyring.root}"
    from showctl.ui.text import text  # names and paths shown as written

    console.print(text("showctl fly --distributed", "bold").append_text(text(
        f" {show.name}: {n} agents over Zenoh at {endpoint} (show {full_hash[:12]}, {how}, signed: {keys}); "
        f"agent logs in {log_dir}")))
    try:
        for i, name in enumerate(names):
            f = open(log_dir / f"{name}.log", "w")
            files.append(f)
            cmd = [sys.executable, "-c", "from showctl.cli import main; main()", "agent", str(cfg.show_path),
                   "--drone", name, "--connect", endpoint, "--faults", cfg.faults, "--seed", str(cfg.seed),
                   "--speedup", repr(cfg.speedup), "--backend", cfg.backend,
                   "--settle-timeout", repr(cfg.settle_timeout_s), "--wait", repr(cfg.ready_timeout_s),
                   "--key-dir", str(agent_key_dirs[name]), "--log", str(log_dir / f"{name}.mcap"),
                   *cfg.extra_agent_args]
            procs.append(subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
        # wait for every agent to be ready: a READY telemetry signed with its own key in this
        # epoch (the last of the preflight's key checks)
        deadline = time.monotonic() + cfg.ready_timeout_s
        while True:
            with agents.lock:
                ready = [p in ("ready", "flying") for p in agents.phase]
            if all(ready):
                break
            dead = [names[i] for i, p in enumerate(procs) if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                why = f"agents exited before the start: {', '.join(dead)}" if dead else \
                    f"agents not ready within {cfg.ready_timeout_s:.0f} s: " + \
                    ", ".join(names[i] for i in range(n) if not ready[i])
                console.print(text("preflight FAILED", "red").append_text(text(f": {why}")))
                for name in dead[:3]:
                    tail = (log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                    for line in tail:
                        console.print(text(f"  {name}: {line}"))
                return 2
            time.sleep(0.05)
        console.print(f"preflight passed: {n} agents ready (show hash and clock checked by each; every drone's "
                      f"READY signed with its key in epoch {epoch:016x})", highlight=False)
        start_wall[0] = time.time() + cfg.start_in_s
        clock = show_clock(start_wall_s=start_wall[0], speedup=cfg.speedup, wall=time.time)
        clock_holder[0] = clock
        send({"type": "start"})
        return _loop(show, cfg, console, clock, agents, verifier, procs, act, send, log_dir)
    except ShowctlError:
        raise
    finally:
        # never leave agents behind: they exit by themselves once landed; wait, then stop the rest
        for p in procs:
            try:
                p.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in files:
            f.close()
        for h in (qy, sub_t, ctl_pub):
            try:
                h.undeclare()
            except Exception:
                pass
        session.close()


def security_events(t_s: float, alarms, who: str = "the conductor") -> list[Event]:
    """SECURITY events for rejected messages, with the key, the reason and the counts in ``data``."""
    return [Event(t_s, EventKind.SECURITY, (), a.message(who),
                  data={"security": {"key": a.key_expr, "reason": a.reason, "new": a.new, "total": a.total}})
            for a in alarms]


def _loop(show, cfg: ConductorConfig, console, clock, agents: _Agents, verifier, procs, act, send,
          log_dir: Path) -> int:
    from showctl.flightlog.writer import FlightLogWriter
    from showctl.ui.dashboard import Dashboard
    from showctl.ui.keys import KeyInterpreter, ScriptedKeys, TerminalKeys

    names = show.drone_names
    n = show.n_drones
    writer = None
    if cfg.log_path is not None:
        # the agents' logs are named relative to this log's folder: `report` finds them (one flight)
        try:
            agent_logs = str(log_dir.resolve().relative_to(cfg.log_path.resolve().parent))
        except ValueError:
            agent_logs = str(log_dir.resolve())
        writer = FlightLogWriter(cfg.log_path, show, {"kind": "fly-distributed", "faults": cfg.faults, "seed": cfg.seed,
                                                     "speedup": cfg.speedup, "rate_hz": cfg.rate_hz,
                                                     "agent_logs": agent_logs}, background=True)
    events: list[Event] = []
    telemetry = LiveTelemetry(show)
    telemetry.publish(events=events, phase="countdown")
    interp = KeyInterpreter(names)
    term_keys = None
    if cfg.key_script:
        source = ScriptedKeys(cfg.key_script)
    elif sys.stdin is not None and sys.stdin.isatty():
        term_keys = TerminalKeys().start()
        source = term_keys
    else:
        source = None
    kill_name, kill_t = None, math.inf
    if cfg.kill_agent:
        kill_name, _, t = cfg.kill_agent.partition("@")
        kill_t = float(t)
    lost = np.zeros(n, dtype=bool)
    silent = np.zeros(n, dtype=bool)
    judge = _Judge(show)
    wall0 = time.monotonic()
    dash = Dashboard(telemetry, console=console, live=not cfg.plain).start()
    dt = 1.0 / cfg.rate_hz
    k = 0
    n_seen = 0
    misses = 0
    quitting = False
    next_hb = 0.0
    import signal

    def on_sigint(signum, frame):
        source_q.append("q")

    source_q: list[str] = []
    old = old_term = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGINT, on_sigint)
        old_term = signal.signal(signal.SIGTERM, on_sigint)  # terminated: land everyone too
    t = -math.inf
    try:
        while True:
            t = k * dt
            late = clock.wait_until(t)
            misses += late > dt
            now = time.monotonic()
            if now >= next_hb:
                send({"type": "heartbeat"})
                next_hb = now + 0.1
            with agents.lock:
                rows = list(agents.rows)
                phases = list(agents.phase)
                new_events = agents.events[n_seen:]
                n_seen = len(agents.events)
                last_t = agents.last_state_t.copy()
                link = agents.link.copy()
                on_ground = agents.on_ground.copy()
                battery = agents.battery.copy()
            events.extend(new_events)
            events.extend(security_events(t, verifier.rejections.alarms()))
            # liveness
            age = t - np.maximum(last_t, 0.0)  # READY stamps come before the start
            if t < 0:
                age[:] = 0.0
            now_silent = (age > cfg.silent_after_s) & ~np.isin(phases, ["done"])
            for i in np.flatnonzero(now_silent & ~silent & ~lost):
                events.append(Event(t, EventKind.LINK_LOST, (int(i),), f"{names[i]}: silent for {age[i]:.1f} s "
                                    "(the others keep clear of its last position)"))
            silent = now_silent
            for i in np.flatnonzero((age > cfg.lost_after_s) & ~lost & ~np.isin(phases, ["done"])):
                lost[i] = True
                alive = procs[i].poll() is None
                events.append(Event(t, EventKind.LINK_LOST, (int(i),),
                                    f"{names[i]}: LOST (silent {age[i]:.1f} s, agent process "
                                    f"{'running' if alive else f'exited with {procs[i].returncode}'}): holding the show"))
                act(OperatorAction("hold"))
            # keys
            keys = (source.poll(t) if source is not None else []) + [source_q.pop() for _ in range(len(source_q))]
            for ch in keys:
                for a in interp.feed(ch):
                    if a.kind == "quit" and not quitting:
                        quitting = True
                        events.append(Event(t, EventKind.OPERATOR, (), "quit: landing everyone"))
                    elif a.kind != "quit":
                        events.append(Event(t, EventKind.OPERATOR, a.drones or (), f"{a.kind} "
                                            f"{'all' if a.drones is None else names[a.drones[0]]}"))
                    act(a)
            if kill_name is not None and t >= kill_t:
                i = names.index(kill_name)
                procs[i].kill()
                events.append(Event(t, EventKind.INFO, (i,), f"test: agent {kill_name} killed"))
                kill_name = None
            # the assembled record
            rec = assemble_record(k, t, rows)
            rec.mode[lost] = int(DroneMode.LOST)
            rec.deadline_missed = bool(late > dt) or rec.deadline_missed
            if t >= 0:
                judge.add(rec, on_ground, lost)
            if writer is not None:
                try:
                    for e in events[getattr(writer, "_n_ev", 0):]:
                        writer.write_event(e)
                    writer._n_ev = len(events)  # type: ignore[attr-defined]
                    if t >= 0:
                        writer.write_tick(rec)
                except Exception as exc:
                    events.append(Event(t, EventKind.INFO, (), f"flight log stopped: {exc}"))
                    writer = None
            telemetry.publish(rec, links=link & ~silent & ~lost, battery=battery, events=events,
                              phase="countdown" if t < 0 else ("landing" if quitting else "show"), prompt=interp.prompt)
            down = (np.isin(rec.mode, [int(DroneMode.LANDED), int(DroneMode.STOPPED)]) & on_ground) | \
                np.array([p == "done" for p in phases])
            if t >= 0 and np.all(down | lost):
                break
            k += 1
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
            signal.signal(signal.SIGTERM, old_term)
        dash.stop()
        if term_keys is not None:
            term_keys.stop()
        if writer is not None:
            writer.close()
    from showctl.runtime.verdict import flight_verdict

    # landed: what each agent says of its drone at the end (its last word follows its last tick),
    # else what its last telemetry measured — never the mere absence of bad news
    wait_until = time.monotonic() + 3.0
    while time.monotonic() < wait_until:
        with agents.lock:
            if all(agents.landed_word[i] is not None or lost[i] or procs[i].poll() is not None for i in range(n)):
                break
        time.sleep(0.02)
    final = np.asarray(rows_mode(agents), dtype=np.int64)
    with agents.lock:
        word = list(agents.landed_word)
        measured = np.isin(final, [int(DroneMode.LANDED)]) & agents.on_ground
    landed = [names[i] for i in range(n) if not lost[i] and (word[i] is True or (word[i] is None and measured[i]))]
    stopped = [names[i] for i in range(n) if final[i] == int(DroneMode.STOPPED)]
    summary = judge.acc.finish(time.monotonic() - wall0, len(landed), len(events))
    verdict = flight_verdict(summary, landed, [names[i] for i in np.flatnonzero(lost)], stopped=stopped)
    rej = verifier.n_rejected
    with agents.lock:
        by_agents = int(agents.rejected_by_agents.sum())
    from showctl.ui.text import text  # names and paths shown as written

    console.print(text(f"distributed show over at t = {t:.2f} s: landed {len(landed)}/{n}"
                  + (f"; LOST (check them!): {', '.join(names[i] for i in np.flatnonzero(lost))}" if lost.any() else "")
                  + f"; signed messages accepted {verifier.accepted}, rejected {rej}"
                  + (f" {verifier.rejections.by_reason()}" if rej else "")
                  + f"; agents rejected {by_agents}; conductor deadline misses {misses}"),
                  soft_wrap=True)  # one line: scripts and tests match it
    console.print(text(verdict.text), soft_wrap=True)
    if cfg.log_path is not None:
        console.print(text(f"flight log: {cfg.log_path}"), soft_wrap=True)
    return 0 if verdict.flown else 1


def rows_mode(agents: _Agents) -> list[int]:
    """Each drone's last reported mode (GROUND for an agent that never reported)."""
    with agents.lock:
        return [int(r["mode"][0]) if r.get("mode") and r["mode"][0] is not None else int(DroneMode.GROUND)
                for r in agents.rows]
