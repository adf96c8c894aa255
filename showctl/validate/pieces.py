"""A flat table of every drone's polynomial pieces, for checks that work piece by piece.

:class:`PieceTable` packs the P pieces of all N drones (coefficients, start, length, drone,
source) and finds the piece a drone flies at a time, for many (drone, time) pairs at once — the
per-pair look-up that :meth:`TrajectorySet.piece_index` (all drones at each time) does not give.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from showctl.trajectory import TrajectorySet, derivative_coeffs
from showctl.validate.polynomials import taylor_shift


@dataclass(frozen=True)
class PieceTable:
    """All pieces of a show, drone after drone, in time order within a drone.

    Attributes:
        coeffs: (P, D+1, 4) power-basis coefficients in local time τ (x, y, z m; yaw rad).
        start_s: (P,) piece start times.
        length_s: (P,) piece lengths (> 0).
        drone: (P,) drone index of each piece.
        source: (P,) source index (into CompiledShow.sources), −1 when unknown.
        first: (N,) index of each drone's first piece; count: (N,) pieces per drone.
        drone_start_s, drone_end_s: (N,) each drone's trajectory span.
    """

    coeffs: np.ndarray
    start_s: np.ndarray
    length_s: np.ndarray
    drone: np.ndarray
    source: np.ndarray
    first: np.ndarray
    count: np.ndarray
    drone_start_s: np.ndarray
    drone_end_s: np.ndarray
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @staticmethod
    def from_set(trajectories: TrajectorySet) -> PieceTable:
        trs = trajectories.trajectories
        count = np.array([t.n_pieces for t in trs])
        first = np.concatenate([[0], np.cumsum(count)[:-1]])
        return PieceTable(
            coeffs=np.concatenate([t.coeffs for t in trs]),
            start_s=np.concatenate([t.breaks_s[:-1] for t in trs]),
            length_s=np.concatenate([np.diff(t.breaks_s) for t in trs]),
            drone=np.repeat(np.arange(len(trs)), count),
            source=np.concatenate([t.sources for t in trs]),
            first=first,
            count=count,
            drone_start_s=np.array([t.start_s for t in trs]),
            drone_end_s=np.array([t.end_s for t in trs]),
        )

    @property
    def n_pieces(self) -> int:
        return int(self.start_s.size)

    @property
    def end_s(self) -> np.ndarray:
        return self.start_s + self.length_s

    def derivative(self, order: int) -> np.ndarray:
        """(P, D+1, 4) coefficients of the ``order``-th time derivative, in local time τ."""
        key = ("d", order)
        if key not in self._cache:
            self._cache[key] = derivative_coeffs(self.coeffs, order)
        return self._cache[key]

    def columns(self, order: int, ax: int) -> list[np.ndarray]:
        """Contiguous (P,) coefficient columns of one axis of one derivative (cached)."""
        key = ("col", order, ax)
        if key not in self._cache:
            c = self.derivative(order)
            self._cache[key] = [np.ascontiguousarray(c[:, j, ax]) for j in range(c.shape[1])]
        return self._cache[key]

    def at(self, k: np.ndarray, tau_s: np.ndarray, order: int = 0, axes: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
        """The order-th derivative of pieces ``k`` at local times ``tau_s`` (any equal shapes S).

        Returns:
            S + (len(axes),). Horner over scalar gathers of each coefficient column.
        """
        out = np.empty(np.shape(k) + (len(axes),))
        for a, ax in enumerate(axes):
            col = self.columns(order, ax)
            o = col[-1][k]
            for c in col[-2::-1]:
                o *= tau_s
                o += c[k]
            out[..., a] = o
        return out

    def end_values(self, order: int = 0) -> np.ndarray:
        """(P, 3) x, y, z of the order-th derivative at each piece's end (τ = length)."""
        key = ("end", order)
        if key not in self._cache:
            self._cache[key] = self.at(np.arange(self.n_pieces), self.length_s, order)
        return self._cache[key]

    def sample(self, t_s: np.ndarray, order: int = 0, axes: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
        """All drones at times ``t_s``: the order-th derivative of the chosen axes, (T, N, len(axes)).

        Same values as :meth:`TrajectorySet.evaluate` (end poses held, derivatives 0 outside a
        drone's span), computed axis by axis with scalar gathers — several times faster for the
        long sample grids of a whole-show check.
        """
        t = np.asarray(t_s, dtype=float)
        n = self.count.size
        key = t.tobytes()
        last = self._cache.get("loc")
        if last is None or last[0] != key:  # the same grid is sampled for several derivatives
            drones = np.broadcast_to(np.arange(n)[None, :], (t.size, n))
            tt = np.broadcast_to(t[:, None], (t.size, n))
            idx = self.locate(drones.ravel(), tt.ravel()).reshape(t.size, n)
            clamped = np.clip(tt, self.drone_start_s[None, :], self.drone_end_s[None, :])
            outside = (tt < self.drone_start_s[None, :]) | (tt > self.drone_end_s[None, :])
            self._cache["loc"] = (key, (idx, clamped - self.start_s[idx], outside))
        idx, tau, outside = self._cache["loc"][1]
        out = self.at(idx, tau, order, axes)
        if order > 0:
            out[outside] = 0.0
        return out

    def locate(self, drone: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """Flat index of the piece drone ``drone[m]`` flies at ``t_s[m]`` (clamped into its span).

        Args:
            drone: (M,) drone indices; t_s: (M,) times.
        Returns:
            (M,) piece indices; a time on a break belongs to the piece that starts there.
        """
        drone = np.asarray(drone, dtype=np.int64)
        t = np.asarray(t_s, dtype=float)
        lo = self.first[drone]
        hi = lo + self.count[drone] - 1
        # Searching each drone's own breaks: one global searchsorted on (drone, time) keys.
        span = float(self.drone_end_s.max() - self.start_s.min()) + 1.0
        t0 = float(self.start_s.min())
        keys = self.drone * span + (self.start_s - t0)
        q = drone * span + (np.clip(t, self.drone_start_s[drone], self.drone_end_s[drone]) - t0)
        idx = np.searchsorted(keys, q, side="right") - 1
        return np.clip(idx, lo, hi)

    def segment(self, drone: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position polynomial of each drone from ``t_s`` on, and until when it is valid.

        Before a drone's start and after its end it holds its end pose (a constant).

        Args:
            drone: (M,), t_s: (M,).
        Returns:
            coeffs (M, D+1, 3) of x, y, z in s = t − t_s; valid_until_s (M,) (the next break,
            +inf after the drone's end).
        """
        drone = np.asarray(drone, dtype=np.int64)
        t = np.asarray(t_s, dtype=float)
        k = self.locate(drone, t)
        start, end = self.drone_start_s[drone], self.drone_end_s[drone]
        tau = np.clip(t, start, end) - self.start_s[k]
        c = taylor_shift(self.coeffs[k, :, :3], tau)
        holding = (t < start) | (t >= end)
        if holding.any():
            c[holding, 1:, :] = 0.0  # the pose at the clamped time, held
        until = np.where(t < start, start, np.where(t >= end, np.inf, self.end_s[k]))
        return c, until
