"""End to end on loopback: MavlinkFleet ↔ virtual drones (real sockets, real time, bounded)."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from showctl.control.config import ControllerConfig
from showctl.errors import FleetError
from showctl.fleet import mavlink_codec as codec
from tests.mavlink.conftest import virtual_fleet, wait_for
from tests.mavlink.test_closed_loop import assert_stale_only_without_telemetry

LOCALIZATION_TIMEOUT_S = ControllerConfig().localization_timeout_s  # the LP's freshness rule


def stream(fleet, command: np.ndarray, duration_s: float, rate_hz: float = 40.0) -> None:
    """Send ``command`` (N, 4) at ``rate_hz`` for ``duration_s`` of real time."""
    ev = threading.Event()
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        fleet.send(fleet.clock(), command)
        ev.wait(1.0 / rate_hz)


def state(fleet):
    return fleet.read_state(fleet.clock())


def climb_to(fleet, vd, height_m: float, timeout_s: float = 5.0) -> None:
    """Stream a 1 m/s climb until every drone is above ``height_m`` (waited for, never timed)."""
    climb = np.array([[0.0, 0.0, 1.0, 0.0]] * fleet.n_drones)
    assert wait_for(lambda: (fleet.send(fleet.clock(), climb), bool(np.all(vd.truth()[:, 2] > height_m)))[1],
                    timeout_s)


def ready_to_fly(fleet) -> None:
    """The firmware's order: the guided mode of the fleet's command mode, seen in the heartbeat;
    then arming, seen in the heartbeat (the virtual drones refuse setpoints otherwise)."""
    fleet.prepare_show()
    fleet.arm_for_show()


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_connect_reads_speeds_arm_takeoff_hover_land() -> None:
    with virtual_fleet(3, params={"WPNAV_SPEED_UP": 150.0, "WPNAV_SPEED_DN": 70.0}) as (vd, fleet):
        assert fleet.vertical_speeds_mps(1) == (1.5, 0.7)  # read from the vehicle, not the profile
        s0 = state(fleet)
        assert s0.on_ground.all() and s0.link_ok.all()
        np.testing.assert_allclose(s0.pose[:, :3], vd.truth()[:, :3], atol=1e-5)
        ready_to_fly(fleet)
        assert all(fleet.armed(i) for i in range(3))
        fleet.takeoff(0.6)  # GUIDED_NOGPS ACKs NAV_TAKEOFF and does nothing (ArduCopter 4.7):
        time.sleep(0.3)      # the controllers fly the take-off
        assert state(fleet).on_ground.all()
        climb = np.array([[0.0, 0.0, 0.8, 0.0]] * 3)
        assert wait_for(lambda: (fleet.send(fleet.clock(), climb), bool(np.all(state(fleet).pose[:, 2] > 0.55)))[1], 15.0)
        hover = np.zeros((3, 4))
        sent = fleet._links[2].sent_setpoints
        fleet.send_one(fleet.clock(), 2, np.zeros(4))  # the per-drone hook
        fleet.send_one(fleet.clock(), 2, np.array([np.nan, 0.0, 0.0, 0.0]))  # never sent
        assert fleet._links[2].sent_setpoints == sent + 1
        stream(fleet, hover, 0.4)
        s = state(fleet)
        truth = vd.truth()
        np.testing.assert_allclose(s.pose[:, :3], truth[:, :3], atol=0.05)
        assert np.all(np.abs(s.velocity[:, :3]) < 0.3)
        assert not s.on_ground.any()
        assert np.all(s.pose_age_s() < LOCALIZATION_TIMEOUT_S)
        assert np.all((s.battery_frac > 0.9) & (s.battery_frac <= 1.0))
        # Thrust 0.5 (hover command) held the height: no climb, no sink.
        assert np.all(np.abs(truth[:, 2] - s.pose[:, 2]) < 0.1)
        with pytest.raises(FleetError, match="disarm refused"):
            fleet.disarm([0])  # in the air: the vehicle refuses
        fleet.land()
        # LAND mode from ~0.8 m: 0.5 m/s down, landed 1.5 s after touch-down, disarmed 0.5 s later,
        # seen in the next HEARTBEAT: 4.5 s with ArduCopter's 1 Hz heartbeat on a quiet machine, so
        # 6 s failed on shared cores (a stalled climb loop leaves the drones higher). An upper
        # bound, not a timing claim.
        assert wait_for(lambda: state(fleet).on_ground.all() and not any(
            fleet.armed(i) for i in range(3)), 20.0)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_tilt_fwd_at_a_yaw_moves_the_drone_along_its_nose() -> None:
    yaw = math.pi / 3
    with virtual_fleet(1, initial_yaw_rad=np.array([yaw])) as (vd, fleet):
        ready_to_fly(fleet)
        climb = np.array([[0.0, 0.0, 1.0, 0.0]])  # the controller takes off (waited for, not timed)
        assert wait_for(lambda: (fleet.send(fleet.clock(), climb), state(fleet).pose[0, 2] > 0.3)[1], 15.0)
        assert state(fleet).pose[0, 3] == pytest.approx(yaw, abs=1e-3)
        stream(fleet, np.array([[0.12, 0.0, 0.0, 0.0]]), 0.6)
        v = state(fleet).velocity[0]
        nose = np.array([math.cos(yaw), math.sin(yaw)])
        left = np.array([-math.sin(yaw), math.cos(yaw)])
        assert v[:2] @ nose > 0.2
        assert abs(v[:2] @ left) < 0.02
        # +ψ̇ (CCW) turns it left: the yaw target the quaternion carries moves at 0.5 rad/s and the
        # vehicle follows it (its yaw loop: 2/s here)
        stream(fleet, np.array([[0.0, 0.0, 0.0, 0.5]]), 1.5)
        s = state(fleet)
        assert s.velocity[0, 3] > 0.3
        assert s.pose[0, 3] > yaw + 0.05
        fleet.emergency_stop()


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_velocity_mode_round_trip() -> None:
    with virtual_fleet(2, command_mode="velocity", profile="generic_velocity") as (vd, fleet):
        assert fleet.command_mode == "velocity"
        ready_to_fly(fleet)
        cmd = np.array([[0.0, 0.0, 0.8, 0.0], [0.0, 0.0, 0.8, 0.0]])
        # GUIDED acts on no velocity setpoint while landed: the first climbing command starts the
        # autopilot's own take-off (NAV_TAKEOFF), and the setpoints flow once it is in the air
        assert wait_for(lambda: (fleet.send(fleet.clock(), cmd), not fleet.taking_off().any()
                                 and all(link.takeoff == "flying" for link in fleet._links))[1], 12.0)
        stream(fleet, cmd, 0.5)
        cmd = np.array([[0.5, -0.3, 0.2, 0.3], [-0.4, 0.2, 0.1, -0.2]])
        stream(fleet, cmd, 1.2)
        s = state(fleet)
        np.testing.assert_allclose(s.velocity, cmd, atol=0.06)
        truth_before = vd.truth()
        np.testing.assert_allclose(s.pose[:, :3], truth_before[:, :3], atol=0.08)
        # Attitude setpoints are not taken by a velocity vehicle.
        assert vd.autopilot(0).rejected_setpoints == 0
        fleet.emergency_stop()


def test_heartbeat_timeout_marks_link_lost() -> None:
    with virtual_fleet(2, heartbeat_timeout_s=0.75, heartbeat_rate_hz=4.0) as (vd, fleet):
        assert wait_for(lambda: state(fleet).link_ok.all(), 10.0)
        # A companion computer on drone 1's system id keeps sending HEARTBEATs: they must not
        # keep the dead autopilot's link up.
        from showctl.fleet.mavlink import open_connection

        local_port = fleet._links[1].conn.port.getsockname()[1]
        companion = open_connection(f"udpout:127.0.0.1:{local_port}", 2, 191)
        try:
            vd.silence(1)

            def lost_despite_companion() -> bool:
                companion.mav.heartbeat_send(18, 8, 0, 0, 4)
                return not state(fleet).link_ok[1]

            assert wait_for(lost_despite_companion, 3.0, poll_s=0.05)
            assert fleet._links[1].foreign_messages > 0
        finally:
            companion.close()
        assert state(fleet).link_ok[0]
        vd.stop()
        assert wait_for(lambda: not state(fleet).link_ok.any(), 10.0)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_localization_dropout_freezes_the_pose_stamp_while_telemetry_flows() -> None:
    with virtual_fleet(2) as (vd, fleet):
        ready_to_fly(fleet)
        climb_to(fleet, vd, 0.3)
        t_sim = vd.t_s
        vd.schedule_dropout(0, t_sim + 0.3, t_sim + 1.6)
        hover = np.zeros((2, 4))
        samples = []
        ev = threading.Event()
        end = time.monotonic() + 1.4
        while time.monotonic() < end:
            fleet.send(fleet.clock(), hover)
            s = state(fleet)
            tr = fleet.tracker(0)
            samples.append((s.t_s, s.pose_stamp_s.copy(), tr.lpn_stamp_s, tr.lpn_count, fleet.tracker(1).lpn_count))
            ev.wait(0.025)
        t = np.array([x[0] for x in samples])
        stamp0 = np.array([x[1][0] for x in samples])
        stamp1 = np.array([x[1][1] for x in samples])
        lpn_stamp = np.array([x[2] for x in samples])
        lpn_count = np.array([x[3] for x in samples])
        lpn1_count = np.array([x[4] for x in samples])
        late = t > t[0] + 0.9  # well inside the dropout
        assert late.sum() > 5
        # frozen (to the µs the vehicle-clock offset is still refined by)
        assert np.all(np.abs(stamp0[late] - stamp0[late][0]) < 1e-3)
        assert np.all(np.diff(lpn_stamp[late]) >= 0) and lpn_stamp[late][-1] > lpn_stamp[late][0] + 0.3
        assert lpn_count[late][-1] > lpn_count[late][0] + 4  # LOCAL_POSITION_NED keeps arriving (20 Hz)
        assert (t - stamp0)[late][-1] > LOCALIZATION_TIMEOUT_S  # the LP's rule now hovers it
        assert stamp1[late][-1] > stamp1[late][0] + 0.3  # the other drone stays fresh
        # fresh, unless the machine held drone 1's own telemetry back (shared cores)
        assert_stale_only_without_telemetry(t[late], (t - stamp1)[late] < LOCALIZATION_TIMEOUT_S, t, lpn1_count,
                                            LOCALIZATION_TIMEOUT_S)
        # After the dropout the stamp advances again.
        assert wait_for(lambda: state(fleet).pose_age_s()[0] < 0.1, 10.0)
        fleet.emergency_stop()


def test_failsafe_preflight_and_emergency_stop() -> None:
    with virtual_fleet(2) as (vd, fleet):
        vd.set_param(0, "FS_GCS_ENABLE", 5.0)  # land (ArduCopter 4.7's default 0 is off)
        vd.set_param(1, "FS_GCS_ENABLE", 1.0)  # RTL: must be refused by the preflight
        reports = fleet.read_failsafe()
        assert [r.action for r in reports] == ["land", "rtl"]
        assert [r.ok for r in reports] == [True, False]
        ready_to_fly(fleet)
        climb_to(fleet, vd, 0.3)
        results = fleet.emergency_stop([0])
        assert results == {"v00": codec.MAV_RESULT_ACCEPTED}
        z1 = vd.truth()[1, 2]
        stream(fleet, np.array([[0.0, 0.0, 1.0, 0.0]] * 2), 0.5)  # drone 0 ignores it: motors off
        assert wait_for(lambda: vd.truth()[0, 2] == 0.0, 10.0)
        assert vd.truth()[1, 2] > z1  # the other one kept climbing
        assert wait_for(lambda: state(fleet).on_ground[0], 10.0)
        # ArduCopter answers a refused arming with MAV_RESULT_FAILED
        assert fleet.command_long(0, codec.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)) == codec.MAV_RESULT_FAILED


def test_external_pose_is_forwarded_as_vision_and_owns_the_stamps() -> None:
    with virtual_fleet(1, localization="external") as (vd, fleet):
        assert state(fleet).pose_stamp_s[0] == -math.inf  # nothing forwarded yet
        ev = threading.Event()
        for k in range(10):
            now = fleet.clock()
            assert fleet.forward_external_pose(0, now - 0.01, np.array([1.0, 2.0, 0.5, 0.3]))
            ev.wait(0.02)
        last = now - 0.01
        assert wait_for(lambda: vd.vehicles[0].vision_count >= 10, 10.0)
        np.testing.assert_allclose(vd.vehicles[0].last_vision_enu, [1.0, 2.0, 0.5, 0.3], atol=1e-6)
        s = state(fleet)
        assert s.pose_stamp_s[0] == last
        np.testing.assert_array_equal(s.pose[0], [1.0, 2.0, 0.5, 0.3])
        assert not fleet.forward_external_pose(0, last - 0.5, np.array([0.0, 0.0, 0.0, 0.0]))
        ev.wait(0.3)  # the feed stopped: the stamp does not move although telemetry does
        assert state(fleet).pose_stamp_s[0] == last
        assert state(fleet).pose_age_s()[0] > LOCALIZATION_TIMEOUT_S


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_emergency_stop_reaches_every_drone_even_with_a_silent_one() -> None:
    with virtual_fleet(3) as (vd, fleet):
        ready_to_fly(fleet)
        climb_to(fleet, vd, 0.3)
        vd.silence(0)  # drone 0 still hears but no longer answers
        # the bound is what a silent drone costs (the others answer as soon as the virtual
        # firmware's thread runs: on shared cores that can take longer than a quiet machine's ms)
        results = fleet.emergency_stop(timeout_s=3.0)
        assert results == {"v00": None, "v01": codec.MAV_RESULT_ACCEPTED,
                           "v02": codec.MAV_RESULT_ACCEPTED}
        assert wait_for(lambda: np.all(vd.truth()[:, 2] == 0.0), 15.0)  # all three fell


def test_connect_to_nobody_names_the_drone() -> None:
    import yaml

    from showctl.fleet.fleet_file import parse_fleet
    from showctl.fleet.mavlink import MavlinkFleet
    from showctl.virtual.server import fleet_yaml
    from tests.mavlink.conftest import free_udp_ports

    spec = parse_fleet(yaml.safe_load(fleet_yaml(1, free_udp_ports(1))))
    fleet = MavlinkFleet(spec.drones)
    try:
        with pytest.raises(FleetError, match="v00"):
            fleet.connect(timeout_s=0.5)
        s = fleet.read_state(fleet.clock())
        assert not s.link_ok[0] and s.pose_stamp_s[0] == -math.inf and np.isnan(s.pose[0]).all()
    finally:
        fleet.close()
