"""MAVLink 2 signing keys and their files (showctl.fleet.signing), FLEET.yaml's `signing:`."""

import hashlib
import hmac
import os

import pytest

from showctl.errors import ConfigError
from showctl.fleet.fleet_file import parse_fleet
from showctl.fleet.signing import (accept_unsigned, load_fleet_secret, make_fleet_secret, signing_timestamp,
                                   vehicle_key)


def test_signing_timestamp_counts_10_microseconds_from_2015():
    assert signing_timestamp(1420070400.0) == 0
    assert signing_timestamp(1420070401.0) == 100_000  # one second = 100 000 ticks of 10 µs
    assert signing_timestamp(1420070400.0 + 86400.5) == 8_640_050_000
    assert signing_timestamp(0.0) == 0  # before the epoch: never negative


def test_vehicle_keys_are_hmac_sha256_of_the_system_id_and_differ_per_vehicle():
    secret = bytes(range(32))
    k1 = vehicle_key(secret, 1)
    want = hmac.new(secret, b"showctl/mavlink-signing/v1/system-id/\x01", hashlib.sha256).digest()
    assert k1 == want and len(k1) == 32
    assert k1.hex() == "93882fce3904052db5f6a01d14a413e6b95e37614e853701ab222f7ed39f30b0"  # pinned
    assert len({vehicle_key(secret, i) for i in range(1, 256)}) == 255
    assert vehicle_key(bytes(31) + b"\x01", 1) != k1
    with pytest.raises(ConfigError):
        vehicle_key(b"short", 1)
    with pytest.raises(ConfigError):
        vehicle_key(secret, 0)


def test_only_radio_frames_pass_unsigned():
    assert accept_unsigned(109) and accept_unsigned(166)  # RADIO_STATUS, RADIO
    assert not accept_unsigned(0) and not accept_unsigned(76)  # HEARTBEAT, COMMAND_LONG


def test_a_fleet_secret_is_made_private_never_overwritten_and_refused_when_others_can_read_it(tmp_path):
    p = make_fleet_secret(tmp_path / "fleet.key")
    assert os.stat(p).st_mode & 0o777 == 0o600
    secret = load_fleet_secret(p)
    assert len(secret) == 32
    before = p.read_text()
    with pytest.raises(ConfigError, match="never overwritten"):
        make_fleet_secret(p)
    assert p.read_text() == before
    os.chmod(p, 0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        load_fleet_secret(p)
    bad = tmp_path / "bad.key"
    bad.write_text("not hex")
    os.chmod(bad, 0o600)
    with pytest.raises(ConfigError, match="hex"):
        load_fleet_secret(bad)
    short = tmp_path / "short.key"
    short.write_text("00ff")
    os.chmod(short, 0o600)
    with pytest.raises(ConfigError, match="at least 32"):
        load_fleet_secret(short)


def test_fleet_file_names_its_secret_relative_to_itself(tmp_path):
    make_fleet_secret(tmp_path / "fleet.key")
    data = {"signing": {"secret_file": "fleet.key"},
            "drones": [{"name": "a", "connection": "udpin:127.0.0.1:14550", "system_id": 3,
                        "setup_connection": "/dev/ttyACM0", "command_mode": "velocity", "profile": "sitl-copter"}]}
    fleet = parse_fleet(data, base_dir=tmp_path)
    assert fleet.signing_secret(tmp_path) == load_fleet_secret(tmp_path / "fleet.key")
    assert fleet.drones[0].setup_connection == "/dev/ttyACM0"
    assert parse_fleet({**data, "signing": None}, base_dir=tmp_path).signing_secret(tmp_path) is None
    with pytest.raises(ConfigError, match="setup_connection"):
        parse_fleet({**data, "drones": [{**data["drones"][0], "setup_connection": "http://x"}]})


def test_fleet_cli_makes_a_secret_and_refuses_to_sign_without_setup_links(tmp_path):
    from typer.testing import CliRunner

    from showctl.cli import app

    r = CliRunner().invoke(app, ["fleet", "secret", str(tmp_path / "k.hex")])
    assert r.exit_code == 0 and (tmp_path / "k.hex").exists()
    fleet = tmp_path / "FLEET.yaml"
    fleet.write_text("signing: {secret_file: k.hex}\ndrones:\n  - {name: a, connection: 'udpin:127.0.0.1:14551', "
                     "system_id: 1, command_mode: velocity, profile: sitl-copter}\n")
    r = CliRunner().invoke(app, ["fleet", "sign", str(fleet)])
    assert r.exit_code == 2 and "no setup_connection for a" in " ".join(r.output.split())


def test_one_forged_far_future_frame_does_not_cut_the_fleet_off_a_vehicle():
    """A frame with another key and the largest timestamp, claiming to be the vehicle: checked in
    the C library's order (signature first), it changes nothing, and the vehicle's genuine signed
    heartbeats keep the link up (with pymavlink's own order they were all refused as replays)."""
    import time

    import yaml

    from showctl.fleet.mavlink import MavlinkFleet, mavutil_module
    from showctl.fleet.signing import provision
    from showctl.virtual import VirtualDrones, fleet_yaml
    from tests.mavlink.conftest import free_udp_ports, wait_for

    secret = bytes(range(32))
    port, setup = free_udp_ports(1), free_udp_ports(1)
    with VirtualDrones(1, port, setup_port=setup, estimator_start_s=0.3) as vd:
        vd.start()
        provision(vd.setup_connections[0], 1, vehicle_key(secret, 1), timeout_s=10.0)
        fleet = MavlinkFleet(parse_fleet(yaml.safe_load(fleet_yaml(1, port))).drones, signing_secret=secret)
        try:
            fleet.connect(timeout_s=15.0)
            link = fleet._links[0]
            fleet_port = link.conn.port.getsockname()[1]
            mav = mavutil_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            mav.signing.secret_key = bytes(32 * [7])
            mav.signing.sign_outgoing = True
            mav.signing.link_id = 1
            mav.signing.timestamp = 2**48 - 10
            forged = mav.heartbeat_encode(2, 3, 0, 4, 4).pack(mav)
            import socket

            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                for _ in range(3):
                    s.sendto(forged, ("127.0.0.1", fleet_port))
            finally:
                s.close()
            before = link.tracker.heartbeats
            assert wait_for(lambda: link.tracker.heartbeats >= before + 3, 15.0)  # genuine ones still count
            time.sleep(0.2)
            assert fleet.read_state(fleet.clock()).link_ok[0]
        finally:
            fleet.close()
