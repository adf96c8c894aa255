"""Conflict scenarios (issue 9) and swarm workloads (issue 8), built in code.

All use d_safe 1 m (hard minimum separation 0.8 m + inflation 0.2 m) unless told otherwise.
Every scenario is a :class:`Scenario`: a compiled show plus where each drone *starts* (which may
differ from its trajectory, e.g. a failed drone hovering in the way) and per-drone fault hooks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from showctl.compiled import CompiledShow
from showctl.scenarios.shows import constant_trajectory, make_show
from showctl.scenarios.waypoints import min_jerk_trajectory
from showctl.stage import Geofence, Stage

MIN_SEP_M = 0.8
INFLATION_M = 0.2
HEIGHT_M = 2.0


@dataclass
class Scenario:
    """A show to rehearse and what is special about it.

    Attributes:
        name: short id.
        show: the compiled show (trajectories start where drones start, in the air).
        starts_m: (N, 3) initial positions (hovering).
        nominal_s: (N,) when each drone is due at its goal (for "arrived within 2× nominal").
        goals_m: (N, 3) where each drone should end.
        setup: a hook called with the SimFleet before the run (faults).
        measure: indices of the drones whose arrival is judged (a failed drone is not).
    """

    name: str
    show: CompiledShow
    starts_m: np.ndarray
    nominal_s: np.ndarray
    goals_m: np.ndarray
    setup: Callable | None = None
    measure: np.ndarray = field(default=None)  # type: ignore[assignment]
    description: str = ""

    def __post_init__(self) -> None:
        if self.measure is None:
            self.measure = np.arange(self.show.n_drones)


A_MAX_MPS2 = (1.0, 1.0, 1.0)
"""The braking the velocity-level rows assume in these scenarios: 30 % of the bebop2's tilt-limited
3.4 m/s². The paper's 0.2 m/s² makes the swaps impossible in their nominal time by the rows' own
guarantee (two drones closing at 3 m/s would have to start braking 22 m apart, on a 12 m circle);
docs/safety.md gives the figures at 0.2 too."""


def _stage(points: np.ndarray, pad_m: float = 12.0, a_max=A_MAX_MPS2) -> Stage:
    # the fence stays beyond the stopping distance at 2 m/s with a_max 0.2 (10 m), so the
    # scenarios measure drone-drone conflicts, not the fence
    lo = points.min(axis=0) - pad_m
    hi = points.max(axis=0) + pad_m
    lo[2] = 0.0
    hi[2] = max(hi[2], HEIGHT_M + 3.0)
    return Stage(geofence=Geofence(min_m=tuple(lo), max_m=tuple(hi)), fence_margin_m=1.0,
                 min_separation_m=MIN_SEP_M, inflation_m=INFLATION_M, a_max_mps2=tuple(a_max))


def _moves(starts: np.ndarray, goals: np.ndarray, t_start: np.ndarray, duration: np.ndarray, total_s: float,
           yaw: np.ndarray | None = None):
    trajs = []
    n = starts.shape[0]
    yaw = np.zeros(n) if yaw is None else yaw
    for i in range(n):
        s = np.append(starts[i], yaw[i])
        g = np.append(goals[i], yaw[i])
        times = [0.0]
        poses = [s]
        if t_start[i] > 1e-9:
            times.append(t_start[i])
            poses.append(s)
        times.append(t_start[i] + duration[i])
        poses.append(g)
        if total_s > times[-1] + 1e-9:
            times.append(total_s)
            poses.append(g)
        trajs.append(min_jerk_trajectory(np.array(times), np.array(poses)))
    return trajs


def antipodal_swap(n: int, radius_m: float, move_s: float, total_factor: float = 6.0, name: str | None = None) -> Scenario:
    """N drones on a circle fly straight to the opposite point in ``move_s`` (all through the centre)."""
    ang = 2 * np.pi * np.arange(n) / n
    starts = np.column_stack([radius_m * np.cos(ang), radius_m * np.sin(ang), np.full(n, HEIGHT_M)])
    goals = np.column_stack([-starts[:, 0], -starts[:, 1], starts[:, 2]])
    t0 = np.full(n, 1.0)
    total = 1.0 + total_factor * move_s
    show = make_show(_moves(starts, goals, t0, np.full(n, move_s), total), stage=_stage(np.vstack([starts, goals])),
                     name=name or f"swap{n}", homes_m=starts)
    return Scenario(show.name, show, starts, t0 + move_s, goals,
                    description=f"antipodal swap, {n} drones, radius {radius_m:g} m, {move_s:g} s")


def lines_crossing(n_per_line: int = 5, spacing_m: float = 2.0, length_m: float = 12.0, move_s: float = 8.0) -> Scenario:
    """Two lines of drones cross at right angles (one flies +x, the other +y)."""
    off = (np.arange(n_per_line) - (n_per_line - 1) / 2) * spacing_m
    a_start = np.column_stack([np.full(n_per_line, -length_m / 2), off, np.full(n_per_line, HEIGHT_M)])
    a_goal = a_start + [length_m, 0, 0]
    b_start = np.column_stack([off, np.full(n_per_line, -length_m / 2), np.full(n_per_line, HEIGHT_M)])
    b_goal = b_start + [0, length_m, 0]
    starts = np.vstack([a_start, b_start])
    goals = np.vstack([a_goal, b_goal])
    n = starts.shape[0]
    t0 = np.full(n, 1.0)
    show = make_show(_moves(starts, goals, t0, np.full(n, move_s), 1.0 + 4 * move_s),
                     stage=_stage(np.vstack([starts, goals])), name="lines_crossing", homes_m=starts)
    return Scenario(show.name, show, starts, t0 + move_s, goals, description="two lines crossing")


def line_flying_together(n: int = 10, spacing_m: float = 1.5, speed_mps: float = 2.0, distance_m: float = 30.0) -> Scenario:
    """A line of drones 1.5 m apart flies *along* the line at 2 m/s (each drone behind another).

    The motion is a cruise at constant speed with smooth (min-jerk) speed ramps of 2 s.
    """
    ramp = 2.0
    cruise = (distance_m - speed_mps * ramp) / speed_mps  # each ramp covers speed·ramp/2
    starts = np.column_stack([np.arange(n) * spacing_m - distance_m / 2 - n * spacing_m / 2, np.zeros(n), np.full(n, HEIGHT_M)])
    trajs = []
    from showctl.trajectory import Trajectory

    for i in range(n):
        # position along x: ramp up (s = v·(τ⁴/T³ − τ⁵/(2T⁴))·... use quintic with v(0)=0, v(T)=V, a=0 at ends)
        T = ramp
        V = speed_mps
        # x(τ) for a min-jerk speed ramp from 0 to V: v(τ) = V·(10u³ − 15u⁴ + 6u⁵), u = τ/T
        ramp_up = np.zeros((6 + 1, 4))
        ramp_up[4, 0] = V * 10 / (4 * T**3)
        ramp_up[5, 0] = -V * 15 / (5 * T**4)
        ramp_up[6, 0] = V * 6 / (6 * T**5)
        dist_ramp = V * T / 2
        c = np.zeros((5, 7, 4))
        c[:, 0, 1] = 0.0
        c[:, 0, 2] = HEIGHT_M
        x0 = starts[i, 0]
        c[0, 0, 0] = x0  # hold 1 s
        c[1] = ramp_up
        c[1, 0, 0] = x0
        c[1, 0, 2] = HEIGHT_M
        c[2, 0, 0] = x0 + dist_ramp
        c[2, 1, 0] = V
        c[2, 0, 2] = HEIGHT_M
        # ramp down: v(τ) = V·(1 − s(u)), x = x_c + Vτ − (ramp_up integral)
        c[3] = -ramp_up
        c[3, 0, 0] = x0 + dist_ramp + V * cruise
        c[3, 1, 0] = V
        c[3, 0, 2] = HEIGHT_M
        c[4, 0, 0] = x0 + 2 * dist_ramp + V * cruise
        c[4, 0, 2] = HEIGHT_M
        breaks = np.array([0.0, 1.0, 1.0 + T, 1.0 + T + cruise, 1.0 + 2 * T + cruise, 1.0 + 2 * T + cruise + 6.0])
        trajs.append(Trajectory(breaks, c))
    goals = starts + [distance_m, 0, 0]
    show = make_show(trajs, stage=_stage(np.vstack([starts, goals])), name="line_together", homes_m=starts)
    nominal = np.full(n, 1.0 + 2 * ramp + cruise)
    return Scenario(show.name, show, starts, nominal, goals, description=f"line of {n} at {spacing_m} m flying along itself at {speed_mps} m/s")


def failed_drone_in_path(n: int = 6, spacing_m: float = 2.0, move_s: float = 8.0) -> Scenario:
    """A line flies through a spot where a failed drone hovers (it stopped responding: hovers in place)."""
    off = (np.arange(n) - (n - 1) / 2) * spacing_m
    starts = np.column_stack([np.full(n, -6.0), off, np.full(n, HEIGHT_M)])
    goals = starts + [12.0, 0, 0]
    failed = np.array([[0.0, off[n // 2] * 0 + 0.3, HEIGHT_M]])
    all_starts = np.vstack([starts, failed])
    all_goals = np.vstack([goals, failed])
    t0 = np.full(n + 1, 1.0)
    trajs = _moves(all_starts, all_goals, t0, np.full(n + 1, move_s), 1.0 + 4 * move_s)

    def setup(fleet, k=n):
        fleet.stop_responding(k, 0.5)

    show = make_show(trajs, stage=_stage(np.vstack([all_starts, all_goals])), name="failed_in_path", homes_m=all_starts)
    return Scenario(show.name, show, all_starts, t0 + move_s, all_goals, setup=setup, measure=np.arange(n),
                    description="a failed drone hovers in the path of a transition")


def late_start(n: int = 6, delay_s: float = 2.0) -> Scenario:
    """Two facing lines swap places; one drone starts its move late."""
    half = n // 2
    off = (np.arange(half) - (half - 1) / 2) * 2.0
    a = np.column_stack([np.full(half, -6.0), off, np.full(half, HEIGHT_M)])
    b = np.column_stack([np.full(half, 6.0), off + 1.0, np.full(half, HEIGHT_M)])
    starts = np.vstack([a, b])
    goals = np.vstack([a + [12, 0, 0], b - [12, 0, 0]])
    t0 = np.full(n, 1.0)
    t0[0] += delay_s
    move = np.full(n, 8.0)
    show = make_show(_moves(starts, goals, t0, move, 1.0 + delay_s + 4 * 8.0), stage=_stage(np.vstack([starts, goals])),
                     name="late_start", homes_m=starts)
    return Scenario(show.name, show, starts, t0 + move, goals, description="a drone starts late into crossing traffic")


def random_goals(n: int = 20, box_m: float = 12.0, seed: int = 0, move_s: float = 10.0) -> Scenario:
    """Drones at random separated points fly to random separated goals in a box."""
    rng = np.random.default_rng(seed)

    def points(k):
        pts: list[np.ndarray] = []
        while len(pts) < k:
            p = np.array([rng.uniform(-box_m / 2, box_m / 2), rng.uniform(-box_m / 2, box_m / 2), rng.uniform(1.5, 4.0)])
            if all(np.linalg.norm(p - q) >= 1.6 for q in pts):
                pts.append(p)
        return np.array(pts)

    starts, goals = points(n), points(n)
    t0 = np.full(n, 1.0)
    show = make_show(_moves(starts, goals, t0, np.full(n, move_s), 1.0 + 4 * move_s),
                     stage=_stage(np.vstack([starts, goals])), name="random_goals", homes_m=starts)
    return Scenario(show.name, show, starts, t0 + move_s, goals, description=f"{n} random goals in a {box_m:g} m box")


def dense_formation(n: int, spacing_m: float = 2.0, speed_mps: float = 1.0, move_s: float = 20.0) -> Scenario:
    """A cubic grid of N drones translating together (a dense formation show, for throughput)."""
    side = int(np.ceil(n ** (1 / 3)))
    idx = np.array([(i, j, k) for k in range(side) for j in range(side) for i in range(side)][:n], dtype=float)
    starts = idx * spacing_m + [0, 0, HEIGHT_M]
    goals = starts + [speed_mps * move_s / 1.875, 0, 0]
    t0 = np.full(n, 1.0)
    show = make_show(_moves(starts, goals, t0, np.full(n, move_s), 1.0 + move_s + 2.0),
                     stage=_stage(np.vstack([starts, goals])), name=f"dense{n}", homes_m=starts)
    return Scenario(show.name, show, starts, t0 + move_s, goals, description=f"grid of {n} at {spacing_m} m translating")


def safety_scenarios() -> list[Scenario]:
    """The scenario set of `showctl bench safety`."""
    return [
        antipodal_swap(8, 6.0, 8.0, name="swap8"),
        antipodal_swap(24, 6.0, 8.0, name="swap24"),
        antipodal_swap(100, 20.0, 16.0, name="swap100"),
        lines_crossing(),
        line_flying_together(),
        failed_drone_in_path(),
        late_start(),
        random_goals(),
    ]
