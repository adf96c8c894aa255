"""``showctl fly`` and ``showctl agent``: perform a show (thin shells over runtime.fly / agent)."""

from __future__ import annotations

import datetime as _dt
import dataclasses
import math
import os
import signal
import sys
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.text import Text

from showctl.cli import app, bench_app, fail
from showctl.errors import ConfigError, FleetError, ShowctlError
from showctl.ui.text import joined, text, visible


def parse_start_at(text: str | None, now_epoch_s: float) -> float | None:
    """``HH:MM[:SS]`` local time today → seconds from now (ConfigError when past)."""
    if text is None:
        return None
    try:
        parts = [int(p) for p in text.split(":")]
        if len(parts) == 2:
            parts.append(0)
        hh, mm, ss = parts
        now = _dt.datetime.fromtimestamp(now_epoch_s)
        at = now.replace(hour=hh, minute=mm, second=ss, microsecond=0)
    except (ValueError, TypeError):
        raise ConfigError(f"--start-at {text!r} is not HH:MM:SS", hint="for example --start-at 20:30:00") from None
    delay = at.timestamp() - now_epoch_s
    if delay < 0:
        raise ConfigError(f"--start-at {text} is in the past", hint="give a time later today")
    return delay


def parse_key_script(text: str | None) -> list[tuple[float, str]]:
    """``"2.0:h,4.5:r"`` → [(2.0, "h"), (4.5, "r")] (show time : keys)."""
    out = []
    for item in (text or "").split(","):
        if not item.strip():
            continue
        t, _, keys = item.partition(":")
        out.append((float(t), keys))
    return out


def _load_fleet(fleet_path: Path, clock):
    try:
        from showctl.fleet import mavlink
    except ImportError as exc:
        raise FleetError(f"the MAVLink fleet backend is not available ({exc})",
                         hint="install pymavlink (pip install pymavlink), or fly virtual drones without --fleet") from None
    from showctl.fleet.mavlink_process import open_mavlink_fleet

    fleet = open_mavlink_fleet(fleet_path, clock=clock)  # FLEET.yaml `io:` (default: links in their own process)
    connect = getattr(fleet, "connect", None)
    if callable(connect):
        try:
            connect()
        except BaseException:
            fleet.close()
            raise
    return fleet


def _countdown(console: Console, clock, stop_flag: list[bool], quiet: bool, arm=None, arm_at_s: float = -2.0) -> None:
    """Announce T-n each second until show time 0 (the clock is already set); call ``arm()`` once
    at show time ``arm_at_s`` (a real fleet arms shortly before the start: its firmware disarms a
    vehicle left armed on the ground for DISARM_DELAY)."""
    last = None
    armed = arm is None
    while True:
        now = clock.now_s()
        if not armed and now >= arm_at_s:
            armed = True
            console.print("arming", highlight=False)
            arm()
            continue
        left = -now
        if left <= 0 or stop_flag[0]:
            return
        n = int(math.ceil(left / 1.0))
        if n != last and not quiet:
            console.print(f"T-{n} s", highlight=False)
            last = n
        nxt = min(0.0, -(n - 1))
        clock.wait_until(nxt if armed or arm_at_s >= nxt or arm_at_s < now else arm_at_s)


@app.command()
def fly(
    show_path: Path = typer.Argument(..., metavar="SHOW", help="Show file: .yaml, compiled .showc or Skybrush .skyc."),
    fleet_path: Path = typer.Option(None, "--fleet", help="FLEET.yaml of real (MAVLink) vehicles; default: virtual drones."),
    faults: str = typer.Option("lab", "--faults", help="Virtual drones: sensor/fault preset (ideal, lab, paper, stage, harsh)."),
    seed: int = typer.Option(0, "--seed", help="Virtual drones: seed of the simulation."),
    start_at: str = typer.Option(None, "--start-at", help="Start show time 0 at this local wall-clock time, HH:MM:SS."),
    force: bool = typer.Option(False, "--force", help="Skip the static clearance (validate)."),
    countdown: float = typer.Option(3.0, "--countdown", help="Seconds of countdown before show time 0."),
    log: Path = typer.Option(None, "--log", help="Flight log (default runs/<show>-fly-<time>.mcap; never an existing file)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --log file (never an input)."),
    distributed: bool = typer.Option(False, "--distributed", help="One agent process per drone over Zenoh, and a conductor."),
    no_dashboard: bool = typer.Option(False, "--no-dashboard", help="Plain status lines instead of the live dashboard."),
    speedup: float = typer.Option(1.0, "--speedup", help="Tests only: run the show clock X times faster than real time.", hidden=True),
    keys: str = typer.Option(None, "--keys", help="Tests only: scripted keys 'T:KEYS,...' (show time : keys).", hidden=True),
    settle_timeout: float = typer.Option(20.0, "--settle-timeout", help="Show seconds after the end before the rest are landed.", hidden=True),
    kill_agent: str = typer.Option(None, "--kill-agent", help="Tests only: 'NAME@T' kills that agent at show time T.", hidden=True),
    listen: str = typer.Option(None, "--listen", help="Distributed: the conductor's Zenoh endpoint (default tls/127.0.0.1:<free>: "
                                                   "mutual TLS; a non-loopback endpoint must be tls/ and needs --key-dir)."),
    key_dir: Path = typer.Option(None, "--key-dir", help="Distributed: the key directory of `showctl keys make` "
                                                         "(default: ephemeral keys for this run, loopback only)."),
    backend: str = typer.Option("vertex", "--backend", help="LP backend."),
    rate: float = typer.Option(40.0, "--rate", help="Control rate, Hz."),
) -> None:
    """Fly SHOW: preflight, countdown, the show in real time at 40 Hz with a live dashboard, the log.

    Keys: h hold · r resume · l land · 0-9 select a drone · ! emergency stop (confirm ! or y) ·
    q or Ctrl-C land everyone, then exit (never with a drone in the air).
    Exit code 0 when every drone landed and the hard limits held; 1 otherwise; 2 bad input or a
    failed preflight.
    """
    from showctl.choreo import load_show
    from showctl.control import ControllerConfig, LPController
    from showctl.runtime.fly import FlyOptions, FlySession, OperatorAction, show_clock, virtual_fleet
    from showctl.runtime.preflight import run_preflight
    from showctl.ui.dashboard import Dashboard
    from showctl.ui.keys import KeyInterpreter, ScriptedKeys, TerminalKeys
    from showctl.ui.summary import summary_renderable

    console = Console()
    plain = no_dashboard or not console.is_terminal
    try:
        show = load_show(show_path)
        if speedup != 1.0 and fleet_path is not None:
            raise ConfigError("--speedup is for virtual drones only")
        delay = parse_start_at(start_at, time.time())
        start_in = countdown if delay is None else delay
        from showctl.outputs import plan_output

        plan = plan_output(log, Path("runs") / f"{show_path.stem}-fly-{time.strftime('%Y%m%d-%H%M%S')}.mcap",
                           inputs=[show_path, fleet_path], overwrite=overwrite, kind="log", make_parents=True)
        log_path = plan.prepare_log()
        opts = FlyOptions(rate_hz=rate, settle_timeout_s=settle_timeout)
        if distributed:
            from showctl.runtime.conductor import ConductorConfig, run_conductor

            if fleet_path is not None:
                raise ConfigError("--distributed flies virtual drones (one per agent) in this version",
                                  hint="run `showctl agent` on each ground station for real vehicles")
            ccfg = ConductorConfig(show_path=show_path, faults=faults, seed=seed, start_in_s=start_in,
                                   speedup=speedup, listen=listen, log_path=log_path, force=force,
                                   settle_timeout_s=settle_timeout, key_script=parse_key_script(keys),
                                   kill_agent=kill_agent, plain=plain, backend=backend, key_dir=key_dir)
            code = run_conductor(show, ccfg, console)
            raise typer.Exit(code)
        if fleet_path is None:
            fleet = virtual_fleet(show, faults, seed)
            kind = f"virtual drones (faults {faults}, seed {seed})"
        else:
            fleet = _load_fleet(fleet_path, None)  # its own clock; readings come in the caller's time
            kind = f"MAVLink fleet {fleet_path}"
            airframe = fleet_profile(fleet)
            if airframe is not None and airframe != show.profile:
                # the LPs and the clearance model the vehicles that fly, not the show's platform
                show = dataclasses.replace(show, profile=airframe)
                kind += f", airframe {airframe.name}"
            zero = getattr(fleet, "zero_heights", None)
            if callable(zero) and getattr(fleet, "origin", None) is not None:
                zero(show.stage.ground_z_m)
        cfg = ControllerConfig.from_stage(show.stage, show.profile, dt_s=1.0 / rate)
        controller = LPController(cfg, backend)
        try:
            report = run_preflight(show, fleet, t_s=0.0, force=force)
        except BaseException:
            fleet.close()
            raise
        console.print(Text.assemble(("showctl fly", "bold"), " ",
                                    text(f"{show.name}: {show.n_drones} drones, {show.duration_s:.1f} s, {kind}")))
        for f in report.findings:
            style = "red" if f.severity == "error" else "yellow"
            console.print(Text.assemble("  ", (f.severity, style), " ", text(f"{f.check}: {f.message}")))
        console.print(text(report.summary_line()))
        if not report.ok:
            fleet.close()
            raise typer.Exit(2)
        prepare = getattr(fleet, "prepare_show", None)  # a real fleet's hook: set the guided mode
        if callable(prepare):
            try:
                prepare()
            except BaseException:
                fleet.close()
                raise
    except ShowctlError as exc:
        raise fail(exc) from None

    clock = show_clock(start_in, speedup)
    aborted = [False]
    from showctl.flightlog.writer import FlightLogWriter

    try:
        writer = FlightLogWriter(log_path, show, {"kind": "fly", "faults": faults if fleet_path is None else None,
                                                 "seed": seed, "fleet": None if fleet_path is None else str(fleet_path),
                                                 "speedup": speedup, "controller": cfg.model_dump(mode="json")},
                                 background=True, overwrite=overwrite)
    except ShowctlError as exc:  # e.g. the log appeared meanwhile: nothing has flown
        _disarm_quietly(fleet)
        fleet.close()
        raise fail(exc) from None
    interp = KeyInterpreter(show.drone_names)
    script = parse_key_script(keys)
    term_keys = None
    if script:
        source = ScriptedKeys(script)
    elif sys.stdin is not None and sys.stdin.isatty():
        term_keys = TerminalKeys().start()
        source = term_keys
    else:
        source = None
    session = FlySession(show, fleet, controller, clock, opts, writer=writer, key_source=source, keys=interp)

    def on_sigint(signum, frame):  # Ctrl-C: land everyone, exit only when all are down
        aborted[0] = True
        session.submit(OperatorAction("quit"))

    old = signal.signal(signal.SIGINT, on_sigint) if _main_thread() else None
    old_term = signal.signal(signal.SIGTERM, on_sigint) if _main_thread() else None
    dash = Dashboard(session.telemetry, console=console, live=not plain)
    arm = getattr(fleet, "arm_for_show", None)
    try:
        try:
            _countdown(console, clock, aborted, quiet=False, arm=arm if callable(arm) else None)
        except ShowctlError as exc:  # arming refused: nothing has flown
            writer.close()
            _disarm_quietly(fleet)
            raise fail(exc) from None
        if aborted[0] and clock.now_s() < 0:
            writer.close()
            _disarm_quietly(fleet)
            console.print("aborted before the start: every drone is still on the ground")
            raise typer.Exit(130)
        console.print(Text.assemble(("show clock running", "bold green"), "  ", text(interp.prompt)))
        dash.start()
        _quiet_gc()
        try:
            result = session.run()
        finally:
            dash.stop()
    finally:
        if term_keys is not None:
            term_keys.stop()
        if old is not None:
            signal.signal(signal.SIGINT, old)
            signal.signal(signal.SIGTERM, old_term)
        fleet.close()
    s = result.summary
    console.print(summary_renderable(s, title=f"fly {show.name}"))
    console.print(text(f"landed {len(result.landed)}/{show.n_drones}" + (f"; LOST (check them!): {joined(result.lost)}" if result.lost else "")
                       + (f"; released to their autopilots: {joined(result.released)}" if result.released else "")
                       + (f"; STILL ARMED: {joined(result.left_armed)}" if result.left_armed else "")), soft_wrap=True)
    verdict = result.verdict
    console.print(text(verdict.text, style="bold green" if verdict.flown else "bold red"), soft_wrap=True)
    console.print(f"control loop work per tick: p50 {result.tick_p50_ms:.2f} ms, p99 {result.tick_p99_ms:.2f} ms, "
                  f"max {result.tick_max_ms:.2f} ms (period {1e3 / rate:.1f} ms)", highlight=False)
    h = result.log_health
    console.print(text(f"flight log: {result.log_path or log_path}"
                       + ("" if h is None or h.ok else f" — {h.describe(flight_end_s=result.end_s)}")), soft_wrap=True)
    raise typer.Exit(0 if result.ok else 1)


def fleet_profile(fleet):
    """The one airframe profile a real fleet's vehicles share (None: none, or several)."""
    profiles = getattr(fleet, "_profiles", None)
    if not profiles:
        return None
    first = profiles[0]
    return first if all(p == first for p in profiles) else None


def _disarm_quietly(fleet) -> None:
    disarm = getattr(fleet, "disarm", None)
    if callable(disarm):
        try:
            disarm()
        except Exception:
            pass


def _quiet_gc() -> None:
    """Move everything allocated so far out of the collector's sight (gc.freeze): the show's
    long-lived objects are then never rescanned, which keeps collection pauses off the loop."""
    import gc

    gc.collect()
    gc.freeze()


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


@app.command()
def agent(
    show_path: Path = typer.Argument(..., metavar="SHOW", help="The show file (the same as the conductor's)."),
    drone: str = typer.Option(..., "--drone", help="The drone this agent flies (its name in the show)."),
    connect: list[str] = typer.Option(None, "--connect", help="Zenoh endpoint(s) to connect to, e.g. tcp/HOST:PORT."),
    listen: list[str] = typer.Option(None, "--listen", help="Zenoh endpoint(s) to listen on."),
    faults: str = typer.Option("lab", "--faults", help="Virtual drone: fault preset."),
    seed: int = typer.Option(0, "--seed", help="Virtual drone: seed (the drone index is added)."),
    speedup: float = typer.Option(1.0, "--speedup", hidden=True, help="Tests only: faster show clock."),
    max_offset: float = typer.Option(0.05, "--max-clock-offset", help="Refuse to start beyond this clock offset to the conductor (s)."),
    backend: str = typer.Option("vertex", "--backend", help="LP backend."),
    settle_timeout: float = typer.Option(20.0, "--settle-timeout", hidden=True),
    wait: float = typer.Option(30.0, "--wait", help="Seconds to wait for the conductor."),
    key_dir: Path = typer.Option(None, "--key-dir", help="Key directory with this drone's keys and the public bundle "
                                                         "(`showctl keys make`; required)."),
    log: Path = typer.Option(None, "--log", help="This agent's own MCAP flight log (its drone's ticks and events)."),
) -> None:
    """Run one drone's controller in its own process, sharing its state over Zenoh.

    Checks its keys, the show's hash and its clock offset against the conductor (a sync reply signed
    by the conductor's key) before the start and refuses a mismatch (exit 2). Signs its state and
    telemetry with its drone's key; takes commands signed by the conductor only. Exits when its
    drone is down.
    """
    from showctl.choreo import load_show
    from showctl.runtime.agent import AgentConfig, run_agent

    try:
        show = load_show(show_path)
        cfg = AgentConfig(drone=drone, connect=list(connect or []), listen=list(listen or []), faults=faults,
                          seed=seed, speedup=speedup, max_clock_offset_s=max_offset, backend=backend,
                          settle_timeout_s=settle_timeout, wait_s=wait, key_dir=key_dir, log_path=log)
        code = run_agent(show, cfg, log=lambda m: print(visible(m), file=sys.stderr, flush=True))
    except ShowctlError as exc:
        raise fail(exc) from None
    raise typer.Exit(code)


@bench_app.command("fly")
def bench_fly(
    show_path: Path = typer.Argument(Path("shows/formations_50.yaml"), metavar="SHOW"),
    duration: float = typer.Option(30.0, "--duration", help="Show seconds to fly (real time)."),
    start: float = typer.Option(0.0, "--start", help="Show time to start at (drones start at their homes)."),
    rate: float = typer.Option(40.0, "--rate"),
    faults: str = typer.Option("lab", "--faults"),
    log: Path = typer.Option(None, "--log", help="Flight log (background writer), as in fly (default runs/bench-fly.mcap, "
                                                 "a free name)."),
    backend: str = typer.Option("vertex", "--backend", help="LP backend (as fly)."),
    inline_physics: bool = typer.Option(False, "--inline-physics",
                                        help="Integrate the virtual drones' physics inside the tick (as rehearsals do) "
                                             "instead of in their own thread while the loop sleeps (as fly does)."),
    mavlink_fleet: bool = typer.Option(False, "--fleet", help="Also fly the show on virtual MAVLink drones (ArduCopter "
                                                              "look-alikes) served by their own process, through a MAVLink "
                                                              "fleet, and give the tick p99 ratio to the simulator's run."),
    as_json: bool = typer.Option(False, "--json", help="With --fleet: the figures as JSON."),
    io: str = typer.Option("process", "--io", help="With --fleet: where the MAVLink links live, `process` (FLEET.yaml's "
                                                   "default) or `thread` (in the control process)."),
) -> None:
    """The fly control loop in one process at RATE Hz in real time on virtual drones: tick work p99.

    Everything ``fly`` does per tick runs (fleet, LPs, background log writer, telemetry hand-over);
    the live dashboard renders plain status lines to /dev/null in its thread. As in ``fly``, the
    virtual drones integrate their own physics (400 Hz) in their own thread while the loop sleeps
    between ticks, so the tick's work is the loop's own (``--inline-physics`` counts it too).
    """
    from showctl.choreo import load_show
    from showctl.control import ControllerConfig, LPController
    from showctl.flightlog.writer import FlightLogWriter
    from showctl.runtime.fly import FlyOptions, FlySession, OperatorAction, show_clock, virtual_fleet
    from showctl.ui.dashboard import Dashboard

    from showctl.outputs import plan_output

    if mavlink_fleet:
        import json as _json
        import tempfile

        from showctl.bench.fly import bench_fly_fleet

        work = Path(tempfile.mkdtemp(prefix="showctl-bench-fly-"))
        if io not in ("process", "thread"):
            raise fail(ConfigError(f"--io must be process or thread, not {io!r}"))
        r = bench_fly_fleet(show_path, duration_s=duration, rate_hz=rate, backend=backend,
                            faults="ideal" if faults == "lab" else faults, workdir=work, io=io)
        if as_json:
            typer.echo(_json.dumps(r, indent=1))
            return
        for key in ("sim", "mavlink"):
            row = r[key]
            typer.echo(f"{row['fleet']:>12}: {row['n_drones']} drones, {row['ticks']} ticks at {rate:g} Hz: tick work p50 "
                       f"{row['tick_p50_ms']:.2f} ms, p99 {row['tick_p99_ms']:.2f} ms, max {row['tick_max_ms']:.2f} ms; "
                       f"deadline misses {row['deadline_misses']}; {row['verdict']}")
        typer.echo(f"MAVLink ({io}) / SimFleet tick p99: {r['p99_ratio']:.2f} (target ≤ 1.2); logs in {work}")
        return
    show = load_show(show_path)
    cfg = ControllerConfig.from_stage(show.stage, show.profile, dt_s=1.0 / rate)
    try:
        log = plan_output(log, Path("runs/bench-fly.mcap"), kind="log", make_parents=True).prepare_log()
    except ShowctlError as exc:
        raise fail(exc) from None
    fleet = virtual_fleet(show, faults, 0)
    writer = FlightLogWriter(log, show, {"kind": "bench-fly"}, background=True)
    session = FlySession(show, fleet, LPController(cfg, backend), show_clock(0.2),
                         FlyOptions(rate_hz=rate, background_physics=not inline_physics), writer=writer)
    stop_at = duration

    times: list[float] = []

    def on_tick(rec, s):
        times.append(rec.t_s)
        if rec.t_s >= stop_at and not s.quitting:
            s.submit(OperatorAction("quit"))

    session.on_tick = on_tick
    with open(os.devnull, "w") as null:
        dash = Dashboard(session.telemetry, console=Console(file=null), live=False).start()
        _quiet_gc()
        try:
            res = session.run()
        finally:
            dash.stop()
    fleet.close()
    w = res.tick_p99_ms
    typer.echo(f"{show.n_drones} drones at {rate:g} Hz, {res.summary.ticks} ticks: tick work p50 {res.tick_p50_ms:.2f} ms, "
               f"p99 {w:.2f} ms, max {res.tick_max_ms:.2f} ms; deadline misses {res.summary.deadline_misses}; "
               f"LP per drone p99 {res.summary.solve_p99_ms:.3f} ms; landed {len(res.landed)}/{show.n_drones}")
    import numpy as np

    work = np.asarray(session.clock.work_s) * 1e3
    t = np.asarray(times[:work.size])
    show_part, landing = work[t < stop_at], work[t >= stop_at]
    if show_part.size and landing.size:
        typer.echo(f"  during the show (t < {stop_at:g} s): p50 {np.percentile(show_part, 50):.2f} ms, p99 "
                   f"{np.percentile(show_part, 99):.2f} ms; during the 50-drone landing in place: p50 "
                   f"{np.percentile(landing, 50):.2f} ms, p99 {np.percentile(landing, 99):.2f} ms")
