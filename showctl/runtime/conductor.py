"""The conductor of ``showctl fly --distributed``: one agent process per drone, over Zenoh.

The conductor starts one ``showctl agent`` per drone (subprocesses, connected to its Zenoh
endpoint), answers their sync queries (show hash + wall clock), waits until every agent is READY,
then announces show time 0 (a wall time in its clock) and keeps a heartbeat going. It publishes
the operator's actions (keys) and subscribes to the agents' states (validated, counted) and
telemetry, from which it assembles one TickRecord per tick for the dashboard and the flight log.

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
from showctl.runtime.zenoh_bus import (SYNC_KEY, StateValidator, control_key, name_from_key, open_session,
                                       show_prefix)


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


class _Judge:
    """The run's figures from the assembled records, as a one-process fly's runner keeps them
    (:class:`~showctl.runtime.summary.SummaryAccumulator`): separation and fence on the drones'
    positions (truth where the agents' simulators give it), tracking in the show, heights."""

    def __init__(self, show: CompiledShow) -> None:
        from showctl.runtime.summary import SummaryAccumulator

        self.stage = show.stage
        self.acc = SummaryAccumulator(list(show.drone_names), show.stage.min_separation_m, show.stage.d_safe_m)
        self.acc.s.tracking_limit_m = show.stage.tracking_limit_m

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


def run_conductor(show: CompiledShow, cfg: ConductorConfig, console) -> int:
    """Run the distributed show; returns the exit code (0 flown: every drone took off, flew within
    its limits and its agent reported it landed; 1 otherwise; 2 refused)."""
    from showctl.errors import ShowctlError
    from showctl.flightlog.writer import FlightLogWriter
    from showctl.ui.dashboard import Dashboard
    from showctl.ui.keys import KeyInterpreter, ScriptedKeys, TerminalKeys

    if not cfg.force:
        from showctl.validate import validate_show

        rep = validate_show(show)
        if not rep.clear:
            for f in rep.errors[:10]:
                console.print(f"  [red]error[/] clearance: {f.message}", highlight=False)
            console.print("preflight FAILED (static clearance; --force skips it)")
            return 2
    names = show.drone_names
    n = show.n_drones
    full_hash = show.content_hash()
    prefix = show_prefix(full_hash)
    endpoint = cfg.listen or f"tcp/127.0.0.1:{free_port()}"
    session = open_session([endpoint], [])
    agents = _Agents(names)
    validator = StateValidator(names)
    clock_holder: list = [None]

    def on_sync(query) -> None:
        query.reply(SYNC_KEY, json.dumps({"hash": full_hash, "wall_s": time.time(), "n_drones": n,
                                          "show": show.name}).encode())

    def on_state(sample) -> None:
        msg = validator.check(str(sample.key_expr), sample.payload.to_bytes())
        if msg is None:
            return
        with agents.lock:
            i = msg.index
            if msg.status == "READY":
                agents.phase[i] = "ready" if agents.phase[i] == "starting" else agents.phase[i]
            agents.last_state_t[i] = msg.t_s

    def on_telemetry(sample) -> None:
        name = name_from_key(str(sample.key_expr))
        try:
            data = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if name not in names or data.get("drone") != name:
            return
        i = names.index(name)
        with agents.lock:
            ph = data.get("phase")
            if ph == "ready" and agents.phase[i] == "starting":
                agents.phase[i] = "ready"
            elif ph == "flying":
                agents.phase[i] = "flying"
                rec = data.get("record")
                if isinstance(rec, dict):
                    agents.rows[i] = rec
                agents.link[i] = bool(data.get("link_ok", True))
                b = data.get("battery_frac")
                agents.battery[i] = np.nan if b is None else float(b)
                agents.on_ground[i] = bool(data.get("on_ground", False))
                for e in data.get("events", []):
                    try:
                        agents.events.append(Event.from_json_dict(e))
                    except (KeyError, ValueError):
                        pass
                agents.rejected_by_agents[i] = int(data.get("rejected", 0))
            elif ph == "done":
                agents.phase[i] = "done"
                agents.landed_word[i] = bool(data.get("landed", False))

    qy = session.declare_queryable(SYNC_KEY, on_sync)
    sub_s = session.declare_subscriber(f"{prefix}/drone/*/state", on_state)
    sub_t = session.declare_subscriber(f"{prefix}/drone/*/telemetry", on_telemetry)
    ctl_pub = session.declare_publisher(control_key(prefix))
    seq = [0]
    start_wall: list[float | None] = [None]

    def send(payload: dict) -> None:
        payload = {**payload, "start_wall_s": start_wall[0], "wall_s": time.time()}
        ctl_pub.put(json.dumps(payload).encode())

    def act(action: OperatorAction) -> None:
        seq[0] += 1
        send({"type": "action", "seq": seq[0], "action": action.to_json_dict()})

    log_dir = (cfg.log_path.with_suffix("") if cfg.log_path else Path("runs") / "agents")
    log_dir = Path(str(log_dir) + "-agents")
    log_dir.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    files = []
    console.print(f"[bold]showctl fly --distributed[/] {show.name}: {n} agents over Zenoh at {endpoint} "
                  f"(show {full_hash[:12]}); agent logs in {log_dir}", highlight=False)
    try:
        for i, name in enumerate(names):
            f = open(log_dir / f"{name}.log", "w")
            files.append(f)
            cmd = [sys.executable, "-c", "from showctl.cli import main; main()", "agent", str(cfg.show_path),
                   "--drone", name, "--connect", endpoint, "--faults", cfg.faults, "--seed", str(cfg.seed),
                   "--speedup", repr(cfg.speedup), "--backend", cfg.backend,
                   "--settle-timeout", repr(cfg.settle_timeout_s), "--wait", repr(cfg.ready_timeout_s),
                   *cfg.extra_agent_args]
            procs.append(subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
        # wait for every agent to be ready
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
                console.print(f"[red]preflight FAILED[/]: {why}", highlight=False)
                for name in dead[:3]:
                    tail = (log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                    for line in tail:
                        console.print(f"  {name}: {line}", highlight=False, markup=False)
                return 2
            time.sleep(0.05)
        console.print(f"preflight passed: {n} agents ready (show hash and clock checked by each)")
        start_wall[0] = time.time() + cfg.start_in_s
        clock = show_clock(start_wall_s=start_wall[0], speedup=cfg.speedup, wall=time.time)
        clock_holder[0] = clock
        send({"type": "start"})
        return _loop(show, cfg, console, clock, agents, validator, procs, act, send, log_dir)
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
        for h in (qy, sub_s, sub_t, ctl_pub):
            try:
                h.undeclare()
            except Exception:
                pass
        session.close()


def _loop(show, cfg: ConductorConfig, console, clock, agents: _Agents, validator: StateValidator, procs, act, send,
          log_dir: Path) -> int:
    from showctl.flightlog.writer import FlightLogWriter
    from showctl.ui.dashboard import Dashboard
    from showctl.ui.keys import KeyInterpreter, ScriptedKeys, TerminalKeys

    names = show.drone_names
    n = show.n_drones
    writer = None
    if cfg.log_path is not None:
        writer = FlightLogWriter(cfg.log_path, show, {"kind": "fly-distributed", "faults": cfg.faults, "seed": cfg.seed,
                                                     "speedup": cfg.speedup}, background=True)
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
    rej = validator.n_rejected
    console.print(f"distributed show over at t = {t:.2f} s: landed {len(landed)}/{n}"
                  + (f"; LOST (check them!): {', '.join(names[i] for i in np.flatnonzero(lost))}" if lost.any() else "")
                  + f"; state messages accepted {validator.accepted}, rejected {rej}"
                  + (f" {dict(validator.rejected)}" if rej else "") + f"; conductor deadline misses {misses}",
                  highlight=False, markup=False, soft_wrap=True)  # one line: scripts and tests match it
    console.print(verdict.text, highlight=False, markup=False, soft_wrap=True)
    if cfg.log_path is not None:
        console.print(f"flight log: {cfg.log_path}", highlight=False)
    return 0 if verdict.flown else 1


def rows_mode(agents: _Agents) -> list[int]:
    """Each drone's last reported mode (GROUND for an agent that never reported)."""
    with agents.lock:
        return [int(r["mode"][0]) if r.get("mode") and r["mode"][0] is not None else int(DroneMode.GROUND)
                for r in agents.rows]
