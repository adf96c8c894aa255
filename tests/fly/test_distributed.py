"""`showctl fly --distributed`: five agent processes over Zenoh on loopback (multicast scouting off,
the conductor listening on a free loopback port, the agents connected to it), in real time. By
default over mutual TLS with ephemeral keys for the run; every message signed (tests/security)."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from showctl.flightlog import read_log
from showctl.records import DroneMode
from tests.fly.conftest import HOP
from tests.procs import alive as _alive
from tests.verdicts import only_the_machines

# six real-time processes for ~30 s each: the full command runs them; the quick one keeps the bus,
# the validator and the agent's refusals (tests/fly/test_zenoh_bus.py)
pytestmark = pytest.mark.slow

SHOWCTL = [sys.executable, "-c", "from showctl.cli import main; main()"]
NAMES = ["ana", "ben", "cleo", "dan", "eva"]


def fly(tmp_path, *extra):
    # at half speed (show time runs at half the wall clock, so each agent's 25 ms tick has 50 ms):
    # six real-time processes on two shared cores otherwise miss deadlines, and the honest verdict
    # (tracking within the bound) then fails the machine, not the software
    log = tmp_path / "dist.mcap"
    p = subprocess.run([*SHOWCTL, "fly", str(HOP), "--distributed", "--countdown", "0.5", "--log", str(log),
                        "--settle-timeout", "2", "--speedup", "0.5", *extra], capture_output=True, text=True, timeout=120,
                       stdin=subprocess.DEVNULL)
    agents = {n: (tmp_path / "dist-agents" / f"{n}.log").read_text() for n in NAMES}
    return p, log, agents


def test_five_agents_fly_the_show_over_zenoh(tmp_path):
    p, log, agents = fly(tmp_path)
    out = p.stdout + p.stderr
    # the verdict is honest: exit 0 exactly when FLOWN; six real-time processes on shared cores can
    # run their ticks late, and then late ticks and tracking may be its reasons (never anything else)
    verdict = next((line for line in out.splitlines() if "FLOWN" in line), "")
    assert verdict, out
    assert (p.returncode == 0) == (verdict == "FLOWN"), out + "\n".join(agents.values())
    if p.returncode:
        assert only_the_machines(verdict), out
    assert "5 agents ready" in out and "landed 5/5" in out
    assert "mutual TLS + access control" in out and "ephemeral keys" in out
    assert "rejected 0; agents rejected 0" in out
    for name, text in agents.items():
        assert "matches, clock offset" in text and "signed by the conductor" in text and "done, landed" in text, (name, text)
        # each agent's own flight log: its drone's ticks to the landing
        own = read_log(tmp_path / "dist-agents" / f"{name}.mcap")
        assert own.n_drones == 1 and own.show.drone_names == (name,)
        assert own.mode[-1, 0] == int(DroneMode.LANDED) and np.nanmax(own.est_pose[:, 0, 2]) > 1.0
    keys_dir = re.search(r"keys (\S+)/agents/ana", agents["ana"]).group(1)
    assert not Path(keys_dir).exists()  # the ephemeral keys are gone with the run
    flown = read_log(log)
    assert flown.n_drones == 5 and flown.t_s[-1] >= 10.5
    assert np.all(flown.mode[-1] == int(DroneMode.LANDED))
    z = flown.est_pose[:, :, 2]
    assert np.nanmax(z) > 1.0  # they did fly
    assert np.nanmin(flown.nearest_m) > 0.8
    # hop_5 goes straight up and down: no drone is pushed off its column (a finished agent's drone,
    # silent on the ground, once grew into an obstacle its neighbour fled from by 1.6 m)
    xy = flown.true_pose[:, :, :2] - np.asarray(flown.show.homes_m)[None, :, :2]
    assert np.nanmax(np.linalg.norm(xy, axis=2)) < 0.5


def test_killing_one_agent_is_reported_and_the_others_keep_flying(tmp_path):
    # cleo's agent is killed at 4 s; the conductor declares it lost and holds the show; at 7 s the
    # operator lands everyone (the key goes to the agents over Zenoh)
    p, log, agents = fly(tmp_path, "--kill-agent", "cleo@4.0", "--keys", "7.0:l")
    out = p.stdout + p.stderr
    assert p.returncode == 1, out  # one drone lost: not a clean show
    assert "agent cleo killed" in out
    assert "cleo: LOST" in out and "agent process exited" in out and "holding the show" in out
    assert "LOST (check them!): cleo" in out
    for name in ("ana", "ben", "dan", "eva"):
        assert "done, landed" in agents[name], (name, agents[name])
    assert "done" not in agents["cleo"]
    flown = read_log(log)
    others = [0, 1, 3, 4]
    assert np.all(flown.mode[-1, others] == int(DroneMode.LANDED))
    assert np.any(flown.mode[:, others] == int(DroneMode.HOLD))  # the conductor held the show
    assert flown.mode[-1, 2] == int(DroneMode.LOST)
    t_land = flown.t_s[np.argmax(np.any(flown.mode[:, others] == int(DroneMode.LANDING), axis=1))]
    assert 7.0 <= t_land < 7.5  # the operator's land reached the agents
    after = flown.t_s > 4.0
    # still in the air after the kill (held where they were: near the end of the 1.2 m take-off,
    # 0.98 m in one CI run, so "flying" is judged well clear of the ground, not at a show height)
    assert np.nanmax(flown.est_pose[after][:, others, 2]) > 0.5


def _pids(tmp_path) -> list[int]:
    out = []
    for n in NAMES:
        m = re.search(r"agent pid (\d+)", (tmp_path / "dist-agents" / f"{n}.log").read_text())
        if m:
            out.append(int(m.group(1)))
    return out



def test_a_killed_conductor_leaves_each_agents_landing_in_its_own_log(tmp_path):
    # SIGKILL the conductor at about 4 s of show time: its log stops there; each agent lands its
    # drone after 3 s of silence and writes the landing into its own flight log
    log = tmp_path / "dist.mcap"
    p = subprocess.Popen([*SHOWCTL, "fly", str(HOP), "--distributed", "--countdown", "0.5", "--log", str(log),
                          "--settle-timeout", "2", "--speedup", "0.5"], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
    agent_log = tmp_path / "dist-agents" / "eva.log"
    pids: list[int] = []
    keys_dir = None
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (agent_log.exists() and "show time 0" in agent_log.read_text()):
            time.sleep(0.1)
        assert "show time 0" in agent_log.read_text(), p.poll()
        pids = _pids(tmp_path)
        keys_dir = re.search(r"keys (\S+)/agents/eva", agent_log.read_text()).group(1)
        time.sleep(0.5 / 0.5 + 4.0 / 0.5)  # the countdown, then 4 s of show time at half speed
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(_alive(pid) for pid in pids):
            time.sleep(0.2)
        texts = {n: (tmp_path / "dist-agents" / f"{n}.log").read_text() for n in NAMES}
        for name in NAMES:
            assert "done, landed" in texts[name], (name, texts[name])
            own = read_log(tmp_path / "dist-agents" / f"{name}.mcap")
            assert own.mode[-1, 0] == int(DroneMode.LANDED), name
            assert any("conductor silent" in e.message for e in own.events), name
            t_kill = own.t_s[np.argmax(own.mode[:, 0] == int(DroneMode.LANDING))]
            assert 4.0 < t_kill < 9.0, (name, t_kill)  # the kill, then 3 s of silence (wall, at half speed)
            assert np.nanmax(own.est_pose[:, 0, 2]) > 0.5  # it was flying when the conductor died
        # the report reads the conductor's log with the agents' logs: one flight, every landing,
        # and never clear (the conductor's record stops at its death)
        r = subprocess.run([*SHOWCTL, "report", str(log), "--json"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        rep = json.loads(r.stdout)
        # incomplete; or violated when the loaded machine ran the agents' ticks late (the report's
        # machine-caused reasons only), the cut record then a note
        assert rep["verdict"] in ("incomplete", "violated"), rep["verdict_reasons"]
        if rep["verdict"] == "violated":
            assert all("control ticks late" in r or r.startswith("tracking error over the stage's bound")
                       for r in rep["verdict_reasons"]), rep["verdict_reasons"]
        told = rep["verdict_reasons"] + rep["notes"]
        assert any("conductor's record of the flight ends at" in r for r in told), told
        assert [p["role"] for p in rep["logs"]] == ["conductor"] + ["agent"] * 5
        assert not rep["logs"][0]["whole"] and all(p["whole"] for p in rep["logs"][1:])
        assert [x["state"] for x in rep["landings"]] == ["landed"] * 5, rep["landings"]
        assert all("conductor silent" in x["cause"] for x in rep["landings"]), rep["landings"]
        assert rep["log"]["end_s"] > rep["logs"][0]["end_s"] + 3.0  # the agents' logs carry the landings
    finally:
        if p.poll() is None:
            p.kill()
        for pid in pids:  # only the agents this test started, by pid
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if keys_dir and Path(keys_dir).name.startswith("showctl-keys-"):
            shutil.rmtree(keys_dir, ignore_errors=True)  # the dead conductor's ephemeral keys
