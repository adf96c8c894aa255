"""What the virtual drones copy from ArduCopter 4.7: mode numbers, MAVLink numbers, parameters.

Pure data, no behaviour. Each number names its source: ArduPilot's source at the SITL commit
(``../shared/sitl/README.md``: master of 2025-10-24, ArduCopter 4.7-dev), the MAVLink common /
ardupilotmega XML, or a measurement on that SITL binary ("measured").

The virtual autopilot keeps its own copies of these numbers on purpose. It does not import the
ground station's codec, so a wrong constant there is not mirrored here and tests can catch it.
"""

from __future__ import annotations

from enum import Enum
from typing import Literal

Firmware = Literal["4.7", "4.6"]
"""Firmware generations the virtual drones can imitate. 4.7 is the target (the SITL binary). 4.6
differs only in the names of two parameters (SYSID_THISMAV, SYSID_MYGCS) and the version number."""

# --- ArduCopter flight modes (ArduCopter/mode.h, Mode::Number) -----------------------------------
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL = 0, 2, 3, 4, 5, 6
LAND, BRAKE, GUIDED_NOGPS, SMART_RTL = 9, 17, 20, 21
MODE_NAMES: dict[int, str] = {
    STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", AUTO: "AUTO", GUIDED: "GUIDED",
    LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE", GUIDED_NOGPS: "GUIDED_NOGPS",
    SMART_RTL: "SMART_RTL",
}
"""The modes a virtual drone can be in. DO_SET_MODE with any other number fails. AUTO is listed
because ArduCopter has it, but the virtual drone has no mission, so switching to AUTO fails too."""

GUIDED_MODES = (GUIDED, GUIDED_NOGPS)
"""Modes that take SET_ATTITUDE_TARGET (both) and SET_POSITION_TARGET_LOCAL_NED (GUIDED only:
GUIDED_NOGPS runs only the angle controller, ``ModeGuidedNoGPS::run``)."""

NEEDS_POSITION = (GUIDED, LOITER, RTL, BRAKE, SMART_RTL, AUTO)
"""Modes ArduCopter refuses to enter without a position estimate (``Mode::requires_GPS``) —
while armed; disarmed, any mode is accepted (measured: GUIDED before the EKF had a position)."""

ARMABLE = (STABILIZE, ALT_HOLD, GUIDED, LOITER, GUIDED_NOGPS)
"""Modes a ground station may arm in (``Mode::allows_arming``): never LAND, RTL, BRAKE, SMART_RTL;
AUTO only with AUTO_OPTIONS bit 0, which the virtual drone does not model."""

AUTOPILOT_MODES = (AUTO, GUIDED, RTL, LAND, BRAKE, GUIDED_NOGPS, SMART_RTL)
"""``Mode::is_autopilot()`` true. With FS_OPTIONS bit 4 (the default) the GCS failsafe does
nothing in the other, pilot-controlled modes (STABILIZE, ALT_HOLD, LOITER)."""

# --- MAVLink numbers (common.xml) --------------------------------------------------------------
MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_SET_MODE = 21, 22, 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE = 511, 512
FORCE_DISARM_MAGIC = 21196.0
"""param2 of ARM_DISARM that disarms in flight (motors stop at once)."""
FORCE_ARM_MAGIC = 2989.0
"""param2 of ARM_DISARM that arms without the pre-arm checks."""

MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_QUADROTOR, MAV_TYPE_GCS = 2, 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_STATE_BOOT, MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 1, 3, 4, 5
BOOT_S = 2.0
"""HEARTBEAT system_status is BOOT this long after boot ("ArduPilot Ready" at 2.1 s, measured)."""
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 2, 4, 6

LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED = 1, 7
MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED = 8, 9
GUIDED_FRAMES = (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED, MAV_FRAME_BODY_NED,
                 MAV_FRAME_BODY_OFFSET_NED)
"""Frames ArduCopter takes in SET_POSITION_TARGET_LOCAL_NED; any other stops the vehicle."""

# ATTITUDE_TARGET_TYPEMASK / POSITION_TARGET_TYPEMASK
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_IGNORE_THRUST, ATT_IGNORE_ATTITUDE = 64, 128
ATT_IGNORE_RATES = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_IGNORE_YAW_RATE
POS_IGNORE_POSITION = 1 | 2 | 4
POS_IGNORE_VELOCITY = 8 | 16 | 32
POS_IGNORE_ACCEL = 64 | 128 | 256
POS_IGNORE_YAW, POS_IGNORE_YAW_RATE = 1024, 2048

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR)
SENSOR_3D_GYRO, SENSOR_3D_ACCEL, SENSOR_3D_MAG, SENSOR_ABS_PRESSURE, SENSOR_GPS = 1, 2, 4, 8, 32
SENSOR_AHRS = 1 << 21
SENSOR_PREARM_CHECK = 1 << 28
"""MAV_SYS_STATUS_PREARM_CHECK: set in ``onboard_control_sensors_health`` when pre-arm passes."""
SENSORS_PRESENT = (SENSOR_3D_GYRO | SENSOR_3D_ACCEL | SENSOR_3D_MAG | SENSOR_ABS_PRESSURE
                   | SENSOR_GPS | SENSOR_AHRS | SENSOR_PREARM_CHECK)

# EKF_STATUS_REPORT flags (ardupilotmega.xml EKF_STATUS_FLAGS)
EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT = 1, 2, 4
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS, EKF_POS_VERT_AGL = 8, 16, 32, 64
EKF_CONST_POS_MODE, EKF_PRED_POS_HORIZ_REL, EKF_PRED_POS_HORIZ_ABS = 128, 256, 512
EKF_FLAGS_HEALTHY = 0b11_0011_1111
"""831 = attitude, velocity (horizontal, vertical), position (horizontal relative and absolute,
vertical absolute) and the predicted horizontal positions: what SITL reports once EKF3 uses GPS
(measured)."""
EKF_FLAGS_WAITING = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT | EKF_POS_VERT_ABS
                     | EKF_CONST_POS_MODE)
"""167: before the estimator has a horizontal position (constant-position mode), from a few
seconds after boot until EKF3 uses GPS (measured on SITL)."""
EKF_FLAGS_DEAD_RECKONING = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT
                            | EKF_POS_VERT_ABS | EKF_PRED_POS_HORIZ_REL)
"""A positioning dropout: the horizontal position is predicted, not measured."""

# --- messages a virtual drone can stream or send on request (MAVLink message ids) -----------------
MSG_HEARTBEAT, MSG_SYS_STATUS, MSG_ATTITUDE = 0, 1, 30
MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT, MSG_GPS_GLOBAL_ORIGIN = 32, 33, 49
MSG_BATTERY_STATUS, MSG_AUTOPILOT_VERSION, MSG_EKF_STATUS_REPORT = 147, 148, 193
MSG_HOME_POSITION, MSG_EXTENDED_SYS_STATE = 242, 245
MSG_RADIO_STATUS, MSG_RADIO, MSG_SETUP_SIGNING = 109, 166, 256
STREAMABLE = (MSG_HEARTBEAT, MSG_SYS_STATUS, MSG_ATTITUDE, MSG_LOCAL_POSITION_NED,
              MSG_GLOBAL_POSITION_INT, MSG_GPS_GLOBAL_ORIGIN, MSG_BATTERY_STATUS,
              MSG_EKF_STATUS_REPORT, MSG_HOME_POSITION, MSG_EXTENDED_SYS_STATE)
"""SET_MESSAGE_INTERVAL accepts these; any other id is DENIED."""
REQUESTABLE = STREAMABLE + (MSG_AUTOPILOT_VERSION,)
"""REQUEST_MESSAGE accepts these; any other id is DENIED."""
DEFAULT_INTERVAL_S = 0.25
"""SET_MESSAGE_INTERVAL with interval 0 ("default rate"): chosen, 4 Hz."""

# --- MAVLink 2 signing (libraries/GCS_MAVLink/GCS_Signing.cpp, measured on SITL) --------------
SIGNING_CHANNEL_TRUSTED = 0
"""The channel (serial port) that accepts unsigned frames even with a key set: SERIAL0, taken
to be USB (``accept_unsigned_callback``). Each channel signs with its number as link id
(measured: 0, 1, 2 on SERIAL0, 1, 2)."""
SIGNING_CHANNEL_FLIGHT = 1
"""The channel of the flight link (SERIAL1)."""
UNSIGNED_ACCEPTED = (MSG_RADIO_STATUS, MSG_RADIO)
"""What every channel accepts unsigned once a key is set: radio modems inject these."""
SIGNING_LOAD_AHEAD = 60 * 100 * 1000
"""``load_signing_key``: the signing timestamp starts one minute past the stored one (10 µs
units), so a reconnect cannot replay (measured: signed frames 58 s ahead of the wall clock just
after SETUP_SIGNING)."""
SIGNING_NEW_STREAM_LAG = 6000 * 1000
"""A new stream (link id, system, component) is refused when its timestamp is more than a minute
behind the vehicle's (``mavlink_signature_check``)."""
SIGNING_EPOCH_UNIX_S = 1420070400
"""2015-01-01: the origin of signing timestamps. With a GPS fix the vehicle raises its
timestamp to the GPS time in whole seconds (``update_signing_timestamp``; measured: +300000
per 3 s)."""

# --- AUTOPILOT_VERSION ----------------------------------------------------------------------
CAP_PARAM_FLOAT, CAP_MISSION_INT, CAP_COMMAND_INT = 2, 4, 8
CAP_SET_ATTITUDE_TARGET, CAP_SET_POSITION_TARGET_LOCAL_NED = 128, 256
CAP_SET_POSITION_TARGET_GLOBAL_INT, CAP_FLIGHT_TERMINATION = 512, 4096
CAP_MAVLINK2, CAP_COMPASS_CALIBRATION = 8192, 16384
CAPABILITIES = 64495
"""What SITL's AUTOPILOT_VERSION says (measured): bits 0-3, 5-9, 11-15, among them MAVLINK2,
SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and COMMAND_INT."""
FLIGHT_SW_VERSION: dict[str, int] = {"4.7": 0x04070000, "4.6": 0x040603FF}
"""(major << 24) | (minor << 16) | (patch << 8) | type, FIRMWARE_VERSION_TYPE 0 = DEV (4.7.0-dev,
measured on SITL) or 255 = OFFICIAL (4.6.3)."""

# --- parameters ------------------------------------------------------------------------------
DEFAULT_PARAMS: dict[str, float] = {
    # AP_Vehicle / GCS (libraries/GCS_MAVLink/GCS.cpp, renamed from SYSID_* in Mar 2025)
    "MAV_SYSID": 1.0,
    "MAV_GCS_SYSID": 255.0,
    # AC_WPNav.h: WPNAV_WP_SPEED_UP_CMS 250, WPNAV_WP_SPEED_DOWN_CMS 150 (measured on SITL too)
    "WPNAV_SPEED": 1000.0,
    "WPNAV_SPEED_UP": 250.0,
    "WPNAV_SPEED_DN": 150.0,
    # ArduCopter/Parameters.cpp
    "FS_GCS_ENABLE": 0.0,       # FS_GCS_DISABLED
    "FS_GCS_TIMEOUT": 5.0,      # s
    "FS_OPTIONS": 16.0,         # GCS_CONTINUE_IF_PILOT_CONTROL
    "FS_THR_ENABLE": 1.0,       # FS_THR_ENABLED_ALWAYS_RTL (also in SITL's copter.parm)
    "FS_EKF_ACTION": 1.0,       # land if the mode needs a position
    "GUID_TIMEOUT": 3.0,        # s
    "GUID_OPTIONS": 0.0,        # bit 3 clear: SET_ATTITUDE_TARGET thrust is a climb rate
    "DISARM_DELAY": 10.0,       # s, AUTO_DISARMING_DELAY
    "LAND_SPEED": 50.0,         # cm/s
    "LAND_SPEED_HIGH": 0.0,     # cm/s, 0 = WPNAV_SPEED_DN
    "LAND_ALT_LOW": 1000.0,     # cm
    "RTL_ALT": 1500.0,          # cm
    "RTL_ALT_FINAL": 0.0,       # cm, 0 = land
    "RTL_SPEED": 0.0,           # cm/s, 0 = WPNAV_SPEED
    "RTL_LOIT_TIME": 5000.0,    # ms
    "PILOT_TKOFF_ALT": 0.0,     # cm
    # libraries/AC_Fence/AC_Fence.cpp
    "FENCE_ENABLE": 0.0,
    "FENCE_ACTION": 1.0,        # RTL or land
    "FENCE_TYPE": 7.0,          # max altitude, circle, polygon
    "FENCE_ALT_MAX": 100.0,     # m
    "FENCE_RADIUS": 150.0,      # m (SITL's copter.parm; the library default is 300)
    # libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp
    "BATT_MONITOR": 4.0,        # analog voltage and current (SITL's copter.parm)
    "BATT_CAPACITY": 3300.0,    # mAh
    "BATT_LOW_VOLT": 10.5,      # V
    "BATT_CRT_VOLT": 0.0,       # V, 0 = disabled
    "BATT_LOW_MAH": 0.0,
    "BATT_CRT_MAH": 0.0,
    "BATT_FS_LOW_ACT": 0.0,     # none
    "BATT_FS_CRT_ACT": 0.0,     # none
    # MAVx_* stream rates of the serial port served (GCS_MAVLink/GCS_MAVLink_Parameters.cpp), Hz
    "MAV1_RAW_SENS": 0.0, "MAV1_EXT_STAT": 0.0, "MAV1_POSITION": 0.0, "MAV1_EXTRA1": 0.0,
    "MAV1_EXTRA2": 0.0, "MAV1_EXTRA3": 0.0,
}
"""The parameters a virtual drone answers, with ArduCopter 4.7's defaults (units of the firmware:
cm, cm/s, s, V, mAh; enums as ArduCopter's). An unknown name gets no PARAM_VALUE. The MAV1_*
rates are 0: the drone streams only what SET_MESSAGE_INTERVAL asked for (measured on SITL's
SERIAL1); setting them has no effect on the virtual drone."""

RENAMED_IN_4_7: dict[str, str] = {"SYSID_THISMAV": "MAV_SYSID", "SYSID_MYGCS": "MAV_GCS_SYSID"}
"""4.6 name → 4.7 name (ArduCopter/Parameters.cpp "SYSID_THISMAV was here"; the SRx_* stream
rates became MAVx_* in the same change and are left out here)."""


def params_for(firmware: Firmware) -> dict[str, float]:
    """The default parameters under the names that firmware generation uses."""
    params = dict(DEFAULT_PARAMS)
    if firmware == "4.6":
        for old, new in RENAMED_IN_4_7.items():
            params[old] = params.pop(new)
        for key in [k for k in params if k.startswith("MAV1_")]:
            params["SR1_" + key[5:]] = params.pop(key)
    return params


def sysid_param(firmware: Firmware) -> str:
    """Name of the vehicle's own system id parameter in that generation."""
    return "SYSID_THISMAV" if firmware == "4.6" else "MAV_SYSID"


def gcs_sysid_param(firmware: Firmware) -> str:
    """Name of the parameter naming the ground station the GCS failsafe watches."""
    return "SYSID_MYGCS" if firmware == "4.6" else "MAV_GCS_SYSID"


class Refusal(str, Enum):
    """Why a virtual drone refused or ignored a message, as ArduCopter would.

    Each refusal is counted (:attr:`VirtualAutopilot.refusal_counts`) and logged with its time
    (:attr:`VirtualAutopilot.refusals`). "stops" below means ArduCopter calls
    ``mode_guided.init(true)``: level attitude and zero climb (GUIDED_NOGPS) or hold (GUIDED).
    """

    NOT_GUIDED = "not_guided"
    """A setpoint outside GUIDED / GUIDED_NOGPS: ignored."""
    VELOCITY_IN_GUIDED_NOGPS = "velocity_in_guided_nogps"
    """SET_POSITION_TARGET_LOCAL_NED in GUIDED_NOGPS: the mode runs only the angle controller."""
    PARTIAL_BODY_RATES = "partial_body_rates"
    """SET_ATTITUDE_TARGET with some but not all body rates ignored (e.g. type_mask 3): stops."""
    THRUST_IGNORED = "thrust_ignored"
    """SET_ATTITUDE_TARGET with the thrust ignored (bit 6): stops."""
    ATTITUDE_IGNORED = "attitude_ignored"
    """SET_ATTITUDE_TARGET with the attitude ignored and not all rates given: stops."""
    NON_UNIT_QUATERNION = "non_unit_quaternion"
    """SET_ATTITUDE_TARGET whose quaternion is not unit length (±1e-3): stops."""
    NOT_FINITE = "not_finite"
    """A setpoint with NaN or inf fields: stops."""
    BAD_FRAME = "bad_frame"
    """SET_POSITION_TARGET_LOCAL_NED in a frame ArduCopter does not take: stops."""
    POSITION_TARGET = "position_target"
    """A position (or position + velocity) target: ArduCopter flies to it; the virtual drone does
    not model it and ignores it."""
    NO_VELOCITY = "no_velocity"
    """SET_POSITION_TARGET_LOCAL_NED that ignores position and velocity: nothing to fly."""
    LANDED = "landed"
    """A GUIDED velocity setpoint while landed: not acted on until a NAV_TAKEOFF completes."""
    DISARMED = "disarmed"
    """A setpoint or take-off while disarmed."""
    ESTIMATOR_NOT_READY = "estimator_not_ready"
    """Arming (or entering a mode that needs a position) before the estimator is ready."""
    MODE_NOT_ARMABLE = "mode_not_armable"
    """Arming in LAND, RTL, BRAKE, SMART_RTL or AUTO."""
    DISARM_IN_AIR = "disarm_in_air"
    """A normal disarm while flying (only the force-disarm magic stops the motors in the air)."""
    UNKNOWN_MODE = "unknown_mode"
    """DO_SET_MODE to a mode number this firmware (or the virtual drone) does not have."""
    NO_CUSTOM_MODE_FLAG = "no_custom_mode_flag"
    """DO_SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1."""
    TAKEOFF_NOT_GUIDED = "takeoff_not_guided"
    """NAV_TAKEOFF outside GUIDED / GUIDED_NOGPS (in GUIDED_NOGPS it is ACCEPTED, measured, but
    not flown)."""
    TAKEOFF_IN_AIR = "takeoff_in_air"
    """NAV_TAKEOFF while already flying."""
    TAKEOFF_BAD_ALTITUDE = "takeoff_bad_altitude"
    """NAV_TAKEOFF to a non-finite or non-positive altitude."""
    UNKNOWN_MESSAGE_ID = "unknown_message_id"
    """SET_MESSAGE_INTERVAL (DENIED) / REQUEST_MESSAGE (FAILED) for a message this vehicle does not
    send (measured)."""
    UNSUPPORTED_COMMAND = "unsupported_command"
    """A COMMAND_LONG this virtual firmware does not implement."""
    STOPPED = "stopped"
    """Anything after an emergency stop (force disarm): the vehicle is down for good."""
    UNSIGNED = "unsigned"
    """An unsigned frame on a signed link other than SERIAL0 (RADIO_STATUS and RADIO excepted):
    dropped unread, no answer (measured on SITL's SERIAL1)."""
    BAD_SIGNATURE = "bad_signature"
    """A frame signed with another key, or replaying a timestamp already seen, or starting a
    stream more than a minute behind the vehicle's timestamp: dropped unread, no answer."""
