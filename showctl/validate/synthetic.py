"""Synthetic shows for benchmarks: many drones on a lattice, wandering smoothly and apart.

:func:`lattice_show` builds a :class:`~showctl.compiled.CompiledShow` straight from trajectory
pieces (no compiler): drones sit on a cubic lattice of spacing ``spacing_m`` and fly through
waypoints every ``piece_s`` seconds — a common move of the whole lattice every other piece
(up to ``move_m`` per axis) plus a private offset of at most ``wander_m`` — joined by quintic Hermite pieces with zero acceleration at the
waypoints (continuous to acceleration). Any two drones stay at least
``spacing_m − 2·wander_m·1.25`` apart (a quintic Hermite piece with these end conditions stays
within 1.25 × the larger end offset), which is well above the minimum separation.
"""

from __future__ import annotations

import numpy as np

from showctl.compiled import CompiledShow, SourceRef
from showctl.platform import PlatformProfile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet


def hermite_quintic(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, length_s: float) -> np.ndarray:
    """Coefficients (..., 6, A) of the quintic with p, v given and a = 0 at both ends of [0, T]."""
    t = length_s
    dp = p1 - p0
    c3 = (10 * dp - (6 * v0 + 4 * v1) * t) / t**3
    c4 = (-15 * dp + (8 * v0 + 7 * v1) * t) / t**4
    c5 = (6 * dp - 3 * (v0 + v1) * t) / t**5
    z = np.zeros_like(p0)
    return np.stack([p0, v0, z, c3, c4, c5], axis=-2)


def lattice_show(
    n_drones: int = 1000,
    duration_s: float = 600.0,
    *,
    spacing_m: float = 3.0,
    wander_m: float = 0.5,
    move_m: float = 4.0,
    piece_s: float = 4.0,
    seed: int = 0,
) -> CompiledShow:
    """A separated, smooth n-drone show of ``duration_s`` (airborne from start to end).

    Args:
        n_drones: drones, placed on the smallest cubic lattice that holds them.
        duration_s: show length, seconds.
        spacing_m: lattice spacing.
        wander_m: largest private waypoint offset of a drone.
        move_m: largest horizontal move of the whole lattice per axis on a moving piece.
        piece_s: seconds between waypoints.
        seed: for ``numpy.random.default_rng``.
    """
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n_drones ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n_drones]
    centre = (g - (side - 1) / 2) * spacing_m
    centre[:, 2] += (side - 1) / 2 * spacing_m + 3.0
    k = max(1, int(round(duration_s / piece_s)))
    # The lattice holds on even pieces and moves as a whole on odd ones (a bounded random walk,
    # at most move_m per axis per move): formations and transitions, as in a show.
    steps = rng.uniform(-move_m, move_m, (k + 1, 3)) * np.array([1.0, 1.0, 0.0])
    steps[::2] = 0.0
    steps[0] = 0.0
    drift = np.clip(np.cumsum(steps, axis=0), -2 * move_m, 2 * move_m)
    off = rng.normal(size=(k + 1, n_drones, 3))
    off *= (wander_m * rng.uniform(0, 1, (k + 1, n_drones, 1)) ** (1 / 3)) / np.linalg.norm(off, axis=-1, keepdims=True)
    off[[0, -1]] = 0.0
    way = centre[None] + drift[:, None, :] + off  # (k+1, N, 3)
    vel = np.zeros_like(way)
    vel[1:-1] = (way[2:] - way[:-2]) / (2 * piece_s)
    yaw = np.zeros((k + 1, n_drones, 1))
    yaw[1:-1] = rng.uniform(-0.5, 0.5, (k - 1, n_drones, 1))
    pos4 = np.concatenate([way, yaw], axis=-1)
    vel4 = np.concatenate([vel, np.zeros_like(yaw)], axis=-1)
    coeffs = hermite_quintic(pos4[:-1], vel4[:-1], pos4[1:], vel4[1:], piece_s)  # (k, N, 6, 4)
    breaks = np.arange(k + 1) * piece_s
    src = np.arange(k) % 8
    trajs = [Trajectory(breaks, coeffs[:, i], src) for i in range(n_drones)]
    half = side / 2 * spacing_m + float(np.abs(drift).max()) + 3.0
    top = float(centre[:, 2].max()) + wander_m * 2 + 3.0
    stage = Stage(geofence=Geofence(min_m=(-half, -half, 0.0), max_m=(half, half, top)), floor_release_height_m=1.0)
    return CompiledShow(
        name=f"lattice-{n_drones}",
        drone_names=tuple(f"d{i:04d}" for i in range(n_drones)),
        trajectories=TrajectorySet(trajs),
        homes_m=way[0],
        stage=stage,
        profile=PlatformProfile(battery_flight_time_s=max(1500.0, duration_s + 400.0)),
        sources=tuple(SourceRef("<synthetic>", line=i + 1, label=f"wander {i}") for i in range(8)),
        origin="compiled",
    )
