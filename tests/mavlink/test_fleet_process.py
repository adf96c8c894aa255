"""The MAVLink fleet with its links in their own process (FLEET.yaml ``io: process``, the default):
the same life cycle as in one process, answered by the child; errors typed as the fleet's own;
a dead child reads as lost links and never raises in the tick."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from showctl.errors import FleetError
from showctl.fleet import mavlink_codec as codec
from showctl.fleet.mavlink_process import MavlinkFleetProcess, open_mavlink_fleet
from showctl.fleet.mavlink import MavlinkFleet

from .conftest import free_udp_ports
from tests.procs import alive as _alive
from showctl.virtual.server import VirtualDrones, fleet_yaml

HOMES = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])



def _wait(pred, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def test_the_process_fleet_flies_the_life_cycle_the_vehicles_confirm(tmp_path: Path) -> None:
    port = free_udp_ports(2)
    path = tmp_path / "fleet.yaml"
    path.write_text(fleet_yaml(2, port, command_mode="velocity", profile="generic_velocity"))
    with VirtualDrones(2, port, profile="generic_velocity", homes_m=HOMES, estimator_start_s=0.2) as vd:
        fleet = open_mavlink_fleet(path)
        assert isinstance(fleet, MavlinkFleetProcess) and fleet.pid != os.getpid()
        pid = fleet.pid
        try:
            assert fleet.drone_names == ("v00", "v01") and fleet.command_mode == "velocity"
            assert fleet.velocity_reference == "command"
            # capability probing sees what MavlinkFleet has, and only that
            assert callable(getattr(fleet, "preflight_checks", None))
            assert getattr(fleet, "advance_in_background", None) is None
            fleet.connect(timeout_s=10.0, ready_timeout_s=20.0)
            t0 = time.monotonic()
            state = fleet.read_state(0.0)
            assert state.link_ok.all() and state.on_ground.all()
            np.testing.assert_allclose(state.pose[:, :2], HOMES[:, :2], atol=0.05)
            mode, armed, est = fleet.vehicle_status_arrays()
            assert mode.shape == (2,) and np.all(armed == 0)
            fleet.prepare_show()
            assert all(vd.autopilot(i).custom_mode == codec.ARDUCOPTER_MODE_GUIDED for i in range(2))
            fleet.arm_for_show()
            assert all(vd.autopilot(i).armed for i in range(2))
            # a climbing command starts the autopilot's take-off (velocity mode), sent without a wait
            fleet.send(time.monotonic() - t0, np.tile([0.0, 0.0, 0.5, 0.0], (2, 1)))
            assert _wait(lambda: fleet.taking_off().all() or not fleet.read_state(time.monotonic() - t0).on_ground.any())
            fleet.land()
            assert fleet.wait_disarmed(timeout_s=20.0) == []
            assert not any(vd.autopilot(i).armed for i in range(2))
        finally:
            fleet.close()
        assert _wait(lambda: not _alive(pid))


def test_io_thread_keeps_the_links_in_the_callers_process(tmp_path: Path) -> None:
    port = free_udp_ports(1)
    path = tmp_path / "fleet.yaml"
    path.write_text("io: thread\n" + fleet_yaml(1, port))
    fleet = open_mavlink_fleet(path)
    try:
        assert isinstance(fleet, MavlinkFleet)
    finally:
        fleet.close()


def test_an_error_in_the_child_is_raised_typed_with_its_hint(tmp_path: Path) -> None:
    port = free_udp_ports(1)
    path = tmp_path / "fleet.yaml"
    path.write_text(fleet_yaml(1, port))  # nobody listens there
    fleet = MavlinkFleetProcess(path)
    try:
        with pytest.raises(FleetError, match="no heartbeat from v00") as info:
            fleet.connect(timeout_s=0.5)
        assert "FLEET.yaml" in (info.value.hint or "")
        with pytest.raises(AttributeError):
            fleet.no_such_method  # noqa: B018
    finally:
        fleet.close()


def test_a_bad_fleet_file_fails_at_start_with_the_childs_error(tmp_path: Path) -> None:
    from showctl.errors import ConfigError

    path = tmp_path / "fleet.yaml"
    path.write_text("backend: mavlink\ndrones: []\n")
    with pytest.raises(ConfigError):
        MavlinkFleetProcess(path)


def test_a_dead_io_process_reads_as_lost_links_and_never_raises_in_the_tick(tmp_path: Path) -> None:
    port = free_udp_ports(2)
    path = tmp_path / "fleet.yaml"
    path.write_text(fleet_yaml(2, port))
    with VirtualDrones(2, port, homes_m=HOMES, estimator_start_s=0.2):
        fleet = MavlinkFleetProcess(path)
        try:
            fleet.connect(timeout_s=10.0, ready_timeout_s=20.0)
            assert fleet.read_state(1.0).link_ok.all()
            os.kill(fleet.pid, signal.SIGKILL)  # by its pid
            assert _wait(lambda: not _alive(fleet.pid) or fleet._dead is not None)
            state = fleet.read_state(2.0)
            assert not state.link_ok.any() and np.isnan(state.pose).all()
            fleet.send(2.0, np.zeros((2, 4)))  # reaches no one, raises nothing in the tick
            with pytest.raises(FleetError, match="I/O process"):
                fleet.land()
        finally:
            fleet.close()
