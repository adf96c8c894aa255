"""The virtual drones sign as ArduPilot does (issue 20 item 3): keys provisioned over the setup
link (SERIAL0), unsigned and wrongly signed frames dropped and counted on the flight link.

What ArduCopter 4.7 SITL does, measured (``tests/sitl/test_conformance.py`` checks the two
against each other): before a key everything is accepted; after SETUP_SIGNING on SERIAL0 the
vehicle signs every frame on every link (link id = the serial port's number, timestamps starting a
minute past the key's); SERIAL1 leaves unsigned and wrong-key commands unanswered and answers the
right key; SERIAL0 answers all three; an all-zero key with timestamp 0 turns signing off.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
import yaml  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from showctl.errors import FleetError  # noqa: E402
from showctl.fleet.fleet_file import parse_fleet  # noqa: E402
from showctl.fleet.mavlink import MavlinkFleet, mavutil_module  # noqa: E402
from showctl.fleet.signing import provision, signing_timestamp, vehicle_key  # noqa: E402
from showctl.virtual import VirtualDrones, fleet_yaml  # noqa: E402
from showctl.virtual import ardupilot as ap  # noqa: E402
from showctl.virtual.ardupilot import Refusal  # noqa: E402
from tests.mavlink.conftest import free_udp_ports, wait_for  # noqa: E402

SECRET = bytes(range(32))
WRONG_SECRET = bytes(range(1, 33))
REQUEST_AV = (ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_AUTOPILOT_VERSION)


class Gcs:
    """A raw pymavlink ground station on one link of vehicle ``system_id``.

    It verifies what it hears with ``key`` and keeps everything (``signed_by_key`` tells a frame
    signed with it); it sends through encoders of its own: unsigned, or signed with any key."""

    def __init__(self, connection: str, key: bytes, system_id: int = 1, source_system: int = 200) -> None:
        mavutil = mavutil_module()
        self.sysid = system_id
        self.conn = mavutil.mavlink_connection(connection, source_system=source_system, source_component=190,
                                               dialect="ardupilotmega")
        self.conn.mav.robust_parsing = True
        self.conn.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=lambda mav, msg_id: True,
                                link_id=5)
        self.heard: list = []

    def encoder(self, key: bytes | None = None, link_id: int = 6, timestamp: int | None = None):  # noqa: ANN201
        enc = self.conn.mav.__class__(self.conn, srcSystem=self.conn.mav.srcSystem,
                                      srcComponent=self.conn.mav.srcComponent)
        if key is not None:
            enc.signing.secret_key = key
            enc.signing.sign_outgoing = True
            enc.signing.link_id = link_id
            enc.signing.timestamp = signing_timestamp() if timestamp is None else timestamp
        return enc

    def drain(self) -> None:
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_type() != "BAD_DATA" and m.get_srcSystem() == self.sysid:
                self.heard.append(m)

    def wait(self, pred, timeout_s: float = 3.0) -> bool:  # noqa: ANN001
        return wait_for(lambda: (self.drain(), pred())[1], timeout_s)

    def heartbeats(self) -> list:
        return [m for m in self.heard if m.get_type() == "HEARTBEAT"]

    def request(self, enc, timeout_s: float = 1.0) -> int | None:  # noqa: ANN001
        """REQUEST_MESSAGE(AUTOPILOT_VERSION) through ``enc``: the ACK's result, None unanswered."""
        start = len(self.heard)
        enc.command_long_send(self.sysid, 1, *REQUEST_AV[:1], 0, REQUEST_AV[1], 0, 0, 0, 0, 0, 0)
        acks: list = []
        self.wait(lambda: bool(acks.extend(m for m in self.heard[start:] if m.get_type() == "COMMAND_ACK"
                                           and m.command == REQUEST_AV[0]) or acks), timeout_s)
        return int(acks[0].result) if acks else None

    def close(self) -> None:
        self.conn.close()


def signed_frame(m) -> bool:  # noqa: ANN001
    return bool(m.get_msgbuf()[2] & 1)


def link_id(m) -> int:  # noqa: ANN001
    return int(m.get_msgbuf()[-13])


def command_refusals(vd: VirtualDrones, drone: int = 0) -> list[Refusal]:
    return [r.reason for r in vd.autopilot(drone).refusals if r.what == "COMMAND_LONG"]


@pytest.fixture
def drones():  # noqa: ANN201
    """Two virtual drones with setup links (system ids 1 and 2), serving in a thread."""
    port, setup = free_udp_ports(2), free_udp_ports(2)
    vd = VirtualDrones(2, port, setup_port=setup, estimator_start_s=0.3,
                       params={"FS_GCS_ENABLE": 5.0, "BATT_FS_LOW_ACT": 1.0, "BATT_FS_CRT_ACT": 1.0})
    vd.start()
    yield vd
    vd.stop()


def test_setup_links_are_off_by_default() -> None:
    vd = VirtualDrones(1, free_udp_ports(1))
    try:
        assert vd.setup_connections == [] and len(vd.vehicles[0].ports) == 1
    finally:
        vd.close()


def test_before_a_key_everything_is_accepted_setup_signing_on_the_flight_link_too(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    g = Gcs(drones.connections[0], key)
    try:
        assert g.request(g.encoder()) == ap.MAV_RESULT_ACCEPTED  # unsigned
        assert g.request(g.encoder(vehicle_key(WRONG_SECRET, 1))) == ap.MAV_RESULT_ACCEPTED  # any signature
        assert not any(signed_frame(m) for m in g.heartbeats())
        g.encoder().setup_signing_send(1, 0, key, signing_timestamp())  # unsigned, on SERIAL1: taken
        assert g.wait(lambda: any(m._signed for m in g.heartbeats()))
        assert drones.autopilot(0).signing_key == key
        assert g.request(g.encoder()) is None
    finally:
        g.close()


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_provisioned_over_the_setup_link_the_flight_link_refuses_unsigned_and_wrong_key(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    provision(drones.setup_connections[0], 1, key, timeout_s=5.0)
    g = Gcs(drones.connections[0], key)
    try:
        assert g.request(g.encoder()) is None                              # unsigned: unanswered
        assert g.request(g.encoder(vehicle_key(WRONG_SECRET, 1))) is None  # wrong key: unanswered
        assert g.request(g.encoder(vehicle_key(SECRET, 2))) is None        # another vehicle's key
        right = g.encoder(key)
        assert g.request(right) == ap.MAV_RESULT_ACCEPTED
        assert g.wait(lambda: any(m.get_type() == "AUTOPILOT_VERSION" and m._signed for m in g.heard))
        assert command_refusals(drones) == [Refusal.UNSIGNED, Refusal.BAD_SIGNATURE, Refusal.BAD_SIGNATURE]
        assert drones.refusal_counts()[0][Refusal.UNSIGNED] >= 1  # and our unsigned heartbeats
        details = [r.detail for r in drones.autopilot(0).refusals if r.what == "COMMAND_LONG"]
        assert details[0].startswith("SERIAL1") and "another key" in details[1]
        # everything the vehicle sends is signed with its key, with the flight link's id
        hb = g.heartbeats()[-1]
        assert hb._signed and link_id(hb) == ap.SIGNING_CHANNEL_FLIGHT
        # the other vehicle was not provisioned: it still takes anything
        g2 = Gcs(drones.connections[1], key, system_id=2)
        try:
            assert g2.request(g2.encoder()) == ap.MAV_RESULT_ACCEPTED
        finally:
            g2.close()
    finally:
        g.close()


def test_a_replayed_or_stale_frame_is_refused_a_forged_far_future_one_locks_nobody_out(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    provision(drones.setup_connections[0], 1, key, timeout_s=5.0)
    g = Gcs(drones.connections[0], key)
    try:
        enc = g.encoder(key, link_id=7)
        assert g.request(enc) == ap.MAV_RESULT_ACCEPTED
        frame = enc.command_long_encode(1, 1, *REQUEST_AV[:1], 0, REQUEST_AV[1], 0, 0, 0, 0, 0, 0).pack(enc)
        g.conn.write(frame)
        g.conn.write(frame)  # the same timestamp again
        assert g.wait(lambda: command_refusals(drones) == [Refusal.BAD_SIGNATURE], 2.0)
        assert "replay" in drones.autopilot(0).refusals[-1].detail
        # a new stream starting more than a minute behind the vehicle's timestamp (which runs a
        # minute ahead of the key's): refused
        assert g.request(g.encoder(key, link_id=8, timestamp=signing_timestamp(time.time() - 120))) is None
        # a wrong key with the largest timestamp on our stream: refused, and our next frame passes
        # (pymavlink alone would have recorded the forged timestamp first)
        assert g.request(g.encoder(vehicle_key(WRONG_SECRET, 1), link_id=7, timestamp=2**48 - 1)) is None
        assert g.request(enc) == ap.MAV_RESULT_ACCEPTED
    finally:
        g.close()


def test_the_setup_link_takes_unsigned_and_wrong_key_frames(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    provision(drones.setup_connections[0], 1, key, timeout_s=5.0)
    g = Gcs(drones.setup_connections[0], key, source_system=201)
    try:
        assert g.wait(lambda: len(g.heartbeats()) > 0)  # udpin: the vehicle speaks first
        hb = g.heartbeats()[-1]
        assert hb._signed and link_id(hb) == ap.SIGNING_CHANNEL_TRUSTED
        assert g.request(g.encoder()) == ap.MAV_RESULT_ACCEPTED
        assert g.request(g.encoder(vehicle_key(WRONG_SECRET, 1))) == ap.MAV_RESULT_ACCEPTED
        assert command_refusals(drones) == []
    finally:
        g.close()


def test_radio_status_passes_unsigned_on_the_flight_link(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    provision(drones.setup_connections[0], 1, key, timeout_s=5.0)
    g = Gcs(drones.connections[0], key)
    try:
        before = drones.vehicles[0].received
        enc = g.encoder()
        for _ in range(3):
            enc.radio_status_send(200, 190, 0, 0, 100, 0, 0)
        assert wait_for(lambda: drones.vehicles[0].received >= before + 3, 2.0)  # read, not refused
        assert not [r for r in drones.autopilot(0).refusals if r.what in ("RADIO_STATUS", "RADIO")]
    finally:
        g.close()


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_zero_key_with_timestamp_zero_turns_signing_off_zero_key_otherwise_is_a_key(drones: VirtualDrones) -> None:
    key = vehicle_key(SECRET, 1)
    provision(drones.setup_connections[0], 1, key, timeout_s=5.0)
    s0 = Gcs(drones.setup_connections[0], key, source_system=201)
    g = Gcs(drones.connections[0], bytes(32))
    try:
        assert s0.wait(lambda: len(s0.heartbeats()) > 0)
        s0.encoder().setup_signing_send(1, 0, bytes(32), signing_timestamp())  # measured: still signing
        assert wait_for(lambda: drones.autopilot(0).signing_key == bytes(32), 2.0)
        assert g.request(g.encoder()) is None
        assert g.request(g.encoder(bytes(32))) == ap.MAV_RESULT_ACCEPTED
        s0.encoder().setup_signing_send(1, 0, bytes(32), 0)
        assert wait_for(lambda: drones.autopilot(0).signing_key is None, 2.0)
        assert g.request(g.encoder()) == ap.MAV_RESULT_ACCEPTED
        n = len(g.heard)
        assert g.wait(lambda: any(m.get_type() == "HEARTBEAT" for m in g.heard[n:]), 2.0)
        assert not signed_frame([m for m in g.heard[n:] if m.get_type() == "HEARTBEAT"][-1])
    finally:
        s0.close()
        g.close()


def _fleet(vd: VirtualDrones, secret: bytes | None, setup: bool = False) -> MavlinkFleet:
    spec = parse_fleet(yaml.safe_load(fleet_yaml(vd.count, vd.port)))
    drones = spec.drones
    if setup:
        drones = tuple(d.model_copy(update={"connection": c}) for d, c in zip(drones, vd.setup_connections))
    return MavlinkFleet(drones, signing_secret=secret)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_a_fleet_with_the_wrong_secret_gets_no_signed_heartbeat(drones: VirtualDrones) -> None:
    for i in range(2):
        provision(drones.setup_connections[i], i + 1, vehicle_key(SECRET, i + 1), timeout_s=5.0)
    fleet = _fleet(drones, WRONG_SECRET)
    try:
        with pytest.raises(FleetError, match="no signed heartbeat from v00, v01"):
            fleet.connect(timeout_s=2.0)
    finally:
        fleet.close()
    for i in range(2):  # the fleet's own frames (heartbeats) were refused by the vehicles
        assert drones.refusal_counts()[i][Refusal.BAD_SIGNATURE] >= 1


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_unsigned_accepted_is_empty_on_keyed_flight_links_and_names_a_drone_flown_on_its_setup_link(
        drones: VirtualDrones) -> None:
    for i in range(2):
        provision(drones.setup_connections[i], i + 1, vehicle_key(SECRET, i + 1), timeout_s=5.0)
    fleet = _fleet(drones, SECRET)
    try:
        fleet.connect(timeout_s=5.0)
        assert fleet.unsigned_accepted() == []
    finally:
        fleet.close()
    assert command_refusals(drones, 0) == [Refusal.UNSIGNED] and command_refusals(drones, 1) == [Refusal.UNSIGNED]
    fleet = _fleet(drones, SECRET, setup=True)
    try:
        fleet.connect(timeout_s=5.0)  # SERIAL0 answers signed frames as well
        assert fleet.unsigned_accepted() == ["v00", "v01"]
    finally:
        fleet.close()


SHOW = """
show: signed_pair
stage:
  geofence: {min: [-3, -3, 0], max: [4, 3, 3], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
  tracking_bound: 1.0
  a_max: 1.0
fleet:
  platform: bebop2
  names: [v00, v01]
  home: {line: {start: [0, 0, 0], end: [1.5, 0, 0]}}
  heading: 0
formations:
  up: {line: {start: [0, 0, 1.0], end: [1.5, 0, 1.0]}}
sequence:
  - takeoff: {height: 1.0, duration: 2s}
  - goto: {formation: up, duration: 1s}
  - land: {duration: 3s}
"""


@pytest.mark.slow  # a real-time flight (20 s): the quick command keeps test_fly_mavlink's, signing's frames are tested above
def test_a_signed_fleet_flies_a_short_show_on_signed_virtual_drones(drones: VirtualDrones, tmp_path: Path) -> None:
    """`fly --fleet` with FLEET.yaml's `signing:` section: every frame signed with each vehicle's
    own key, both ways; the vehicles refused nothing of the fleet's."""
    from showctl.cli import app

    for i in range(2):
        provision(drones.setup_connections[i], i + 1, vehicle_key(SECRET, i + 1), timeout_s=5.0)
    secret_file = tmp_path / "fleet.secret"
    secret_file.write_text(SECRET.hex() + "\n")
    secret_file.chmod(0o600)
    fleet_file = tmp_path / "FLEET.yaml"
    fleet_file.write_text(fleet_yaml(2, drones.port) + "signing: {secret_file: fleet.secret}\n")
    show = tmp_path / "show.yaml"
    show.write_text(SHOW)
    r = CliRunner().invoke(app, ["fly", str(show), "--fleet", str(fleet_file), "--no-dashboard", "--countdown", "1",
                                 "--log", str(tmp_path / "fly.mcap")])
    assert "Traceback" not in r.output, r.output
    assert "landed 2/2" in r.output, r.output
    assert not any(drones.autopilot(i).armed for i in range(2))
    assert all(drones.autopilot(i).signing_key == vehicle_key(SECRET, i + 1) for i in range(2))
    # the preflight's unsigned probe is the only frame of the fleet's the vehicles refused
    for i in range(2):
        assert command_refusals(drones, i) == [Refusal.UNSIGNED]
        assert drones.refusal_counts()[i][Refusal.BAD_SIGNATURE] == 0
