"""Refit a trajectory into few, long degree-7 pieces: what fits a Crazyflie's trajectory memory.

The Crazyflie keeps an uploaded trajectory in 4096 bytes of RAM as ``poly4d`` pieces (4 × 8 float32
coefficients + a float32 duration = 132 bytes): 31 pieces. A compiled show has one quintic piece per
0.5 s of curved motion (intro_5: 71 pieces), so the export refits it.

The refit, per drone and vectorized over drones:

- knots lie on the whole-millisecond grid, the first at the time origin, the last at the drone's end;
- between two knots a, b (h = b − a, s = (t − a)/h ∈ [0, 1]) each axis is the degree-7 polynomial

      p(s) = q₅(s) + s³(1 − s)³ · (α + β·s),

  where the quintic q₅ matches the curve's value, velocity and acceleration at both knots (so the
  refit is continuous to acceleration, as the compiled show is) and α, β are the least-squares fit
  to the curve at :data:`FIT_SAMPLES` points inside;
- the knots are placed greedily: from each knot, the farthest next knot (bisected on the ms grid)
  whose piece keeps every checked sample within the position tolerance (and the yaw tolerance) when
  evaluated the way the firmware does, in float32.

The result is checked again at every 10 ms of the whole show (:func:`refit_error`); the
caller re-validates the refitted curves (``showctl.validate``), since the clearance was proven on
the compiled ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import comb
from typing import Any

import numpy as np

from showctl.errors import ShapeError
from showctl.trajectory import Trajectory, derivative_coeffs

DEGREE = 7
FIT_SAMPLES = 96
"""Samples per candidate piece for the least-squares part and the greedy check."""
CHECK_STEP_S = 0.01
"""Step of the final check of the refit against the curve (s)."""
GRID_S = 1e-3
"""Knots lie on this grid (s): durations are whole milliseconds."""


def _quintic_hermite_matrix() -> np.ndarray:
    """(6, 6) M with q₅'s coefficients in s = M @ [f(0), f'(0), f''(0), f(1), f'(1), f''(1)] (s-derivatives)."""
    a = np.zeros((6, 6))
    for r in range(3):
        for j in range(6):
            fall = float(np.prod(np.arange(j, j - r, -1))) if j >= r else 0.0
            a[r, j] = fall if j == r else 0.0  # at s = 0 only s^r survives
            a[3 + r, j] = fall  # at s = 1 every power is 1
    return np.linalg.inv(a)


_M5 = _quintic_hermite_matrix()


def _bump_coeffs() -> np.ndarray:
    """(2, 8) coefficients in s of s³(1 − s)³ and s⁴(1 − s)³ (zero value, slope, curvature at both ends)."""
    base = np.zeros(8)
    for k in range(4):  # (1 − s)³ = Σ C(3, k) (−s)^k
        base[3 + k] = comb(3, k) * (-1) ** k
    second = np.concatenate([[0.0], base[:-1]])
    return np.stack([base, second])


_BUMP = _bump_coeffs()


class _FlatEval:
    """Evaluate many drones' trajectories at per-drone times: (N,) trajectories, (N, S) times."""

    def __init__(self, trajectories: list[Trajectory]) -> None:
        deg = max(t.degree for t in trajectories)
        trajs = [t.with_degree(deg) for t in trajectories]
        self.start = np.array([t.start_s for t in trajs])
        self.end = np.array([t.end_s for t in trajs])
        counts = np.array([t.n_pieces for t in trajs])
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.counts = counts
        self.piece_start = np.concatenate([t.breaks_s[:-1] for t in trajs])
        self.coeffs = [np.concatenate([derivative_coeffs(t.coeffs, r) for t in trajs]) for r in range(3)]
        self.t_min = float(self.start.min())
        self.span = float(self.end.max() - self.t_min) + 1.0
        self.keys = np.repeat(np.arange(len(trajs)), counts) * self.span + (self.piece_start - self.t_min)

    def __call__(self, drones: np.ndarray, t_s: np.ndarray, derivative: int) -> np.ndarray:
        """(len(drones), S, 4): derivative of each drone's pose at its times (held outside its span)."""
        t = np.clip(t_s, self.start[drones][:, None], self.end[drones][:, None])
        keys = drones[:, None] * self.span + (t - self.t_min)
        idx = np.searchsorted(self.keys, keys, side="right") - 1
        lo = self.first[drones][:, None]
        idx = np.clip(idx, lo, lo + self.counts[drones][:, None] - 1)
        tau = t - self.piece_start[idx]
        c = self.coeffs[derivative][idx]  # (n, S, D+1, 4)
        out = c[..., -1, :].copy()
        for j in range(c.shape[-2] - 2, -1, -1):
            out = out * tau[..., None] + c[..., j, :]
        if derivative > 0:
            outside = (t_s < self.start[drones][:, None]) | (t_s > self.end[drones][:, None])
            out[outside] = 0.0
        return out


@dataclass(frozen=True)
class KinematicBounds:
    """What a refitted piece may not exceed at its samples (the platform's limits, a little inside
    them: the samples miss the peaks between them, which ``showctl.validate`` finds exactly).

    A refit within 2 cm can still be 0.05 m/s faster than the curve (formations_50's waves: the
    descent went 0.754 → 0.804 m/s over a 0.8 m/s limit), so position alone is not enough.
    """

    horizontal_speed_mps: float = math.inf
    climb_speed_mps: float = math.inf
    descent_speed_mps: float = math.inf
    horizontal_accel_mps2: float = math.inf
    yaw_rate_radps: float = math.inf

    @staticmethod
    def for_show(trajectories: Any, profile: Any, share: float = 0.998, step_s: float = 0.05) -> KinematicBounds:
        """``share`` of a :class:`~showctl.platform.PlatformProfile`'s limits, or the curves' own
        peaks (sampled every ``step_s``) where those are higher: a refit is not held to a limit its
        curve already breaks (validation judges that).

        Args:
            trajectories: the compiled curves (a :class:`~showctl.trajectory.TrajectorySet`).
        """
        peaks = np.zeros(5)
        t_all = np.arange(trajectories.start_s, trajectories.end_s + step_s, step_s)
        for t in np.array_split(t_all, max(1, t_all.size // 2000)):
            v = trajectories.evaluate(t, 1)
            a = trajectories.evaluate(t, 2)
            peaks = np.maximum(peaks, [np.hypot(v[..., 0], v[..., 1]).max(), v[..., 2].max(), -v[..., 2].min(),
                                       np.hypot(a[..., 0], a[..., 1]).max(), np.abs(v[..., 3]).max()])
        limits = share * np.array([profile.max_horizontal_speed_mps, profile.max_climb_speed_mps,
                                   profile.max_descent_speed_mps, profile.max_horizontal_accel_mps2,
                                   profile.max_yaw_rate_radps])
        return KinematicBounds(*[float(x) for x in np.maximum(limits, peaks)])

    def within(self, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """(n,) True where velocities and accelerations (n, S, 4) stay within the bounds at every sample."""
        hs = np.hypot(vel[..., 0], vel[..., 1]).max(axis=1)
        ha = np.hypot(acc[..., 0], acc[..., 1]).max(axis=1)
        return ((hs <= self.horizontal_speed_mps) & (vel[..., 2].max(axis=1) <= self.climb_speed_mps)
                & (-vel[..., 2].min(axis=1) <= self.descent_speed_mps) & (ha <= self.horizontal_accel_mps2)
                & (np.abs(vel[..., 3]).max(axis=1) <= self.yaw_rate_radps))


def _fit(ev: _FlatEval, drones: np.ndarray, a_s: np.ndarray, b_s: np.ndarray,
         bounds: KinematicBounds | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degree-7 pieces over [a, b] per drone and their worst sampled errors.

    Returns:
        coefficients in τ = t − a, (n, 8, 4), and the max position error (n,) (m) and yaw error (n,)
        (rad) at the samples, evaluated from float32 coefficients in float32 (as the firmware does);
        a piece that leaves ``bounds`` somewhere gets an infinite position error.
    """
    h = b_s - a_s
    ends = np.stack([a_s, b_s], axis=1)  # (n, 2)
    d = [ev(drones, ends, r) for r in range(3)]  # each (n, 2, 4)
    hp = h[:, None] ** np.arange(3)[None, :]  # (n, 3): derivatives in s are h^r · d^r/dt^r
    rhs = np.concatenate([np.stack([d[r][:, 0] * hp[:, r, None] for r in range(3)], 1),
                          np.stack([d[r][:, 1] * hp[:, r, None] for r in range(3)], 1)], axis=1)  # (n, 6, 4)
    q5 = np.matmul(_M5, rhs)  # (n, 6, 4) in s
    t = a_s[:, None] + h[:, None] * _S[None, :]
    f = ev(drones, t, 0)  # (n, S, 4)
    ab = np.matmul(_LSQ, f - np.matmul(_SP[:, :6], q5))  # (n, 2, 4): the least-squares α, β
    coeffs_s = np.zeros((drones.size, 8, 4))
    coeffs_s[:, :6] = q5
    coeffs_s += np.matmul(_BUMP.T, ab)
    scale = h[:, None, None] ** np.arange(8)[None, :, None]
    coeffs = coeffs_s / scale
    got = horner_float32(coeffs.astype(np.float32), (t - a_s[:, None]).astype(np.float32))
    err = got.astype(float) - f
    pos = np.linalg.norm(err[..., :3], axis=-1).max(axis=1)
    if bounds is not None:  # d/dt = (1/h) d/ds: velocity and acceleration at the samples, from s
        vel = np.matmul(_SP1, coeffs_s) / h[:, None, None]
        acc = np.matmul(_SP2, coeffs_s) / (h * h)[:, None, None]
        pos = np.where(bounds.within(vel, acc), pos, np.inf)
    return coeffs, pos, np.abs(err[..., 3]).max(axis=1)


_S = (np.arange(FIT_SAMPLES) + 0.5) / FIT_SAMPLES
"""(S,) sample fractions s inside a piece."""
_SP = _S[:, None] ** np.arange(8)[None, :]
"""(S, 8) powers s^j at the samples."""
_SP1 = np.where(np.arange(8) >= 1, np.arange(8) * _S[:, None] ** np.maximum(np.arange(8) - 1, 0), 0.0)
"""(S, 8) d/ds s^j at the samples."""
_SP2 = np.where(np.arange(8) >= 2, np.arange(8) * (np.arange(8) - 1) * _S[:, None] ** np.maximum(np.arange(8) - 2, 0), 0.0)
"""(S, 8) d²/ds² s^j at the samples."""
_BUMPS_AT = _SP @ _BUMP.T
_LSQ = np.linalg.solve(_BUMPS_AT.T @ _BUMPS_AT, _BUMPS_AT.T)
"""(2, S): the least-squares solution of the two bump amplitudes from the residual at the samples."""


def horner_float32(coeffs: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
    """Evaluate pieces in float32 as the Crazyflie does: coeffs (n, 8, 4) float32, tau (n, S) float32 → (n, S, 4)."""
    c = coeffs.astype(np.float32)
    tau = tau_s.astype(np.float32)[..., None]
    out = np.broadcast_to(c[:, None, -1, :], tau.shape[:2] + (c.shape[2],)).astype(np.float32)
    for j in range(c.shape[1] - 2, -1, -1):
        out = out * tau + c[:, None, j, :]
    return out


@dataclass(frozen=True)
class RefitResult:
    """Degree-7 pieces for every drone, from the time origin to each drone's end.

    Attributes:
        durations_s: per drone, (K_i,) piece durations (whole milliseconds).
        coeffs: per drone, (K_i, 8, 4) coefficients in the time since each piece's start
            (x, y, z in m, yaw in rad).
        max_position_error_m: (N,) worst distance from the curve at every 10 ms (float32 evaluation).
        max_yaw_error_rad: (N,) worst yaw difference at the same times.
    """

    durations_s: tuple[np.ndarray, ...]
    coeffs: tuple[np.ndarray, ...]
    max_position_error_m: np.ndarray
    max_yaw_error_rad: np.ndarray

    @property
    def piece_counts(self) -> np.ndarray:
        """(N,) pieces per drone."""
        return np.array([d.size for d in self.durations_s])

    def trajectory(self, i: int, origin_s: float) -> Trajectory:
        """Drone ``i``'s refitted curve as a Trajectory in show time (it starts at ``origin_s``)."""
        breaks = origin_s + np.concatenate([[0.0], np.cumsum(self.durations_s[i])])
        return Trajectory(breaks, self.coeffs[i])


def refit(trajectories: list[Trajectory], origin_s: float, tolerance_m: float, yaw_tolerance_rad: float,
          max_pieces: int, knots_s: list[np.ndarray] | None = None,
          bounds: KinematicBounds | None = None) -> RefitResult:
    """Fewest degree-7 pieces (greedy, ms knots) within the tolerances, from ``origin_s`` to each end.

    The greedy search aims at a share of the tolerances (:data:`AIM`) and the result is checked at
    every 10 ms; should a drone's check still exceed a tolerance, the search runs again for all
    drones aiming lower. A drone that would need more than ``max_pieces`` gets its first
    ``max_pieces + 1`` only (its count then says it does not fit; the caller names it in an error).

    Args:
        trajectories: N curves (show time, s); before its start a curve holds its first pose.
        origin_s: show time of the exported t = 0 (not after any drone's start).
        tolerance_m: position tolerance (m).
        yaw_tolerance_rad: yaw tolerance (rad).
        max_pieces: pieces allowed per drone.
        knots_s: per drone, show times that must be knots (rounded to the ms grid), e.g. the ends
            of the pieces on the ground, so that take-off and landing are copied, not refitted.
        bounds: speeds and accelerations no piece may exceed at its samples.
    """
    if not tolerance_m > 0 or not yaw_tolerance_rad > 0:
        raise ShapeError("refit tolerances must be positive")
    ev = _FlatEval(trajectories)
    n = len(trajectories)
    durations: list[np.ndarray] = [np.zeros(0)] * n
    coeffs: list[np.ndarray] = [np.zeros((0, 8, 4))] * n
    pos_err, yaw_err = np.full(n, np.inf), np.full(n, np.inf)
    todo = np.arange(n)
    for aim in AIM:  # again, aiming lower, for the drones whose check missed
        d, c = _greedy(ev, origin_s, aim * tolerance_m, aim * yaw_tolerance_rad, max_pieces, knots_s, bounds, todo)
        e, y = _subset_error(ev, trajectories, origin_s, d, c, todo)
        for k, i in enumerate(todo):
            durations[i], coeffs[i], pos_err[i], yaw_err[i] = d[i], c[i], e[k], y[k]
        todo = todo[(e > tolerance_m) | (y > yaw_tolerance_rad)]
        if todo.size == 0:
            break
    return RefitResult(tuple(durations), tuple(coeffs), pos_err, yaw_err)


def _subset_error(ev: _FlatEval, trajectories: list[Trajectory], origin_s: float, d: tuple[np.ndarray, ...],
                  c: tuple[np.ndarray, ...], todo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refit_error` of the drones ``todo`` only: (len(todo),), (len(todo),)."""
    keep = np.zeros(len(trajectories), dtype=bool)
    keep[todo] = True
    empty = (np.zeros(0), np.zeros((0, 8, 4)))
    e, y = refit_error(trajectories, origin_s, tuple(d[i] if keep[i] else empty[0] for i in range(len(d))),
                       tuple(c[i] if keep[i] else empty[1] for i in range(len(c))), ev)
    return e[todo], y[todo]


AIM = (0.95, 0.8, 0.5)
"""Shares of the tolerances the greedy search aims at, in turn (the samples of a piece are 96)."""


def _greedy(ev: _FlatEval, origin_s: float, tolerance_m: float, yaw_tolerance_rad: float,
            max_pieces: int, knots_s: list[np.ndarray] | None,
            bounds: KinematicBounds | None, drones: np.ndarray) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Knots placed greedily (see the module docstring) for ``drones``: per drone durations (K,)
    and coeffs (K, 8, 4), empty for the others."""
    n = ev.start.size
    end_ms = np.ceil((ev.end - origin_s) / GRID_S - 1e-6).astype(np.int64)
    fixed = [np.unique(np.clip(np.round((np.asarray(k, dtype=float) - origin_s) / GRID_S).astype(np.int64), 1, e))
             if k is not None and len(k) else np.array([e], dtype=np.int64)
             for k, e in zip(knots_s or [None] * n, end_ms)]
    a_ms = np.zeros(n, dtype=np.int64)
    pieces_d: list[list[np.ndarray]] = [[] for _ in range(n)]
    pieces_c: list[list[np.ndarray]] = [[] for _ in range(n)]
    active = np.intersect1d(np.nonzero(end_ms > 0)[0], drones)
    while active.size:
        lo = a_ms[active] + 1  # one millisecond always fits (the curve is smooth)
        hi = np.array([min(int(end_ms[i]), int(fixed[i][np.searchsorted(fixed[i], a_ms[i], side="right")])
                           if fixed[i][-1] > a_ms[i] else int(end_ms[i])) for i in active], dtype=np.int64)
        best = lo.copy()
        # First try the whole rest; then bisect the largest feasible end on the ms grid.
        _, e, y = _fit(ev, active, origin_s + a_ms[active] * GRID_S, origin_s + hi * GRID_S, bounds)
        done = (e <= tolerance_m) & (y <= yaw_tolerance_rad)
        best[done] = hi[done]
        lo_b, hi_b = lo.copy(), hi.copy()
        hi_b[done] = lo_b[done]
        while True:
            open_ = hi_b - lo_b > 1
            if not open_.any():
                break
            mid = (lo_b + hi_b) // 2
            sel = np.nonzero(open_)[0]
            _, e, y = _fit(ev, active[sel], origin_s + a_ms[active[sel]] * GRID_S, origin_s + mid[sel] * GRID_S,
                           bounds)
            ok = (e <= tolerance_m) & (y <= yaw_tolerance_rad)
            lo_b[sel[ok]] = mid[sel[ok]]
            hi_b[sel[~ok]] = mid[sel[~ok]]
        best[~done] = lo_b[~done]
        coeffs, _, _ = _fit(ev, active, origin_s + a_ms[active] * GRID_S, origin_s + best * GRID_S)
        for k, i in enumerate(active):
            pieces_d[i].append(np.array([(best[k] - a_ms[i]) * GRID_S]))
            pieces_c[i].append(coeffs[k : k + 1])
        a_ms[active] = best
        counts = np.array([len(p) for p in pieces_d])
        active = np.intersect1d(np.nonzero((a_ms < end_ms) & (counts <= max_pieces))[0], drones)
    durations = tuple(np.concatenate(d) if d else np.zeros(0) for d in pieces_d)
    coeffs_all = tuple(np.concatenate(c) if c else np.zeros((0, 8, 4)) for c in pieces_c)
    return durations, coeffs_all


def refit_error(trajectories: list[Trajectory], origin_s: float, durations_s: tuple[np.ndarray, ...],
                coeffs: tuple[np.ndarray, ...], ev: _FlatEval | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Worst position (m) and yaw (rad) difference per drone between the curves and float32 pieces,
    at every :data:`CHECK_STEP_S` from ``origin_s`` over the pieces' span. Shapes (N,), (N,).

    Args:
        ev: the curves packed for evaluation, when the caller has them (else packed here once).
    """
    ev = ev or _FlatEval(trajectories)
    pos = np.zeros(len(trajectories))
    yaw = np.zeros(len(trajectories))
    for i in range(len(trajectories)):
        d = durations_s[i]
        if d.size == 0:
            continue
        breaks = np.concatenate([[0.0], np.cumsum(d)])
        t = np.arange(0.0, breaks[-1] + CHECK_STEP_S / 2, CHECK_STEP_S)
        k = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, d.size - 1)
        tau = np.minimum(t - breaks[k], d[k])
        got = horner_float32(coeffs[i][k].astype(np.float32), tau[:, None].astype(np.float32))[:, 0].astype(float)
        ref = ev(np.array([i]), origin_s + t[None, :], 0)[0]
        pos[i] = np.linalg.norm(got[:, :3] - ref[:, :3], axis=1).max()
        yaw[i] = np.abs(got[:, 3] - ref[:, 3]).max()
    return pos, yaw
