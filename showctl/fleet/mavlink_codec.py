"""Pure conversions between showctl's commands/states (ENU, FLU) and MAVLink fields (NED, FRD).

No sockets, no pymavlink: every function takes and returns plain numbers, so the golden vectors in
``docs/mavlink.md`` and ``tests/mavlink/test_codec.py`` pin each sign. All frame work goes through
:mod:`showctl.frames` (tested there); this module only assembles the MAVLink messages' fields.

Conventions (lp-controller.md "Conventions"): world ENU, yaw ψ CCW from east; body FLU;
``tilt_fwd`` > 0 accelerates along +x_body, ``tilt_left`` > 0 along +y_body. MAVLink: world NED,
body FRD, quaternions (w, x, y, z), roll = −tilt_left, pitch = −tilt_fwd, ψ_NED = π/2 − ψ_ENU,
ψ̇_NED = −ψ̇_ENU.

Numbers from the MAVLink common/ardupilotmega XML (https://mavlink.io/en/messages/common.html):
ATTITUDE_TARGET_TYPEMASK, POSITION_TARGET_TYPEMASK, EKF_STATUS_FLAGS, ESTIMATOR_STATUS_FLAGS,
MAV_LANDED_STATE. Thrust as climb rate: ArduCopter GUIDED_NOGPS (``GCS_Mavlink.cpp``
handle_set_attitude_target with GUIDED_OPTIONS bit "SetAttitudeTarget_ThrustAsThrust" clear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from showctl import frames

# --- type masks (MAVLink common.xml) -------------------------------------------------------
ATT_IGNORE_BODY_ROLL_RATE = 1
ATT_IGNORE_BODY_PITCH_RATE = 2
ATT_IGNORE_BODY_YAW_RATE = 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128

ATT_IGNORE_BODY_RATES = ATT_IGNORE_BODY_ROLL_RATE | ATT_IGNORE_BODY_PITCH_RATE | ATT_IGNORE_BODY_YAW_RATE
ATTITUDE_TYPE_MASK = ATT_IGNORE_BODY_RATES
"""SET_ATTITUDE_TARGET mask showctl sends (= 7): quaternion (roll, pitch and the yaw target) and
thrust used, all three body rates ignored. ArduCopter takes the body rates only when all three are
given and refuses the message when some but not all are ignored (mask 3: a yaw rate alone), so the
turn is carried by the quaternion's yaw, a target the fleet integrates from the LP's yaw rate."""

ATT_QUAT_UNIT_TOLERANCE = 1e-3
"""ArduCopter refuses a quaternion whose norm is off 1 by more than this (Quaternion::is_unit_length)."""

POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z = 1, 2, 4
POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ = 8, 16, 32
POS_IGNORE_AX, POS_IGNORE_AY, POS_IGNORE_AZ = 64, 128, 256
POS_FORCE_SET = 512
POS_IGNORE_YAW = 1024
POS_IGNORE_YAW_RATE = 2048

VELOCITY_TYPE_MASK = (POS_IGNORE_X | POS_IGNORE_Y | POS_IGNORE_Z | POS_IGNORE_AX | POS_IGNORE_AY
                      | POS_IGNORE_AZ | POS_IGNORE_YAW)
"""SET_POSITION_TARGET_LOCAL_NED mask (= 0b0000_0101_1100_0111 = 1479): velocity and yaw rate
used; position, acceleration/force and absolute yaw ignored."""

MAV_FRAME_LOCAL_NED = 1

# --- estimator health flags ------------------------------------------------------------------
EKF_ATTITUDE = 1
EKF_VELOCITY_HORIZ = 2
EKF_VELOCITY_VERT = 4
EKF_POS_HORIZ_REL = 8
EKF_POS_HORIZ_ABS = 16
EKF_POS_VERT_ABS = 32
EKF_POS_VERT_AGL = 64
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_REL = 256
EKF_PRED_POS_HORIZ_ABS = 512
EKF_UNINITIALIZED = 1024
EKF_GPS_GLITCHING = 32768

EKF_HEALTHY_FLAGS = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT | EKF_POS_HORIZ_REL
                     | EKF_POS_HORIZ_ABS | EKF_POS_VERT_ABS | EKF_PRED_POS_HORIZ_REL
                     | EKF_PRED_POS_HORIZ_ABS)
"""Flags a vehicle with a fused external position reports (what the virtual drones send)."""

EKF_DEAD_RECKONING_FLAGS = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT
                            | EKF_POS_VERT_ABS | EKF_PRED_POS_HORIZ_REL)
"""Flags during a vision dropout: no horizontal position fused, the filter dead-reckons."""

ESTIMATOR_POS_HORIZ_REL = 8
ESTIMATOR_POS_HORIZ_ABS = 16
ESTIMATOR_CONST_POS_MODE = 128
ESTIMATOR_GPS_GLITCH = 1024
ESTIMATOR_ACCEL_ERROR = 2048

MAX_INNOVATION_RATIO = 1.0
"""EKF test ratios (EKF_STATUS_REPORT variances, ESTIMATOR_STATUS ratios) ≥ 1 mean measurements
are being rejected: the estimate is then coasting, whatever the flags say."""

# --- landed state ----------------------------------------------------------------------------
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4

# --- commands --------------------------------------------------------------------------------
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
FORCE_DISARM_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that disarms even in flight (motors stop at once)."""

MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4

ARDUCOPTER_MODE_STABILIZE = 0
ARDUCOPTER_MODE_ALT_HOLD = 2
ARDUCOPTER_MODE_GUIDED = 4
ARDUCOPTER_MODE_LOITER = 5
ARDUCOPTER_MODE_RTL = 6
ARDUCOPTER_MODE_LAND = 9
ARDUCOPTER_MODE_BRAKE = 17
ARDUCOPTER_MODE_SMART_RTL = 21
ARDUCOPTER_MODE_GUIDED_NOGPS = 20
"""ArduCopter custom modes (``Copter::Mode::Number``)."""

ARDUCOPTER_MODE_NAMES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
                         6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP",
                         15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW", 20: "GUIDED_NOGPS",
                         21: "SMART_RTL", 27: "AUTO_RTL"}


def mode_name(custom_mode: int) -> str:
    """ArduCopter's name of a custom mode, e.g. ``LOITER (5)``."""
    return f"{ARDUCOPTER_MODE_NAMES.get(int(custom_mode), 'mode')} ({int(custom_mode)})"


def firmware_version_text(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version (0xMMmmPPTT) → ``4.7.0-dev`` ('?' when unknown)."""
    if flight_sw_version is None or flight_sw_version < 0:
        return "?"
    v = int(flight_sw_version)
    kind = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}.get(v & 0xFF, f"-{v & 0xFF}")
    return f"{v >> 24}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}{kind}"


MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_SET_MESSAGE_INTERVAL = 511
SYS_STATUS_PREARM_CHECK = 1 << 28
"""MAV_SYS_STATUS_PREARM_CHECK: SYS_STATUS health bit set while the pre-arm checks pass."""

TELEMETRY_RATES_HZ: dict[int, float] = {
    32: 20.0,   # LOCAL_POSITION_NED
    30: 20.0,   # ATTITUDE
    193: 10.0,  # EKF_STATUS_REPORT (the freshness rule's health reports)
    1: 2.0,     # SYS_STATUS (pre-arm health, battery)
    245: 5.0,   # EXTENDED_SYS_STATE (landed state)
    147: 1.0,   # BATTERY_STATUS
}
"""Messages showctl asks every vehicle for (MAV_CMD_SET_MESSAGE_INTERVAL), Hz."""

MSG_ID_AUTOPILOT_VERSION = 148
MSG_ID_GPS_GLOBAL_ORIGIN = 49


# --- thrust as climb rate --------------------------------------------------------------------
def thrust_from_climb_rate(vz_mps: float, climb_max_mps: float, descent_max_mps: float) -> float:
    """ArduPilot GUIDED_NOGPS thrust for a climb rate: 0.5 holds, 1 = +climb_max, 0 = −descent_max.

    Args:
        vz_mps: desired vertical speed, up positive (ENU).
        climb_max_mps: the vehicle's climb speed (WPNAV_SPEED_UP / 100), > 0.
        descent_max_mps: the vehicle's descent speed magnitude (WPNAV_SPEED_DN / 100), > 0.
    Returns:
        thrust in [0, 1] (clipped: a faster request saturates at the vehicle's own rate).
    """
    if not (climb_max_mps > 0 and descent_max_mps > 0):
        raise ValueError("climb and descent speeds must be positive")
    scale = climb_max_mps if vz_mps >= 0 else descent_max_mps
    return float(min(1.0, max(0.0, 0.5 + 0.5 * vz_mps / scale)))


def climb_rate_from_thrust(thrust: float, climb_max_mps: float, descent_max_mps: float) -> float:
    """Inverse of :func:`thrust_from_climb_rate` (what ArduCopter does with ``thrust``), m/s up."""
    t = min(1.0, max(0.0, float(thrust)))
    if t >= 0.5:
        return (t - 0.5) * 2.0 * climb_max_mps
    return (t - 0.5) * 2.0 * descent_max_mps


# --- attitude command ------------------------------------------------------------------------
@dataclass(frozen=True)
class AttitudeTarget:
    """Fields of one SET_ATTITUDE_TARGET.

    Attributes:
        q_wxyz: (4,) NED/FRD attitude quaternion (w, x, y, z), unit length.
        body_rates_frd_radps: (3,) sent as 0 and ignored (``type_mask`` 7).
        thrust: climb-rate thrust in [0, 1] (0.5 = hold altitude).
        type_mask: :data:`ATTITUDE_TYPE_MASK`.
    """

    q_wxyz: np.ndarray
    body_rates_frd_radps: np.ndarray
    thrust: float
    type_mask: int = ATTITUDE_TYPE_MASK


def encode_attitude_command(
    command: np.ndarray, yaw_target_enu_rad: float, climb_max_mps: float, descent_max_mps: float
) -> AttitudeTarget:
    """showctl attitude command → SET_ATTITUDE_TARGET fields.

    Args:
        command: (4,) u = [tilt_fwd_rad, tilt_left_rad, vz_mps (up), yaw_rate_radps (ENU, CCW)];
            the yaw rate is not sent: it moves the yaw target (:func:`advance_yaw_target`).
        yaw_target_enu_rad: the heading the vehicle is to hold (ENU), carried by the quaternion.
        climb_max_mps, descent_max_mps: the vehicle's own vertical speeds (thrust scaling).
    Returns:
        The target: roll = −tilt_left, pitch = −tilt_fwd, yaw_NED = π/2 − ψ_target, body rates
        ignored (type_mask 7), thrust from the climb rate.
    """
    q, thrust = encode_attitude_commands(np.asarray(command, dtype=float).reshape(1, 4),
                                         np.array([yaw_target_enu_rad], dtype=float),
                                         np.array([climb_max_mps]), np.array([descent_max_mps]))
    return AttitudeTarget(q_wxyz=q[0], body_rates_frd_radps=np.zeros(3), thrust=float(thrust[0]))


def encode_attitude_commands(
    commands: np.ndarray, yaw_target_enu_rad: np.ndarray, climb_max_mps: np.ndarray,
    descent_max_mps: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized :func:`encode_attitude_command` for N drones.

    Args:
        commands: (N, 4) attitude commands; yaw_target_enu_rad, climb_max_mps, descent_max_mps: (N,).
    Returns:
        q_wxyz (N, 4) unit quaternions, thrust (N,) in [0, 1].
    """
    u = np.asarray(commands, dtype=float)
    up, dn = np.asarray(climb_max_mps, dtype=float), np.asarray(descent_max_mps, dtype=float)
    if np.any(~(up > 0)) or np.any(~(dn > 0)):
        raise ValueError("climb and descent speeds must be positive")
    q = np.asarray(frames.mavlink_attitude_quat(u[:, 0], u[:, 1], np.asarray(yaw_target_enu_rad, dtype=float)),
                   dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    vz = u[:, 2]
    thrust = np.clip(0.5 + 0.5 * vz / np.where(vz >= 0, up, dn), 0.0, 1.0)
    return q, thrust


def advance_yaw_target(
    target_enu_rad: np.ndarray, yaw_now_enu_rad: np.ndarray, yaw_rate_enu_radps: np.ndarray,
    dt_s: float | np.ndarray, max_lead_rad: float = math.radians(30.0),
) -> np.ndarray:
    """Integrate the LP's yaw rate into the heading target an attitude command carries.

    target ← target + ψ̇·Δt, kept within ±``max_lead_rad`` of the vehicle's present yaw (a vehicle
    that cannot turn as fast is not wound up; a target never leads by more than the bound).
    A non-finite target starts at the present yaw. All (N,) arrays, ENU radians; wrapped to (−π, π].
    """
    now = np.asarray(yaw_now_enu_rad, dtype=float)
    tgt = np.where(np.isfinite(target_enu_rad), np.asarray(target_enu_rad, dtype=float), now)
    rate = np.nan_to_num(np.asarray(yaw_rate_enu_radps, dtype=float))
    lead = frames.wrap_angle(tgt + rate * np.asarray(dt_s, dtype=float) - now)
    lead = np.clip(lead, -max_lead_rad, max_lead_rad)
    return np.asarray(frames.wrap_angle(now + lead), dtype=float)


def attitude_target_acceptable(q_wxyz: np.ndarray, type_mask: int) -> str | None:
    """Why ArduCopter (GUIDED_NOGPS, ``handle_message_set_attitude_target``) refuses a
    SET_ATTITUDE_TARGET, or None when it takes it: thrust ignored; some but not all body rates
    ignored; a quaternion (when used) not unit length within :data:`ATT_QUAT_UNIT_TOLERANCE`."""
    if type_mask & ATT_IGNORE_THRUST:
        return "thrust ignored"
    rates = type_mask & ATT_IGNORE_BODY_RATES
    if rates not in (0, ATT_IGNORE_BODY_RATES):
        return f"body rates partly ignored (type_mask {type_mask})"
    if not type_mask & ATT_IGNORE_ATTITUDE:
        q = np.asarray(q_wxyz, dtype=float)
        if not np.all(np.isfinite(q)) or abs(float(np.dot(q, q)) - 1.0) > ATT_QUAT_UNIT_TOLERANCE:
            return "quaternion not unit length"
    return None


def decode_attitude_target(
    q_wxyz: np.ndarray,
    body_yaw_rate_frd_radps: float,
    thrust: float,
    type_mask: int,
    climb_max_mps: float,
    descent_max_mps: float,
    yaw_now_enu_rad: float,
    yaw_gain_per_s: float = 2.0,
) -> np.ndarray:
    """SET_ATTITUDE_TARGET → showctl attitude command (what a vehicle does with it).

    The tilt comes from the quaternion's roll and pitch; the yaw rate from ``body_yaw_rate``
    when it is used, else from tracking the quaternion's yaw with ``yaw_gain_per_s``.

    Returns:
        (4,) u = [tilt_fwd_rad, tilt_left_rad, vz_mps, yaw_rate_radps] (ENU/FLU).
    """
    rpy = frames.euler_from_quat_wxyz(np.asarray(q_wxyz, dtype=float))
    if type_mask & ATT_IGNORE_ATTITUDE:
        tilt_fwd, tilt_left = 0.0, 0.0
    else:
        tilt_fwd, tilt_left = frames.roll_pitch_to_tilt(rpy[0], rpy[1])
    if type_mask & ATT_IGNORE_BODY_YAW_RATE:
        yaw_target_enu = frames.yaw_ned_to_enu(rpy[2])
        yaw_rate = yaw_gain_per_s * frames.wrap_angle(yaw_target_enu - yaw_now_enu_rad)
    else:
        yaw_rate = frames.yaw_rate_ned_to_enu(body_yaw_rate_frd_radps)
    vz = 0.0 if type_mask & ATT_IGNORE_THRUST else climb_rate_from_thrust(
        thrust, climb_max_mps, descent_max_mps)
    return np.array([tilt_fwd, tilt_left, vz, yaw_rate], dtype=float)


# --- velocity command ------------------------------------------------------------------------
def encode_velocity_command(command: np.ndarray) -> tuple[float, float, float, float]:
    """showctl velocity command [vx, vy, vz, ψ̇] (ENU) → (vx, vy, vz, yaw_rate) NED for
    SET_POSITION_TARGET_LOCAL_NED with :data:`VELOCITY_TYPE_MASK`."""
    u = np.asarray(command, dtype=float).reshape(4)
    v = frames.enu_to_ned(u[:3])
    return float(v[0]), float(v[1]), float(v[2]), float(frames.yaw_rate_enu_to_ned(u[3]))


def decode_velocity_target(
    vx_ned: float, vy_ned: float, vz_ned: float, yaw_rate_ned: float, type_mask: int
) -> np.ndarray:
    """SET_POSITION_TARGET_LOCAL_NED velocity fields → (4,) [vx, vy, vz, ψ̇] ENU (ignored = 0)."""
    v_ned = np.array([
        0.0 if type_mask & POS_IGNORE_VX else vx_ned,
        0.0 if type_mask & POS_IGNORE_VY else vy_ned,
        0.0 if type_mask & POS_IGNORE_VZ else vz_ned,
    ])
    r = 0.0 if type_mask & POS_IGNORE_YAW_RATE else yaw_rate_ned
    return np.concatenate([frames.ned_to_enu(v_ned), [frames.yaw_rate_ned_to_enu(r)]])


def velocity_type_mask_is_usable(type_mask: int) -> bool:
    """True when a setpoint uses all three velocity components and ignores position."""
    pos = POS_IGNORE_X | POS_IGNORE_Y | POS_IGNORE_Z
    vel = POS_IGNORE_VX | POS_IGNORE_VY | POS_IGNORE_VZ
    return (type_mask & pos) == pos and (type_mask & vel) == 0


# --- telemetry -------------------------------------------------------------------------------
def encode_local_position(
    position_enu_m: np.ndarray, velocity_enu_mps: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    """ENU position and velocity → LOCAL_POSITION_NED (x, y, z, vx, vy, vz)."""
    p = frames.enu_to_ned(np.asarray(position_enu_m, dtype=float))
    v = frames.enu_to_ned(np.asarray(velocity_enu_mps, dtype=float))
    return (float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]))


def decode_local_position(
    x: float, y: float, z: float, vx: float, vy: float, vz: float
) -> tuple[np.ndarray, np.ndarray]:
    """LOCAL_POSITION_NED fields → ((3,) ENU position m, (3,) ENU velocity m/s)."""
    return (frames.ned_to_enu(np.array([x, y, z], dtype=float)),
            frames.ned_to_enu(np.array([vx, vy, vz], dtype=float)))


def encode_attitude(
    tilt_fwd_rad: float, tilt_left_rad: float, yaw_enu_rad: float, yaw_rate_enu_radps: float
) -> tuple[float, float, float, float, float, float]:
    """A drone's tilt, ENU yaw and world yaw rate → ATTITUDE (roll, pitch, yaw, p, q, r) NED/FRD.

    Body rates are those of a pure turn about the world vertical at this roll and pitch (Euler
    kinematics with φ̇ = θ̇ = 0): p = −ψ̇ sin θ, q = ψ̇ sin φ cos θ, r = ψ̇ cos φ cos θ (ψ̇ NED).
    """
    roll, pitch = frames.tilt_to_roll_pitch(tilt_fwd_rad, tilt_left_rad)
    yaw = frames.yaw_enu_to_ned(yaw_enu_rad)
    psi_dot = frames.yaw_rate_enu_to_ned(yaw_rate_enu_radps)
    p = -psi_dot * math.sin(pitch)
    q = psi_dot * math.sin(roll) * math.cos(pitch)
    r = psi_dot * math.cos(roll) * math.cos(pitch)
    return (float(roll), float(pitch), float(yaw), float(p), float(q), float(r))


def decode_attitude(
    roll: float, pitch: float, yaw: float, rollspeed: float, pitchspeed: float, yawspeed: float
) -> tuple[float, float, float, float]:
    """ATTITUDE (NED/FRD) → (tilt_fwd_rad, tilt_left_rad, yaw_enu_rad, yaw_rate_enu_radps).

    The world yaw rate is the Euler rate ψ̇ = (q sin φ + r cos φ) / cos θ, negated into ENU.
    """
    tilt_fwd, tilt_left = frames.roll_pitch_to_tilt(roll, pitch)
    cos_p = math.cos(pitch)
    psi_dot_ned = (pitchspeed * math.sin(roll) + yawspeed * math.cos(roll)) / max(cos_p, 1e-6)
    return (float(tilt_fwd), float(tilt_left), float(frames.yaw_ned_to_enu(yaw)),
            float(frames.yaw_rate_ned_to_enu(psi_dot_ned)))


def encode_vision_position(pose_enu: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """External pose [x, y, z, ψ] (ENU) → VISION_POSITION_ESTIMATE (x, y, z, roll, pitch, yaw) NED.

    Roll and pitch are sent as 0 (a position-and-heading feed; the autopilot's IMU owns tilt)."""
    p = np.asarray(pose_enu, dtype=float).reshape(4)
    n = frames.enu_to_ned(p[:3])
    return (float(n[0]), float(n[1]), float(n[2]), 0.0, 0.0, float(frames.yaw_enu_to_ned(p[3])))


def decode_vision_position(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """VISION_POSITION_ESTIMATE NED fields → (4,) [x, y, z, ψ] ENU."""
    return np.concatenate([frames.ned_to_enu(np.array([x, y, z], dtype=float)),
                           [frames.yaw_ned_to_enu(yaw)]])


# --- health ----------------------------------------------------------------------------------
def ekf_position_healthy(flags: int, pos_horiz_variance: float, pos_vert_variance: float) -> bool:
    """Is an ArduPilot EKF_STATUS_REPORT vouching for a *measured* (not dead-reckoned) position?

    Healthy = relative horizontal position, velocity and vertical position flagged good, not in
    constant-position mode, initialised, and the position innovation test ratios below 1.
    """
    need = EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_POS_HORIZ_REL | EKF_POS_VERT_ABS
    if flags & need != need:
        return False
    if flags & (EKF_CONST_POS_MODE | EKF_UNINITIALIZED | EKF_GPS_GLITCHING):
        return False
    return bool(pos_horiz_variance < MAX_INNOVATION_RATIO and pos_vert_variance < MAX_INNOVATION_RATIO)


def estimator_position_healthy(flags: int, pos_horiz_ratio: float, pos_vert_ratio: float) -> bool:
    """Is a PX4 ESTIMATOR_STATUS vouching for a measured position? (Same rule as the EKF report.)"""
    need = ESTIMATOR_POS_HORIZ_REL | 32  # ESTIMATOR_POS_VERT_ABS
    if flags & need != need:
        return False
    if flags & (ESTIMATOR_CONST_POS_MODE | ESTIMATOR_GPS_GLITCH | ESTIMATOR_ACCEL_ERROR):
        return False
    return bool(pos_horiz_ratio < MAX_INNOVATION_RATIO and pos_vert_ratio < MAX_INNOVATION_RATIO)


def battery_fraction(battery_remaining_pct: int) -> float:
    """BATTERY_STATUS / SYS_STATUS ``battery_remaining`` (%, −1 = unknown) → [0, 1] or NaN."""
    if battery_remaining_pct is None or battery_remaining_pct < 0:
        return float("nan")
    return min(1.0, battery_remaining_pct / 100.0)


# --- ODOMETRY --------------------------------------------------------------------------------
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20


def rotation_from_quat_wxyz(q_wxyz: np.ndarray) -> np.ndarray:
    """(3, 3) rotation body → world of a (w, x, y, z) quaternion (normalized here)."""
    q = np.asarray(q_wxyz, dtype=float)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def decode_odometry(
    frame_id: int, child_frame_id: int, position_ned: np.ndarray, q_wxyz: np.ndarray,
    velocity: np.ndarray, body_rates_frd: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, float, float, float] | None:
    """ODOMETRY → (position ENU (3,), velocity ENU (3,), tilt_fwd, tilt_left, yaw_ENU, ψ̇_ENU).

    Only ``frame_id = MAV_FRAME_LOCAL_NED`` is north-aligned and accepted (LOCAL_FRD's heading is
    arbitrary); the velocity is in ``child_frame_id``: BODY_FRD (rotated to NED by q) or LOCAL_NED.

    Returns:
        None for frames it cannot place in ENU.
    """
    if frame_id != MAV_FRAME_LOCAL_NED or child_frame_id not in (MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED):
        return None
    q = np.asarray(q_wxyz, dtype=float)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
        return None
    v = np.asarray(velocity, dtype=float)
    v_ned = rotation_from_quat_wxyz(q) @ v if child_frame_id == MAV_FRAME_BODY_FRD else v
    roll, pitch, yaw = frames.euler_from_quat_wxyz(q)
    rates = np.asarray(body_rates_frd, dtype=float)
    tf, tl, yaw_enu, rate_enu = decode_attitude(roll, pitch, yaw, rates[0], rates[1], rates[2])
    return (frames.ned_to_enu(np.asarray(position_ned, dtype=float)), frames.ned_to_enu(v_ned),
            tf, tl, yaw_enu, rate_enu)
