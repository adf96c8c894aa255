"""A distributed flight's conductor log and its agents' logs read as one flight (issue 20 item 5):
the logs are made from one closed-loop flight of hop_5 (FastClock), the conductor's cut as a
SIGKILL leaves it (no footer), the agents' whole."""

import dataclasses
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from showctl.errors import LogError
from showctl.flightlog import FlightLogWriter, read_flight, read_log
from showctl.flightlog.schemas import TICK_ARRAY_FIELDS
from showctl.records import DroneMode
from showctl.report import analyze
from showctl.runtime.fly import sub_show

KILL_S = 4.0


def one_drone(rec, i):
    return dataclasses.replace(rec, **{f: np.asarray(getattr(rec, f))[i:i + 1] for f in TICK_ARRAY_FIELDS})


def write(path, show, config, recs, events=()):
    with FlightLogWriter(path, show, config, display_rate_hz=0.0) as w:
        for e in events:
            w.write_event(e)
        for r in recs:
            w.write_tick(r)


@pytest.fixture
def flight(tmp_path, flown_hop, hop_show):
    """(conductor log path, agents' folder, records): the conductor's log cut after KILL_S, every
    agent's log whole to its landing."""
    _, recs, _ = flown_hop
    recs = [r for r in recs if r.t_s >= 0]
    conductor = tmp_path / "dist.mcap"
    agents = tmp_path / "dist-agents"
    agents.mkdir()
    # a SIGKILL at KILL_S: what was flushed is on disk, no summary, no footer
    w = FlightLogWriter(conductor, hop_show, {"kind": "fly-distributed", "rate_hz": 40.0, "agent_logs": "dist-agents"},
                        display_rate_hz=0.0)
    for r in recs:
        if r.t_s > KILL_S:
            break
        w.write_tick(r)
    w.flush()
    killed = conductor.read_bytes()
    w.close()
    conductor.write_bytes(killed)
    full_hash = hop_show.content_hash()
    for i, name in enumerate(hop_show.drone_names):
        write(agents / f"{name}.mcap", sub_show(hop_show, i),
              {"kind": "agent", "drone": name, "show_hash": full_hash}, [one_drone(r, i) for r in recs])
    return conductor, agents, recs


def test_the_conductor_log_alone_ends_at_the_kill(flight):
    conductor, _, recs = flight
    alone = read_flight(conductor, with_agents=False)
    assert alone.truncated and KILL_S - 0.5 < alone.t_s[-1] <= KILL_S
    assert not alone.parts


def test_the_agents_logs_carry_every_drone_to_its_landing_and_the_verdict_is_not_clear(flight, hop_show):
    conductor, _, recs = flight
    log = read_flight(conductor)
    assert [p.role for p in log.parts] == ["conductor"] + ["agent"] * 5
    assert all(p.whole for p in log.parts[1:]) and not log.parts[0].whole
    # the grid runs to the last landing, every drone has a position at every tick
    assert log.t_s[-1] == pytest.approx(recs[-1].t_s, abs=1e-9)
    assert log.n_ticks == len(recs)
    assert np.all(np.isfinite(log.true_pose[..., :3]))
    assert log.missing_s == []
    # the drones' own rows: the merged positions after the kill are the agents' (bit for bit)
    after = np.flatnonzero(log.t_s > KILL_S + 1.5)
    for k in after[:: max(1, after.size // 7)]:
        np.testing.assert_array_equal(log.true_pose[k], recs[k].true_pose)
    a = analyze(log)
    assert a.verdict == "incomplete"  # the conductor's record after its death is lost: never clear
    assert "conductor's record of the flight ends at" in a.verdict_reasons[0]
    assert [x.state for x in a.landings] == ["landed"] * 5
    for x in a.landings:
        assert x.t_s > KILL_S and x.cause == "end of the show"
        home = hop_show.homes_m[x.drone]
        assert math.hypot(x.xy_m[0] - home[0], x.xy_m[1] - home[1]) < 0.3


def test_a_drone_without_its_agent_log_is_missing_after_the_conductor_log_ends(flight):
    conductor, agents, _ = flight
    (agents / "eva.mcap").unlink()
    log = read_flight(conductor)
    eva = log.drone_names.index("eva")
    part = next(p for p in log.parts if p.drone == "eva")
    assert part.status == "absent"
    assert len(log.missing_s) == 1 and math.isinf(log.missing_s[0][1])
    t_cut = read_log(conductor).t_s[-1]
    assert log.missing_s[0][0] == pytest.approx(t_cut, abs=0.03)
    gone = log.t_s > t_cut + 1e-6
    assert np.all(np.isnan(log.true_pose[gone, eva, :3]))
    assert np.all(np.isfinite(log.true_pose[gone][:, [0, 1, 2, 3], :3]))
    a = analyze(log)
    assert a.verdict == "incomplete"
    assert a.landings[eva].state == "in the air"  # its last known tick: flying, as the conductor saw it
    assert sum(x.state == "landed" for x in a.landings) == 4


def test_an_agent_log_of_another_show_is_refused(flight, hop_show, short_show):
    conductor, agents, recs = flight
    (agents / "ana.mcap").unlink()
    write(agents / "ana.mcap", sub_show(hop_show, 0), {"kind": "agent", "drone": "ana", "show_hash": "f" * 64},
          [one_drone(r, 0) for r in recs[:10]])
    with pytest.raises(LogError, match="another show"):
        read_flight(conductor)


def test_report_cli_reads_the_flight_and_names_its_logs(flight):
    from showctl.cli import app

    conductor, _, _ = flight
    r = CliRunner().invoke(app, ["report", str(conductor), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["verdict"] == "incomplete"
    assert [p["role"] for p in out["logs"]] == ["conductor"] + ["agent"] * 5
    assert [x["state"] for x in out["landings"]] == ["landed"] * 5
    r = CliRunner().invoke(app, ["report", str(conductor), "--strict"])
    assert r.exit_code == 1
    assert "Landings (5 of 5 landed)" in r.output and "One flight from 6 logs" in r.output
    r = CliRunner().invoke(app, ["report", str(conductor), "--json", "--conductor-only"])
    out = json.loads(r.output)
    assert out["logs"] == [] and out["verdict"] == "incomplete"
    assert not any(x["state"] == "landed" for x in out["landings"])  # cut in the air
