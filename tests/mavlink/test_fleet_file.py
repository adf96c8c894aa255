"""FLEET.yaml: strict validation with file and hint."""

from __future__ import annotations

from pathlib import Path

import pytest

from showctl.errors import ConfigError
from showctl.fleet.fleet_file import load_fleet_file
from showctl.virtual.server import fleet_yaml

GOOD = """\
backend: mavlink
heartbeat_timeout_s: 2.5
drones:
  - name: d00
    connection: udpout:127.0.0.1:14560
    system_id: 1
    command_mode: attitude
    profile: bebop2
    localization: vehicle
  - name: d01
    connection: tcp:10.0.0.2:5760
    system_id: 2
    command_mode: attitude
    localization: external
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "FLEET.yaml"
    p.write_text(text, encoding="utf-8")
    return p


def test_good_file(tmp_path: Path) -> None:
    f = load_fleet_file(write(tmp_path, GOOD))
    assert f.names == ("d00", "d01")
    assert f.heartbeat_timeout_s == 2.5
    assert f.drones[1].localization == "external" and f.drones[1].profile == "bebop2"


def test_generated_virtual_fleet_file_is_valid(tmp_path: Path) -> None:
    f = load_fleet_file(write(tmp_path, fleet_yaml(3, 15000, "velocity", "generic_velocity")))
    assert [d.system_id for d in f.drones] == [1, 2, 3]
    assert f.drones[2].connection == "udpout:127.0.0.1:15002"


@pytest.mark.parametrize("edit, words", [
    (("localization: vehicle", "localization: gps"), "localization"),
    (("system_id: 2", "system_id: 1"), "same system_id"),
    (("name: d01", "name: d00"), "same name"),
    (("tcp:10.0.0.2:5760", "serial:/dev/ttyUSB0"), "connection"),
    (("profile: bebop2", "profile: nosuch"), "unknown platform profile"),
    (("profile: bebop2", "profile: generic_velocity"), "velocity profile"),
    (("backend: mavlink", "backend: mavlink\ncolour: red"), "colour"),
    (("system_id: 1", "system_id: 300"), "system_id"),
])
def test_bad_files_raise_config_error_with_file(tmp_path: Path, edit, words) -> None:
    path = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ConfigError) as err:
        load_fleet_file(path)
    assert words in str(err.value)
    assert str(path) in err.value.message
    assert err.value.hint


def test_missing_not_yaml_and_not_a_mapping(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_fleet_file(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_fleet_file(write(tmp_path, "drones: [\n"))
    with pytest.raises(ConfigError, match="mapping"):
        load_fleet_file(write(tmp_path, "- a\n- b\n"))
    with pytest.raises(ConfigError, match="drones"):
        load_fleet_file(write(tmp_path, "backend: mavlink\ndrones: []\n"))
