"""The fly control loop on a MAVLink fleet beside the same loop on the simulator, in one run.

``showctl bench fly --fleet`` flies a show twice in real time at the fly rate, with everything
``fly`` does per tick (fleet read, LPs, commands, background log writer, telemetry hand-over):

1. on the built-in simulator (:class:`~showctl.fleet.sim.SimFleet`, physics in its own thread) —
   the reference;
2. on N virtual MAVLink drones (ArduCopter look-alikes, :class:`~showctl.virtual.VirtualDrones`)
   served by **another process** at the show's homes, through a :class:`MavlinkFleet` with its
   whole life cycle (connect, telemetry rates, guided mode, arming, take-off, landing).

The figure of merit is the control tick's own work (the loop's busy time per tick, as
``FlyResult.tick_p99_ms``): MAVLink p99 over SimFleet p99, measured in the same run on the same
machine, so the ratio says what the MAVLink path costs, not how fast the machine is.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from showctl.compiled import CompiledShow


@dataclass
class FlyBenchRow:
    fleet: str
    n_drones: int
    ticks: int
    tick_p50_ms: float
    tick_p99_ms: float
    tick_max_ms: float
    deadline_misses: int
    landed: int
    verdict: str

    def as_dict(self) -> dict:
        return asdict(self)


def _session_run(show: CompiledShow, fleet, duration_s: float, rate_hz: float, backend: str, log: Path,
                 start_in_s: float = 0.3, arm=None) -> FlyBenchRow:
    from rich.console import Console

    from showctl.control import ControllerConfig, LPController
    from showctl.flightlog.writer import FlightLogWriter
    from showctl.runtime.fly import FlyOptions, FlySession, OperatorAction, show_clock
    from showctl.ui.dashboard import Dashboard

    cfg = ControllerConfig.from_stage(show.stage, show.profile, dt_s=1.0 / rate_hz)
    writer = FlightLogWriter(log, show, {"kind": "bench-fly"}, background=True)
    clock = show_clock(start_in_s)
    session = FlySession(show, fleet, LPController(cfg, backend), clock, FlyOptions(rate_hz=rate_hz), writer=writer)

    def on_tick(rec, s):
        if rec.t_s >= duration_s and not s.quitting:
            s.submit(OperatorAction("quit"))

    session.on_tick = on_tick
    if arm is not None:
        # as fly's countdown: arm at T − 2 s (the firmware disarms a vehicle left armed on the
        # ground for DISARM_DELAY), once the log writer has its show attached
        while clock.now_s() < -2.0:
            time.sleep(0.05)
        arm()
    with open(os.devnull, "w") as null:
        dash = Dashboard(session.telemetry, console=Console(file=null), live=False).start()
        try:
            res = session.run()
        finally:
            dash.stop()
    return FlyBenchRow(type(fleet).__name__, show.n_drones, res.summary.ticks, res.tick_p50_ms, res.tick_p99_ms,
                       res.tick_max_ms, res.summary.deadline_misses, len(res.landed), res.verdict.text)


def _wait_for(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return False


def free_udp_base(n: int, host: str = "127.0.0.1") -> int:
    """A base port P with P … P+n−1 free for UDP on ``host`` (checked by binding them)."""
    import socket

    for _ in range(50):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((host, 0))
        base = s.getsockname()[1]
        s.close()
        if base + n >= 65535:
            continue
        held = []
        try:
            for p in range(base, base + n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                t.bind((host, p))
                held.append(t)
            return base
        except OSError:
            continue
        finally:
            for t in held:
                t.close()
    raise RuntimeError("no run of free UDP ports")


def bench_fly_fleet(show_path: Path, duration_s: float = 20.0, rate_hz: float = 40.0, backend: str = "vertex",
                    faults: str = "ideal", seed: int = 0, workdir: Path | None = None, io: str = "process") -> dict:
    """Fly ``show_path`` on the simulator, then on virtual MAVLink drones in their own process.

    ``io``: where the MAVLink links live, ``process`` (the default of FLEET.yaml) or ``thread``.

    Returns:
        ``{"show", "rate_hz", "duration_s", "io", "sim": row, "mavlink": row, "p99_ratio"}`` (rows as
        :class:`FlyBenchRow` dicts; ``p99_ratio`` = MAVLink tick p99 / SimFleet tick p99).
    """
    from showctl.choreo import load_show
    from showctl.fleet.mavlink import MavlinkFleet
    from showctl.fleet.mavlink_process import MavlinkFleetProcess, open_mavlink_fleet
    from showctl.runtime.fly import virtual_fleet

    show = load_show(show_path)
    work = Path(workdir or tempfile.mkdtemp(prefix="showctl-bench-fly-"))
    work.mkdir(parents=True, exist_ok=True)
    simfleet = virtual_fleet(show, faults, seed)
    try:
        sim = _session_run(show, simfleet, duration_s, rate_hz, backend, work / "sim.mcap")
    finally:
        simfleet.close()  # its physics thread would otherwise run on beside the MAVLink run

    n = show.n_drones
    port = free_udp_base(n)
    fleet_file = work / "FLEET.yaml"
    serve_s = duration_s + 120.0
    cmd = [sys.executable, "-m", "showctl.bench.fleet_server", str(show_path), "--port", str(port),
           "--faults", faults, "--seed", str(seed), "--fleet-out", str(fleet_file), "--serve-s", str(serve_s)]
    server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(work / "server.log", "wb"),
                              stdin=subprocess.DEVNULL)
    try:
        if not _wait_for(fleet_file.exists, 30.0):
            raise RuntimeError(f"the virtual drones did not start (see {work / 'server.log'})")
        fleet = open_mavlink_fleet(fleet_file) if io == "file" else (
            MavlinkFleetProcess(fleet_file) if io == "process" else MavlinkFleet.from_file(fleet_file))
        try:
            fleet.connect(timeout_s=30.0)
            fleet.prepare_show()
            mav = _session_run(show, fleet, duration_s, rate_hz, backend, work / "mavlink.mcap", start_in_s=3.0,
                               arm=fleet.arm_for_show)
            fleet.wait_disarmed(timeout_s=20.0)
        finally:
            fleet.close()
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(5)
    ratio = mav.tick_p99_ms / sim.tick_p99_ms if sim.tick_p99_ms > 0 else float("nan")
    return {"show": show.name, "rate_hz": rate_hz, "duration_s": duration_s, "io": io, "sim": sim.as_dict(),
            "mavlink": mav.as_dict(), "p99_ratio": float(np.round(ratio, 3))}
