"""Closed-loop throughput: N drones (simulator + one LP controller each) per wall second."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from showctl.control import ControllerConfig, LPController
from showctl.fleet.sim import SimFleet
from showctl.runtime.runner import RunOptions, ShowRunner
from showctl.scenarios.library import Scenario, antipodal_swap, dense_formation


@dataclass
class SwarmBenchRow:
    scenario: str
    n_drones: int
    ticks: int
    show_s: float
    wall_s: float
    drone_steps_per_s: float
    realtime_factor: float
    controller_share: float
    """Share of the wall time spent in the controllers (build + solve)."""
    lp_redo_share: float
    """Share of drone-steps whose optimum needed the wider peer search."""

    def as_dict(self) -> dict:
        return asdict(self)


def swap_for(n: int, speed_mps: float = 2.0) -> Scenario:
    """An antipodal swap on a circle large enough for N drones 2.5 m apart."""
    radius = max(6.0, n * 2.5 / (2 * np.pi))
    return antipodal_swap(n, radius, move_s=max(8.0, 2 * radius * 1.875 / (2 * speed_mps)), name=f"swap{n}")


def time_shifted(sc: Scenario, start_s: float) -> tuple:
    """The scenario's show with show time ``start_s`` moved to 0, and where the drones are then."""
    from dataclasses import replace

    from showctl.trajectory import Trajectory, TrajectorySet

    ts = sc.show.trajectories
    trajs = [Trajectory(t.breaks_s - start_s, t.coeffs, t.sources) for t in ts.trajectories]
    starts = ts.evaluate(start_s, 0)[:, :3]
    return replace(sc.show, trajectories=TrajectorySet(trajs), homes_m=starts), starts


def run_scenario_bench(sc: Scenario, show_s: float, faults: str = "lab", seed: int = 0, start_s: float = 0.0,
                       backend: str = "vertex", physics_rate_hz: float = 400.0) -> SwarmBenchRow:
    """Time ``show_s`` seconds of the closed loop from the scenario's show time ``start_s`` (the
    drones start there, hovering on their nominal positions)."""
    show, starts = time_shifted(sc, start_s)
    fleet = SimFleet(starts, show.profile, faults, seed=seed, physics_rate_hz=physics_rate_hz)
    cfg = ControllerConfig.from_stage(show.stage, show.profile)
    ctl = LPController(cfg, backend)
    runner = ShowRunner(show, fleet, ctl, RunOptions(dt_s=cfg.dt_s, end_s=show_s, settle_s=0.0))
    ctl_time = 0.0
    original = ctl.step

    def timed(inputs):
        nonlocal ctl_time
        t0 = time.perf_counter()
        out = original(inputs)
        ctl_time += time.perf_counter() - t0
        return out

    ctl.step = timed  # type: ignore[method-assign]
    ticks = 0
    t_wall = 0.0
    wall0 = time.perf_counter()
    for _rec in runner.ticks():
        ticks += 1
    t_wall = time.perf_counter() - wall0
    steps = ticks * show.n_drones
    return SwarmBenchRow(sc.name, show.n_drones, ticks, ticks * cfg.dt_s, t_wall, steps / t_wall,
                         ticks * cfg.dt_s / t_wall, ctl_time / t_wall, ctl.redo_count / max(steps, 1))
