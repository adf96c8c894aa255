"""`showctl fly` end to end, in real time (show clock ×4) on virtual drones: without a terminal and
in a pseudo-terminal (live dashboard, keys from the terminal)."""

import fcntl
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time

import numpy as np

from showctl.flightlog import read_log
from showctl.records import DroneMode
from tests.fly.conftest import SHORT

SHOWCTL = [sys.executable, "-c", "from showctl.cli import main; main()"]
TIMEOUT_S = 60.0


def test_fly_without_a_terminal_flies_the_whole_show_and_leaves_a_log(tmp_path):
    log = tmp_path / "fly.mcap"
    p = subprocess.run([*SHOWCTL, "fly", str(SHORT), "--speedup", "4", "--countdown", "0.3", "--log", str(log),
                        "--settle-timeout", "3"], capture_output=True, text=True, timeout=TIMEOUT_S,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stdout + p.stderr
    out = p.stdout
    assert "preflight passed" in out and "landed 5/5" in out
    assert " | show | " in out  # plain periodic status lines, no live dashboard
    assert "\x1b[" not in out
    flown = read_log(log)
    assert flown.n_drones == 5 and flown.n_ticks > 600
    assert flown.t_s[-1] >= 18.5
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    assert "deadline_missed" in flown.schema_names or hasattr(flown, "deadline_missed")


def _run_in_pty(args, send=None, timeout_s=TIMEOUT_S):
    """Run in a pseudo-terminal; ``send`` = (marker, delay_s, keys): type keys after the marker."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 180, 0, 0))
    p = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave, close_fds=True,
                         env={**os.environ, "TERM": "xterm-256color", "COLUMNS": "180", "LINES": "50"})
    os.close(slave)
    out = b""
    seen_at = None
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout_s:
            r, _, _ = select.select([master], [], [], 0.1)
            if r:
                try:
                    data = os.read(master, 65536)
                except OSError:
                    break
                if not data:
                    break
                out += data
            if send and seen_at is None and send[0] in out:
                seen_at = time.monotonic()
            if send and seen_at is not None and time.monotonic() - seen_at >= send[1]:
                os.write(master, send[2])
                send = None
            if p.poll() is not None and not r:
                break
        rc = p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
        os.close(master)
    return rc, out.decode("utf-8", "replace")


def test_fly_in_a_terminal_live_dashboard_and_q_lands_everyone_before_exiting(tmp_path):
    log = tmp_path / "pty.mcap"
    rc, out = _run_in_pty([*SHOWCTL, "fly", str(SHORT), "--speedup", "4", "--countdown", "0.3", "--log", str(log),
                           "--settle-timeout", "3"], send=(b"show clock running", 1.0, b"q"))
    assert rc == 0, out[-3000:]
    assert "\x1b[" in out  # rich live rendering
    for word in ("drone", "mode", "near m", "LP ms", "batt", "bar:beat"):
        assert word in out, word
    assert "quit: landing everyone" in out
    assert "landed 5/5" in out
    flown = read_log(log)
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    assert flown.t_s[-1] < 18.5  # it ended early, after everyone was down


def test_fly_refuses_a_show_that_fails_the_clearance(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHORT.read_text().replace("min_separation: 0.8", "min_separation: 2.5"))
    p = subprocess.run([*SHOWCTL, "fly", str(bad), "--countdown", "0", "--log", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "preflight FAILED" in p.stdout
