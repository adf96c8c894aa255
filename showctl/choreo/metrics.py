"""Summary figures of a compiled show: duration, peak speeds, acceleration and implied tilt.

The tilt a drone needs follows the platform's simplified dynamic model (eq. 20, physical sign):
b_a_h = −k ∘ b_v_h + G ∘ tilt, so tilt = (b_a_h + k ∘ b_v_h) / G per body axis, and the peak tilt
reported is atan(|(b_a_h + k ∘ b_v_h) / G|) (body frame: world horizontal rotated by −ψ).

Imported shows promise only position continuity, so for them the largest velocity jump at a
piece boundary is reported instead of a peak acceleration.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from showctl.compiled import CompiledShow
from showctl.trajectory import derivative_coeffs

SAMPLES_PER_PIECE = 33
"""Points per piece; a 20 s min-jerk piece is sampled every 0.6 s, within 0.1 % of its peaks."""
_CHUNK_PIECES = 20_000  # pieces evaluated at once (~20 MB per derivative)


@dataclass(frozen=True)
class ShowMetrics:
    """Peaks over all drones and the whole show (every piece sampled, see :func:`show_metrics`)."""

    n_drones: int
    duration_s: float
    duration_bars: float | None
    peak_horizontal_speed_mps: float
    peak_climb_speed_mps: float
    peak_descent_speed_mps: float
    peak_horizontal_accel_mps2: float | None
    peak_vertical_accel_mps2: float | None
    peak_tilt_rad: float | None
    peak_yaw_rate_radps: float
    max_velocity_jump_mps: float
    max_altitude_m: float
    n_pieces: int
    origin: str

    def to_dict(self) -> dict:
        return asdict(self)


def velocity_jumps(show: CompiledShow) -> np.ndarray:
    """(N,) largest |Δv| (x, y, z; m/s) at any interior piece boundary of each drone."""
    out = np.zeros(show.n_drones)
    for i, tr in enumerate(show.trajectories.trajectories):
        if tr.n_pieces < 2:
            continue
        d = derivative_coeffs(tr.coeffs, 1)
        h = np.diff(tr.breaks_s)[:-1]
        powers = h[:, None] ** np.arange(d.shape[1])[None, :]  # (K-1, D+1)
        v_end = np.einsum("kj,kja->ka", powers, d[:-1])
        v_start = d[1:, 0, :]
        out[i] = float(np.max(np.linalg.norm((v_end - v_start)[:, :3], axis=1)))
    return out


def show_metrics(show: CompiledShow, samples_per_piece: int = SAMPLES_PER_PIECE) -> ShowMetrics:
    """Measure a show: every polynomial piece of every drone sampled at ``samples_per_piece``
    points (ends and midpoint included), vectorized over pieces in chunks. Pure."""
    trajs = show.trajectories.trajectories
    coeffs = np.concatenate([t.coeffs for t in trajs])  # (P, D+1, 4)
    h = np.concatenate([np.diff(t.breaks_s) for t in trajs])  # (P,)
    u = np.linspace(0.0, 1.0, samples_per_piece)
    prof = show.profile
    k = np.asarray(prof.drag_per_s)
    G = np.asarray(prof.tilt_gain_mps2)
    d1, d2 = derivative_coeffs(coeffs, 1), derivative_coeffs(coeffs, 2)
    hs = cl = de = ha = va = tilt = yr = 0.0
    zmax = -np.inf
    for s in range(0, coeffs.shape[0], _CHUNK_PIECES):
        sl = slice(s, s + _CHUNK_PIECES)
        powers = (h[sl, None] * u[None, :])[..., None] ** np.arange(coeffs.shape[1])  # (p, S, D+1)
        p = np.matmul(powers, coeffs[sl])  # (p, S, 4)
        v = np.matmul(powers, d1[sl])
        a = np.matmul(powers, d2[sl])
        hs = max(hs, float(np.hypot(v[..., 0], v[..., 1]).max()))
        cl = max(cl, float(v[..., 2].max()))
        de = max(de, float((-v[..., 2]).max()))
        ha = max(ha, float(np.hypot(a[..., 0], a[..., 1]).max()))
        va = max(va, float(np.abs(a[..., 2]).max()))
        yr = max(yr, float(np.abs(v[..., 3]).max()))
        zmax = max(zmax, float(p[..., 2].max()))
        c, sn = np.cos(p[..., 3]), np.sin(p[..., 3])
        # World → body by −ψ: b = [c·x + s·y, −s·x + c·y].
        bv = np.stack([c * v[..., 0] + sn * v[..., 1], -sn * v[..., 0] + c * v[..., 1]], axis=-1)
        ba = np.stack([c * a[..., 0] + sn * a[..., 1], -sn * a[..., 0] + c * a[..., 1]], axis=-1)
        w = (ba + k * bv) / G
        tilt = max(tilt, float(np.arctan(np.linalg.norm(w, axis=-1)).max()))
    n = show.n_drones
    compiled = show.origin == "compiled"
    jumps = velocity_jumps(show)
    bars = None if show.music is None else show.duration_s / (show.music.beats_per_bar * show.music.beat_s)
    return ShowMetrics(
        n_drones=n,
        duration_s=show.duration_s,
        duration_bars=bars,
        peak_horizontal_speed_mps=hs,
        peak_climb_speed_mps=max(cl, 0.0),
        peak_descent_speed_mps=max(de, 0.0),
        peak_horizontal_accel_mps2=ha if compiled else None,
        peak_vertical_accel_mps2=va if compiled else None,
        peak_tilt_rad=tilt if compiled else None,
        peak_yaw_rate_radps=yr,
        max_velocity_jump_mps=float(jumps.max()) if jumps.size else 0.0,
        max_altitude_m=zmax,
        n_pieces=int(coeffs.shape[0]),
        origin=show.origin,
    )


def degrees(rad: float | None) -> float | None:
    return None if rad is None else math.degrees(rad)
