"""`showctl fly` end to end, in real time on virtual drones: without a terminal and in a
pseudo-terminal (live dashboard, keys from the terminal).

The flights run at speedup 1, as fly runs in the field: at speedup 4 (6.25 ms of wall time a
tick) on shared cores (load 7-10 on 2 cores) the loop fell behind for good: per-tick work p50 4 s,
drones 50 m off the show, runs past the 60 s timeout. They are marked slow (about 15 s each);
the fly logic itself is tested on a stepped clock in test_session.py."""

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
import pytest

from showctl.flightlog import read_log
from showctl.records import DroneMode
from tests.fly.conftest import HOP, SHORT

SHOWCTL = [sys.executable, "-c", "from showctl.cli import main; main()"]
TIMEOUT_S = 60.0


@pytest.mark.slow
def test_fly_without_a_terminal_flies_the_whole_show_and_leaves_a_log(tmp_path, hop_show):
    log = tmp_path / "fly.mcap"
    p = subprocess.run([*SHOWCTL, "fly", str(HOP), "--speedup", "1", "--countdown", "0.3", "--log", str(log),
                        "--settle-timeout", "3"], capture_output=True, text=True, timeout=TIMEOUT_S,
                       stdin=subprocess.DEVNULL)
    out = p.stdout
    flown = read_log(log)
    _assert_clean_or_late(p.returncode, out + p.stderr, flown)
    assert "preflight passed" in out and "landed 5/5" in out
    assert " | show | " in out  # plain periodic status lines, no live dashboard
    assert "\x1b[" not in out
    assert flown.n_drones == 5 and not flown.truncated
    _assert_ticks_on_the_show_clock(flown)
    assert flown.t_s[-1] >= hop_show.end_s
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    assert "deadline_missed" in flown.schema_names or hasattr(flown, "deadline_missed")


def _assert_ticks_on_the_show_clock(flown, rate_hz: float = 40.0) -> None:
    """What fly guarantees whatever the machine's speed: every tick on the 40 Hz show-time grid, in
    order, and a tick skipped only because the loop was late (the tick after the gap says so).
    How many ticks a loaded machine skips is not the software's to promise."""
    assert flown.n_ticks > 10
    assert np.all(np.diff(flown.tick) >= 1)
    np.testing.assert_allclose(flown.t_s, flown.t_s[0] + (flown.tick - flown.tick[0]) / rate_hz, atol=1e-9)
    after_gap = np.flatnonzero(np.diff(flown.tick) > 1) + 1
    assert np.all(flown.deadline_missed[after_gap]), "ticks skipped without a deadline miss"


def _assert_clean_or_late(rc: int, out: str, flown) -> None:
    """Exit 0; or exit 1 when the loop ran late on this machine: on shared cores it can miss
    deadlines, the vehicles keep their last command for the ticks skipped and a limit can break.
    fly must then say so (exit 1 and deadline misses in the log); any other failure fails."""
    if rc == 0:
        return
    assert rc == 1 and flown.deadline_missed.any(), out[-3000:]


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


@pytest.mark.slow
def test_fly_in_a_terminal_live_dashboard_and_q_lands_everyone_before_exiting(tmp_path, hop_show):
    log = tmp_path / "pty.mcap"
    rc, out = _run_in_pty([*SHOWCTL, "fly", str(HOP), "--speedup", "1", "--countdown", "0.3", "--log", str(log),
                           "--settle-timeout", "3"], send=(b"show clock running", 3.0, b"q"))
    flown = read_log(log)
    _assert_clean_or_late(rc, out, flown)
    assert "\x1b[" in out  # rich live rendering
    for word in ("drone", "mode", "near m", "LP ms", "batt", "bar:beat"):
        assert word in out, word
    assert "landing everyone" in out  # the prompt answers the key
    # the event is logged; whether a dashboard frame showed it before five "land" events pushed it
    # out of the feed depends on when the frames fell
    assert any(e.message.startswith("quit: landing everyone") for e in flown.events)
    assert "landed 5/5" in out
    _assert_ticks_on_the_show_clock(flown)
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    assert flown.t_s[-1] < hop_show.end_s  # it ended early, after everyone was down


def test_fly_refuses_a_show_that_fails_the_clearance(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHORT.read_text().replace("min_separation: 0.8", "min_separation: 2.5"))
    p = subprocess.run([*SHOWCTL, "fly", str(bad), "--countdown", "0", "--log", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "preflight FAILED" in p.stdout
