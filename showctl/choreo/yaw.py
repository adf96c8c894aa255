"""Yaw during a move: fixed heading, face a centre, or face the direction of travel.

The *target* heading ψ*(t) of each mode is unwrapped along time and shifted by whole turns to lie
within π of the heading the drone has when the move starts (ψ_prev); the remaining offset
c = ψ*(0) − ψ_prev is blended out with the minimum-jerk profile over the blend time T_b:

    ψ(t) = ψ*(t) − c·(1 − s(t/T_b)),   so ψ(0) = ψ_prev and ψ(t) = ψ*(t) for t ≥ T_b.

face_travel uses the horizontal velocity; below ``min_speed`` the last heading is held (so yaw
never spins on noise or at rest). Yaw is continuous and unwrapped (it may exceed ±π).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from showctl.choreo.profiles import min_jerk

_FD_S = 1e-3  # step of the central differences for the target's derivatives


@dataclass(frozen=True)
class YawMode:
    """Resolved yaw mode of one move.

    Attributes:
        mode: ``keep``, ``fixed``, ``face_center`` or ``face_travel``.
        heading_rad: for ``fixed`` (None keeps the current heading).
        center_m: (3,) for ``face_center``.
        min_speed_mps: for ``face_travel``.
    """

    mode: str = "keep"
    heading_rad: float | None = None
    center_m: np.ndarray | None = None
    min_speed_mps: float = 0.2

    @property
    def varies(self) -> bool:
        """Whether the target heading changes during a move (needs several pieces)."""
        return self.mode in ("face_center", "face_travel")


def _target(motion, t: np.ndarray, mode: YawMode, prev: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Raw (wrapped) target heading (n, T); face_travel holds below min speed (forward fill)."""
    n = prev.shape[0]
    if mode.mode == "keep" or (mode.mode == "fixed" and mode.heading_rad is None):
        return np.broadcast_to(prev[:, None], (n, t.size)).copy()
    if mode.mode == "fixed":
        return np.full((n, t.size), float(mode.heading_rad))
    p, v, _ = motion.evaluate(t)
    if mode.mode == "face_center":
        d = mode.center_m[None, None, :2] - p[..., :2]  # type: ignore[index]
        far = np.hypot(d[..., 0], d[..., 1]) > 1e-3
        raw = np.arctan2(d[..., 1], d[..., 0])
    else:
        far = np.hypot(v[..., 0], v[..., 1]) >= mode.min_speed_mps
        raw = np.arctan2(v[..., 1], v[..., 0])
    # Where the target is undefined (at rest, at the centre) hold the last valid heading; before
    # the first valid one, take that first one (the start offset is blended out separately).
    raw = np.where(far, raw, np.nan)
    any_valid = far.any(axis=1)
    first = np.argmax(far, axis=1)
    lead = np.where(any_valid, raw[np.arange(n), first], prev)
    raw[:, 0] = np.where(far[:, 0], raw[:, 0], lead)
    idx = np.where(np.isnan(raw), 0, np.arange(t.size)[None, :])
    np.maximum.accumulate(idx, axis=1, out=idx)
    return np.take_along_axis(raw, idx, axis=1)


def yaw_at_knots(
    motion,  # type: ignore[no-untyped-def]
    knots_s: np.ndarray,
    mode: YawMode,
    prev_rad: np.ndarray,
    blend_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Yaw, yaw rate and yaw acceleration at the knots of a move.

    Args:
        motion: the move's motion (``evaluate(t)`` → p, v, a of shape (n, T, 3)).
        knots_s: (K+1,) local knot times from 0 to T.
        mode: the resolved yaw mode.
        prev_rad: (n,) unwrapped heading at the start of the move.
        blend_s: T_b, the time over which the start offset is blended out (≤ T).
    Returns:
        Three (n, K+1) arrays: ψ (rad), ψ̇ (rad/s), ψ̈ (rad/s²); ψ̇ = ψ̈ = 0 at both ends.
    """
    n = prev_rad.shape[0]
    T = float(knots_s[-1])
    if not mode.varies:
        target0 = _target(motion, knots_s[:1], mode, prev_rad)[:, 0]
        tgt = target0 + 2 * math.pi * np.round((prev_rad - target0) / (2 * math.pi))
        psi_star = np.broadcast_to(tgt[:, None], (n, knots_s.size))
        d1 = np.zeros_like(psi_star)
        d2 = np.zeros_like(psi_star)
    else:
        # One target evaluation over a sorted grid holding the knots and their ±δ neighbours,
        # so the hold logic and the unwrapping are consistent for values and differences.
        tm = np.clip(knots_s - _FD_S, 0.0, T)
        tp = np.clip(knots_s + _FD_S, 0.0, T)
        grid = np.unique(np.concatenate([knots_s, tm, tp, np.linspace(0.0, T, 257)]))
        un = np.unwrap(_target(motion, grid, mode, prev_rad), axis=1)
        un += 2 * math.pi * np.round((prev_rad - un[:, 0]) / (2 * math.pi))[:, None]
        psi_star = un[:, np.searchsorted(grid, knots_s)]
        lo = un[:, np.searchsorted(grid, tm)]
        hi = un[:, np.searchsorted(grid, tp)]
        hm, hp = (knots_s - tm)[None, :], (tp - knots_s)[None, :]
        dm, dp = psi_star - lo, hi - psi_star
        both = (hm > 0) & (hp > 0)
        d1 = (dm + dp) / (hm + hp)
        d2 = np.where(both, 2 * (dp / np.where(hp > 0, hp, 1) - dm / np.where(hm > 0, hm, 1)) / (hm + hp), 0.0)
    c = psi_star[:, 0] - prev_rad
    tb = max(min(blend_s, T), 1e-9)
    s, ds, dds = min_jerk(np.minimum(knots_s, tb), tb)
    after = knots_s >= tb
    ds = np.where(after, 0.0, ds)
    dds = np.where(after, 0.0, dds)
    psi = psi_star - c[:, None] * (1 - s)[None, :]
    dpsi = d1 + c[:, None] * ds[None, :]
    ddpsi = d2 + c[:, None] * dds[None, :]
    psi = np.array(psi, copy=True)
    psi[:, 0] = prev_rad  # exactly, so moves join without rounding drift
    dpsi[:, [0, -1]] = 0.0
    ddpsi[:, [0, -1]] = 0.0
    return psi, dpsi, ddpsi
