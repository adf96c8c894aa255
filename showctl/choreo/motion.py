"""Analytic motions of a move: exact position, velocity and acceleration of n drones at any time.

Each motion is defined on local time t ∈ [0, T] and is at rest at both ends. ``evaluate(t)``
returns three (n, len(t), 3) arrays (m, m/s, m/s²); ``knots()`` returns the (K+1,) local times
where the compiler fits quintic Hermite pieces (profile breakpoints included, pieces ≤ ``h_max``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from showctl.choreo.profiles import (
    MIN_JERK_PEAK_ACCEL,
    MIN_JERK_PEAK_SPEED,
    RAMP_PEAK_ACCEL,
    Triple,
    envelope,
    min_jerk,
    ramp_profile,
)

PIECE_S = 0.5
"""Longest Hermite piece for curved motions (s): the fit error of a 1 rad/s, 10 m orbit is ~µm."""
MAX_MOVE_PIECES = 200_000
"""Most pieces one move may be cut into (guards memory before any array is made)."""


class TooManyPieces(ValueError):
    """A move would need more than :data:`MAX_MOVE_PIECES` pieces."""


def _split(edges: list[float], h_max: float, min_pieces: int = 1) -> np.ndarray:
    """Knots subdividing each interval of ``edges`` into pieces no longer than ``h_max``."""
    total = sum(max(min_pieces, math.ceil((b - a) / h_max - 1e-9)) for a, b in zip(edges, edges[1:]) if b - a > 1e-12)
    if total > MAX_MOVE_PIECES:
        raise TooManyPieces(f"the move would need {total} pieces (at most {MAX_MOVE_PIECES})")
    out = [edges[0]]
    for a, b in zip(edges, edges[1:]):
        if b - a <= 1e-12:
            continue
        k = max(min_pieces, math.ceil((b - a) / h_max - 1e-9))
        out.extend(np.linspace(a, b, k + 1)[1:].tolist())
    return np.asarray(out)


@dataclass
class Profile:
    """A common scalar time profile: ``min_jerk`` (ramp_s unused) or ``ramp``."""

    duration_s: float
    kind: str = "min_jerk"
    ramp_s: float = 0.0

    def __call__(self, t_s: np.ndarray) -> Triple:
        if self.kind == "min_jerk":
            return min_jerk(t_s, self.duration_s)
        return ramp_profile(t_s, self.duration_s, self.ramp_s)

    def edges(self) -> list[float]:
        T = self.duration_s
        if self.kind == "min_jerk":
            return [0.0, T]
        tr = min(self.ramp_s, T / 2)
        return sorted({0.0, tr, T - tr, T})


@dataclass
class Straight:
    """p_i(t) = a_i + (b_i − a_i)·s(t): straight lines, one common profile (CAPT's condition)."""

    start_m: np.ndarray  # (n, 3)
    end_m: np.ndarray  # (n, 3)
    profile: Profile
    pieces: int = 1

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def evaluate(self, t_s: np.ndarray) -> Triple:
        s, ds, dds = self.profile(t_s)
        d = (self.end_m - self.start_m)[:, None, :]
        return self.start_m[:, None, :] + d * s[None, :, None], d * ds[None, :, None], d * dds[None, :, None]

    def exact_peaks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(n,) exact peak horizontal speed, horizontal acceleration, climb and descent speed.

        min-jerk: ṡ_max = 1.875/T, |s̈|_max = 5.7735/T²; ramp: φ̇_max = r, |φ̈|_max = 1.5·r/T_r.
        """
        T = self.duration_s
        if self.profile.kind == "min_jerk":
            k1, k2 = MIN_JERK_PEAK_SPEED / T, MIN_JERK_PEAK_ACCEL / T**2
        else:
            tr = min(self.profile.ramp_s, T / 2)
            r = 1.0 / (T - tr)
            k1, k2 = r, RAMP_PEAK_ACCEL * r / tr
        d = self.end_m - self.start_m
        dxy = np.hypot(d[:, 0], d[:, 1])
        return dxy * k1, dxy * k2, np.maximum(d[:, 2], 0) * k1, np.maximum(-d[:, 2], 0) * k1

    def knots(self) -> np.ndarray:
        if self.profile.kind == "min_jerk":
            # One quintic is exact; more pieces only when yaw needs them.
            return np.linspace(0.0, self.duration_s, self.pieces + 1)
        # The ramps are degree 4 in t and the cruise linear: one exact quintic piece each.
        return np.asarray(self.profile.edges())


@dataclass
class Orbit:
    """Rotation about the axis k through c by θ(t) = θ_total·φ(t) (Rodrigues' formula):

    r(θ) = r0 cos θ + (k × r0) sin θ + k (k·r0)(1 − cos θ),
    ṙ = θ̇ (k × r),   r̈ = θ̈ (k × r) + θ̇² k × (k × r).
    """

    start_m: np.ndarray  # (n, 3)
    center_m: np.ndarray  # (3,)
    axis: np.ndarray  # (3,) unit
    angle_rad: float
    profile: Profile

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def evaluate(self, t_s: np.ndarray) -> Triple:
        phi, dphi, ddphi = self.profile(t_s)
        th, dth, ddth = (self.angle_rad * x for x in (phi, dphi, ddphi))
        k = self.axis
        r0 = (self.start_m - self.center_m)[:, None, :]  # (n, 1, 3)
        kxr0 = np.cross(k, r0)
        kdot = (r0 @ k)[..., None]
        c, s = np.cos(th)[None, :, None], np.sin(th)[None, :, None]
        r = r0 * c + kxr0 * s + k * kdot * (1 - c)
        kxr = np.cross(k, r)
        kxkxr = np.cross(k, kxr)
        v = dth[None, :, None] * kxr
        a = ddth[None, :, None] * kxr + (dth**2)[None, :, None] * kxkxr
        return self.center_m + r, v, a

    def knots(self) -> np.ndarray:
        return _split(self.profile.edges(), PIECE_S, 2)


@dataclass
class WaveMotion:
    """d_i(t) = A·e(t)·sin(ω t − φ_i)·u along unit direction u; each drone ends where it began."""

    start_m: np.ndarray  # (n, 3)
    direction: np.ndarray  # (3,) unit
    amplitude_m: float
    period_s: float
    phases_rad: np.ndarray  # (n,)
    duration: float
    ramp_s: float

    @property
    def duration_s(self) -> float:
        return self.duration

    def evaluate(self, t_s: np.ndarray) -> Triple:
        t = np.asarray(t_s, dtype=float)
        e, de, dde = envelope(t, self.duration, self.ramp_s)
        w = 2 * math.pi / self.period_s
        arg = w * t[None, :] - self.phases_rad[:, None]
        sn, cs = np.sin(arg), np.cos(arg)
        A = self.amplitude_m
        d = A * e * sn
        dd = A * (de * sn + e * w * cs)
        ddd = A * (dde * sn + 2 * de * w * cs - e * w**2 * sn)
        u = self.direction
        return (self.start_m[:, None, :] + d[..., None] * u, dd[..., None] * u, ddd[..., None] * u)

    def knots(self) -> np.ndarray:
        tr = min(self.ramp_s, self.duration / 2)
        edges = sorted({0.0, tr, self.duration - tr, self.duration})
        return _split(edges, min(PIECE_S, self.period_s / 8), 2)


@dataclass
class SplinePath:
    """p_i(t) = S_i(M·φ(t)), S_i a natural C2 cubic spline through the drone's M+1 points at
    parameters 0..M; ṗ = S′·M φ̇, p̈ = S″·(M φ̇)² + S′·M φ̈ (zero at both ends since φ̇ = φ̈ = 0)."""

    points_m: np.ndarray  # (n, M+1, 3)
    profile: Profile

    def __post_init__(self) -> None:
        m = self.points_m.shape[1] - 1
        self._m = m
        u = np.arange(m + 1, dtype=float)
        # One spline over all drones at once: y has shape (M+1, n, 3).
        self._spline = CubicSpline(u, np.swapaxes(self.points_m, 0, 1), bc_type="natural", axis=0)

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def evaluate(self, t_s: np.ndarray) -> Triple:
        phi, dphi, ddphi = self.profile(t_s)
        u = self._m * phi
        s0 = np.moveaxis(self._spline(u), 1, 0)  # (n, T, 3)
        s1 = np.moveaxis(self._spline(u, 1), 1, 0)
        s2 = np.moveaxis(self._spline(u, 2), 1, 0)
        du, ddu = (self._m * dphi)[None, :, None], (self._m * ddphi)[None, :, None]
        return s0, s1 * du, s2 * du**2 + s1 * ddu

    def knots(self) -> np.ndarray:
        # Times where the parameter crosses a waypoint (spline joints), found on a fine grid.
        T = self.duration_s
        grid = np.linspace(0.0, T, 4097)
        u = self._m * self.profile(grid)[0]
        crossings = np.interp(np.arange(1, self._m), u, grid).tolist() if self._m > 1 else []
        edges = sorted(set(self.profile.edges()) | set(crossings))
        return _split(edges, PIECE_S, 1 if len(edges) > 2 else 4)


@dataclass
class Still:
    """Hold: p_i(t) = p_i."""

    start_m: np.ndarray
    duration: float

    @property
    def duration_s(self) -> float:
        return self.duration

    def evaluate(self, t_s: np.ndarray) -> Triple:
        t = np.asarray(t_s, dtype=float)
        p = np.broadcast_to(self.start_m[:, None, :], (self.start_m.shape[0], t.size, 3)).copy()
        return p, np.zeros_like(p), np.zeros_like(p)

    def knots(self) -> np.ndarray:
        return np.array([0.0, self.duration])
