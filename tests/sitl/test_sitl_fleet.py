"""showctl against the real ArduCopter firmware (SITL): each test asserts on the flight log and on
the vehicles' own final state, read over a second link (SERIAL2)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from showctl.fleet import mavlink_codec as codec
from showctl.flightlog.reader import read_log
from tests.sitl.conftest import VehicleWatch

pytestmark = pytest.mark.sitl

ONE_SHOW = """
show: solo_{name}
stage:
  geofence: {{min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}}
  min_separation: 0.8
  inflation: 0.3
  a_max: 1.0
fleet:
  platform: sitl-copter
  names: [{name}]
  home: {{line: {{start: [{x}, {y}, 0], end: [{x}, {y}, 0]}}}}
  heading: 90
formations:
  up: {{line: {{start: [{x}, {y}, 1.5], end: [{x}, {y}, 1.5]}}}}
  side: {{line: {{start: [{x2}, {y2}, 1.5], end: [{x2}, {y2}, 1.5]}}}}
sequence:
  - takeoff: {{height: 1.5, duration: 4s}}
  - goto: {{formation: side, duration: 4s}}
  - goto: {{formation: up, duration: 4s}}
  - land: {{duration: 4s}}
"""


SHOWCTL = [sys.executable, "-c", "from showctl.cli import main; main()"]


def _fly_cmd(show: Path, fleet: Path, log: Path) -> list[str]:
    return [*SHOWCTL, "fly", str(show), "--fleet", str(fleet), "--no-dashboard", "--countdown", "3", "--log", str(log)]


def _fly(show: Path, fleet: Path, log: Path, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run(_fly_cmd(show, fleet, log), capture_output=True, text=True, timeout=timeout_s, env=env)


def _watch_all(sitl_five, idx, pred, timeout_s: float) -> list[VehicleWatch]:
    """Each vehicle's own state over its second link; asserts ``pred`` holds for every one in time."""
    watches = [VehicleWatch(sitl_five.instances[i].aux_connection, sitl_five.instances[i].system_id) for i in idx]
    try:
        for w in watches:
            w.request_streams()
        for i, w in zip(idx, watches):
            assert w.wait(pred, timeout_s), f"{sitl_five.names[i]}: mode {w.mode} armed {w.armed} landed {w.landed_state}"
    finally:
        for w in watches:
            w.close()
    return watches


def _one_drone(sitl_five, k: int, tmp_path: Path, mode: str) -> tuple[Path, Path, str]:
    inst = sitl_five.instances[k]
    name = sitl_five.names[k]
    x, y, _ = sitl_five.homes_show_m[k]
    show = tmp_path / f"solo_{name}.yaml"
    show.write_text(ONE_SHOW.format(name=name, x=x, y=y, x2=x + 1.5, y2=y + 1.0))
    spec = sitl_five.fleet_dict(command_mode=mode, profile="sitl-copter" if mode == "velocity" else "bebop2")
    spec["drones"] = [spec["drones"][k]]
    fleet = tmp_path / "FLEET.yaml"
    fleet.write_text(yaml.safe_dump(spec))
    return show, fleet, inst.aux_connection


def test_one_vehicle_velocity_mode_takes_off_flies_lands_and_disarms(sitl_five, tmp_path) -> None:
    show, fleet, aux = _one_drone(sitl_five, 0, tmp_path, "velocity")
    log = tmp_path / "v.mcap"
    res = _fly(show, fleet, log)
    out = res.stdout + res.stderr
    assert "autopilot take-off" in out and "LAND mode" in out, out[-3000:]
    flight = read_log(log)
    z = flight.arrays["est_pose"][:, 0, 2]
    assert z.max() > 1.3, out[-2000:]  # it flew the show's 1.5 m, not a hop
    watch = VehicleWatch(aux, sitl_five.instances[0].system_id)
    try:
        watch.request_streams()
        assert watch.wait(lambda w: w.armed is False and w.mode == codec.ARDUCOPTER_MODE_LAND, 20.0), \
            f"mode {watch.mode} armed {watch.armed}"
    finally:
        watch.close()
    # the verdict is honest: exit 0 exactly when FLOWN is printed (tracking is judged against the
    # stage's bound; on a machine whose cores are shared the LP ticks run late and tracking suffers)
    assert ("FLOWN" in out) and ((res.returncode == 0) == ("NOT FLOWN" not in out)), out[-3000:]


def test_one_vehicle_attitude_mode_guided_nogps_takes_off_and_disarms(sitl_five, tmp_path) -> None:
    show, fleet, aux = _one_drone(sitl_five, 1, tmp_path, "attitude")
    log = tmp_path / "a.mcap"
    res = _fly(show, fleet, log)
    out = res.stdout + res.stderr
    flight = read_log(log)
    z = flight.arrays["est_pose"][:, 0, 2]
    assert z.max() > 1.0, out[-3000:]  # GUIDED_NOGPS took the type_mask 7 targets and climbed
    assert "LAND mode" in out, out[-3000:]
    watch = VehicleWatch(aux, sitl_five.instances[1].system_id)
    try:
        watch.request_streams()
        assert watch.wait(lambda w: w.armed is False, 20.0), f"mode {watch.mode} armed {watch.armed}"
    finally:
        watch.close()
    # the verdict is honest either way: exit 0 only with FLOWN printed
    assert (res.returncode == 0) == ("NOT FLOWN" not in out), out[-3000:]


def _five_fleet(sitl_five, tmp_path: Path) -> Path:
    fleet = tmp_path / "FLEET.yaml"
    fleet.write_text(yaml.safe_dump(sitl_five.fleet_dict(command_mode="velocity", profile="sitl-copter")))
    return fleet


def test_five_vehicles_at_five_homes_fly_intro_5_in_one_show_frame(sitl_five, tmp_path) -> None:
    """Five GPS vehicles, five EKF origins, one show frame (+y at 30°): all take off, keep the hard
    minimum separation, land and disarm; the report shows their tracking and closest pair."""
    from tests.sitl.conftest import INTRO

    log = tmp_path / "intro.mcap"
    res = _fly(INTRO, _five_fleet(sitl_five, tmp_path), log, timeout_s=300)
    out = res.stdout + res.stderr
    assert "preflight passed" in out and "landed 5/5" in out, out[-4000:]
    assert out.count("autopilot take-off") == 5 and out.count("LAND mode") == 5, out[-4000:]
    flight = read_log(log)
    z = flight.arrays["est_pose"][:, :, 2]
    assert np.all(z.max(axis=0) > 1.5), z.max(axis=0)  # every drone flew the show's heights
    assert float(np.nanmin(flight.arrays["nearest_m"])) >= 0.8
    _watch_all(sitl_five, range(5), lambda w: w.armed is False, 20.0)
    assert ("FLOWN" in out) and ((res.returncode == 0) == ("NOT FLOWN" not in out)), out[-3000:]
    rep = subprocess.run([*SHOWCTL, "report", str(log), "--json"], capture_output=True, text=True, timeout=120)
    assert rep.returncode in (0, 1), rep.stderr
    import json

    data = json.loads(rep.stdout)
    text = json.dumps(data)
    assert all(n in text for n in sitl_five.names) and "tracking" in text and "separation" in text


FIVE_SHORT = """
show: five_short
stage:
  geofence: {min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
  a_max: 1.0
fleet:
  platform: sitl-copter
  names: [ana, ben, cleo, dan, eva]
  home: {line: {start: [-4, -3, 0], end: [4, -3, 0]}}
  heading: 90
formations:
  forward: {line: {start: [-4, -1, 1.6], end: [4, -1, 1.6]}}
sequence:
  - takeoff: {height: 1.6, duration: 4s}
  - goto: {formation: forward, duration: 5s}
  - hold: 3s
  - goto: {formation: home, duration: 5s}
  - land: {duration: 4s}
"""


def test_a_vehicle_switched_to_loiter_is_released_and_the_others_finish(sitl_five, tmp_path) -> None:
    """A pilot takes eva (LOITER) once it flies: no longer commanded, an event, the others fly on
    and land; the verdict names it and the exit code is 1."""
    INTRO = tmp_path / "five_short.yaml"
    INTRO.write_text(FIVE_SHORT)
    log = tmp_path / "loiter.mcap"
    env = {**os.environ, "COLUMNS": "200"}
    eva = sitl_five.names.index("eva")
    watch = VehicleWatch(sitl_five.instances[eva].aux_connection, sitl_five.instances[eva].system_id)
    try:
        watch.request_streams()
        proc = subprocess.Popen(_fly_cmd(INTRO, _five_fleet(sitl_five, tmp_path), log), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, env=env)
        # the pilot's switch once eva is flying the show (its own link says so)
        if not watch.wait(lambda w: w.armed and w.z_up_m > 1.2, 150.0):
            proc.kill()
            pytest.fail(f"eva never flew (mode {watch.mode}, z {watch.z_up_m}):\n{proc.communicate()[0][-4000:]}")
        watch.pump(1.0)
        watch.set_mode(codec.ARDUCOPTER_MODE_LOITER)
        assert watch.wait(lambda w: w.mode == codec.ARDUCOPTER_MODE_LOITER, 5.0)
        out, _ = proc.communicate(timeout=200)
        assert "eva: left GUIDED (4) for LOITER (5)" in out and "eva: released from the show" in out, out[-4000:]
        assert proc.returncode == 1 and "NOT FLOWN" in out and "released to their autopilots mid-show: eva" in out, out[-3000:]
        assert "landed 4/5" in out, out[-3000:]
        others = [i for i in range(5) if i != eva]
        _watch_all(sitl_five, others, lambda w: w.armed is False, 20.0)
        watch.set_mode(codec.ARDUCOPTER_MODE_LAND)  # the pilot lands it
        assert watch.wait(lambda w: w.armed is False, 40.0), f"eva mode {watch.mode} armed {watch.armed}"
    finally:
        watch.close()


def test_killed_showctl_leaves_the_landing_to_the_firmware_failsafe(sitl_five, tmp_path) -> None:
    """showctl killed mid-show: with FS_GCS_ENABLE 5 each vehicle's own GCS failsafe lands it in
    place and disarms (read from the vehicle after)."""
    show, fleet, aux = _one_drone(sitl_five, 2, tmp_path, "velocity")
    log = tmp_path / "kill.mcap"
    env = {**os.environ, "COLUMNS": "200"}
    watch = VehicleWatch(aux, sitl_five.instances[2].system_id)
    try:
        watch.request_streams()
        proc = subprocess.Popen(_fly_cmd(show, fleet, log), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        assert watch.wait(lambda w: w.armed and w.z_up_m > 1.0, 150.0), "never flew"
        proc.kill()  # SIGKILL, by its own pid: no landing from showctl
        proc.wait(timeout=10)
        assert watch.wait(lambda w: w.mode == codec.ARDUCOPTER_MODE_LAND, 15.0), f"mode {watch.mode}"
        assert watch.wait(lambda w: w.armed is False, 45.0), f"mode {watch.mode} armed {watch.armed}"
        assert watch.z_up_m < 0.3
    finally:
        watch.close()


def _ack_of_request(connection: str, system_id: int, key: bytes | None, timeout_s: float = 2.5):
    """One MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) on ``connection`` (signed with ``key``, or
    unsigned): the COMMAND_ACK's result, or None when the vehicle does not answer."""
    import time

    from pymavlink import mavutil

    from showctl.fleet.signing import enable_signing

    conn = mavutil.mavlink_connection(connection, source_system=253, source_component=190)
    try:
        if key is not None:
            enable_signing(conn, key)
        # a UDP link is answered once the vehicle has sent on it: wait for its first datagram
        # (a heartbeat with the wrong key is dropped by the parser, but its sender is known)
        end = time.monotonic() + 10.0
        while not conn.clients and time.monotonic() < end:
            conn.recv_match(blocking=True, timeout=0.2)
        assert conn.clients, "the vehicle sent nothing on its flight link"
        conn.mav.command_long_send(system_id, 1, codec.MAV_CMD_REQUEST_MESSAGE, 0, codec.MSG_ID_AUTOPILOT_VERSION,
                                   0, 0, 0, 0, 0, 0)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if m is not None and m.command == codec.MAV_CMD_REQUEST_MESSAGE and m.get_srcSystem() == system_id:
                return int(m.result)
        return None
    finally:
        conn.close()


def test_a_signed_vehicle_answers_only_showctls_signed_commands_on_its_flight_link(sitl_five, tmp_path) -> None:
    """MAVLink 2 signing on the real firmware: the key provisioned over SERIAL0, then on SERIAL1 an
    unsigned and a wrong-key request go unanswered, the signed one is answered; a signed fleet
    connects (signed heartbeats, ACKed telemetry rates) and its preflight probe finds the link
    closed to unsigned commands; a fleet with another secret cannot connect."""
    from showctl.errors import FleetError
    from showctl.fleet.fleet_file import parse_fleet
    from showctl.fleet.mavlink import MavlinkFleet
    from showctl.fleet.signing import load_fleet_secret, make_fleet_secret, vehicle_key

    k = 3
    inst = sitl_five.instances[k]
    secret = load_fleet_secret(make_fleet_secret(tmp_path / "fleet.key"))
    other = load_fleet_secret(make_fleet_secret(tmp_path / "other.key"))
    key = vehicle_key(secret, inst.system_id)
    spec = sitl_five.fleet_dict(command_mode="velocity", profile="sitl-copter")
    spec["drones"] = [spec["drones"][k]]
    drones = parse_fleet(spec).drones
    inst.provision_signing(key)
    try:
        assert _ack_of_request(inst.connection, inst.system_id, None) is None
        assert _ack_of_request(inst.connection, inst.system_id, vehicle_key(other, inst.system_id)) is None
        assert _ack_of_request(inst.connection, inst.system_id, key) == codec.MAV_RESULT_ACCEPTED
        fleet = MavlinkFleet(drones, signing_secret=secret, origin=sitl_five.origin, connect_timeout_s=15)
        try:
            fleet.connect(ready_timeout_s=60)
            assert fleet.unsigned_accepted() == []
            msgs = [f.message for f in fleet.preflight_checks()]
            assert not any("signing is off" in m or "unsigned" in m for m in msgs), msgs
        finally:
            fleet.close()
        wrong = MavlinkFleet(drones, signing_secret=other, connect_timeout_s=4)
        try:
            with pytest.raises(FleetError, match="no signed heartbeat"):
                wrong.connect()
        finally:
            wrong.close()
    finally:
        inst.provision_signing(None)  # the module's other vehicles are unsigned: leave this one so too
    assert _ack_of_request(inst.connection, inst.system_id, None) == codec.MAV_RESULT_ACCEPTED
