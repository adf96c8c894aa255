"""``showctl virtual-drones`` through Typer's CliRunner, reached with the fleet file it writes."""

from __future__ import annotations

import threading
from pathlib import Path

from typer.testing import CliRunner

from showctl.cli import app
from showctl.fleet.mavlink import MavlinkFleet
from tests.mavlink.conftest import free_udp_ports, wait_for
import pytest


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_virtual_drones_command_serves_and_writes_a_fleet_file(tmp_path: Path) -> None:
    port = free_udp_ports(2)
    fleet_path = tmp_path / "FLEET.yaml"
    out: dict = {}

    def run() -> None:
        out["result"] = CliRunner().invoke(app, [
            "virtual-drones", "--count", "2", "--port", str(port), "--seed", "3",
            "--faults", "lab", "--write-fleet", str(fleet_path), "--duration", "6"])

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        assert wait_for(fleet_path.exists, 15.0)
        fleet = MavlinkFleet.from_file(fleet_path)
        try:
            # the drones' estimators start 3 s after boot (VirtualDrones' default)
            fleet.connect(timeout_s=2.0, ready_timeout_s=5.0)
            s = fleet.read_state(fleet.clock())
            assert s.link_ok.all() and s.on_ground.all()
            assert abs(s.pose[1, 0] - 1.5) < 0.05  # the second home, 1.5 m east (lab noise 1 cm)
        finally:
            fleet.close()
    finally:
        th.join(timeout=10.0)
    result = out["result"]
    assert result.exit_code == 0, result.output
    assert f"udp 127.0.0.1:{port}…{port + 1}" in result.output


def test_virtual_drones_bad_input_exit_code_2() -> None:
    result = CliRunner().invoke(app, ["virtual-drones", "--count", "0", "--port", "15000"])
    assert result.exit_code == 2
    result = CliRunner().invoke(app, ["virtual-drones", "--count", "1", "--port", "15000",
                                      "--faults", "nosuch"])
    assert result.exit_code == 2
