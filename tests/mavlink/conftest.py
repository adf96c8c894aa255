"""Loopback helpers: free UDP ports, bounded waits, a virtual fleet plus a MavlinkFleet."""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import yaml  # noqa: E402

from showctl.fleet.fleet_file import parse_fleet  # noqa: E402
from showctl.fleet.mavlink import MavlinkFleet  # noqa: E402
from showctl.virtual.server import VirtualDrones, fleet_yaml  # noqa: E402


def free_udp_ports(count: int, attempts: int = 50) -> int:
    """A base port p with p … p+count−1 free on 127.0.0.1 (checked by binding)."""
    for _ in range(attempts):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1]
        socks = [probe]
        try:
            if base + count - 1 > 65535:
                continue
            for k in range(1, count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free consecutive UDP ports on 127.0.0.1")


def wait_for(pred: Callable[[], Any], timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll ``pred`` until true or ``timeout_s`` (real time) passed; returns the last value."""
    import time

    ev = threading.Event()
    deadline = time.monotonic() + timeout_s
    while True:
        value = pred()
        if value or time.monotonic() >= deadline:
            return bool(value)
        ev.wait(poll_s)


@contextmanager
def virtual_fleet(count: int, command_mode: str = "attitude", profile: str = "bebop2",
                  localization: str = "vehicle", heartbeat_timeout_s: float = 3.0,
                  connect: bool = True, **server_kw: Any) -> Iterator[tuple[VirtualDrones, MavlinkFleet]]:
    """Start ``count`` virtual drones and a connected MavlinkFleet; stop both on exit.

    The drones' estimators are ready after ``estimator_start_s`` (default here 0.3 s of simulated
    time, instead of the firmware-like 3 s), so tests do not wait for them. Their HEARTBEAT runs at
    ``heartbeat_rate_hz`` 4 Hz here instead of ArduCopter's 1 Hz: the fleet confirms each mode
    change and arming from the heartbeat, which cost up to 1 s of real time per step (measured:
    prepare 0.95 s and arm 1.0 s at 1 Hz, 0.23 s each at 4 Hz). The 1 Hz rate is flown end to end
    in test_fly_mavlink.py (VirtualDrones' default) and on SITL."""
    port = free_udp_ports(count)
    server_kw.setdefault("estimator_start_s", 0.3)
    server_kw.setdefault("heartbeat_rate_hz", 4.0)
    vd = VirtualDrones(count, port, profile=profile, **server_kw)
    fleet = None
    try:
        vd.start()
        spec = parse_fleet(yaml.safe_load(fleet_yaml(count, port, command_mode, profile,
                                                     localization=localization)))
        fleet = MavlinkFleet(spec.drones, heartbeat_timeout_s=heartbeat_timeout_s)
        if connect:
            fleet.connect(timeout_s=5.0)
        yield vd, fleet
    finally:
        if fleet is not None:
            fleet.close()
        vd.stop()
