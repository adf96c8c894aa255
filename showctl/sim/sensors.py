"""Simulated sensors: the localization pose and the velocity estimate, each at its own rate, noise
and latency.

A measurement is taken of the true state at a physics step on the sensor's clock (the first step at
or after each ``k / rate_hz``; every step when ``rate_hz`` is None), carries the time it was taken
as its stamp, and is *delivered* ``latency_s`` (+ a uniform jitter in [0, ``latency_jitter_s``],
never overtaking the previous one) later. A reader at time t sees the latest measurement delivered
by t: its stamp is ≤ t − latency. Noise is Gaussian, independent per axis, drone and sample; yaw
noise is wrapped.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class PoseSensor(BaseModel):
    """Localization (camera, motion capture) of [x, y, z, ψ]."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_hz: float | None = Field(default=100.0, gt=0.0)
    """Measurement rate; None = every physics step."""
    sigma_m: float = Field(default=0.0, ge=0.0)
    """Position noise σ per axis, m."""
    sigma_yaw_rad: float = Field(default=0.0, ge=0.0)
    """Yaw noise σ, rad."""
    latency_s: float = Field(default=0.0, ge=0.0)
    """Delay from measurement to delivery, s."""
    latency_jitter_s: float = Field(default=0.0, ge=0.0)
    """Extra delay, uniform in [0, jitter], per measurement (all drones alike), s."""


class VelocitySensor(BaseModel):
    """The vehicle's velocity estimate [ẋ, ẏ, ż, ψ̇] (world frame)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_hz: float | None = Field(default=100.0, gt=0.0)
    """Estimate rate; None = every physics step."""
    sigma_mps: float = Field(default=0.0, ge=0.0)
    """Velocity noise σ per axis, m/s."""
    sigma_yaw_rate_radps: float = Field(default=0.0, ge=0.0)
    """Yaw-rate noise σ, rad/s."""
    latency_s: float = Field(default=0.0, ge=0.0)
    """Delay from estimate to delivery, s."""
    latency_jitter_s: float = Field(default=0.0, ge=0.0)
    """Extra delay, uniform in [0, jitter], per estimate, s."""


class DelayedChannel:
    """Measurements of N drones in flight from the sensor to the reader.

    Args:
        n_drones: N.
        rate_hz: measurement rate, None = every physics step.
        sigma: (4,) noise σ per component.
        latency_s / jitter_s: delivery delay and its jitter.
        wrap_index: component wrapped to (−π, π] after noise (3 for the pose's yaw), or None.
        rng: generator for noise and jitter.
    """

    def __init__(
        self,
        n_drones: int,
        rate_hz: float | None,
        sigma: np.ndarray,
        latency_s: float,
        jitter_s: float,
        wrap_index: int | None,
        rng: np.random.Generator,
    ) -> None:
        self.n = n_drones
        self.period_s = None if rate_hz is None else 1.0 / rate_hz
        self.sigma = np.asarray(sigma, dtype=float)
        self._noisy = bool(np.any(self.sigma > 0))
        self.latency_s = float(latency_s)
        self.jitter_s = float(jitter_s)
        self._wrap = wrap_index
        self._rng = rng
        self._k_next = 0  # index of the next sample on the sensor clock
        self._pending: deque[tuple[float, float, np.ndarray, np.ndarray | None]] = deque()
        self._last_delivery_s = -np.inf
        self.latest = np.full((n_drones, 4), np.nan)
        """(N, 4) the latest delivered measurement."""
        self.latest_stamp_s = np.full(n_drones, -np.inf)
        """(N,) its measurement time (−inf before the first)."""

    def due(self, t_s: float, eps_s: float) -> bool:
        """Whether a measurement falls due at physics time ``t_s``."""
        if self.period_s is None:
            return True
        return t_s >= self._k_next * self.period_s - eps_s

    def measure(self, t_s: float, truth: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Take a measurement of ``truth`` (N, 4) at ``t_s``; drones with ``valid`` False get none."""
        if self.period_s is not None:
            # Next slot strictly after this one (skip slots a slow physics step jumped over).
            self._k_next = max(self._k_next + 1, int(np.floor(t_s / self.period_s + 1e-9)) + 1)
        z = truth.copy()
        if self._noisy:
            z += self._rng.standard_normal(z.shape) * self.sigma
            if self._wrap is not None:
                z[:, self._wrap] = np.pi - np.mod(np.pi - z[:, self._wrap], 2.0 * np.pi)
        delay = self.latency_s
        if self.jitter_s > 0:
            delay += self._rng.uniform(0.0, self.jitter_s)
        deliver = max(t_s + delay, self._last_delivery_s)  # a link does not reorder
        self._last_delivery_s = deliver
        self._pending.append((deliver, t_s, z, None if valid is None else valid.copy()))

    def preload(self, t_s: float, truth: np.ndarray) -> None:
        """Make a measurement of ``truth`` at ``t_s`` (≤ 0) already delivered (a running sensor)."""
        z = truth.copy()
        if self._noisy:
            z += self._rng.standard_normal(z.shape) * self.sigma
            if self._wrap is not None:
                z[:, self._wrap] = np.pi - np.mod(np.pi - z[:, self._wrap], 2.0 * np.pi)
        self.latest = z
        self.latest_stamp_s = np.full(self.n, float(t_s))

    def deliver(self, t_s: float, eps_s: float = 1e-9) -> None:
        """Hand over every measurement delivered by ``t_s``."""
        while self._pending and self._pending[0][0] <= t_s + eps_s:
            _, stamp, z, valid = self._pending.popleft()
            if valid is None:
                self.latest = z
                self.latest_stamp_s = np.full(self.n, stamp)
            else:
                self.latest[valid] = z[valid]
                self.latest_stamp_s[valid] = stamp
