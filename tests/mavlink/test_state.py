"""The vehicle tracker (pure): stamps from the vehicle's clock, the freshness rule, link, ground."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as m  # noqa: E402

from showctl.fleet import mavlink_codec as codec  # noqa: E402
from showctl.fleet.mavlink_failsafe import classify_failsafe  # noqa: E402
from showctl.fleet.mavlink_state import ClockOffset, VehicleTracker  # noqa: E402

BOOT_S = 42.0  # the vehicle booted 42 s before show time 0


def lpn(t_vehicle_s: float, p_enu=(1.0, 2.0, 3.0), v_enu=(0.1, -0.2, 0.3)):
    return m.MAVLink_local_position_ned_message(int(round(t_vehicle_s * 1000)),
                                                *codec.encode_local_position(np.array(p_enu), np.array(v_enu)))


def att(t_vehicle_s: float, yaw_enu: float = math.pi / 3, rate_enu: float = 0.2):
    return m.MAVLink_attitude_message(int(round(t_vehicle_s * 1000)),
                                      *codec.encode_attitude(0.0, 0.0, yaw_enu, rate_enu))


def ekf(healthy: bool):
    if healthy:
        return m.MAVLink_ekf_status_report_message(codec.EKF_HEALTHY_FLAGS, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0)
    return m.MAVLink_ekf_status_report_message(codec.EKF_DEAD_RECKONING_FLAGS, 0.1, 1.5, 0.1, 0.1, 0, 0)


def heartbeat(armed: bool = False):
    return m.MAVLink_heartbeat_message(2, 3, 1 | (128 if armed else 0), 20, 4, 3)


def test_clock_offset_takes_the_fastest_delivery_and_never_stamps_the_future() -> None:
    c = ClockOffset()
    c.observe(10.0, 0.030)  # 30 ms late
    c.observe(10.1, 0.105)  # 5 ms late: the best so far
    assert c.offset_s == pytest.approx(-9.995)
    assert c.to_show(10.2, 0.300) == pytest.approx(0.205)
    assert c.to_show(10.5, 0.400) == 0.400  # never later than the arrival
    c.observe(0.5, 1.0)  # vehicle clock went back: reboot
    assert c.resets == 1 and c.offset_s == pytest.approx(0.5)


def test_telemetry_of_a_known_enu_state_decodes_back() -> None:
    tr = VehicleTracker("vehicle")
    tr.on_message(heartbeat(armed=True), 0.0)
    tr.on_message(att(BOOT_S + 0.0), 0.002)
    tr.on_message(lpn(BOOT_S + 0.0), 0.002)
    tr.on_message(ekf(True), 0.003)
    r = tr.reading(0.01)
    np.testing.assert_allclose(r.pose, [1.0, 2.0, 3.0, math.pi / 3], atol=1e-6)  # float32 wire
    np.testing.assert_allclose(r.velocity, [0.1, -0.2, 0.3, 0.2], atol=1e-6)
    assert r.pose_stamp_s == pytest.approx(0.002) and r.velocity_stamp_s == pytest.approx(0.002)
    assert tr.armed and r.link_ok


def test_pose_stamp_stops_when_the_ekf_reports_dead_reckoning() -> None:
    """LOCAL_POSITION_NED keeps coming at 50 Hz; the stamp advances only while vouched for."""
    tr = VehicleTracker("vehicle")
    latency = 0.004
    stamps, positions = [], []
    for k in range(100):  # 2 s at 50 Hz; vision lost from 1.0 s; EKF reports at 10 Hz
        t = k * 0.02
        tr.on_message(heartbeat(), t + latency)
        tr.on_message(att(BOOT_S + t), t + latency)
        tr.on_message(lpn(BOOT_S + t, p_enu=(t, 0.0, 1.0)), t + latency)
        if k % 5 == 4:
            tr.on_message(ekf(healthy=t < 1.0), t + latency)
        r = tr.reading(t + latency)
        stamps.append(r.pose_stamp_s)
        positions.append(r.pose[0])
    stamps = np.array(stamps)
    assert tr.lpn_count == 100
    assert positions[-1] == pytest.approx(1.98, abs=1e-5)  # the dead-reckoned pose still flows
    frozen = stamps[60:]
    assert np.all(frozen == frozen[0])  # no advance after the first unhealthy report
    # The last *vouched* time: the last healthy report (sent at 0.98 s), before the loss at 1.0 s.
    assert frozen[0] == pytest.approx(0.98 + latency)
    # Before the loss the age stays within one health-report period.
    ages = (np.arange(100) * 0.02 + latency) - stamps
    assert np.all(ages[10:45] <= 0.1 + 1e-9)
    # Recovery: healthy again, the stamp advances.
    tr.on_message(lpn(BOOT_S + 2.0), 2.0 + latency)
    tr.on_message(ekf(healthy=True), 2.0 + latency)
    assert tr.reading(2.01).pose_stamp_s == pytest.approx(2.0 + latency)


def test_no_health_report_means_no_fresh_pose() -> None:
    tr = VehicleTracker("vehicle")
    for k in range(10):
        tr.on_message(lpn(BOOT_S + 0.02 * k), 0.02 * k)
    assert tr.reading(0.2).pose_stamp_s == -math.inf


def test_estimator_status_vouches_with_its_own_stamp() -> None:
    tr = VehicleTracker("vehicle")
    tr.on_message(lpn(BOOT_S + 1.0), 1.001)
    tr.on_message(m.MAVLink_estimator_status_message(int((BOOT_S + 0.9) * 1e6), 8 | 32, 0.1, 0.1, 0.1,
                                                     0.1, 0.1, 0.1, 0.01, 0.01), 1.002)
    assert tr.reading(1.01).pose_stamp_s == pytest.approx(0.901, abs=1e-6)


def test_external_localization_uses_the_forwarded_stamps() -> None:
    tr = VehicleTracker("external")
    tr.on_message(lpn(BOOT_S), 0.001)
    tr.on_message(ekf(False), 0.002)  # the vehicle's health does not matter here
    tr.on_external_pose(0.5, np.array([1.0, 2.0, 3.0, 0.1]))
    tr.on_external_pose(0.4, np.array([9.0, 9.0, 9.0, 0.0]))  # older: ignored
    tr.on_external_pose(0.6, np.array([np.nan, 0, 0, 0]))  # not finite: ignored
    r = tr.reading(0.7)
    assert r.pose_stamp_s == 0.5
    np.testing.assert_array_equal(r.pose, [1.0, 2.0, 3.0, 0.1])


def test_link_ground_and_battery() -> None:
    tr = VehicleTracker("vehicle", heartbeat_timeout_s=1.0)
    tr.on_message(heartbeat(), 0.0)
    tr.on_message(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 5.0)  # a GCS's heartbeat: no
    assert tr.link_ok(0.9) and not tr.link_ok(1.1)
    tr.on_message(lpn(BOOT_S, p_enu=(0, 0, 0.01), v_enu=(0, 0, 0)), 0.01)
    assert tr.on_ground()  # no landed state reported: by height
    tr.on_message(m.MAVLink_extended_sys_state_message(0, codec.LANDED_IN_AIR), 0.02)
    assert not tr.on_ground()
    tr.on_message(m.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, 55, 0, 0, 0, 0, 0, 0), 0.03)
    assert tr.battery_frac == 0.55
    tr.on_message(m.MAVLink_battery_status_message(0, 0, 0, 32767, [65535] * 10, -1, -1, -1, 80), 0.04)
    tr.on_message(m.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, 55, 0, 0, 0, 0, 0, 0), 0.05)
    assert tr.battery_frac == 0.80  # BATTERY_STATUS preferred once seen


@pytest.mark.parametrize("value, action, ok", [(0, "disabled", False), (1, "rtl", False),
                                               (3, "rtl", False), (4, "rtl", False),
                                               (5, "land", True), (6, "rtl", False),
                                               (7, "hover", True), (42, "unknown", False)])
def test_ardupilot_failsafe_classification(value, action, ok) -> None:
    rep = classify_failsafe("d00", {"FS_GCS_ENABLE": value, "FS_GCS_TIMEOUT": 5.0})
    assert (rep.action, rep.ok) == (action, ok)
    assert rep.timeout_s == 5.0
    if not ok:
        assert "not safe" in rep.detail


def test_px4_and_missing_failsafe() -> None:
    assert classify_failsafe("d", {"NAV_DLL_ACT": 3}).action == "land"
    assert classify_failsafe("d", {"NAV_DLL_ACT": 1}).ok
    assert not classify_failsafe("d", {"NAV_DLL_ACT": 2}).ok
    rep = classify_failsafe("d", {})
    assert rep.action == "unknown" and not rep.ok


def test_odometry_with_body_frame_velocity() -> None:
    """ODOMETRY (PX4 style): position NED, velocity in BODY_FRD rotated by q into the world."""
    yaw_enu = math.pi / 3
    q = codec.frames.mavlink_attitude_quat(0.0, 0.0, yaw_enu)
    tr = VehicleTracker("vehicle")
    msg = m.MAVLink_odometry_message(int((BOOT_S + 1.0) * 1e6), codec.MAV_FRAME_LOCAL_NED,
                                     codec.MAV_FRAME_BODY_FRD, 2.0, 1.0, -3.0, list(q),
                                     0.5, 0.0, 0.0, 0.0, 0.0, -0.2, [math.nan] * 21, [math.nan] * 21)
    tr.on_message(msg, 1.0)
    np.testing.assert_allclose(tr.position_enu_m, [1.0, 2.0, 3.0], atol=1e-6)
    # 0.5 m/s forward along a nose pointing 60° CCW from east.
    np.testing.assert_allclose(tr.velocity_enu_mps, [0.5 * math.cos(yaw_enu), 0.5 * math.sin(yaw_enu), 0.0],
                               atol=1e-6)
    assert tr.yaw_enu_rad == pytest.approx(yaw_enu, abs=1e-6)
    assert tr.yaw_rate_enu_radps == pytest.approx(0.2, abs=1e-6)
    bad = m.MAVLink_odometry_message(int((BOOT_S + 1.1) * 1e6), codec.MAV_FRAME_LOCAL_FRD,
                                     codec.MAV_FRAME_BODY_FRD, 9.0, 9.0, 9.0, list(q),
                                     0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21)
    tr.on_message(bad, 1.1)
    np.testing.assert_allclose(tr.position_enu_m, [1.0, 2.0, 3.0], atol=1e-6)  # not north-aligned: ignored


def test_predicted_yaw_for_the_command_quaternion() -> None:
    tr = VehicleTracker("vehicle")
    assert math.isnan(tr.predicted_yaw_enu_rad(0.0))
    tr.on_message(att(BOOT_S + 1.0, yaw_enu=3.1, rate_enu=0.5), 1.0)
    assert tr.predicted_yaw_enu_rad(1.1) == pytest.approx(3.15 - 2 * math.pi, abs=1e-6)  # wrapped
    assert tr.predicted_yaw_enu_rad(5.0) == pytest.approx(3.2 - 2 * math.pi, abs=1e-6)  # capped 0.2 s


def test_clock_offset_follows_a_vehicle_clock_that_caught_up_within_two_windows() -> None:
    """A simulator clock that ran 0.6 s ahead of real time once: the old all-time minimum kept every
    later stamp 0.6 s old (the LP hovered a drone whose pose was fresh, SITL on shared cores)."""
    from showctl.fleet.mavlink_state import ClockOffset

    c = ClockOffset(window_s=5.0)
    for k in range(50):                       # 20 ms latency: offset 90.02
        c.observe(10.0 + 0.1 * k, 100.02 + 0.1 * k)
    assert c.offset_s == pytest.approx(90.02)
    c.observe(15.0, 105.02 - 0.6)             # one message 0.6 s "early" by the ground's clock
    assert c.offset_s == pytest.approx(89.42)
    for k in range(51, 200):                  # 15 s of steady 20 ms latency again
        c.observe(10.0 + 0.1 * k, 100.02 + 0.1 * k)
    assert c.offset_s == pytest.approx(90.02)  # forgotten within two windows
    assert c.to_show(29.9, 119.92) == pytest.approx(119.92)
