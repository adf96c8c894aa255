"""A real distributed flight under attack (slow: six real-time processes at half speed). The
conductor listens on plain tcp/ on loopback, so the signatures alone stand between the attacker
and the drones: a separate Zenoh session answers the sync query, then sends unsigned stops with
seq 1e12, a phantom state for ben (t_s = 1e9, seq 2^62), a forged `done` for every drone, a forged
start and heartbeats. The show is flown and every drone landed; the attacks are counted and
raised as SECURITY events in the conductor's log."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from showctl.flightlog import read_log
from showctl.records import DroneMode
from showctl.runtime.conductor import free_port
from showctl.runtime.zenoh_bus import SYNC_KEY, control_key, open_session, show_prefix, state_key, telemetry_key
from tests.fly.conftest import HOP
from tests.verdicts import only_the_machines

pytestmark = pytest.mark.slow

SHOWCTL = [sys.executable, "-c", "from showctl.cli import main; main()"]
NAMES = ["ana", "ben", "cleo", "dan", "eva"]


def _attacker(endpoint: str, prefix: str, stop: threading.Event, sent: dict) -> None:
    session = None
    while session is None and not stop.is_set():
        try:
            session = open_session([], [endpoint])
            if not list(session.info.peers_zid()):
                session.close()
                session = None
                time.sleep(0.1)
        except Exception:
            time.sleep(0.1)
    if session is None:
        return
    try:
        def rogue(q):  # a rogue sync answer: the right hash (it is public), a clock 5 s off
            q.reply(SYNC_KEY, json.dumps({"hash": "0" * 64, "wall_s": time.time() + 5.0}).encode())
            sent["sync"] = sent.get("sync", 0) + 1

        qy = session.declare_queryable(SYNC_KEY, rogue)
        ctl = session.declare_publisher(control_key(prefix))
        phantom = session.declare_publisher(state_key(prefix, "ben"))
        while not stop.is_set():
            for i in range(len(NAMES)):
                ctl.put(json.dumps({"type": "action", "seq": 10 ** 12, "action": {"kind": "stop", "drones": [i]},
                                    "start_wall_s": time.time(), "wall_s": time.time()}).encode())
            ctl.put(json.dumps({"type": "start", "start_wall_s": time.time() + 60, "wall_s": time.time()}).encode())
            ctl.put(json.dumps({"type": "heartbeat", "start_wall_s": None, "wall_s": time.time()}).encode())
            phantom.put(json.dumps({"drone": "ben", "index": 1, "t_s": 1e9, "position_m": [9.0, 9.0, 3.0],
                                    "velocity_mps": [0, 0, 0], "status": "SHOW", "seq": 2 ** 62}).encode())
            for i, n in enumerate(NAMES):
                session.put(telemetry_key(prefix, n), json.dumps({"drone": n, "index": i, "phase": "done",
                                                                  "landed": True}).encode())
            sent["rounds"] = sent.get("rounds", 0) + 1
            time.sleep(0.1)
        qy.undeclare()
    finally:
        session.close()


def test_the_show_is_flown_under_attack_and_every_attack_is_counted(tmp_path, hop_show):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    prefix = show_prefix(hop_show.content_hash())
    stop, sent = threading.Event(), {}
    th = threading.Thread(target=_attacker, args=(endpoint, prefix, stop, sent), daemon=True)
    th.start()
    log = tmp_path / "dist.mcap"
    try:
        p = subprocess.run([*SHOWCTL, "fly", str(HOP), "--distributed", "--countdown", "0.5", "--log", str(log),
                            "--settle-timeout", "2", "--speedup", "0.5", "--listen", endpoint], capture_output=True,
                           text=True, timeout=150, stdin=subprocess.DEVNULL)
    finally:
        stop.set()
        th.join(timeout=10)
    out = p.stdout + p.stderr
    agents = {n: (tmp_path / "dist-agents" / f"{n}.log").read_text() for n in NAMES}
    assert sent.get("rounds", 0) > 20 and sent.get("sync", 0) >= 1, sent
    assert "landed 5/5" in out, out + "\n".join(agents.values())
    flown = read_log(log)
    if p.returncode != 0:
        # six real-time processes and the attacker on two shared cores: a loop that falls behind
        # runs late and tracks badly, which fails the honest verdict but is no attack's doing; any
        # other reason fails the test
        verdict = next(line for line in out.splitlines() if "FLOWN" in line)
        assert only_the_machines(verdict), out
        assert any(e.kind.name == "DEADLINE_MISS" for e in flown.events), out
        assert p.returncode == 1, out
    for name, text in agents.items():
        assert "signed by the conductor" in text and "done, landed" in text, (name, text)
        assert "unsigned or malformed" in text, (name, text)  # the forged stops, counted by each agent
    assert "agents rejected 0" not in out and "rejected 0;" not in out  # the conductor's (forged done) too
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    assert not np.any(flown.mode == int(DroneMode.STOPPED))  # no forged stop cut a motor
    alarms = [e for e in flown.events if e.kind.name == "SECURITY"]
    assert alarms and all("SECURITY" in e.message and e.data["security"]["total"] >= 1 for e in alarms)
    assert any("conductor/control" in e.message for e in alarms)  # raised by the agents
    assert any("/telemetry" in e.message and "by the conductor" in e.message for e in alarms)
    # ben stayed visible where he flew: no peer avoided the phantom at (9, 9, 3)
    assert np.nanmin(flown.nearest_m) > 0.8
    xy = flown.true_pose[:, :, :2] - np.asarray(flown.show.homes_m)[None, :, :2]
    assert np.nanmax(np.linalg.norm(xy, axis=2)) < 0.3
