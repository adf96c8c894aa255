"""Rest-to-rest minimum-jerk trajectories through timed waypoints (for scenarios and tests).

Between waypoints q_k at t_k and q_{k+1} at t_{k+1}, every axis follows
q(τ) = q_k + (q_{k+1} − q_k)·s(τ/T), s(u) = 10u³ − 15u⁴ + 6u⁵, T = t_{k+1} − t_k:
zero velocity and acceleration at every waypoint, so the curve is C² by construction.
"""

from __future__ import annotations

import numpy as np

from showctl.errors import ShapeError
from showctl.trajectory import Trajectory

_S = np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])  # s(u) coefficients, u = τ/T


def min_jerk_trajectory(times_s: np.ndarray, poses: np.ndarray, source: int = -1) -> Trajectory:
    """A trajectory through ``poses`` (K+1, 4) at ``times_s`` (K+1,), at rest at each.

    Peak speed on a piece of length D is 1.875 D/T, peak acceleration 5.7735 D/T².
    """
    t = np.asarray(times_s, dtype=float)
    q = np.asarray(poses, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4 or q.shape[0] != t.size or t.size < 2:
        raise ShapeError(f"need (K+1,) times and (K+1, 4) poses, got {t.shape} and {q.shape}")
    T = np.diff(t)
    dq = np.diff(q, axis=0)  # (K, 4)
    powers = np.arange(6)
    scale = _S[None, :] / T[:, None] ** powers[None, :]  # (K, 6): coefficient of τ^j
    coeffs = scale[:, :, None] * dq[:, None, :]
    coeffs[:, 0, :] += q[:-1]
    return Trajectory(t, coeffs, np.full(T.size, source))


def hold_then_move(
    start_pose: np.ndarray, goal_pose: np.ndarray, t_move_s: float, duration_s: float, t_end_s: float
) -> Trajectory:
    """Hold at start until ``t_move_s``, move in ``duration_s``, hold at the goal until ``t_end_s``."""
    times = [0.0, t_move_s, t_move_s + duration_s, t_end_s]
    poses = [start_pose, start_pose, goal_pose, goal_pose]
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    return min_jerk_trajectory(np.asarray(times)[keep], np.asarray(poses, float)[keep])
