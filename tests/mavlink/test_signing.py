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
