"""Faults the simulator injects: localization dropouts, wind gusts, drones that stop responding.

Each fault has a pydantic spec (what a preset or a user writes) and, where it evolves in time, a
small runtime object that is vectorized over N drones and driven by its own seeded generator.

- Dropouts: scheduled windows ``(drone, start_s, end_s)`` and random ones (a Poisson process per
  drone, ``rate_per_min``, durations exponential with ``mean_duration_s``). During a window no pose
  measured inside it reaches the fleet; the velocity estimate keeps arriving (the Bebop's own
  estimate does not depend on the external localization).
- Gusts: events that add a horizontal world acceleration ``a(τ) = A·τ/rise`` for ``0 ≤ τ < rise``,
  then ``A·exp(−(τ − rise)/decay)``, cut off after ``rise + 8·decay``; random events per drone
  (Poisson, ``rate_per_min``, direction uniform, peak ``peak_accel_mps2 · U(0.5, 1.5)``), scheduled
  ones, and an optional steady wind acceleration.
- Stops: from ``t_s`` a drone ignores new commands and keeps flying its last one (``hold_last``,
  e.g. a hung ground-station process), its own failsafe brakes it to a hover in place (``hover``,
  what a Bebop does when its Wi-Fi link drops), or its motors stop and it falls (``motors_off``).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from showctl.errors import ConfigError, ShapeError

_GUST_TAIL = 8.0  # gust cut off after rise + 8 decay times (e^-8 ≈ 3e-4 of the peak)


class ScheduledDropout(BaseModel):
    """No localization pose for ``drone`` measured in [start_s, end_s)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    drone: int = Field(ge=0)
    """Drone index (0-based, fleet order)."""
    start_s: float
    """Start of the window, show time, s."""
    end_s: float
    """End of the window (exclusive), s."""

    @model_validator(mode="after")
    def _order(self) -> ScheduledDropout:
        if not self.end_s > self.start_s:
            raise ValueError("end_s must be after start_s")
        return self


class RandomDropouts(BaseModel):
    """Random localization losses, independent per drone."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_per_min: float = Field(default=0.0, ge=0.0)
    """Mean number of dropouts per drone per minute (0 = none)."""
    mean_duration_s: float = Field(default=0.5, gt=0.0)
    """Mean duration (exponential distribution), s."""


class GustModel(BaseModel):
    """Random wind gusts per drone plus a steady wind, as horizontal world accelerations."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_per_min: float = Field(default=0.0, ge=0.0)
    """Mean number of gusts per drone per minute (0 = none)."""
    peak_accel_mps2: float = Field(default=0.3, ge=0.0)
    """Typical peak acceleration; each gust draws ``peak · U(0.5, 1.5)``, m/s²."""
    rise_s: float = Field(default=0.5, gt=0.0)
    """Linear rise time to the peak, s."""
    decay_s: float = Field(default=1.5, gt=0.0)
    """Exponential decay time constant after the peak, s."""
    steady_accel_mps2: tuple[float, float] = (0.0, 0.0)
    """Constant wind acceleration [east, north] on every airborne drone, m/s²."""


class ScheduledGust(BaseModel):
    """One gust at a known time, on one drone or all."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    drone: int | None = Field(default=None, ge=0)
    """Drone index, or None for every drone."""
    start_s: float
    """When the gust starts rising, s."""
    accel_mps2: tuple[float, float]
    """Peak acceleration [east, north], m/s²."""
    rise_s: float = Field(default=0.5, gt=0.0)
    decay_s: float = Field(default=1.5, gt=0.0)


class StopFault(BaseModel):
    """A drone that stops responding from ``t_s``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    drone: int = Field(ge=0)
    t_s: float
    """From this show time on, s."""
    mode: Literal["hold_last", "hover", "motors_off"] = "hold_last"
    """``hold_last``: ignores new commands, keeps executing its last one;
    ``hover``: ignores new commands, its own failsafe brakes it to a stop and holds altitude;
    ``motors_off``: the motors stop, the drone falls to the ground and stays there."""
    link_lost: bool = True
    """Whether its link goes down too: link_ok False, no more velocity estimate or battery
    telemetry (external localization poses keep arriving: the cameras still see it)."""


def check_drone_indices(n_drones: int, *specs: list) -> None:
    """Raise ConfigError when a fault names a drone index ≥ N."""
    for group in specs:
        for spec in group:
            d = getattr(spec, "drone", None)
            if d is not None and d >= n_drones:
                raise ConfigError(
                    f"{type(spec).__name__} names drone {d}, the fleet has {n_drones}",
                    hint="drone indices are 0-based in fleet order",
                )


# ---------------------------------------------------------------------------------------------
class DropoutProcess:
    """Which drones' localization is out at a given time (monotonic queries).

    Args:
        n_drones: N.
        scheduled: the scheduled windows (may grow later with :meth:`add`).
        random: the random-dropout spec.
        rng: generator for the random windows.
    """

    def __init__(
        self,
        n_drones: int,
        scheduled: list[ScheduledDropout],
        random: RandomDropouts,
        rng: np.random.Generator,
    ) -> None:
        self.n = n_drones
        self._rng = rng
        self._rate_per_s = random.rate_per_min / 60.0
        self._mean_s = random.mean_duration_s
        self._drone = np.zeros(0, dtype=np.int64)
        self._start = np.zeros(0)
        self._end = np.zeros(0)
        for d in scheduled:
            self.add(d.drone, d.start_s, d.end_s)
        self._r_start = np.full(n_drones, np.inf)
        self._r_end = np.full(n_drones, -np.inf)
        if self._rate_per_s > 0:
            self._r_start = rng.exponential(1.0 / self._rate_per_s, n_drones)
            self._r_end = self._r_start + rng.exponential(self._mean_s, n_drones)
        self.random_windows: list[tuple[int, float, float]] = []
        """Every random window drawn so far (drone, start_s, end_s), for logs and tests."""
        for i in range(n_drones if self._rate_per_s > 0 else 0):
            self.random_windows.append((i, float(self._r_start[i]), float(self._r_end[i])))

    def add(self, drone: int, start_s: float, end_s: float) -> None:
        """Add a scheduled window for ``drone`` over [start_s, end_s)."""
        if not 0 <= drone < self.n:
            raise ShapeError(f"drone index {drone} out of range for {self.n} drones")
        if not end_s > start_s:
            raise ConfigError("a dropout must end after it starts")
        self._drone = np.append(self._drone, drone)
        self._start = np.append(self._start, float(start_s))
        self._end = np.append(self._end, float(end_s))

    def blocked(self, t_s: float) -> np.ndarray:
        """(N,) bool: True where a pose measured at ``t_s`` is lost."""
        out = np.zeros(self.n, dtype=bool)
        if self._drone.size:
            hit = (self._start <= t_s) & (t_s < self._end)
            out[self._drone[hit]] = True
        if self._rate_per_s > 0:
            # Draw the next window for drones whose window is over (lazily, so the horizon is open).
            over = t_s >= self._r_end
            while over.any():
                idx = np.flatnonzero(over)
                gap = self._rng.exponential(1.0 / self._rate_per_s, idx.size)
                dur = self._rng.exponential(self._mean_s, idx.size)
                self._r_start[idx] = self._r_end[idx] + gap
                self._r_end[idx] = self._r_start[idx] + dur
                for i, a, b in zip(idx, self._r_start[idx], self._r_end[idx]):
                    self.random_windows.append((int(i), float(a), float(b)))
                over = t_s >= self._r_end
            out |= (self._r_start <= t_s) & (t_s < self._r_end)
        return out


class GustField:
    """Horizontal wind acceleration on each drone over time (monotonic queries).

    Args:
        n_drones: N.
        model: random-gust and steady-wind spec.
        scheduled: scheduled gusts.
        rng: generator for the random gusts.
    """

    def __init__(
        self,
        n_drones: int,
        model: GustModel,
        scheduled: list[ScheduledGust],
        rng: np.random.Generator,
    ) -> None:
        self.n = n_drones
        self._rng = rng
        self._model = model
        self._rate_per_s = model.rate_per_min / 60.0
        self._steady = np.asarray(model.steady_accel_mps2, dtype=float)
        self._has_steady = bool(np.any(self._steady != 0.0))
        # Active events as parallel arrays (M,), M small.
        self._ev_drone = np.zeros(0, dtype=np.int64)
        self._ev_t0 = np.zeros(0)
        self._ev_amp = np.zeros((0, 2))
        self._ev_rise = np.zeros(0)
        self._ev_decay = np.zeros(0)
        self._next = np.full(n_drones, np.inf)
        if self._rate_per_s > 0:
            self._next = rng.exponential(1.0 / self._rate_per_s, n_drones)
        self._zeros = np.zeros((n_drones, 2))
        self.events: list[tuple[int, float, float, float]] = []
        """Every gust so far (drone, start_s, peak_east_mps2, peak_north_mps2), for logs and tests."""
        for g in scheduled:
            self.add(g.drone, g.start_s, g.accel_mps2, g.rise_s, g.decay_s)

    def add(
        self,
        drone: int | None,
        start_s: float,
        accel_mps2: tuple[float, float],
        rise_s: float = 0.5,
        decay_s: float = 1.5,
    ) -> None:
        """Schedule a gust with peak ``accel_mps2`` [east, north] on ``drone`` (None = all)."""
        if not (rise_s > 0 and decay_s > 0):
            raise ConfigError("gust rise_s and decay_s must be positive")
        drones = np.arange(self.n) if drone is None else np.array([drone])
        if np.any(drones >= self.n) or np.any(drones < 0):
            raise ShapeError(f"drone index {drone} out of range for {self.n} drones")
        amp = np.broadcast_to(np.asarray(accel_mps2, dtype=float), (drones.size, 2))
        self._append(drones, np.full(drones.size, float(start_s)), amp,
                     np.full(drones.size, float(rise_s)), np.full(drones.size, float(decay_s)))

    def _append(self, drones, t0, amp, rise, decay) -> None:
        self._ev_drone = np.concatenate([self._ev_drone, drones.astype(np.int64)])
        self._ev_t0 = np.concatenate([self._ev_t0, t0])
        self._ev_amp = np.concatenate([self._ev_amp, amp])
        self._ev_rise = np.concatenate([self._ev_rise, rise])
        self._ev_decay = np.concatenate([self._ev_decay, decay])
        for d, t, a in zip(drones, t0, amp):
            self.events.append((int(d), float(t), float(a[0]), float(a[1])))

    def accel(self, t_s: float) -> np.ndarray | None:
        """(N, 2) wind acceleration at ``t_s``, or None when there is none (the common case)."""
        if self._rate_per_s > 0 and t_s >= self._next.min():
            m = self._model
            due = np.flatnonzero(t_s >= self._next)
            k = due.size
            ang = self._rng.uniform(-np.pi, np.pi, k)
            peak = m.peak_accel_mps2 * self._rng.uniform(0.5, 1.5, k)
            amp = np.column_stack([peak * np.cos(ang), peak * np.sin(ang)])
            self._append(due, self._next[due].copy(), amp, np.full(k, m.rise_s), np.full(k, m.decay_s))
            self._next[due] += self._rng.exponential(1.0 / self._rate_per_s, k)
        if self._ev_t0.size == 0:
            return (self._zeros + self._steady) if self._has_steady else None
        tau = t_s - self._ev_t0
        done = tau > self._ev_rise + _GUST_TAIL * self._ev_decay
        if done.any():
            keep = ~done
            self._ev_drone, self._ev_t0 = self._ev_drone[keep], self._ev_t0[keep]
            self._ev_amp, self._ev_rise = self._ev_amp[keep], self._ev_rise[keep]
            self._ev_decay, tau = self._ev_decay[keep], tau[keep]
        shape = np.where(
            tau < 0.0,
            0.0,
            np.where(tau < self._ev_rise, tau / self._ev_rise,
                     np.exp(-np.maximum(tau - self._ev_rise, 0.0) / self._ev_decay)),
        )
        out = np.zeros((self.n, 2)) + self._steady
        np.add.at(out, self._ev_drone, self._ev_amp * shape[:, None])
        return out
