"""`showctl bench safety`: conflict scenarios flown by the paper's controller, showctl's default
and ORCA (pyrvo, 2-D, for comparison only)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from showctl.control import ControllerConfig, LPController
from showctl.control.config import PAPER_LP
from showctl.fleet.sim import SimFleet
from showctl.runtime.runner import RunOptions, ShowRunner
from showctl.scenarios.library import Scenario

ARRIVAL_TOL_M = 0.3
"""A drone has arrived when it is within this of its goal."""


@dataclass
class SafetyRow:
    scenario: str
    controller: str
    n_drones: int
    min_separation_m: float
    hard_violations: int
    """Ticks at which some pair was below the hard minimum separation, plus ticks outside the fence."""
    arrived_share: float
    """Share of the judged drones that arrived within 2× their nominal arrival time."""
    mean_arrival_s: float
    path_length_m: float
    """Mean path length per judged drone."""
    peak_speed_mps: float
    tracking_rms_m: float
    tracking_max_m: float
    wall_s: float

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def _metrics(sc: Scenario, name: str, t: np.ndarray, pos: np.ndarray, desired: np.ndarray, min_sep_m: float,
             fence_out_ticks: int, wall_s: float) -> SafetyRow:
    """Figures from positions (T, N, 3) and desired positions (T, N, 3)."""
    from scipy.spatial.distance import pdist

    m = sc.measure
    dmin = np.array([pdist(p).min() if p.shape[0] > 1 else np.inf for p in pos])
    hard = int(np.sum(dmin < min_sep_m)) + fence_out_ticks
    dist_goal = np.linalg.norm(pos[:, m] - sc.goals_m[m][None], axis=2)  # (T, M)
    arrived_at = np.full(m.size, np.inf)
    for k in range(m.size):
        hit = np.flatnonzero(dist_goal[:, k] <= ARRIVAL_TOL_M)
        # arrived = reaches the goal and stays (first time after which it is always within)
        if hit.size:
            out = np.flatnonzero(dist_goal[:, k] > ARRIVAL_TOL_M)
            last_out = out.max() if out.size else -1
            if last_out + 1 < t.size:
                arrived_at[k] = t[last_out + 1]
    due = 2.0 * sc.nominal_s[m]
    arrived = arrived_at <= due
    steps = np.linalg.norm(np.diff(pos[:, m], axis=0), axis=2)
    dt = np.diff(t)
    speed = steps / dt[:, None]
    err = np.linalg.norm(pos[:, m] - desired[:, m], axis=2)
    return SafetyRow(
        scenario=sc.name, controller=name, n_drones=sc.show.n_drones, min_separation_m=float(dmin.min()),
        hard_violations=hard, arrived_share=float(arrived.mean()),
        mean_arrival_s=float(np.mean(arrived_at[np.isfinite(arrived_at)])) if np.isfinite(arrived_at).any() else float("nan"),
        path_length_m=float(steps.sum(axis=0).mean()), peak_speed_mps=float(speed.max()),
        tracking_rms_m=float(np.sqrt(np.mean(err**2))), tracking_max_m=float(err.max()), wall_s=wall_s,
    )


def run_lp(sc: Scenario, config: ControllerConfig, name: str, faults: str = "lab", seed: int = 0,
           backend: str = "vertex", predict_velocity: bool = True) -> SafetyRow:
    """Fly a scenario with LP controllers in the simulator."""
    show = sc.show
    fleet = SimFleet(sc.starts_m, show.profile, faults, seed=seed, ground_z_m=show.stage.ground_z_m)
    if sc.setup is not None:
        sc.setup(fleet)
    runner = ShowRunner(show, fleet, LPController(config, backend),
                        RunOptions(dt_s=config.dt_s, settle_s=0.0, predict_velocity=predict_velocity))
    ts, pos, des = [], [], []
    fence_out = 0
    outer = show.stage.geofence
    t0 = time.perf_counter()
    for rec in runner.ticks():
        ts.append(rec.t_s)
        pos.append(rec.true_pose[:, :3])
        des.append(rec.desired_pose[:, :3])
        fence_out += int(np.any(outer.signed_distance(rec.true_pose[:, :3]) < 0))
    wall = time.perf_counter() - t0
    return _metrics(sc, name, np.array(ts), np.array(pos), np.array(des), show.stage.min_separation_m, fence_out, wall)


def run_orca(sc: Scenario, dt_s: float = 1 / 40, time_horizon_s: float = 2.0, neighbor_dist_m: float = 10.0,
             max_neighbors: int = 10, seed: int = 0, perturb_mps: float = 0.05) -> SafetyRow:
    """Fly a scenario with ORCA (pyrvo, 2-D single integrators at each drone's height).

    Preferred velocity: the same tracking law as the LP's v_pid with feed-forward,
    v_d + K_P (x_d − x), capped at the profile's horizontal speed. Agent radius d_safe/2. A drone
    that stops responding is an agent with maximum speed 0. Heights follow the trajectory exactly
    (ORCA is 2-D). As in RVO2's own examples, the preferred velocities get a tiny seeded random
    perturbation (``perturb_mps``) so that perfectly symmetric meetings do not deadlock.
    """
    rng = np.random.default_rng(seed)
    import pyrvo

    show = sc.show
    prof = show.profile
    d_safe = show.stage.d_safe_m
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(dt_s)
    vmax = prof.max_horizontal_speed_mps
    sim.set_agent_defaults(neighbor_dist_m, max_neighbors, time_horizon_s, time_horizon_s, d_safe / 2, vmax)
    n = show.n_drones
    for i in range(n):
        sim.add_agent(tuple(map(float, sc.starts_m[i, :2])))
    failed = np.setdiff1d(np.arange(n), sc.measure)
    for i in failed:
        sim.set_agent_max_speed(int(i), 0.0)
    traj = show.trajectories
    t_end = show.end_s
    ts, pos, des = [], [], []
    outer = show.stage.geofence
    fence_out = 0
    t0 = time.perf_counter()
    k = 0
    while True:
        t = k * dt_s
        p = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
        xd = traj.evaluate(t, 0)
        vd = traj.evaluate(t, 1)
        pos3 = np.column_stack([p, xd[:, 2]])
        for i in failed:
            pos3[i, 2] = sc.starts_m[i, 2]
        ts.append(t)
        pos.append(pos3)
        des.append(xd[:, :3])
        fence_out += int(np.any(outer.signed_distance(pos3) < 0))
        pref = vd[:, :2] + prof.kp_position_per_s * (xd[:, :2] - p)
        sp = np.linalg.norm(pref, axis=1, keepdims=True)
        pref = pref * np.minimum(1.0, vmax / np.maximum(sp, 1e-12))
        ang = rng.uniform(0, 2 * np.pi, n)
        pref = pref + perturb_mps * np.column_stack([np.cos(ang), np.sin(ang)])
        for i in range(n):
            sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
        if t >= t_end:
            break
        sim.do_step()
        k += 1
    wall = time.perf_counter() - t0
    return _metrics(sc, "orca", np.array(ts), np.array(pos), np.array(des), show.stage.min_separation_m, fence_out, wall)


def controllers(stage_config: ControllerConfig) -> dict[str, ControllerConfig]:
    """The LP controllers compared: the paper's and showctl's default (feed-forward on both, so
    that tracking compares like with like; the paper's own experiments run it off)."""
    return {
        "paper": stage_config.model_copy(update=PAPER_LP),
        "showctl": stage_config,
    }


def run_safety(scenarios: list[Scenario], faults: str = "lab", seed: int = 0, with_orca: bool = True,
               variants: dict[str, dict[str, Any]] | None = None, progress=None) -> list[SafetyRow]:
    out: list[SafetyRow] = []
    for sc in scenarios:
        base = ControllerConfig.from_stage(sc.show.stage, sc.show.profile)
        ctls = controllers(base)
        for vname, upd in (variants or {}).items():
            ctls[vname] = base.model_copy(update=upd)
        for name, cfg in ctls.items():
            out.append(run_lp(sc, cfg, name, faults=faults, seed=seed))
            if progress:
                progress()
        if with_orca:
            try:
                out.append(run_orca(sc))
            except ImportError:
                pass
            if progress:
                progress()
    return out
