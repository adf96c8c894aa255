"""Bring a late velocity estimate to the tick by replaying the commands sent since it was measured.

The Bebop's velocity estimate arrives at 5 Hz and about 200 ms late (lp-controller.md: this
latency sets the overshoot). The acceleration controller (17) needs the velocity *now*; between
the measurement and the tick the drone obeyed commands we know, so the estimate is integrated
forward through the profile's own model (20): b_a_h = G ∘ tilt − k ∘ b_v_h for attitude
platforms, a first-order approach to the commanded velocity for velocity platforms.
Only the horizontal axes are predicted (ż and ψ̇ are commanded directly and not re-estimated).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from showctl.platform import PlatformProfile


class CommandHistory:
    """The last commands sent, per tick: (t_s, commands (N, 4), yaw (N,))."""

    def __init__(self, horizon_s: float = 0.6, dt_s: float = 1 / 40) -> None:
        self._items: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=int(np.ceil(horizon_s / dt_s)) + 1)
        self.dt_s = dt_s

    def add(self, t_s: float, commands: np.ndarray, yaw_rad: np.ndarray) -> None:
        self._items.append((t_s, np.array(commands, dtype=float), np.array(yaw_rad, dtype=float)))

    def __iter__(self):
        return iter(self._items)


def predict_velocity(
    velocity: np.ndarray, velocity_stamp_s: np.ndarray, t_s: float, history: CommandHistory,
    profile: PlatformProfile, max_horizon_s: float = 0.5,
) -> np.ndarray:
    """Velocity estimates (N, 4) brought from their stamps to ``t_s``.

    Each command in ``history`` acted from its time to the next command's; the part of that
    interval after a drone's velocity stamp is integrated (exactly for the linear drag model,
    per command interval). Rows with non-finite velocity are returned unchanged.
    """
    v = np.array(velocity, dtype=float)
    ok = np.isfinite(v).all(axis=1) & np.isfinite(velocity_stamp_s)
    if not ok.any():
        return v
    start = np.maximum(velocity_stamp_s, t_s - max_horizon_s)
    items = list(history)
    if not items:
        return v
    times = np.array([it[0] for it in items])
    t_next = np.append(times[1:], t_s)
    # commands that ended before every drone's stamp act on no one: start at the first that can
    first = int(np.searchsorted(t_next, float(np.min(start[ok])), side="right"))
    k = np.asarray(profile.drag_per_s)
    g = np.asarray(profile.tilt_gain_mps2)
    attitude = profile.command_mode == "attitude"
    tau = max(profile.attitude_lag_s, 1e-3)
    for idx in range(first, len(items)):
        tc, cmd, yaw = items[idx]
        dt = t_next[idx] - np.maximum(tc, start)
        use = ok & (dt > 0)
        if not use.any():
            continue
        dt = np.where(use, dt, 0.0)
        vx, vy = v[:, 0], v[:, 1]
        if attitude:
            c, s = np.cos(yaw), np.sin(yaw)
            w_inf = g * cmd[:, :2] / k  # steady body velocity under this tilt
            decay = np.exp(-k[None, :] * dt[:, None])
            w0 = w_inf[:, 0] + (c * vx + s * vy - w_inf[:, 0]) * decay[:, 0]
            w1 = w_inf[:, 1] + (-s * vx + c * vy - w_inf[:, 1]) * decay[:, 1]
            nx, ny = c * w0 - s * w1, s * w0 + c * w1
        else:
            decay = np.exp(-dt / tau)
            nx = cmd[:, 0] + (vx - cmd[:, 0]) * decay
            ny = cmd[:, 1] + (vy - cmd[:, 1]) * decay
        # rows not predicted over this command keep their value exactly
        v[:, 0] = np.where(use, nx, vx)
        v[:, 1] = np.where(use, ny, vy)
    return v
