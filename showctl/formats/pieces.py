"""Piece-level tools for imported trajectories: re-splitting pieces, velocity jumps at joints.

An imported trajectory (a Skybrush show) is promised to be continuous in position only; these
helpers find where its velocity jumps, and let another channel (yaw) with its own breaks be merged
into the position pieces without changing the curve.
"""

from __future__ import annotations

from math import comb

import numpy as np

from showctl.compiled import CompiledShow
from showctl.trajectory import Trajectory, derivative_coeffs

DEFAULT_JUMP_TOLERANCE_MPS = 0.05
"""Velocity changes below this at a joint are not listed. Chosen above the jumps that positions
rounded to 1 cm over 0.5 s segments produce (0.02 m/s), far below anything a crew would notice."""


def shift_coeffs(coeffs: np.ndarray, offset_s: np.ndarray) -> np.ndarray:
    """Re-centre power-basis pieces: coefficients of q(τ + d) in τ.

    Args:
        coeffs: (P, D+1, A) coefficients.
        offset_s: (P,) offsets d.
    Returns:
        (P, D+1, A) with c'_i = Σ_{j ≥ i} C(j, i) d^(j−i) c_j.
    """
    c = np.asarray(coeffs, dtype=float)
    d = np.asarray(offset_s, dtype=float)
    d1 = c.shape[1]
    m = np.zeros((d.size, d1, d1))
    for i in range(d1):
        for j in range(i, d1):
            m[:, i, j] = comb(j, i) * d ** (j - i)
    return np.einsum("pij,pja->pia", m, c)


def refine_breaks(trajectory: Trajectory, new_breaks_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same curve cut at extra breaks (those strictly inside its span).

    Returns:
        breaks_s (K'+1,), coeffs (K', D+1, 4) and sources (K',) of the refined pieces.
    """
    b = trajectory.breaks_s
    extra = np.asarray(new_breaks_s, dtype=float)
    extra = extra[(extra > b[0]) & (extra < b[-1])]
    breaks = np.unique(np.concatenate([b, extra]))
    starts = breaks[:-1]
    k = np.clip(np.searchsorted(b, starts, side="right") - 1, 0, trajectory.n_pieces - 1)
    coeffs = shift_coeffs(trajectory.coeffs[k], starts - b[k])
    return breaks, coeffs, trajectory.sources[k]


def joint_velocities(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (x, y, z) at the start and at the end of every piece.

    Returns:
        start (K, 3) and end (K, 3) velocities, m/s.
    """
    c1 = derivative_coeffs(trajectory.coeffs[:, :, :3], 1)
    start = c1[:, 0, :]
    dur = np.diff(trajectory.breaks_s)
    powers = dur[:, None] ** np.arange(c1.shape[1])[None, :]  # (K, D+1)
    end = np.einsum("kj,kja->ka", powers, c1)
    return start, end


def velocity_jumps(
    show: CompiledShow, tolerance_mps: float = DEFAULT_JUMP_TOLERANCE_MPS
) -> list[tuple[int, float, float]]:
    """Velocity discontinuities larger than ``tolerance_mps``, for every drone.

    Joints between pieces are checked, and also the start and the end of each trajectory: before
    its start and after its end a trajectory holds still, so a curve that starts moving jumps
    from rest.

    Returns:
        (drone_index, t_s, jump_mps) sorted by drone then time; jump is |v_after − v_before|.
    """
    out: list[tuple[int, float, float]] = []
    for i, traj in enumerate(show.trajectories.trajectories):
        start, end = joint_velocities(traj)
        zero = np.zeros((1, 3))
        before = np.concatenate([zero, end])  # (K+1, 3): velocity just before each break
        after = np.concatenate([start, zero])
        jump = np.linalg.norm(after - before, axis=1)
        for j in np.nonzero(jump > tolerance_mps)[0]:
            out.append((i, float(traj.breaks_s[j]), float(jump[j])))
    return out
