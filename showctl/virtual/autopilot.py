"""The autopilot logic of one virtual drone: arming, take-off, landing, setpoint timeouts, failsafe.

Pure (no sockets, no clock reads): :class:`VirtualAutopilot` takes decoded commands with the time
they arrived and says which command the simulated airframe flies now (:meth:`sim_command`), in the
simulator's command mode (showctl's own frames: ENU/FLU, see :mod:`showctl.fleet.base`).

Behaviour (a small ArduCopter GUIDED / GUIDED_NOGPS look-alike):

- disarmed: motors idle on the ground; setpoints are ignored;
- armed on the ground: waits; a take-off command climbs to its height, a setpoint with a climb
  rate > 0 takes off under showctl's control;
- setpoints (attitude or velocity) are flown until ``setpoint_timeout_s`` passes without one;
  then an attitude vehicle levels with zero climb rate (and coasts), a velocity vehicle stops;
- land: descends in place at ``land_speed_mps`` while damping horizontal motion; on touch-down it
  disarms;
- GCS failsafe: armed in the air, a ground station seen once, then no HEARTBEAT from it for
  ``FS_GCS_TIMEOUT`` and ``FS_GCS_ENABLE`` ≠ 0 → it lands in place (every action is simulated as a landing here);
- emergency stop (force disarm): motors off at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from showctl.fleet import mavlink_codec as codec

Phase = Literal["ground", "takeoff", "flying", "landing", "stopped"]

DEFAULT_PARAMS: dict[str, float] = {
    "WPNAV_SPEED_UP": 100.0,
    "WPNAV_SPEED_DN": 80.0,
    "FS_GCS_ENABLE": 5.0,
    "FS_GCS_TIMEOUT": 5.0,
    "FS_THR_ENABLE": 0.0,
    "FS_OPTIONS": 0.0,
    "SYSID_THISMAV": 1.0,
}
"""Parameters a virtual drone answers (cm/s, s, enums as ArduCopter's)."""


@dataclass
class VirtualAutopilot:
    """State machine of one virtual vehicle.

    Args:
        command_mode: what the airframe flies (``attitude`` or ``velocity``).
        params: the vehicle's parameters (WPNAV_SPEED_UP/DN in cm/s, failsafe).
        max_tilt_rad: tilt the hold/landing logic may use.
    """

    command_mode: Literal["attitude", "velocity"]
    params: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    max_tilt_rad: float = math.radians(15.0)
    setpoint_timeout_s: float = 1.0
    land_speed_mps: float = 0.5
    custom_mode: int = codec.ARDUCOPTER_MODE_GUIDED_NOGPS
    armed: bool = False
    phase: Phase = "ground"
    takeoff_height_m: float = 1.0
    setpoint: np.ndarray = field(default_factory=lambda: np.zeros(4))
    setpoint_arrival_s: float = -math.inf
    last_gcs_heartbeat_s: float = -math.inf
    events: list[tuple[float, str]] = field(default_factory=list)
    rejected_setpoints: int = 0

    @property
    def climb_max_mps(self) -> float:
        return self.params["WPNAV_SPEED_UP"] / 100.0

    @property
    def descent_max_mps(self) -> float:
        return abs(self.params["WPNAV_SPEED_DN"]) / 100.0

    # --- inputs ------------------------------------------------------------------------------
    def gcs_heartbeat(self, t_s: float) -> None:
        self.last_gcs_heartbeat_s = t_s

    def attitude_target(self, t_s: float, q_wxyz: np.ndarray, body_yaw_rate: float, thrust: float,
                        type_mask: int, yaw_now_enu_rad: float) -> bool:
        """A SET_ATTITUDE_TARGET arrived; False when this vehicle does not take it now."""
        if self.command_mode != "attitude":
            self.rejected_setpoints += 1
            return False
        u = codec.decode_attitude_target(q_wxyz, body_yaw_rate, thrust, type_mask,
                                         self.climb_max_mps, self.descent_max_mps, yaw_now_enu_rad)
        return self._setpoint(t_s, u)

    def velocity_target(self, t_s: float, frame: int, type_mask: int, vx: float, vy: float,
                        vz: float, yaw_rate: float) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED arrived; only velocity + yaw-rate setpoints in
        MAV_FRAME_LOCAL_NED are flown."""
        if (self.command_mode != "velocity" or frame != codec.MAV_FRAME_LOCAL_NED
                or not codec.velocity_type_mask_is_usable(type_mask)):
            self.rejected_setpoints += 1
            return False
        return self._setpoint(t_s, codec.decode_velocity_target(vx, vy, vz, yaw_rate, type_mask))

    def _setpoint(self, t_s: float, u: np.ndarray) -> bool:
        if not np.all(np.isfinite(u)) or not self.armed or self.phase in ("landing", "stopped"):
            self.rejected_setpoints += 1
            return False
        self.setpoint = u
        self.setpoint_arrival_s = t_s
        if self.phase == "takeoff" or (self.phase == "ground" and u[2] > 0):
            self.phase = "flying"
        return True

    def command_long(self, t_s: float, command: int, p: tuple[float, ...], on_ground: bool) -> int:
        """COMMAND_LONG → MAV_RESULT."""
        if command == codec.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.phase == "stopped":
                    return codec.MAV_RESULT_DENIED
                self.armed = True
                self.events.append((t_s, "armed"))
                return codec.MAV_RESULT_ACCEPTED
            if abs(p[1] - codec.FORCE_DISARM_MAGIC) < 0.5:
                self.armed = False
                self.phase = "stopped"
                self.events.append((t_s, "emergency stop"))
                return codec.MAV_RESULT_ACCEPTED
            if not on_ground:
                return codec.MAV_RESULT_DENIED
            self.armed = False
            self.phase = "ground"
            self.events.append((t_s, "disarmed"))
            return codec.MAV_RESULT_ACCEPTED
        if command == codec.MAV_CMD_NAV_TAKEOFF:
            height = p[6]
            if not self.armed or not on_ground or not (math.isfinite(height) and height > 0):
                return codec.MAV_RESULT_DENIED
            self.takeoff_height_m = float(height)
            self.phase = "takeoff"
            self.events.append((t_s, f"take-off to {height:.2f} m"))
            return codec.MAV_RESULT_ACCEPTED
        if command == codec.MAV_CMD_NAV_LAND:
            if self.armed and not on_ground:
                self.phase = "landing"
                self.events.append((t_s, "landing"))
            return codec.MAV_RESULT_ACCEPTED
        if command == codec.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(round(p[1]))
            return codec.MAV_RESULT_ACCEPTED
        return codec.MAV_RESULT_UNSUPPORTED

    # --- output ------------------------------------------------------------------------------
    def sim_command(self, t_s: float, height_m: float, velocity_enu_mps: np.ndarray,
                    yaw_enu_rad: float, on_ground: bool) -> np.ndarray:
        """The (4,) command the airframe flies at ``t_s`` (simulator frames and mode).

        Args:
            height_m: the vehicle's height estimate (ENU z).
            velocity_enu_mps: (3,) its velocity estimate.
            yaw_enu_rad: its yaw.
            on_ground: resting on the ground.
        """
        self._failsafe(t_s, on_ground)
        if self.phase == "landing" and on_ground:
            self.armed = False
            self.phase = "ground"
            self.events.append((t_s, "landed, disarmed"))
        if not self.armed or self.phase in ("ground", "stopped"):
            return np.array([0.0, 0.0, -1.0, 0.0])
        if self.phase == "takeoff":
            err = self.takeoff_height_m - height_m
            vz = min(self.climb_max_mps, max(0.3 if err > 0.05 else -0.3, 1.5 * err))
            return self._hold(vz, velocity_enu_mps, yaw_enu_rad)
        if self.phase == "landing":
            return self._hold(-min(self.land_speed_mps, self.descent_max_mps), velocity_enu_mps,
                              yaw_enu_rad)
        if t_s - self.setpoint_arrival_s > self.setpoint_timeout_s:
            if self.command_mode == "attitude":
                return np.zeros(4)  # the attitude target lapsed: level, hold altitude, coast
            return np.zeros(4)  # velocity setpoint timed out: stop
        return self.setpoint.copy()

    def _hold(self, vz: float, v: np.ndarray, yaw: float) -> np.ndarray:
        if self.command_mode == "velocity":
            return np.array([0.0, 0.0, vz, 0.0])
        c, s = math.cos(yaw), math.sin(yaw)
        vb = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])  # world → body
        tilt = np.clip(-0.2 * vb, -self.max_tilt_rad, self.max_tilt_rad)
        return np.array([tilt[0], tilt[1], vz, 0.0])

    def _failsafe(self, t_s: float, on_ground: bool) -> None:
        if not self.armed or on_ground or self.phase in ("landing", "stopped"):
            return
        if self.params.get("FS_GCS_ENABLE", 0.0) == 0.0 or not math.isfinite(self.last_gcs_heartbeat_s):
            return  # disabled, or no ground station seen yet (ArduCopter's rule too)
        if t_s - self.last_gcs_heartbeat_s > self.params.get("FS_GCS_TIMEOUT", 5.0):
            self.phase = "landing"
            self.events.append((t_s, "GCS failsafe: landing"))

    def landed_state(self, on_ground: bool) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.phase == "takeoff":
            return codec.LANDED_TAKEOFF
        if self.phase == "landing" and not on_ground:
            return codec.LANDED_LANDING
        return codec.LANDED_ON_GROUND if on_ground else codec.LANDED_IN_AIR
