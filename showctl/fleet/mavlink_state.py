"""What the ground station knows about one MAVLink vehicle, built from the messages it sent.

Pure: :class:`VehicleTracker` is fed decoded pymavlink messages with their arrival time (show
seconds) and answers :meth:`VehicleTracker.reading`. No sockets, no threads, no clock reads.

Timestamps. The vehicle stamps its messages with its own clock (``time_boot_ms``, ``time_usec``).
A :class:`ClockOffset` maps vehicle time to show time: ``offset = min(arrival − vehicle time)`` over
the messages seen (the fastest delivery), and a mapped stamp is never later than the message's
arrival. Freshness is judged from these stamps, never from arrival:

- ``localization: vehicle`` — LOCAL_POSITION_NED is the autopilot's filter output and keeps
  coming, dead-reckoned, after vision is lost. The pose's stamp is therefore the time up to which
  a *health report* vouches for it: ``pose_stamp = min(LOCAL_POSITION_NED stamp, healthy_until)``,
  where ``healthy_until`` advances only when EKF_STATUS_REPORT (ArduPilot; no stamp of its own, so
  it vouches up to the latest vehicle time seen on the link) or ESTIMATOR_STATUS (PX4,
  ``time_usec``) reports a measured position (:func:`~showctl.fleet.mavlink_codec.ekf_position_healthy`).
  An unhealthy report, or no report at all, stops the stamp: the LP's freshness rule then hovers
  the drone.
- ``localization: external`` — showctl forwards the external pose (VISION_POSITION_ESTIMATE) and
  owns its stamps: the pose and stamp are the last forwarded ones
  (:meth:`VehicleTracker.on_external_pose`); when the feed stops, the stamp stops.

The velocity estimate [ẋ ẏ ż ψ̇] comes from LOCAL_POSITION_NED (ENU) and ATTITUDE (the Euler yaw
rate) — or from ODOMETRY (``frame_id`` LOCAL_NED, velocity in BODY_FRD or LOCAL_NED) for vehicles
that send it — stamped by the position message's own time: the IMU-aided estimate stays usable when
the position is not (the LP needs v_e always).

Link: lost when no HEARTBEAT has *arrived* for ``heartbeat_timeout_s`` (arrival is the right
measure for a link). Ground: EXTENDED_SYS_STATE ``landed_state`` when the vehicle reports it,
else height below ``ground_height_m`` and nearly still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from showctl.fleet import mavlink_codec as codec
from showctl.fleet.base import DroneReading

_NAN4 = (math.nan,) * 4
MAV_MODE_FLAG_SAFETY_ARMED = 128


class ClockOffset:
    """Vehicle clock → show clock: ``show_s = vehicle_s + offset_s``.

    ``offset_s`` is the smallest ``arrival_s − vehicle_s`` seen over the last one to two windows
    of ``window_s`` (arrival time), so a mapped stamp is late by at most the fastest recent
    delivery's latency and never after its own message's arrival. The window lets the offset
    follow a vehicle clock that runs at another rate than the ground's: with an all-time minimum,
    a simulator that fell behind real time and caught up (SITL on shared cores) left every later
    pose 0.6 s "older" than it was, and the LP hovered a drone whose pose was fresh.
    """

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = float(window_s)
        self.offset_s = math.inf
        self.n_samples = 0
        self._last_vehicle_s = -math.inf
        self.resets = 0
        self._cur_min = math.inf
        self._prev_min = math.inf
        self._cur_start_s = -math.inf

    @property
    def known(self) -> bool:
        return math.isfinite(self.offset_s)

    def observe(self, vehicle_s: float, arrival_s: float) -> None:
        """One message stamped ``vehicle_s`` (vehicle clock) arrived at ``arrival_s`` (show)."""
        if vehicle_s < self._last_vehicle_s - 1.0:
            # The vehicle clock went back by more than a second: it rebooted. Start over (the
            # new offset is larger, so mapped stamps keep increasing in show time).
            self._cur_min = self._prev_min = math.inf
            self._cur_start_s = -math.inf
            self.resets += 1
            self._last_vehicle_s = vehicle_s
        else:
            self._last_vehicle_s = max(vehicle_s, self._last_vehicle_s)
        if arrival_s - self._cur_start_s >= self.window_s:
            self._prev_min = self._cur_min if math.isfinite(self._cur_start_s) else math.inf
            self._cur_min = math.inf
            self._cur_start_s = arrival_s
        self._cur_min = min(self._cur_min, arrival_s - vehicle_s)
        self.offset_s = min(self._cur_min, self._prev_min)
        self.n_samples += 1

    def to_show(self, vehicle_s: float, arrival_s: float) -> float:
        """Show time of a vehicle stamp, never later than the message's arrival."""
        if not self.known:
            return -math.inf
        return min(vehicle_s + self.offset_s, arrival_s)


@dataclass
class _Health:
    healthy: bool = False
    healthy_until_s: float = -math.inf
    reports: int = 0
    last_report_arrival_s: float = -math.inf


class VehicleTracker:
    """Latest state of one vehicle from its MAVLink messages.

    Args:
        localization: ``vehicle`` or ``external`` (see the module docstring).
        heartbeat_timeout_s: link lost after this long without an arriving HEARTBEAT.
        ground_height_m: below this height (ENU z) and nearly still, a vehicle that does not
            report its landed state is taken to be on the ground.
    """

    def __init__(
        self,
        localization: Literal["vehicle", "external"] = "vehicle",
        heartbeat_timeout_s: float = 3.0,
        ground_height_m: float = 0.05,
    ) -> None:
        self.localization = localization
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.ground_height_m = float(ground_height_m)
        self.clock = ClockOffset()
        self.health = _Health()
        self.last_heartbeat_arrival_s = -math.inf
        self.armed = False
        self.custom_mode = -1
        self.position_enu_m = np.full(3, math.nan)
        self.velocity_enu_mps = np.full(3, math.nan)
        self.lpn_stamp_s = -math.inf
        self.lpn_count = 0
        self.tilt_rad = np.full(2, math.nan)
        self.yaw_enu_rad = math.nan
        self.yaw_rate_enu_radps = math.nan
        self.attitude_stamp_s = -math.inf
        self.last_vehicle_stamp_s = -math.inf
        self.landed_state = codec.LANDED_UNDEFINED
        self.battery_frac = math.nan
        self._battery_from_status = False
        self.external_pose = np.full(4, math.nan)
        self.external_stamp_s = -math.inf
        self.messages = 0
        self.system_status = -1
        self.prearm_ok: bool | None = None
        """SYS_STATUS pre-arm health bit (None until a SYS_STATUS reports it)."""
        self.ekf_flags = -1
        self.estimator_ok = False
        """The latest health report vouches for a measured position (EKF_STATUS_REPORT)."""
        self.flight_sw_version = -1
        """AUTOPILOT_VERSION.flight_sw_version (0xMMmmPPTT), −1 before it arrived."""
        self.gps_origin: tuple[float, float, float] | None = None
        """GPS_GLOBAL_ORIGIN (latitude_deg, longitude_deg, altitude_m AMSL)."""
        self.status_texts: list[tuple[float, int, str]] = []
        """STATUSTEXT (arrival, severity, text) not yet taken by the fleet."""
        self.heartbeats = 0

    # --- input -------------------------------------------------------------------------------
    def on_message(self, msg: Any, arrival_s: float) -> None:
        """Take one decoded pymavlink message that arrived at show time ``arrival_s``."""
        kind = msg.get_type()
        self.messages += 1
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg, float(arrival_s))

    def on_external_pose(self, stamp_s: float, pose_enu: np.ndarray) -> None:
        """showctl forwarded an external pose [x, y, z, ψ] (ENU) measured at ``stamp_s`` (show)."""
        p = np.asarray(pose_enu, dtype=float).reshape(4)
        if not np.all(np.isfinite(p)) or not stamp_s > self.external_stamp_s:
            return  # stamps must increase; a non-finite pose is never forwarded
        self.external_pose = p.copy()
        self.external_stamp_s = float(stamp_s)

    def _stamp_ms(self, time_boot_ms: int, arrival_s: float) -> float:
        vehicle_s = time_boot_ms / 1000.0
        self.clock.observe(vehicle_s, arrival_s)
        s = self.clock.to_show(vehicle_s, arrival_s)
        self.last_vehicle_stamp_s = max(self.last_vehicle_stamp_s, s)
        return s

    def _heartbeat(self, msg: Any, arrival_s: float) -> None:
        if msg.type == 6:  # MAV_TYPE_GCS: another ground station's heartbeat, not the vehicle
            return
        self.last_heartbeat_arrival_s = arrival_s
        self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = int(msg.custom_mode)
        self.system_status = int(msg.system_status)
        self.heartbeats += 1

    def _local_position(self, msg: Any, arrival_s: float) -> None:
        stamp = self._stamp_ms(msg.time_boot_ms, arrival_s)
        if stamp < self.lpn_stamp_s:
            return  # out of order: keep the newer one
        pos, vel = codec.decode_local_position(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
            return
        self.position_enu_m, self.velocity_enu_mps = pos, vel
        self.lpn_stamp_s = stamp
        self.lpn_count += 1

    def _attitude(self, msg: Any, arrival_s: float) -> None:
        stamp = self._stamp_ms(msg.time_boot_ms, arrival_s)
        if stamp < self.attitude_stamp_s:
            return
        tf, tl, yaw, rate = codec.decode_attitude(msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                                                  msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(x) for x in (tf, tl, yaw, rate)):
            return
        self.tilt_rad = np.array([tf, tl])
        self.yaw_enu_rad, self.yaw_rate_enu_radps = yaw, rate
        self.attitude_stamp_s = stamp

    def _odometry(self, msg: Any, arrival_s: float) -> None:
        vehicle_s = msg.time_usec / 1e6
        self.clock.observe(vehicle_s, arrival_s)
        stamp = self.clock.to_show(vehicle_s, arrival_s)
        self.last_vehicle_stamp_s = max(self.last_vehicle_stamp_s, stamp)
        out = codec.decode_odometry(int(msg.frame_id), int(msg.child_frame_id),
                                    np.array([msg.x, msg.y, msg.z]), np.array(msg.q),
                                    np.array([msg.vx, msg.vy, msg.vz]),
                                    np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]))
        if out is None or stamp < self.lpn_stamp_s:
            return
        pos, vel, tf, tl, yaw, rate = out
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and math.isfinite(yaw)):
            return
        self.position_enu_m, self.velocity_enu_mps = pos, vel
        self.lpn_stamp_s = stamp
        self.lpn_count += 1
        self.tilt_rad = np.array([tf, tl])
        self.yaw_enu_rad, self.yaw_rate_enu_radps = yaw, rate
        self.attitude_stamp_s = stamp

    def _ekf_status(self, msg: Any, arrival_s: float) -> None:
        ok = codec.ekf_position_healthy(int(msg.flags), float(msg.pos_horiz_variance),
                                        float(msg.pos_vert_variance))
        # EKF_STATUS_REPORT has no stamp: it vouches up to the latest vehicle time on the link.
        self.ekf_flags = int(msg.flags)
        self.estimator_ok = ok
        self._health_report(ok, self.last_vehicle_stamp_s, arrival_s)

    def _estimator_status(self, msg: Any, arrival_s: float) -> None:
        vehicle_s = msg.time_usec / 1e6
        self.clock.observe(vehicle_s, arrival_s)
        stamp = self.clock.to_show(vehicle_s, arrival_s)
        ok = codec.estimator_position_healthy(int(msg.flags), float(msg.pos_horiz_ratio),
                                              float(msg.pos_vert_ratio))
        self._health_report(ok, stamp, arrival_s)

    def _health_report(self, ok: bool, vouched_s: float, arrival_s: float) -> None:
        h = self.health
        h.reports += 1
        h.last_report_arrival_s = arrival_s
        h.healthy = ok
        if ok:
            h.healthy_until_s = max(h.healthy_until_s, vouched_s)

    def _extended_sys_state(self, msg: Any, arrival_s: float) -> None:
        self.landed_state = int(msg.landed_state)

    def _battery_status(self, msg: Any, arrival_s: float) -> None:
        if getattr(msg, "id", 0) != 0:
            return
        frac = codec.battery_fraction(int(msg.battery_remaining))
        if math.isfinite(frac):
            self.battery_frac = frac
            self._battery_from_status = True

    def _sys_status(self, msg: Any, arrival_s: float) -> None:
        if int(msg.onboard_control_sensors_present) & codec.SYS_STATUS_PREARM_CHECK:
            self.prearm_ok = bool(int(msg.onboard_control_sensors_health) & codec.SYS_STATUS_PREARM_CHECK)
        if self._battery_from_status:
            return  # BATTERY_STATUS is preferred when the vehicle sends it
        frac = codec.battery_fraction(int(msg.battery_remaining))
        if math.isfinite(frac):
            self.battery_frac = frac

    def _autopilot_version(self, msg: Any, arrival_s: float) -> None:
        self.flight_sw_version = int(msg.flight_sw_version)

    def _gps_global_origin(self, msg: Any, arrival_s: float) -> None:
        self.gps_origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def _statustext(self, msg: Any, arrival_s: float) -> None:
        text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else str(msg.text)
        self.status_texts.append((arrival_s, int(msg.severity), text.rstrip("\x00")))
        del self.status_texts[:-50]

    @property
    def ready(self) -> bool:
        """The vehicle's estimator vouches for its position and its pre-arm checks pass."""
        return bool(self.estimator_ok and self.prearm_ok)

    # --- output ------------------------------------------------------------------------------
    def link_ok(self, t_s: float) -> bool:
        """A HEARTBEAT arrived within ``heartbeat_timeout_s`` before ``t_s``."""
        return t_s - self.last_heartbeat_arrival_s <= self.heartbeat_timeout_s

    def pose_stamp_s(self) -> float:
        """Measurement time of the pose the LP may use (−inf before the first vouched one)."""
        if self.localization == "external":
            return self.external_stamp_s
        return min(self.lpn_stamp_s, self.health.healthy_until_s)

    def pose(self) -> np.ndarray:
        """(4,) [x, y, z, ψ] ENU: the external pose, or the vehicle's estimate with its yaw."""
        if self.localization == "external":
            return self.external_pose.copy()
        return np.concatenate([self.position_enu_m, [self.yaw_enu_rad]])

    def predicted_yaw_enu_rad(self, t_s: float, max_horizon_s: float = 0.2) -> float:
        """The yaw now: the latest ATTITUDE yaw carried forward by its yaw rate over its age
        (capped at ``max_horizon_s``), wrapped; the quaternion of an attitude command uses it so
        that the vehicle is not pulled back toward where it pointed one latency ago. NaN before
        the first ATTITUDE."""
        if not math.isfinite(self.yaw_enu_rad):
            return math.nan
        age = min(max(t_s - self.attitude_stamp_s, 0.0), max_horizon_s)
        rate = self.yaw_rate_enu_radps if math.isfinite(self.yaw_rate_enu_radps) else 0.0
        return float(np.pi - np.mod(np.pi - (self.yaw_enu_rad + rate * age), 2.0 * np.pi))

    def on_ground(self) -> bool:
        if self.landed_state == codec.LANDED_ON_GROUND:
            return True
        if self.landed_state in (codec.LANDED_IN_AIR, codec.LANDED_TAKEOFF, codec.LANDED_LANDING):
            return False
        z, vz = self.position_enu_m[2], self.velocity_enu_mps[2]
        return bool(math.isfinite(z) and z < self.ground_height_m and abs(vz) < 0.1)

    def reading(self, t_s: float) -> DroneReading:
        """The :class:`DroneReading` at show time ``t_s`` (stamps ≤ t_s by construction)."""
        vel = np.concatenate([self.velocity_enu_mps, [self.yaw_rate_enu_radps]])
        return DroneReading(
            pose=self.pose(),
            pose_stamp_s=self.pose_stamp_s(),
            velocity=vel,
            velocity_stamp_s=self.lpn_stamp_s if np.all(np.isfinite(vel)) else -math.inf,
            true_pose=np.array(_NAN4),
            true_velocity=np.array(_NAN4),
            link_ok=self.link_ok(t_s),
            battery_frac=self.battery_frac,
            on_ground=self.on_ground(),
        )


_HANDLERS = {
    "HEARTBEAT": VehicleTracker._heartbeat,
    "LOCAL_POSITION_NED": VehicleTracker._local_position,
    "ATTITUDE": VehicleTracker._attitude,
    "ODOMETRY": VehicleTracker._odometry,
    "EKF_STATUS_REPORT": VehicleTracker._ekf_status,
    "ESTIMATOR_STATUS": VehicleTracker._estimator_status,
    "EXTENDED_SYS_STATE": VehicleTracker._extended_sys_state,
    "BATTERY_STATUS": VehicleTracker._battery_status,
    "SYS_STATUS": VehicleTracker._sys_status,
    "AUTOPILOT_VERSION": VehicleTracker._autopilot_version,
    "GPS_GLOBAL_ORIGIN": VehicleTracker._gps_global_origin,
    "STATUSTEXT": VehicleTracker._statustext,
}
