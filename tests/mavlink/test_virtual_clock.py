"""Virtual drones stepped by an injected clock (no real-time pacing of the simulation)."""

from __future__ import annotations

import math

import numpy as np

from showctl import frames
from showctl.fleet.mavlink import open_connection
from showctl.virtual import VirtualDrones
from showctl.virtual import ardupilot as ap
from tests.mavlink.conftest import free_udp_ports, wait_for


def test_injected_clock_steps_the_simulation_exactly() -> None:
    now = [100.0]
    port = free_udp_ports(1)
    vd = VirtualDrones(1, port, clock=lambda: now[0], heartbeat_rate_hz=10.0, estimator_start_s=0.0)
    gcs = open_connection(f"udpout:127.0.0.1:{port}", 255, 190)
    acks: list = []

    def command(cmd: int, *p: float) -> None:
        n = len(acks)
        gcs.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))

        def acked() -> bool:
            vd.serve_once()
            while (msg := gcs.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
                acks.append(msg)
            return len(acks) > n

        assert wait_for(acked, 10.0)
        assert (acks[-1].command, acks[-1].result) == (cmd, ap.MAV_RESULT_ACCEPTED)

    try:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        for msg_id, interval_us in ((ap.MSG_LOCAL_POSITION_NED, 20_000), (ap.MSG_ATTITUDE, 20_000),
                                    (ap.MSG_EKF_STATUS_REPORT, 50_000),
                                    (ap.MSG_EXTENDED_SYS_STATE, 200_000),
                                    (ap.MSG_BATTERY_STATUS, 200_000)):
            command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        command(ap.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED_NOGPS)
        command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert vd.autopilot(0).armed
        assert vd.t_s == 0.0  # the injected clock has not moved
        # climb at 0.6 m/s: thrust 0.8 with WPNAV_SPEED_UP 100 cm/s (bebop2); type_mask 7, level
        q = frames.quat_wxyz_from_euler(0.0, 0.0, math.pi / 2)
        gcs.mav.set_attitude_target_send(0, 1, 1, 7, q.tolist(), 0, 0, 0, 0.8)
        before = vd.vehicles[0].received
        assert wait_for(lambda: vd.serve_once() is not None and vd.vehicles[0].received > before, 10.0)
        assert vd.autopilot(0).refused() == 0
        for _ in range(100):  # 0.5 s of simulation in 5 ms steps
            now[0] += 0.005
            vd.serve_once()
        assert abs(vd.sim.t_s - 0.5) < 1e-9
        z = vd.truth()[0, 2]
        assert 0.1 < z < 0.3  # climbing at 0.6 m/s through a 0.3 s vertical lag
        kinds: set[str] = set()

        def heard_all() -> bool:
            while (msg := gcs.recv_match(blocking=False)) is not None:
                kinds.add(msg.get_type())
            return {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "EKF_STATUS_REPORT",
                    "EXTENDED_SYS_STATE", "BATTERY_STATUS"} <= kinds

        assert wait_for(heard_all, 10.0)
        lpn = gcs.messages["LOCAL_POSITION_NED"]
        # The vehicle clock is sim time + its boot offset (7 s for drone 0), NED z = −height.
        assert 7480 <= lpn.time_boot_ms <= 7500
        assert np.isclose(-lpn.z, z, atol=0.02)
    finally:
        gcs.close()
        vd.stop()
