"""Bring a late pose to the control tick: predict it forward with the velocity estimate.

Poses arrive slower than 40 Hz (24 Hz in the paper) and late; the LP wants the pose *now*. The
prediction moves the position along the velocity estimate and the yaw along the yaw rate for the
pose's age, but never further than ``max_horizon_s`` (past the localization timeout the gate
hovers the drone anyway, and dead-reckoning further only invents positions). The pose keeps its
measurement stamp: eq. (14) judges the age of the *measurement*, not of the prediction.
"""

from __future__ import annotations

import numpy as np


def predict_poses(
    pose: np.ndarray, pose_stamp_s: np.ndarray, velocity: np.ndarray, t_s: float, max_horizon_s: float
) -> np.ndarray:
    """Poses predicted to ``t_s``.

    Args:
        pose: (N, 4) latest measured poses [x y z ψ].
        pose_stamp_s: (N,) their measurement times.
        velocity: (N, 4) velocity estimates (non-finite rows are not used for prediction).
        t_s: the tick time.
        max_horizon_s: the longest prediction.
    Returns:
        (N, 4) predicted poses (rows with a non-finite pose stay non-finite).
    """
    age = np.clip(t_s - pose_stamp_s, 0.0, max_horizon_s)
    age = np.where(np.isfinite(age), age, 0.0)
    vel = np.where(np.isfinite(velocity), velocity, 0.0)
    return pose + vel * age[:, None]
