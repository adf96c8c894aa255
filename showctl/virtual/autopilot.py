"""The autopilot of one virtual drone: an ArduCopter 4.7 look-alike, as a pure state machine.

:class:`VirtualAutopilot` takes decoded MAVLink inputs with the simulated time they arrived and
says which command the simulated airframe flies now (:meth:`VirtualAutopilot.sim_command`), in the
simulator's command mode and frames (ENU/FLU, :mod:`showctl.fleet.base`). No sockets, no clock
reads: the server passes the time in.

It refuses what ArduCopter refuses, and counts each refusal with its reason
(:class:`~showctl.virtual.ardupilot.Refusal`; :attr:`~VirtualAutopilot.refusal_counts`,
:attr:`~VirtualAutopilot.refusals`). The life cycle, as measured on the SITL binary or read in
ArduCopter's source (``../shared/sitl/README.md``):

- boot: STABILIZE, disarmed, landed. The estimator comes up in two stages, as EKF3 does on
  SITL: at ``attitude_ready_s`` the attitude and the sensor checks pass (SITL: 20-30 s after
  boot), at ``estimator_start_s`` the horizontal position (SITL: "EKF3 IMU0 is using GPS" at
  about 40 s). Before the first, arming fails ("Arm: AHRS: EKF3 still initialising"); between
  them arming works only in a mode that needs no position (STABILIZE, ALT_HOLD, GUIDED_NOGPS):
  in GUIDED or LOITER it fails with "Arm: Need Position Estimate". The SYS_STATUS pre-arm bit
  is the result of checks for the mode the vehicle is in, run once a second (``AP_Arming::update``
  at 1 Hz: measured, the bit still clear in GUIDED just after EKF3 had a position and the arming
  passed; :attr:`VirtualAutopilot.prearm_bit`), while arming runs them at once. An armed vehicle
  cannot enter GUIDED, LOITER, RTL, BRAKE or SMART_RTL without the position (disarmed, any mode
  is accepted, as on SITL);
- MAVLink 2 signing: SETUP_SIGNING stores the key and its timestamp for the process lifetime
  (ArduPilot keeps them in storage); an all-zero key with timestamp 0 turns signing off. The
  server signs and checks the frames (:mod:`showctl.virtual.server`);
- DO_SET_MODE (param1 with the custom-mode flag, param2 the mode) and ARM_DISARM are answered as
  ArduCopter does; home is set where the vehicle arms;
- armed on the ground with no take-off for DISARM_DELAY s → it disarms itself;
- GUIDED: MAV_CMD_NAV_TAKEOFF climbs to param7 m above home after a 3 s spool-up (landed state
  ON_GROUND, TAKEOFF, then IN_AIR); in GUIDED_NOGPS it is ACCEPTED and does nothing;
  velocity setpoints are not acted on while landed; after GUID_TIMEOUT s without one the vehicle
  stops (zero velocity);
- GUIDED / GUIDED_NOGPS: SET_ATTITUDE_TARGET with all body rates or none (type_mask 7: the yaw
  comes from the quaternion), a unit quaternion and the thrust as a climb rate (0.5 hold,
  1 = +WPNAV_SPEED_UP, 0 = −WPNAV_SPEED_DN); anything else is refused and the vehicle stops
  (level, zero climb). Landed and armed, a climb rate > 0 takes off. After GUID_TIMEOUT s without
  a target it levels with zero climb and keeps its yaw (``ModeGuided::angle_control_run``);
- LAND: descends in place (WPNAV_SPEED_DN above LAND_ALT_LOW, then LAND_SPEED), touches down,
  detects the landing after ``land_detect_s`` (1.5 s) and disarms ``land_disarm_s`` (0.5 s)
  later; LOITER and BRAKE hold the position;
- RTL / SMART_RTL: climb to RTL_ALT, fly home, descend and land (SMART_RTL is flown as a straight
  return here, but the heartbeat says SMART_RTL);
- GCS failsafe (``Copter::failsafe_gcs_check``): FS_GCS_ENABLE ≠ 0, a heartbeat seen once from
  system MAV_GCS_SYSID, then none for FS_GCS_TIMEOUT s while armed → landed: disarm; else per
  FS_GCS_ENABLE (1, 2, 6 RTL; 3, 4 SMART_RTL; 5 LAND after a 4 s pause; 7 BRAKE), except that with
  FS_OPTIONS bit 4 (default) nothing happens in a pilot-controlled mode (STABILIZE, ALT_HOLD,
  LOITER) and with bit 3 a landing continues;
- force disarm (param2 21196) stops the motors at once, for good.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from showctl import frames
from showctl.virtual import ardupilot as ap
from showctl.virtual.ardupilot import Refusal

Flight = Literal["ground", "takeoff", "air", "stopped"]
TargetKind = Literal["none", "angle", "velocity", "stop"]
G_MPS2 = 9.80665

DEFAULT_PARAMS = ap.DEFAULT_PARAMS
"""Re-exported: the parameters every virtual drone answers (ArduCopter 4.7 defaults)."""


@dataclass(frozen=True)
class RefusalRecord:
    """One refused or ignored input.

    Attributes:
        t_s: simulated time it arrived.
        what: the message or command (``SET_ATTITUDE_TARGET``, ``COMMAND_LONG 400``, …).
        reason: why.
        detail: the firmware's words where it has some (STATUSTEXT), else a short note.
    """

    t_s: float
    what: str
    reason: Refusal
    detail: str = ""


@dataclass
class VirtualAutopilot:
    """State machine of one virtual ArduCopter.

    Args:
        command_mode: what the simulated airframe flies (``attitude`` or ``velocity``); the
            vehicle takes both kinds of setpoint, as ArduCopter does, and converts them.
        params: the vehicle's parameters (default :data:`~showctl.virtual.ardupilot.DEFAULT_PARAMS`).
        firmware: the firmware generation imitated (parameter names, AUTOPILOT_VERSION).
        estimator_start_s: simulated time from which the estimator has a horizontal position
            (pre-arm passes in every mode).
        attitude_ready_s: simulated time from which the attitude and sensor checks pass
            (arming in STABILIZE, ALT_HOLD and GUIDED_NOGPS); None: ``estimator_start_s``.
        prearm_check_period_s: the periodic pre-arm checks behind the SYS_STATUS bit run this
            often (1 s, ``AP_Arming::update``).
        max_tilt_rad: tilt the vehicle's own position and velocity controllers may use.
        max_yaw_rate_radps: yaw rate its heading controller may use.
        land_detect_s: on the ground this long before the landing is detected (measured on
            SITL: landed state ON_GROUND 1.5 s after the touch-down).
        land_disarm_s: LAND (and RTL) disarm this long after the landing is detected, once the
            motors have spooled down (measured: "Disarming motors" 2.1 s after the touch-down).
        land_pause_s: a failsafe LAND waits this long before descending (LAND_WITH_DELAY_MS).
        velocity_lag_s: time constant of a velocity airframe, used to fly attitude targets on it.
        velocity_gain_rad_per_mps: tilt per m/s of velocity error, when an attitude airframe flies
            a velocity or position target.
        takeoff_spool_s: NAV_TAKEOFF spools the motors up this long before climbing; the landed
            state stays ON_GROUND meanwhile (measured on SITL: TAKEOFF 3.1 s after the command,
            IN_AIR at 3 m 3.6 s later).
    """

    command_mode: Literal["attitude", "velocity"]
    params: dict[str, float] = field(default_factory=lambda: dict(ap.DEFAULT_PARAMS))
    firmware: ap.Firmware = "4.7"
    estimator_start_s: float = 3.0
    max_tilt_rad: float = math.radians(15.0)
    max_yaw_rate_radps: float = math.radians(90.0)
    land_detect_s: float = 1.5
    land_disarm_s: float = 0.5
    land_pause_s: float = 4.0
    velocity_lag_s: float = 0.3
    velocity_gain_rad_per_mps: float = 0.2
    takeoff_spool_s: float = 3.0
    attitude_ready_s: float | None = None
    prearm_check_period_s: float = 1.0
    # --- state (read by the server and by tests) ---------------------------------------------
    custom_mode: int = ap.STABILIZE
    armed: bool = False
    flight: Flight = "ground"
    position_ok: bool = True
    """Set by the server: the estimator's horizontal position is measured (no dropout)."""
    home_enu_m: np.ndarray | None = None
    takeoff_height_m: float = 0.0
    takeoff_start_s: float = -math.inf
    target_kind: TargetKind = "none"
    target: np.ndarray = field(default_factory=lambda: np.zeros(4))
    target_yaw_enu_rad: float | None = None
    target_s: float = -math.inf
    hold_enu_m: np.ndarray | None = None
    land_pause_until_s: float = -math.inf
    rtl_stage: Literal["climb", "return", "descend"] = "climb"
    ground_since_s: float = -math.inf
    landed_since_s: float = 0.0
    last_gcs_heartbeat_s: float = -math.inf
    gcs_failsafe: bool = False
    events: list[tuple[float, str]] = field(default_factory=list)
    refusals: list[RefusalRecord] = field(default_factory=list)
    refusal_counts: Counter = field(default_factory=Counter)
    statustexts: list[tuple[int, str]] = field(default_factory=list)
    """STATUSTEXT (severity, text) waiting to be sent; the server empties it."""
    prearm_bit: bool = False
    """The last periodic pre-arm result (MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS)."""
    signing_key: bytes | None = None
    """The MAVLink 2 signing key (32 bytes) set by SETUP_SIGNING; None: signing off."""
    signing_key_timestamp: int = 0
    """The timestamp stored with the key (10 µs units since 2015-01-01)."""
    _yaw_now: float = 0.0
    _on_ground: bool = True
    _t_last_s: float = -math.inf
    _dt_s: float = 0.0
    _vel_integral: np.ndarray = field(default_factory=lambda: np.zeros(2))
    _next_prearm_check_s: float = -math.inf

    # --- derived -------------------------------------------------------------------------------
    @property
    def climb_max_mps(self) -> float:
        return self.params["WPNAV_SPEED_UP"] / 100.0

    @property
    def descent_max_mps(self) -> float:
        return abs(self.params["WPNAV_SPEED_DN"]) / 100.0

    @property
    def land_complete(self) -> bool:
        """ArduCopter's ``ap.land_complete``: on the ground (and detected so)."""
        return self.flight in ("ground", "stopped")

    @property
    def phase(self) -> str:
        """Coarse phase: ``ground``, ``takeoff``, ``flying``, ``landing`` or ``stopped``."""
        if self.flight == "stopped":
            return "stopped"
        if self.flight == "ground":
            return "ground"
        if self.flight == "takeoff":
            return "takeoff"
        return "landing" if self._is_landing() else "flying"

    @phase.setter
    def phase(self, value: str) -> None:  # for tests that place the vehicle in a phase
        self.flight = {"flying": "air", "landing": "air"}.get(value, value)  # type: ignore[assignment]
        if value == "landing":
            self.custom_mode = ap.LAND

    @property
    def rejected_setpoints(self) -> int:
        """Setpoints (attitude or velocity targets) refused or ignored so far."""
        return sum(1 for r in self.refusals if r.what.startswith("SET_"))

    def estimator_ready(self, t_s: float) -> bool:
        """The estimator has a horizontal position, and it is measured (no dropout)."""
        return t_s >= self.estimator_start_s and self.position_ok

    def attitude_ready(self, t_s: float) -> bool:
        """The attitude estimate and the sensor checks pass (arming needs at least this)."""
        start = self.estimator_start_s if self.attitude_ready_s is None else self.attitude_ready_s
        return t_s >= min(start, self.estimator_start_s)

    def prearm_ok(self, t_s: float, mode: int | None = None) -> bool:
        """The pre-arm checks pass for ``mode`` (default: the current one): the SYS_STATUS bit.
        A mode that needs a position needs the estimator's (``Mode::requires_GPS``)."""
        mode = self.custom_mode if mode is None else mode
        if not self.attitude_ready(t_s):
            return False
        return mode not in ap.NEEDS_POSITION or self.estimator_ready(t_s)

    def refused(self, reason: Refusal | None = None) -> int:
        """How many inputs were refused (for ``reason``, or all)."""
        if reason is None:
            return sum(self.refusal_counts.values())
        return self.refusal_counts[reason]

    def mode_name(self) -> str:
        return ap.MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    # --- bookkeeping --------------------------------------------------------------------------
    def _refuse(self, t_s: float, what: str, reason: Refusal, detail: str = "") -> None:
        self.refusals.append(RefusalRecord(t_s, what, reason, detail))
        self.refusal_counts[reason] += 1

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))

    def _stop(self, t_s: float) -> None:
        """``mode_guided.init(true)``: level with zero climb (GUIDED_NOGPS) or hold (GUIDED)."""
        self.target_kind = "stop"
        self.target = np.zeros(4)
        self.target_yaw_enu_rad = self._yaw_now
        self.target_s = t_s

    # --- inputs -------------------------------------------------------------------------------
    def setup_signing(self, t_s: float, key: bytes, initial_timestamp: int) -> bool:
        """SETUP_SIGNING arrived (``GCS_MAVLINK::handle_setup_signing``): store the key and its
        timestamp. An all-zero key with timestamp 0 turns signing off; an all-zero key with any
        other timestamp is a key like another (measured on SITL).

        Returns:
            True when the vehicle signs from now on.
        """
        key = bytes(key)[:32].ljust(32, b"\0")
        if not any(key) and int(initial_timestamp) == 0:
            self.signing_key = None
            self.signing_key_timestamp = 0
            self._event(t_s, "signing off")
            return False
        self.signing_key = key
        self.signing_key_timestamp = int(initial_timestamp)
        self._event(t_s, "signing key set")
        return True

    def gcs_heartbeat(self, t_s: float, system_id: int | None = None) -> None:
        """A HEARTBEAT from a ground station. Only MAV_GCS_SYSID's counts for the failsafe
        (``sysid_mygcs_seen``); ``None`` means "from that station" (tests)."""
        gcs = int(self.params.get(ap.gcs_sysid_param(self.firmware), 255))
        if system_id is None or system_id == gcs:
            self.last_gcs_heartbeat_s = t_s

    def attitude_target(self, t_s: float, q_wxyz: np.ndarray, body_yaw_rate: float, thrust: float,
                        type_mask: int, yaw_now_enu_rad: float,
                        body_rates_frd: tuple[float, float, float] | None = None) -> bool:
        """A SET_ATTITUDE_TARGET arrived (``handle_message_set_attitude_target``).

        Args:
            q_wxyz: (4,) NED/FRD attitude quaternion.
            body_yaw_rate: FRD body yaw rate, rad/s (used only with all three rates).
            thrust: [0, 1], a climb rate (GUID_OPTIONS bit 3 clear) or a thrust (set).
            type_mask: ATTITUDE_TARGET_TYPEMASK.
            yaw_now_enu_rad: the vehicle's yaw now.
            body_rates_frd: (roll, pitch, yaw) rates; default (0, 0, body_yaw_rate).
        Returns:
            True when the target is taken.
        """
        what = "SET_ATTITUDE_TARGET"
        self._yaw_now = float(yaw_now_enu_rad)
        if self.flight == "stopped":
            self._refuse(t_s, what, Refusal.STOPPED)
            return False
        if self.custom_mode not in ap.GUIDED_MODES:
            self._refuse(t_s, what, Refusal.NOT_GUIDED, f"mode {self.mode_name()}")
            return False
        q = np.asarray(q_wxyz, dtype=float).reshape(4)
        ignored = type_mask & ap.ATT_IGNORE_RATES
        reason = None
        if type_mask & ap.ATT_IGNORE_THRUST:
            reason = Refusal.THRUST_IGNORED
        elif ignored not in (0, ap.ATT_IGNORE_RATES):
            reason = Refusal.PARTIAL_BODY_RATES
        elif type_mask & ap.ATT_IGNORE_ATTITUDE and ignored:
            reason = Refusal.ATTITUDE_IGNORED
        elif not (np.all(np.isfinite(q)) and math.isfinite(thrust) and math.isfinite(body_yaw_rate)):
            reason = Refusal.NOT_FINITE
        elif not type_mask & ap.ATT_IGNORE_ATTITUDE and abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
            reason = Refusal.NON_UNIT_QUATERNION
        if reason is not None:
            self._refuse(t_s, what, reason, f"type_mask {type_mask}")
            self._stop(t_s)
            return False
        if type_mask & ap.ATT_IGNORE_ATTITUDE:
            tilt_fwd = tilt_left = 0.0
            yaw_ned = frames.yaw_enu_to_ned(self._yaw_now)
        else:
            roll, pitch, yaw_ned = (float(a) for a in frames.euler_from_quat_wxyz(q))
            tilt_fwd, tilt_left = -pitch, -roll
        if self.params.get("GUID_OPTIONS", 0.0) and int(self.params["GUID_OPTIONS"]) & 8:
            climb = 0.0  # thrust as thrust: a hover throttle the virtual airframe does not model
        else:
            climb = self._climb_rate_from_thrust(thrust)
        if ignored:  # no rates: the yaw is the quaternion's
            self.target_yaw_enu_rad = float(frames.yaw_ned_to_enu(yaw_ned))
            yaw_rate = math.nan
        else:
            rates = body_rates_frd if body_rates_frd is not None else (0.0, 0.0, body_yaw_rate)
            self.target_yaw_enu_rad = None
            yaw_rate = -float(rates[2])
        self.target_kind = "angle"
        self.target = np.array([tilt_fwd, tilt_left, climb, yaw_rate])
        self.target_s = t_s
        if self.armed and self.flight == "ground" and climb > 0.0:
            self.flight = "air"  # "interpret positive climb rate or thrust as triggering take-off"
            self._event(t_s, "take-off (climb rate > 0)")
        return True

    def velocity_target(self, t_s: float, frame: int, type_mask: int, vx: float, vy: float,
                        vz: float, yaw_rate: float, yaw: float = math.nan) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED arrived (NED fields).

        Returns:
            True when the setpoint is flown.
        """
        what = "SET_POSITION_TARGET_LOCAL_NED"
        if self.flight == "stopped":
            self._refuse(t_s, what, Refusal.STOPPED)
            return False
        if self.custom_mode not in ap.GUIDED_MODES:
            self._refuse(t_s, what, Refusal.NOT_GUIDED, f"mode {self.mode_name()}")
            return False
        if frame not in ap.GUIDED_FRAMES:
            self._refuse(t_s, what, Refusal.BAD_FRAME, f"frame {frame}")
            self._stop(t_s)
            return False
        if self.custom_mode == ap.GUIDED_NOGPS:
            self._refuse(t_s, what, Refusal.VELOCITY_IN_GUIDED_NOGPS)
            return False
        pos_used = (type_mask & ap.POS_IGNORE_POSITION) != ap.POS_IGNORE_POSITION
        vel_used = (type_mask & ap.POS_IGNORE_VELOCITY) != ap.POS_IGNORE_VELOCITY
        if pos_used:
            self._refuse(t_s, what, Refusal.POSITION_TARGET, f"type_mask {type_mask}")
            return False
        if not vel_used:
            self._refuse(t_s, what, Refusal.NO_VELOCITY, f"type_mask {type_mask}")
            return False
        v_ned = np.array([0.0 if type_mask & 8 else vx, 0.0 if type_mask & 16 else vy,
                          0.0 if type_mask & 32 else vz])
        rate = 0.0 if type_mask & ap.POS_IGNORE_YAW_RATE else float(yaw_rate)
        if not (np.all(np.isfinite(v_ned)) and math.isfinite(rate)):
            self._refuse(t_s, what, Refusal.NOT_FINITE)
            self._stop(t_s)
            return False
        if self.land_complete or (self.flight == "takeoff" and (self._on_ground or self._spooling())):
            self._refuse(t_s, what, Refusal.LANDED)
            return False
        v_enu = frames.ned_to_enu(v_ned)
        if frame in (ap.MAV_FRAME_BODY_NED, ap.MAV_FRAME_BODY_OFFSET_NED):
            c, s = math.cos(self._yaw_now), math.sin(self._yaw_now)
            v_enu = np.array([c * v_enu[0] - s * v_enu[1], s * v_enu[0] + c * v_enu[1], v_enu[2]])
        if type_mask & ap.POS_IGNORE_YAW_RATE and not type_mask & ap.POS_IGNORE_YAW and math.isfinite(yaw):
            self.target_yaw_enu_rad = float(frames.yaw_ned_to_enu(yaw))
            rate = math.nan
        else:
            self.target_yaw_enu_rad = None
            rate = -rate
        if self.flight == "takeoff":
            self.flight = "air"
            self._event(t_s, "take-off ended by a velocity setpoint")
        self.target_kind = "velocity"
        self.target = np.array([v_enu[0], v_enu[1], v_enu[2], rate])
        self.target_s = t_s
        return True

    def command_long(self, t_s: float, command: int, p: tuple[float, ...], on_ground: bool) -> int:
        """COMMAND_LONG (arm/disarm, take-off, land, set mode) → MAV_RESULT.

        SET_MESSAGE_INTERVAL and REQUEST_MESSAGE are the server's (it owns the streams); they
        return UNSUPPORTED here.
        """
        what = f"COMMAND_LONG {command}"
        p = tuple(p) + (0.0,) * (7 - len(p))
        if self.flight == "stopped" and command != ap.MAV_CMD_COMPONENT_ARM_DISARM:
            self._refuse(t_s, what, Refusal.STOPPED)
            return ap.MAV_RESULT_DENIED
        if command == ap.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(t_s, what, p)
        if command == ap.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._refuse(t_s, what, Refusal.NO_CUSTOM_MODE_FLAG, f"param1 {p[0]}")
                return ap.MAV_RESULT_DENIED
            return ap.MAV_RESULT_ACCEPTED if self.set_mode(t_s, int(round(p[1])), what) \
                else ap.MAV_RESULT_FAILED
        if command == ap.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(t_s, what, p[6])
        if command == ap.MAV_CMD_NAV_LAND:
            return ap.MAV_RESULT_ACCEPTED if self.set_mode(t_s, ap.LAND, what) else ap.MAV_RESULT_FAILED
        self._refuse(t_s, what, Refusal.UNSUPPORTED_COMMAND)
        return ap.MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, t_s: float, what: str, p: tuple[float, ...]) -> int:
        if p[0] >= 0.5:  # arm
            if self.flight == "stopped":
                self._refuse(t_s, what, Refusal.STOPPED)
                return ap.MAV_RESULT_FAILED
            if self.armed:
                return ap.MAV_RESULT_ACCEPTED
            forced = abs(p[1] - ap.FORCE_ARM_MAGIC) < 0.5
            if not forced and not self.prearm_ok(t_s):
                text = ("Arm: Need Position Estimate" if self.attitude_ready(t_s)
                        else "Arm: AHRS: EKF3 still initialising")  # SITL's words
                self._text(ap.MAV_SEVERITY_CRITICAL, text)
                self._refuse(t_s, what, Refusal.ESTIMATOR_NOT_READY, text)
                return ap.MAV_RESULT_FAILED
            if not forced and self.custom_mode not in ap.ARMABLE:
                text = f"Arm: {self.mode_name()} mode not armable"  # as SITL says it
                self._text(ap.MAV_SEVERITY_CRITICAL, text)
                self._refuse(t_s, what, Refusal.MODE_NOT_ARMABLE, text)
                return ap.MAV_RESULT_FAILED
            self.armed = True
            self._text(ap.MAV_SEVERITY_INFO, "Arming motors")
            self.flight = "ground"
            self.landed_since_s = t_s
            self.home_enu_m = None  # set at the next step, where the vehicle is
            self.gcs_failsafe = False
            self._event(t_s, "armed")
            return ap.MAV_RESULT_ACCEPTED
        if abs(p[1] - ap.FORCE_DISARM_MAGIC) < 0.5:
            self.armed = False
            self.flight = "stopped"
            self._event(t_s, "emergency stop")
            return ap.MAV_RESULT_ACCEPTED
        if not self.armed:
            return ap.MAV_RESULT_ACCEPTED
        if not self.land_complete:
            self._refuse(t_s, what, Refusal.DISARM_IN_AIR)
            return ap.MAV_RESULT_FAILED
        self._disarm(t_s, "disarmed")
        return ap.MAV_RESULT_ACCEPTED

    def _disarm(self, t_s: float, why: str) -> None:
        self.armed = False
        self._text(ap.MAV_SEVERITY_INFO, "Disarming motors")
        self.flight = "ground"
        self.target_kind = "none"
        self._event(t_s, why)

    def set_mode(self, t_s: float, mode: int, what: str = "set_mode") -> bool:
        """Enter ``mode`` as ArduCopter's ``set_mode`` does; False when it refuses."""
        if mode not in ap.MODE_NAMES or mode == ap.AUTO:
            self._text(ap.MAV_SEVERITY_WARNING, f"No such mode {mode}")  # SITL's words
            self._refuse(t_s, what, Refusal.UNKNOWN_MODE, f"mode {mode}")
            return False
        # Copter::set_mode: disarmed, any mode may be entered (the arming checks judge it later)
        if mode in ap.NEEDS_POSITION and self.armed and not self.estimator_ready(t_s):
            text = f"Mode change to {ap.MODE_NAMES[mode]} failed: requires position"
            self._text(ap.MAV_SEVERITY_WARNING, text)
            self._refuse(t_s, what, Refusal.ESTIMATOR_NOT_READY, text)
            return False
        if mode == self.custom_mode:
            return True
        self.custom_mode = mode
        self._event(t_s, f"mode {ap.MODE_NAMES[mode]}")
        self.target_kind = "none"
        self.target_yaw_enu_rad = self._yaw_now
        self.target_s = t_s
        self.hold_enu_m = None
        self.land_pause_until_s = -math.inf
        self.rtl_stage = "climb"
        if self.flight == "takeoff":
            self.flight = "air"
        return True

    def _takeoff(self, t_s: float, what: str, height_m: float) -> int:
        if not self.armed:
            self._refuse(t_s, what, Refusal.DISARMED)
            return ap.MAV_RESULT_FAILED
        if self.custom_mode not in ap.GUIDED_MODES:
            self._refuse(t_s, what, Refusal.TAKEOFF_NOT_GUIDED, f"mode {self.mode_name()}")
            return ap.MAV_RESULT_FAILED
        if not self.land_complete:
            self._refuse(t_s, what, Refusal.TAKEOFF_IN_AIR)
            return ap.MAV_RESULT_FAILED
        if not (math.isfinite(height_m) and height_m > 0):
            self._refuse(t_s, what, Refusal.TAKEOFF_BAD_ALTITUDE, f"altitude {height_m}")
            return ap.MAV_RESULT_FAILED
        if self.custom_mode == ap.GUIDED_NOGPS:
            # ACKed ACCEPTED (measured on SITL), but ModeGuidedNoGPS::run runs only the angle
            # controller: nothing happens until an attitude target climbs
            self._event(t_s, f"take-off to {height_m:.2f} m accepted, not flown in GUIDED_NOGPS")
            return ap.MAV_RESULT_ACCEPTED
        self.takeoff_height_m = float(height_m)
        self.takeoff_start_s = t_s
        self.flight = "takeoff"
        self.target_kind = "none"
        self._event(t_s, f"take-off to {height_m:.2f} m")
        return ap.MAV_RESULT_ACCEPTED

    # --- time passes --------------------------------------------------------------------------
    def sim_command(self, t_s: float, height_m: float, velocity_enu_mps: np.ndarray,
                    yaw_enu_rad: float, on_ground: bool,
                    position_enu_m: np.ndarray | None = None) -> np.ndarray:
        """Advance the firmware's timers to ``t_s`` and say what the airframe flies.

        Args:
            height_m: the vehicle's height estimate (ENU z).
            velocity_enu_mps: (3,) its velocity estimate.
            yaw_enu_rad: its yaw.
            on_ground: resting on the ground.
            position_enu_m: (3,) its position estimate (default: (0, 0, height)).
        Returns:
            (4,) command in the airframe's command mode (ENU/FLU).
        """
        p = (np.array([0.0, 0.0, height_m]) if position_enu_m is None
             else np.asarray(position_enu_m, dtype=float).reshape(3))
        v = np.asarray(velocity_enu_mps, dtype=float).reshape(3)
        self._yaw_now = float(yaw_enu_rad)
        self._on_ground = bool(on_ground)
        self._dt_s = min(0.1, max(0.0, t_s - self._t_last_s)) if math.isfinite(self._t_last_s) else 0.0
        self._t_last_s = t_s
        if on_ground:
            self._vel_integral = np.zeros(2)
        if self.armed and self.home_enu_m is None:
            self.home_enu_m = p.copy()
        self._land_detector(t_s, on_ground)
        self._prearm_checks(t_s)
        if (self.armed and self.flight == "ground" and self.target_kind == "angle"
                and self.custom_mode in ap.GUIDED_MODES and self.target[2] > 0.0
                and t_s - self.target_s <= self.params.get("GUID_TIMEOUT", 3.0)):
            self.flight = "air"  # angle_control_run: a positive climb rate takes off
            self._event(t_s, "take-off (climb rate > 0)")
        self._auto_disarm(t_s)
        self._failsafe(t_s)
        if not self.armed or self.flight in ("ground", "stopped"):
            return np.array([0.0, 0.0, -1.0, 0.0])
        return self._fly(t_s, p, v)

    def _prearm_checks(self, t_s: float) -> None:
        """``AP_Arming::update``: the periodic checks behind the SYS_STATUS bit."""
        if t_s >= self._next_prearm_check_s:
            self.prearm_bit = self.prearm_ok(t_s)
            self._next_prearm_check_s = t_s + self.prearm_check_period_s

    def _land_detector(self, t_s: float, on_ground: bool) -> None:
        if self.flight == "stopped":
            return
        if not self.armed:
            self.flight = "ground"
        if self.flight != "air" or not on_ground:
            self.ground_since_s = -math.inf
            return
        if not math.isfinite(self.ground_since_s):
            self.ground_since_s = t_s
        if t_s - self.ground_since_s >= self.land_detect_s - 1e-9:
            self.flight = "ground"
            self.landed_since_s = t_s
            self.target_kind = "none"
            self._event(t_s, "landed")


    def _auto_disarm(self, t_s: float) -> None:
        if not self.armed or self.flight != "ground":
            return
        if self.custom_mode in (ap.LAND, ap.RTL, ap.SMART_RTL):
            # ModeLand::run: landed and the motors spooled down to idle → disarm
            if t_s - self.landed_since_s >= self.land_disarm_s - 1e-9:
                self._disarm(t_s, "landed, disarmed")
            return
        delay = self.params.get("DISARM_DELAY", 10.0)
        if delay <= 0:
            return
        if t_s - self.landed_since_s >= delay - 1e-9:
            self._disarm(t_s, "auto disarm (DISARM_DELAY)")

    def _failsafe(self, t_s: float) -> None:
        enable = int(self.params.get("FS_GCS_ENABLE", 0.0))
        if enable == 0 or not math.isfinite(self.last_gcs_heartbeat_s):
            return
        if t_s - self.last_gcs_heartbeat_s <= self.params.get("FS_GCS_TIMEOUT", 5.0):
            if self.gcs_failsafe:
                self.gcs_failsafe = False
                self._text(ap.MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")
                self._event(t_s, "GCS failsafe cleared")
            return
        if self.gcs_failsafe or not self.armed:
            return
        self.gcs_failsafe = True
        self._text(ap.MAV_SEVERITY_WARNING, "GCS Failsafe")
        if self.land_complete:
            self._disarm(t_s, "GCS failsafe: disarmed on the ground")
            return
        options = int(self.params.get("FS_OPTIONS", 0.0))
        if self.custom_mode == ap.LAND and options & 8:
            self._event(t_s, "GCS failsafe: landing continues")
            return
        if options & 16 and self.custom_mode not in ap.AUTOPILOT_MODES:
            self._event(t_s, f"GCS failsafe: none (pilot-controlled {self.mode_name()})")
            return
        action = {1: ap.RTL, 2: ap.RTL, 3: ap.SMART_RTL, 4: ap.SMART_RTL, 5: ap.LAND, 6: ap.RTL,
                  7: ap.BRAKE}.get(enable, ap.RTL)
        if action == ap.LAND:
            self._land_with_pause(t_s, "GCS failsafe")
        elif not self.set_mode(t_s, action, "GCS failsafe"):
            self._land_with_pause(t_s, "GCS failsafe")
        else:
            self._event(t_s, f"GCS failsafe: {ap.MODE_NAMES[action]}")

    def _land_with_pause(self, t_s: float, why: str) -> None:
        if self.custom_mode != ap.LAND:
            self.set_mode(t_s, ap.LAND, why)
            self.land_pause_until_s = t_s + self.land_pause_s
        self._event(t_s, f"{why}: LAND")

    def _spooling(self) -> bool:
        return self.flight == "takeoff" and self._t_last_s - self.takeoff_start_s < self.takeoff_spool_s

    def _is_landing(self) -> bool:
        return (self.custom_mode == ap.LAND
                or (self.custom_mode in (ap.RTL, ap.SMART_RTL) and self.rtl_stage == "descend"))

    def landed_state(self, on_ground: bool | None = None) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE (``Copter::update_landed_state``… order:
        landed, landing, taking off, in the air)."""
        if self.land_complete or self._spooling():
            return ap.LANDED_ON_GROUND
        if self._is_landing():
            return ap.LANDED_LANDING
        if self.flight == "takeoff":
            return ap.LANDED_TAKEOFF
        return ap.LANDED_IN_AIR

    # --- flying -------------------------------------------------------------------------------
    def _fly(self, t_s: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        mode = self.custom_mode
        home = self.home_enu_m if self.home_enu_m is not None else p
        if self.flight == "takeoff":
            target_z = float(home[2]) + self.takeoff_height_m
            if t_s - self.takeoff_start_s < self.takeoff_spool_s:
                return np.array([0.0, 0.0, -1.0, 0.0])  # spooling up on the ground
            if p[2] >= target_z - 0.1:
                self.flight = "air"
                self.hold_enu_m = np.array([p[0], p[1], target_z])
                self._event(t_s, "take-off complete")
            else:
                xy = self.hold_enu_m if self.hold_enu_m is not None else p
                self.hold_enu_m = np.array([xy[0], xy[1], target_z])
                return self._to_point(self.hold_enu_m, p, v, climb_max=self.climb_max_mps)
        if mode in ap.GUIDED_MODES:
            return self._guided(t_s, p, v)
        if mode == ap.LAND:
            return self._land(t_s, p, v)
        if mode in (ap.RTL, ap.SMART_RTL):
            return self._rtl(t_s, p, v, home)
        if mode in (ap.LOITER, ap.BRAKE):
            if self.hold_enu_m is None:
                self.hold_enu_m = p.copy()
            return self._to_point(self.hold_enu_m, p, v)
        return self._attitude(0.0, 0.0, 0.0, self._yaw_rate_to(self._yaw_hold()), v)  # ALT_HOLD, STABILIZE

    def _guided(self, t_s: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        fresh = t_s - self.target_s <= self.params.get("GUID_TIMEOUT", 3.0)
        kind = self.target_kind
        if kind == "velocity" and fresh:
            self.hold_enu_m = None
            u = self.target
            rate = u[3] if math.isfinite(u[3]) else self._yaw_rate_to(self._yaw_hold())
            return self._velocity(u[:3], rate, v)
        if kind == "angle" and fresh:
            self.hold_enu_m = None
            u = self.target
            rate = u[3] if math.isfinite(u[3]) else self._yaw_rate_to(self._yaw_hold())
            return self._attitude(u[0], u[1], u[2], rate, v)
        if self.custom_mode == ap.GUIDED_NOGPS or kind == "angle":
            # the angle target lapsed (or was stopped): level, zero climb, keep the yaw; coasts
            return self._attitude(0.0, 0.0, 0.0, self._yaw_rate_to(self._yaw_hold()), v)
        if kind == "velocity":  # the velocity setpoint lapsed: stop
            return self._velocity(np.zeros(3), self._yaw_rate_to(self._yaw_hold()), v)
        if self.hold_enu_m is None:  # GUIDED entered in the air, or stopped: hold here
            self.hold_enu_m = p.copy()
        return self._to_point(self.hold_enu_m, p, v)

    def _land(self, t_s: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        if self.hold_enu_m is None:
            self.hold_enu_m = p.copy()
        if t_s < self.land_pause_until_s:
            return self._to_point(self.hold_enu_m, p, v)
        home_z = float(self.home_enu_m[2]) if self.home_enu_m is not None else 0.0
        high = p[2] - home_z > self.params.get("LAND_ALT_LOW", 1000.0) / 100.0
        speed_cms = (self.params.get("LAND_SPEED_HIGH", 0.0) or self.params["WPNAV_SPEED_DN"]) \
            if high else self.params.get("LAND_SPEED", 50.0)
        vz = -min(abs(speed_cms) / 100.0, self.descent_max_mps)
        target = np.array([self.hold_enu_m[0], self.hold_enu_m[1], p[2]])
        return self._to_point(target, p, v, vz_override=vz)

    def _rtl(self, t_s: float, p: np.ndarray, v: np.ndarray, home: np.ndarray) -> np.ndarray:
        rtl_z = float(home[2]) + self.params.get("RTL_ALT", 1500.0) / 100.0
        if self.hold_enu_m is None:
            self.hold_enu_m = np.array([p[0], p[1], max(p[2], rtl_z)])
        if self.rtl_stage == "climb":
            if p[2] >= self.hold_enu_m[2] - 0.2:
                self.rtl_stage = "return"
                self.hold_enu_m = np.array([home[0], home[1], self.hold_enu_m[2]])
            return self._to_point(self.hold_enu_m, p, v, climb_max=self.climb_max_mps)
        if self.rtl_stage == "return":
            if float(np.hypot(*(p[:2] - home[:2]))) < 0.5:
                self.rtl_stage = "descend"
            speed = (self.params.get("RTL_SPEED", 0.0) or self.params.get("WPNAV_SPEED", 1000.0)) / 100.0
            return self._to_point(self.hold_enu_m, p, v, speed_max=speed)
        target = np.array([home[0], home[1], p[2]])
        return self._to_point(target, p, v, vz_override=-min(self.params.get("LAND_SPEED", 50.0) / 100.0,
                                                             self.descent_max_mps))

    # --- the vehicle's own controllers → the airframe's command ----------------------------------
    def _yaw_hold(self) -> float:
        if self.target_yaw_enu_rad is None:
            self.target_yaw_enu_rad = self._yaw_now
        return self.target_yaw_enu_rad

    def _yaw_rate_to(self, yaw_target: float) -> float:
        err = float(frames.wrap_angle(yaw_target - self._yaw_now))
        return float(np.clip(2.0 * err, -self.max_yaw_rate_radps, self.max_yaw_rate_radps))

    def _to_point(self, target: np.ndarray, p: np.ndarray, v: np.ndarray,
                  climb_max: float | None = None, speed_max: float = 2.0,
                  vz_override: float | None = None) -> np.ndarray:
        """Position control: a velocity toward ``target`` (P gain 1/s), limited."""
        err = target - p
        vh = 1.0 * err[:2]
        n = float(np.linalg.norm(vh))
        if n > speed_max:
            vh *= speed_max / n
        up = climb_max if climb_max is not None else self.climb_max_mps
        vz = float(np.clip(1.5 * err[2], -self.descent_max_mps, up)) if vz_override is None else vz_override
        if climb_max is not None and err[2] > 0.05:
            vz = max(vz, min(0.3, up))
        return self._velocity(np.array([vh[0], vh[1], vz]), self._yaw_rate_to(self._yaw_hold()), v)

    def _velocity(self, v_des: np.ndarray, yaw_rate: float, v: np.ndarray) -> np.ndarray:
        """A world velocity target → the airframe's command."""
        if self.command_mode == "velocity":
            return np.array([v_des[0], v_des[1], v_des[2], yaw_rate])
        c, s = math.cos(self._yaw_now), math.sin(self._yaw_now)
        dv = v_des[:2] - v[:2]
        dv_body = np.array([c * dv[0] + s * dv[1], -s * dv[0] + c * dv[1]])
        # PI on the velocity error (the integral holds the tilt that balances drag)
        limit = self.max_tilt_rad / self.velocity_gain_rad_per_mps
        self._vel_integral = np.clip(self._vel_integral + dv_body * self._dt_s, -limit, limit)
        tilt = np.clip(self.velocity_gain_rad_per_mps * (dv_body + self._vel_integral),
                       -self.max_tilt_rad, self.max_tilt_rad)
        return np.array([tilt[0], tilt[1], v_des[2], yaw_rate])

    def _attitude(self, tilt_fwd: float, tilt_left: float, vz: float, yaw_rate: float,
                  v: np.ndarray) -> np.ndarray:
        """An attitude target → the airframe's command."""
        vz = float(np.clip(vz, -self.descent_max_mps, self.climb_max_mps))
        if self.command_mode == "attitude":
            return np.array([tilt_fwd, tilt_left, vz, yaw_rate])
        c, s = math.cos(self._yaw_now), math.sin(self._yaw_now)
        a_body = G_MPS2 * np.tan(np.array([tilt_fwd, tilt_left]))
        a = np.array([c * a_body[0] - s * a_body[1], s * a_body[0] + c * a_body[1]])
        vh = v[:2] + a * self.velocity_lag_s
        return np.array([vh[0], vh[1], vz, yaw_rate])

    def _climb_rate_from_thrust(self, thrust: float) -> float:
        t = min(1.0, max(0.0, float(thrust)))
        if t >= 0.5:
            return (t - 0.5) * 2.0 * self.climb_max_mps
        return (t - 0.5) * 2.0 * self.descent_max_mps
