"""What the platform can fly: peak speeds, accelerations and yaw rate of a move's pieces.

Peaks are measured on the fitted polynomials at ``SAMPLES`` points per piece, and for straight
moves also by the exact formulas of their profile (min-jerk: 1.875·D/T and 5.7735·D/T²), so a
sampled peak never hides a slightly higher true one where the exact value is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from showctl.platform import PlatformProfile
from showctl.trajectory import derivative_coeffs

SAMPLES = 17
"""Points per piece (ends included, midpoint too) where the polynomials are evaluated;
pieces of curved moves last at most 0.5 s, so samples are at most 31 ms apart."""
REL_TOL = 1e-9


@dataclass
class Peaks:
    """Per-drone peaks over a move, each (n,): m/s, m/s², rad/s."""

    h_speed: np.ndarray
    h_accel: np.ndarray
    climb: np.ndarray
    descent: np.ndarray
    yaw_rate: np.ndarray

    def merged(self, other: Peaks | None) -> Peaks:
        if other is None:
            return self
        return Peaks(*(np.maximum(a, b) for a, b in zip(self.astuple(), other.astuple())))

    def astuple(self) -> tuple[np.ndarray, ...]:
        return (self.h_speed, self.h_accel, self.climb, self.descent, self.yaw_rate)


def _eval(coeffs: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """coeffs (n, K, D+1, 4), powers (K, S, D+1) of τ → values (K, S, n, 4), one batched matmul."""
    n, k, d1, a = coeffs.shape
    c = np.ascontiguousarray(np.moveaxis(coeffs, 0, 2)).reshape(k, d1, n * a)  # (K, D+1, n·4)
    return np.matmul(powers, c).reshape(k, powers.shape[1], n, a)


def sampled_peaks(coeffs: np.ndarray, h_s: np.ndarray, samples: int = SAMPLES) -> Peaks:
    """Peaks of the pieces ``coeffs`` (n, K, D+1, 4) with lengths ``h_s`` (K,)."""
    tau = h_s[:, None] * np.linspace(0.0, 1.0, samples)[None, :]
    powers = tau[..., None] ** np.arange(coeffs.shape[2])  # (K, S, D+1)
    v = _eval(derivative_coeffs(coeffs, 1), powers)
    a = _eval(derivative_coeffs(coeffs, 2), powers)
    n = coeffs.shape[0]

    def per_drone(x: np.ndarray, how) -> np.ndarray:  # type: ignore[no-untyped-def]
        return how(x.reshape(-1, n), axis=0)

    hs = per_drone(np.hypot(v[..., 0], v[..., 1]), np.max)
    ha = per_drone(np.hypot(a[..., 0], a[..., 1]), np.max)
    climb = per_drone(v[..., 2], np.max)
    sink = per_drone(v[..., 2], np.min)
    yr = per_drone(np.abs(v[..., 3]), np.max)
    return Peaks(hs, ha, np.maximum(climb, 0.0), np.maximum(-sink, 0.0), yr)


LIMITS = (
    ("horizontal speed", "max_horizontal_speed_mps", "m/s"),
    ("horizontal acceleration", "max_horizontal_accel_mps2", "m/s²"),
    ("climb speed", "max_climb_speed_mps", "m/s"),
    ("descent speed", "max_descent_speed_mps", "m/s"),
    ("yaw rate", "max_yaw_rate_radps", "rad/s"),
)


@dataclass(frozen=True)
class Violation:
    """The worst excess of one limit in a move."""

    what: str
    field: str
    unit: str
    value: float
    limit: float
    drone: int
    """Index into the move's drones."""

    @property
    def ratio(self) -> float:
        return self.value / self.limit


def violations(peaks: Peaks, profile: PlatformProfile) -> list[Violation]:
    """Every limit exceeded (worst drone each), worst ratio first."""
    out = []
    for (what, field, unit), values in zip(LIMITS, peaks.astuple()):
        limit = float(getattr(profile, field))
        if values.size == 0:
            continue
        i = int(np.argmax(values))
        if values[i] > limit * (1 + REL_TOL):
            out.append(Violation(what, field, unit, float(values[i]), limit, i))
    return sorted(out, key=lambda v: -v.ratio)


def worst_drones(peaks: Peaks, profile: PlatformProfile, k: int = 4) -> np.ndarray:
    """Indices of the (up to k) drones whose peaks are highest relative to the limits."""
    ratios = np.max(
        np.stack([vals / float(getattr(profile, f)) for (_, f, _), vals in zip(LIMITS, peaks.astuple())]),
        axis=0,
    )
    return np.argsort(-ratios)[:k]
