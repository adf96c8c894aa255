"""The braking fallback: what a drone does when its LP cannot be trusted (lp-controller.md).

Attitude platforms: the tilt that would stop the drone's horizontal motion in one step of the
acceleration controller (17)–(20), scaled down along its direction to the tilt limit — so the
strongest braking the limits allow, never a reversal; ż = 0, ψ̇ = 0. Level (u = 0) only when the
velocity estimate (or the yaw needed to rotate it into the body frame) is not finite.
Velocity platforms: v = 0.
"""

from __future__ import annotations

import numpy as np

from showctl.platform import PlatformProfile


def braking_command(pose: np.ndarray, velocity: np.ndarray, profile: PlatformProfile) -> np.ndarray:
    """Fallback commands for N drones.

    Args:
        pose: (N, 4) estimated poses (only ψ is used; may be non-finite).
        velocity: (N, 4) estimated velocities (may be non-finite).
    Returns:
        (N, 4) u: [tilt_fwd, tilt_left, 0, 0] (attitude) or zeros (velocity). Always finite.
    """
    n = pose.shape[0]
    u = np.zeros((n, 4))
    if profile.command_mode == "velocity":
        return u
    yaw = pose[:, 3]
    ok = np.isfinite(yaw) & np.isfinite(velocity[:, :2]).all(axis=1)
    if not ok.any():
        return u
    # v_e scaled to its largest component first: at 1e308 m/s c·vx + s·vy overflowed to inf and
    # inf × 0 gave a NaN tilt. The direction comes from the scaled velocity, the size from `mag`.
    vh = velocity[ok, :2]
    mag = np.abs(vh).max(axis=1)
    unit = vh / np.where(mag > 0, mag, 1.0)[:, None]
    c, s = np.cos(yaw[ok]), np.sin(yaw[ok])
    w = np.stack([c * unit[:, 0] + s * unit[:, 1], -s * unit[:, 0] + c * unit[:, 1]], axis=1)
    k = np.asarray(profile.drag_per_s)
    g = np.asarray(profile.tilt_gain_mps2)
    need = (k - profile.ka_accel_per_s) * w / g  # tilt that reaches w = 0 through (17)–(20), per unit of mag
    peak = np.abs(need).max(axis=1)
    with np.errstate(over="ignore"):
        full = peak * mag  # the tilt's largest component, inf when it overflows
    scale = np.where(full > profile.max_tilt_rad, profile.max_tilt_rad / np.maximum(peak, 1e-300), mag)
    u[ok, :2] = need * scale[:, None]
    return u
