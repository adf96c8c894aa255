"""Frame conversions at showctl's boundaries, vectorized over leading axes.

showctl's own frames (``docs/frames.md``, lp-controller.md "Conventions"):

- world **ENU**: x east, y north, z up; yaw ψ counter-clockwise from +x, radians;
- body **FLU**: x forward, y left, z up;
- tilt named by effect: ``tilt_fwd`` > 0 accelerates along +x_body, ``tilt_left`` > 0 along
  +y_body.

Other systems use:

- MAVLink: world **NED** (x north, y east, z down), body **FRD**, yaw clockwise from north;
  quaternions in (w, x, y, z) order;
- Skybrush: world **NWU** (x north, y west, z up), yaw counter-clockwise from +x (north);
- Foxglove: ENU/FLU like showctl, quaternions in (x, y, z, w) order.

Every position map here is a proper rotation (determinant +1). A map that only negates z
(ENU → "ENU with z down") has determinant −1: it is a mirror and would fly the show
mirror-imaged. ``tests/test_frames.py`` checks each map's determinant.

All functions take arrays of shape (..., 3) for vectors or (...) for angles and return the
same shape; they never modify their input.
"""

from __future__ import annotations

import numpy as np

from showctl.errors import ShapeError

# --- position maps as matrices: p_target = M @ p_source ----------------------------------
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""(3, 3) ENU → NED: (x, y, z) → (y, x, −z). Its own inverse."""

ENU_TO_NWU = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""(3, 3) ENU → NWU (Skybrush): (x, y, z) → (y, −x, z), a +90° turn about z."""

NWU_TO_ENU = ENU_TO_NWU.T
"""(3, 3) NWU → ENU: (x, y, z) → (−y, x, z)."""

FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
"""(3, 3) body FLU → FRD: (x, y, z) → (x, −y, −z), a 180° turn about x. Its own inverse."""


def _vec3(v: np.ndarray | list | tuple) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ShapeError(f"expected (..., 3) vectors, got shape {a.shape}")
    return a


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Angle wrapped to (−π, π] (π stays π, −π becomes π).

    Args:
        angle_rad: (...) radians.
    Returns:
        (...) radians; a Python float for a scalar input.
    """
    a = np.asarray(angle_rad, dtype=float)
    # −((−a + π) mod 2π − π) maps onto (−π, π]; plain (a + π) mod 2π − π would give [−π, π).
    out = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return float(out) if out.ndim == 0 else out


# --- world frames --------------------------------------------------------------------------
def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """Position or velocity ENU → NED: (x, y, z) → (y, x, −z). Shape (..., 3)."""
    v = _vec3(v_enu)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """Position or velocity NED → ENU: (n, e, d) → (e, n, −d). Shape (..., 3)."""
    return enu_to_ned(v_ned)  # the swap-and-negate map is its own inverse


def yaw_enu_to_ned(yaw_enu_rad: np.ndarray | float) -> np.ndarray | float:
    """Yaw ENU (CCW from east) → NED (CW from north): ψ_NED = π/2 − ψ_ENU, wrapped."""
    return wrap_angle(np.pi / 2 - np.asarray(yaw_enu_rad, dtype=float))


def yaw_ned_to_enu(yaw_ned_rad: np.ndarray | float) -> np.ndarray | float:
    """Yaw NED → ENU: ψ_ENU = π/2 − ψ_NED, wrapped (the same reflection as the forward map)."""
    return wrap_angle(np.pi / 2 - np.asarray(yaw_ned_rad, dtype=float))


def yaw_rate_enu_to_ned(yaw_rate_enu_radps: np.ndarray | float) -> np.ndarray | float:
    """Yaw rate ENU → NED: negated (z up vs z down)."""
    out = -np.asarray(yaw_rate_enu_radps, dtype=float)
    return float(out) if out.ndim == 0 else out


yaw_rate_ned_to_enu = yaw_rate_enu_to_ned
"""Yaw rate NED → ENU: negated."""


def enu_to_nwu(v_enu: np.ndarray) -> np.ndarray:
    """Position or velocity ENU → Skybrush NWU: (x, y, z) → (y, −x, z). Shape (..., 3)."""
    v = _vec3(v_enu)
    return np.stack([v[..., 1], -v[..., 0], v[..., 2]], axis=-1)


def nwu_to_enu(v_nwu: np.ndarray) -> np.ndarray:
    """Position or velocity NWU → ENU: (n, w, u) → (−w, n, u). Shape (..., 3)."""
    v = _vec3(v_nwu)
    return np.stack([-v[..., 1], v[..., 0], v[..., 2]], axis=-1)


def yaw_enu_to_nwu(yaw_enu_rad: np.ndarray | float) -> np.ndarray | float:
    """Yaw ENU → NWU (both CCW about z up): ψ_NWU = ψ_ENU − π/2, wrapped."""
    return wrap_angle(np.asarray(yaw_enu_rad, dtype=float) - np.pi / 2)


def yaw_nwu_to_enu(yaw_nwu_rad: np.ndarray | float) -> np.ndarray | float:
    """Yaw NWU → ENU: ψ_ENU = ψ_NWU + π/2, wrapped. Yaw rates are unchanged."""
    return wrap_angle(np.asarray(yaw_nwu_rad, dtype=float) + np.pi / 2)


# --- body frames ---------------------------------------------------------------------------
def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body vector FLU → FRD: (x, y, z) → (x, −y, −z). Shape (..., 3).

    Also maps body rates (p, q, r): the roll rate is the same, pitch and yaw rates are negated.
    """
    v = _vec3(v_flu)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body vector or body rates FRD → FLU (the same map, its own inverse)."""
    return flu_to_frd(v_frd)


def tilt_to_roll_pitch(
    tilt_fwd_rad: np.ndarray | float, tilt_left_rad: np.ndarray | float
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """showctl tilt → aircraft (MAVLink FRD) roll and pitch.

    A right-handed roll about +x_body lowers the right side and accelerates toward −y_body
    (right), so ``roll = −tilt_left``; a positive FRD pitch raises the nose and accelerates
    backwards, so ``pitch = −tilt_fwd``.

    Returns:
        (roll_rad, pitch_rad), each shaped like the inputs.
    """
    roll = -np.asarray(tilt_left_rad, dtype=float)
    pitch = -np.asarray(tilt_fwd_rad, dtype=float)
    if roll.ndim == 0 and pitch.ndim == 0:
        return float(roll), float(pitch)
    return roll, pitch


def roll_pitch_to_tilt(
    roll_rad: np.ndarray | float, pitch_rad: np.ndarray | float
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Aircraft (FRD) roll and pitch → showctl (tilt_fwd, tilt_left) = (−pitch, −roll)."""
    tilt_fwd = -np.asarray(pitch_rad, dtype=float)
    tilt_left = -np.asarray(roll_rad, dtype=float)
    if tilt_fwd.ndim == 0 and tilt_left.ndim == 0:
        return float(tilt_fwd), float(tilt_left)
    return tilt_fwd, tilt_left


# --- quaternions -----------------------------------------------------------------------------
def quat_wxyz_from_euler(
    roll_rad: np.ndarray | float, pitch_rad: np.ndarray | float, yaw_rad: np.ndarray | float
) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the Z-Y-X (yaw, then pitch, then roll) Euler angles.

    MAVLink's order (SET_ATTITUDE_TARGET ``q``, ATTITUDE_QUATERNION): pass NED/FRD angles,
    e.g. from :func:`mavlink_attitude_quat`. The same formula holds in ENU/FLU with ENU angles.

    Returns:
        (..., 4) with the inputs broadcast together.
    """
    r, p, y = np.broadcast_arrays(
        np.asarray(roll_rad, float) / 2, np.asarray(pitch_rad, float) / 2, np.asarray(yaw_rad, float) / 2
    )
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    yy = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return np.stack([w, x, yy, z], axis=-1)


def quat_xyzw_from_euler(
    roll_rad: np.ndarray | float, pitch_rad: np.ndarray | float, yaw_rad: np.ndarray | float
) -> np.ndarray:
    """As :func:`quat_wxyz_from_euler` but in Foxglove's (x, y, z, w) order. Shape (..., 4)."""
    return wxyz_to_xyzw(quat_wxyz_from_euler(roll_rad, pitch_rad, yaw_rad))


def euler_from_quat_wxyz(q_wxyz: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (roll, pitch, yaw) of a (w, x, y, z) quaternion; pitch in [−π/2, π/2].

    Args:
        q_wxyz: (..., 4), need not be normalized.
    Returns:
        (..., 3) radians.
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ShapeError(f"expected (..., 4) quaternions, got shape {q.shape}")
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder quaternions (w, x, y, z) → (x, y, z, w). Shape (..., 4)."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder quaternions (x, y, z, w) → (w, x, y, z). Shape (..., 4)."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def foxglove_yaw_quat(yaw_enu_rad: np.ndarray | float) -> np.ndarray:
    """ENU/FLU yaw-only orientation for Foxglove: (x, y, z, w) = (0, 0, sin ψ/2, cos ψ/2).

    Returns:
        (..., 4).
    """
    h = np.asarray(yaw_enu_rad, dtype=float) / 2
    zeros = np.zeros_like(h)
    return np.stack([zeros, zeros, np.sin(h), np.cos(h)], axis=-1)


def mavlink_attitude_quat(
    tilt_fwd_rad: np.ndarray | float,
    tilt_left_rad: np.ndarray | float,
    yaw_enu_rad: np.ndarray | float,
) -> np.ndarray:
    """MAVLink attitude quaternion (w, x, y, z) in NED/FRD for a showctl tilt and ENU yaw.

    roll = −tilt_left, pitch = −tilt_fwd, yaw_NED = π/2 − ψ_ENU.

    Returns:
        (..., 4).
    """
    roll, pitch = tilt_to_roll_pitch(tilt_fwd_rad, tilt_left_rad)
    return quat_wxyz_from_euler(roll, pitch, yaw_enu_to_ned(yaw_enu_rad))
