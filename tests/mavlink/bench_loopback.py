"""Measure the MAVLink path (not a test): ``python -m tests.mavlink.bench_loopback N [seconds]``.

Starts ``showctl virtual-drones --count N`` in its own process, connects a MavlinkFleet, arms,
and calls read_state + send (hover commands) at 40 Hz; prints connect time, COMMAND_ACK latency,
per-tick cost p50/p99, LOCAL_POSITION_NED rate per drone and pose age p50/p99.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from showctl.fleet.mavlink import MavlinkFleet
from tests.mavlink.conftest import free_udp_ports, wait_for


def main(n: int, window_s: float = 5.0) -> None:
    port = free_udp_ports(n)
    fleet_path = Path(tempfile.mkdtemp()) / "FLEET.yaml"
    server = subprocess.Popen(
        ["showctl", "virtual-drones", "--count", str(n), "--port", str(port),
         "--duration", str(window_s + 15), "--write-fleet", str(fleet_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        if not wait_for(fleet_path.exists, 15.0):
            raise SystemExit("virtual drones did not start")
        fleet = MavlinkFleet.from_file(fleet_path)
        t = time.monotonic()
        fleet.connect(timeout_s=15)
        connect_s = time.monotonic() - t
        lat = []
        for i in range(min(n, 10)):
            a = time.monotonic()
            fleet.command_long(i, 400, (1.0,))
            lat.append(time.monotonic() - a)
        cmd = np.tile([0.0, 0.0, 0.5, 0.0], (n, 1))
        ticks, ages = [], []
        c0 = np.array([fleet.tracker(i).lpn_count for i in range(n)])
        ev = threading.Event()
        start = next_t = time.monotonic()
        while time.monotonic() - start < window_s:
            a = time.perf_counter()
            s = fleet.read_state(fleet.clock())
            fleet.send(fleet.clock(), cmd)
            ticks.append(time.perf_counter() - a)
            ages.append(s.pose_age_s())
            next_t += 0.025
            ev.wait(max(0.0, next_t - time.monotonic()))
        dur = time.monotonic() - start
        rate = (np.array([fleet.tracker(i).lpn_count for i in range(n)]) - c0) / dur
        tk, ag = np.array(ticks) * 1e3, np.array(ages) * 1e3
        print(f"N={n} connect {connect_s:.2f} s; ACK median {np.median(lat) * 1e3:.2f} ms; "
              f"tick read+send p50 {np.percentile(tk, 50):.2f} p99 {np.percentile(tk, 99):.2f} ms; "
              f"LOCAL_POSITION_NED per drone min {rate.min():.1f} Hz; pose age p50 "
              f"{np.percentile(ag, 50):.1f} p99 {np.percentile(ag, 99):.1f} ms ({len(tk)} ticks)")
        fleet.emergency_stop()
        fleet.close()
    finally:
        server.terminate()
        server.wait(5)


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK20", "1")
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5,
         float(sys.argv[2]) if len(sys.argv) > 2 else 5.0)
