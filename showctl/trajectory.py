"""Trajectories: piecewise polynomials per drone with exact derivatives, evaluated vectorized.

A drone's trajectory is K pieces; piece k covers [breaks[k], breaks[k+1]) and holds a
polynomial per axis (x, y, z, yaw) in local time τ = t − breaks[k]:

    q_axis(t) = Σ_j coeffs[k, j, axis] · τ^j

Outside [start, end] the trajectory holds its end pose with zero derivatives.
A :class:`TrajectorySet` packs all drones' pieces in one flat array so that evaluating N drones at
T times is one ``searchsorted`` and one Horner loop over the degree, never a loop over drones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from math import factorial

import numpy as np

from showctl.errors import ShapeError

AXES = ("x", "y", "z", "yaw")
N_AXES = 4


@dataclass(frozen=True)
class Trajectory:
    """One drone's piecewise polynomial.

    Attributes:
        breaks_s: (K+1,) strictly increasing piece boundaries, seconds.
        coeffs: (K, D+1, 4) power-basis coefficients in local time, axes x, y, z (m), yaw (rad).
        sources: (K,) index of the source (YAML line) that made each piece, −1 when unknown.
    """

    breaks_s: np.ndarray
    coeffs: np.ndarray
    sources: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        b = np.asarray(self.breaks_s, dtype=float)
        c = np.asarray(self.coeffs, dtype=float)
        if b.ndim != 1 or b.size < 2:
            raise ShapeError(f"breaks_s must be (K+1,) with K ≥ 1, got {b.shape}")
        if c.ndim != 3 or c.shape[0] != b.size - 1 or c.shape[2] != N_AXES:
            raise ShapeError(f"coeffs must be (K, D+1, 4) with K={b.size - 1}, got {c.shape}")
        if not np.all(np.diff(b) > 0):
            raise ShapeError("breaks_s must be strictly increasing")
        s = (
            np.full(b.size - 1, -1, dtype=np.int64)
            if self.sources is None
            else np.asarray(self.sources, dtype=np.int64)
        )
        if s.shape != (b.size - 1,):
            raise ShapeError(f"sources must be (K,), got {s.shape}")
        object.__setattr__(self, "breaks_s", b)
        object.__setattr__(self, "coeffs", c)
        object.__setattr__(self, "sources", s)

    @property
    def n_pieces(self) -> int:
        return self.coeffs.shape[0]

    @property
    def degree(self) -> int:
        return self.coeffs.shape[1] - 1

    @property
    def start_s(self) -> float:
        return float(self.breaks_s[0])

    @property
    def end_s(self) -> float:
        return float(self.breaks_s[-1])

    def evaluate(self, t_s: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Pose (or its derivative) at times ``t_s``: shape ``t_s.shape + (4,)``."""
        return TrajectorySet([self]).evaluate(np.asarray(t_s, dtype=float), derivative)[..., 0, :]

    def with_degree(self, degree: int) -> Trajectory:
        """The same curve with coefficients zero-padded to ``degree``."""
        if degree < self.degree:
            raise ShapeError("cannot lower the degree of a trajectory")
        pad = np.zeros((self.n_pieces, degree - self.degree, N_AXES))
        return Trajectory(self.breaks_s, np.concatenate([self.coeffs, pad], axis=1), self.sources)

    @staticmethod
    def concatenate(parts: Sequence[Trajectory]) -> Trajectory:
        """Join trajectories end to start (each part's start must equal the previous end)."""
        if not parts:
            raise ShapeError("nothing to concatenate")
        deg = max(p.degree for p in parts)
        parts = [p.with_degree(deg) for p in parts]
        for a, b in zip(parts, parts[1:]):
            if abs(a.end_s - b.start_s) > 1e-9:
                raise ShapeError(f"gap between trajectory parts at {a.end_s} / {b.start_s}")
        breaks = np.concatenate([parts[0].breaks_s] + [p.breaks_s[1:] for p in parts[1:]])
        return Trajectory(
            breaks,
            np.concatenate([p.coeffs for p in parts]),
            np.concatenate([p.sources for p in parts]),
        )


def derivative_coeffs(coeffs: np.ndarray, order: int) -> np.ndarray:
    """Coefficients of the ``order``-th derivative in the same power basis (degree kept).

    Args:
        coeffs: (..., D+1, A) coefficients over the degree axis −2.
    """
    if order == 0:
        return coeffs
    d1 = coeffs.shape[-2]
    j = np.arange(d1)
    # d^r/dτ^r τ^j = j!/(j−r)! τ^(j−r)
    scale = np.array([factorial(i) / factorial(i - order) if i >= order else 0.0 for i in j])
    out = np.zeros_like(coeffs)
    if order < d1:
        out[..., : d1 - order, :] = (coeffs * scale[:, None])[..., order:, :]
    return out


class TrajectorySet:
    """All drones' trajectories, packed for vectorized evaluation.

    Args:
        trajectories: one :class:`Trajectory` per drone (degrees may differ; padded to the max).
    """

    def __init__(self, trajectories: Sequence[Trajectory]) -> None:
        if len(trajectories) == 0:
            raise ShapeError("a trajectory set needs at least one drone")
        deg = max(t.degree for t in trajectories)
        self.trajectories: tuple[Trajectory, ...] = tuple(t.with_degree(deg) for t in trajectories)
        self.n_drones = len(self.trajectories)
        self.degree = deg
        counts = np.array([t.n_pieces for t in self.trajectories])
        self._first_piece = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self._counts = counts
        self._coeffs = np.concatenate([t.coeffs for t in self.trajectories])  # (P, D+1, 4)
        starts = np.concatenate([t.breaks_s[:-1] for t in self.trajectories])
        self._piece_start = starts
        self._start = np.array([t.start_s for t in self.trajectories])
        self._end = np.array([t.end_s for t in self.trajectories])
        # Sorted key: drone index dominates, local break time orders within a drone.
        span = float(np.max(self._end) - np.min(self._start)) + 1.0
        self._span = span
        self._keys = (
            np.repeat(np.arange(self.n_drones), counts) * span + (starts - np.min(self._start))
        )
        self._t0 = float(np.min(self._start))
        self._deriv_cache: dict[int, np.ndarray] = {0: self._coeffs}

    @property
    def start_s(self) -> float:
        return float(self._start.min())

    @property
    def end_s(self) -> float:
        return float(self._end.max())

    def _coeffs_for(self, derivative: int) -> np.ndarray:
        if derivative not in self._deriv_cache:
            self._deriv_cache[derivative] = derivative_coeffs(self._coeffs, derivative)
        return self._deriv_cache[derivative]

    def piece_index(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat piece index and clamped time for every (time, drone).

        Args:
            t_s: (T,) times.
        Returns:
            (T, N) flat piece indices and (T, N) times clamped into each drone's span.
        """
        t = np.clip(t_s[:, None], self._start[None, :], self._end[None, :])
        keys = np.arange(self.n_drones)[None, :] * self._span + (t - self._t0)
        idx = np.searchsorted(self._keys, keys, side="right") - 1
        lo = self._first_piece[None, :]
        idx = np.clip(idx, lo, lo + self._counts[None, :] - 1)
        return idx, t

    def evaluate(self, t_s: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Pose or a derivative of it for all drones.

        Args:
            t_s: scalar or (T,) times in seconds.
            derivative: 0 pose, 1 velocity, 2 acceleration, 3 jerk.
        Returns:
            (N, 4) for a scalar time, else (T, N, 4). Outside a drone's span its derivatives are 0.
        """
        t_arr = np.asarray(t_s, dtype=float)
        scalar = t_arr.ndim == 0
        t_flat = t_arr.reshape(-1)
        idx, t = self.piece_index(t_flat)
        tau = t - self._piece_start[idx]
        c = self._coeffs_for(derivative)[idx]  # (T, N, D+1, 4)
        out = c[..., -1, :].copy()
        for j in range(c.shape[-2] - 2, -1, -1):
            out = out * tau[..., None] + c[..., j, :]
        if derivative > 0:
            outside = (t_flat[:, None] < self._start[None, :]) | (t_flat[:, None] > self._end[None, :])
            out[outside] = 0.0
        return out[0] if scalar else out

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        return self.evaluate(t_s, 0)

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        return self.evaluate(t_s, 1)

    def acceleration(self, t_s: np.ndarray | float) -> np.ndarray:
        return self.evaluate(t_s, 2)

    def source_at(self, t_s: float) -> np.ndarray:
        """(N,) source index of the piece each drone flies at ``t_s``."""
        idx, _ = self.piece_index(np.array([t_s], dtype=float))
        sources = np.concatenate([tr.sources for tr in self.trajectories])
        return sources[idx[0]]

    def all_breaks_s(self) -> np.ndarray:
        """Sorted unique piece boundaries of all drones."""
        return np.unique(np.concatenate([t.breaks_s for t in self.trajectories]))
