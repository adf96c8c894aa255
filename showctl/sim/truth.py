"""The truth model: the airframes the simulator flies, which may differ from the controller's profile.

Real airframes differ from the profile the controller was tuned with (drag, response times, thrust).
:class:`ModelMismatch` says by how much; :func:`draw_truth` makes one :class:`TruthModel` for N
drones with a seeded, per-drone draw. With ``relative = 0`` the truth *is* the profile.

A perturbed parameter is ``p_true = p_profile · (1 + δ)`` with δ drawn per drone and per parameter:
``draw = "sign"`` takes δ = ±relative (each parameter exactly ``relative`` off, sign at random,
so "10 % off" is literally true for every drone), ``draw = "uniform"`` takes δ uniform in
[−relative, +relative].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from showctl.errors import ShapeError
from showctl.platform.profile import PlatformProfile

GRAVITY_MPS2 = 9.81
"""Gravity used by the simulator (the profile's G = 9.81 is the same number)."""


class ModelMismatch(BaseModel):
    """How far the simulated airframes are off the controller's profile (relative, per drone)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    relative: float = Field(default=0.0, ge=0.0, lt=0.9)
    """Default relative amount for every perturbed group below (0.1 = 10 % off)."""

    drag: float | None = Field(default=None, ge=0.0, lt=0.9)
    """Relative amount for the drag k (body x and y drawn independently); None = ``relative``."""

    gain: float | None = Field(default=None, ge=0.0, lt=0.9)
    """Relative amount for the tilt gain G (x, y) and the thrust authority
    (max_vertical_accel, velocity-mode accel); None = ``relative``."""

    lags: float | None = Field(default=None, ge=0.0, lt=0.9)
    """Relative amount for the attitude, vertical and yaw lags; None = ``relative``."""

    draw: Literal["sign", "uniform"] = "sign"
    """``sign``: δ = ±amount with a random sign; ``uniform``: δ ~ U[−amount, +amount]."""


@dataclass(frozen=True)
class TruthModel:
    """Per-drone physical parameters of the simulated airframes (shapes: N drones).

    Attributes:
        drag_per_s: (N, 2) body-frame linear drag k_true [x_body, y_body], 1/s.
        tilt_gain_mps2: (N, 2) G_true: body acceleration per tan(tilt) at hover thrust, m/s².
        attitude_lag_s: (N,) first-order time constant commanded → reached tilt, s.
        vertical_lag_s: (N,) first-order time constant of the vertical-speed loop, s (in velocity
            mode also the horizontal velocity loop's).
        yaw_lag_s: (N,) first-order time constant of the yaw-rate loop, s.
        max_vertical_accel_mps2: (N,) thrust authority above/below hover, m/s².
        velocity_mode_accel_mps2: (N,) horizontal acceleration limit of a velocity-mode
            vehicle's own velocity loop (norm), m/s².
        max_tilt_rad: (N,) the vehicle's own tilt limit (clips commanded tilt), rad.
        max_climb_speed_mps / max_descent_speed_mps: (N,) the vehicle's vertical-speed limits.
        max_yaw_rate_radps: (N,) the vehicle's yaw-rate limit.
    """

    drag_per_s: np.ndarray
    tilt_gain_mps2: np.ndarray
    attitude_lag_s: np.ndarray
    vertical_lag_s: np.ndarray
    yaw_lag_s: np.ndarray
    max_vertical_accel_mps2: np.ndarray
    velocity_mode_accel_mps2: np.ndarray
    max_tilt_rad: np.ndarray
    max_climb_speed_mps: np.ndarray
    max_descent_speed_mps: np.ndarray
    max_yaw_rate_radps: np.ndarray

    @property
    def n_drones(self) -> int:
        return int(self.attitude_lag_s.shape[0])

    @staticmethod
    def from_profile(profile: PlatformProfile, n_drones: int) -> TruthModel:
        """The profile itself, repeated for N drones (no mismatch)."""
        return draw_truth(profile, n_drones, ModelMismatch(), np.random.default_rng(0))


def draw_truth(
    profile: PlatformProfile,
    n_drones: int,
    mismatch: ModelMismatch,
    rng: np.random.Generator,
) -> TruthModel:
    """Draw N airframes around ``profile``.

    Args:
        profile: the controller's platform profile (the nominal airframe).
        n_drones: N ≥ 1.
        mismatch: how far off, and how drawn.
        rng: the generator for the draw (the same state gives the same airframes).

    Returns:
        A :class:`TruthModel` with per-drone arrays.
    """
    if n_drones < 1:
        raise ShapeError(f"a truth model needs at least one drone, got {n_drones}")
    n = n_drones

    def delta(amount: float | None, shape: tuple[int, ...]) -> np.ndarray:
        a = mismatch.relative if amount is None else amount
        # Always draw, even for amount 0, so changing one amount does not shift the other draws.
        if mismatch.draw == "sign":
            d = np.where(rng.random(shape) < 0.5, -1.0, 1.0) * a
        else:
            d = rng.uniform(-1.0, 1.0, shape) * a
        return 1.0 + d

    full = np.full
    drag = np.asarray(profile.drag_per_s, float)[None, :] * delta(mismatch.drag, (n, 2))
    gain = np.asarray(profile.tilt_gain_mps2, float)[None, :] * delta(mismatch.gain, (n, 2))
    lags = delta(mismatch.lags, (n, 3))
    thrust = delta(mismatch.gain, (n,))
    return TruthModel(
        drag_per_s=drag,
        tilt_gain_mps2=gain,
        attitude_lag_s=profile.attitude_lag_s * lags[:, 0],
        vertical_lag_s=profile.vertical_lag_s * lags[:, 1],
        yaw_lag_s=profile.yaw_lag_s * lags[:, 2],
        max_vertical_accel_mps2=profile.max_vertical_accel_mps2 * thrust,
        velocity_mode_accel_mps2=profile.velocity_mode_max_accel_mps2 * thrust,
        max_tilt_rad=full(n, profile.max_tilt_rad),
        max_climb_speed_mps=full(n, profile.max_climb_speed_mps),
        max_descent_speed_mps=full(n, profile.max_descent_speed_mps),
        max_yaw_rate_radps=full(n, profile.max_yaw_rate_radps),
    )
