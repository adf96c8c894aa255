"""The paper's experiments (Section V) as code: setups, runs, and the figures they measure.

Run as the paper did: velocity feed-forward off (the paper's eq. 3), ω = 1000, 40 Hz, and the
``paper`` sensor preset (camera poses at 24 Hz, the Bebop's velocity estimate at 5 Hz and
200 ms late); ``ideal`` beside it shows what the model alone does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from showctl.control.config import PAPER_LP
from showctl.compiled import CompiledShow
from showctl.runtime.simulation import SimulationConfig, simulate_show
from showctl.scenarios.shows import make_show
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory


def constant_speed_line(start: np.ndarray, goal: np.ndarray, speed_mps: float, t_end_s: float,
                        t_start_s: float = 1.0) -> Trajectory:
    """Hold at ``start``, then move towards ``goal`` at constant speed, then hold (as the paper's
    trajectories: the desired velocity jumps at start and end)."""
    start = np.asarray(start, float)
    goal = np.asarray(goal, float)
    dist = float(np.linalg.norm(goal[:3] - start[:3]))
    dur = dist / speed_mps
    c = np.zeros((3, 2, 4))
    c[0, 0] = start
    c[1, 0] = start
    c[1, 1, :3] = (goal[:3] - start[:3]) / dur
    c[2, 0] = goal
    return Trajectory(np.array([0.0, t_start_s, t_start_s + dur, max(t_end_s, t_start_s + dur + 1.0)]), c)


# --- Fig. 6/7: safe distance -------------------------------------------------------------------

FIG7_D_SAFE_M = 2.0
PAPER_CONTROLLER = {**PAPER_LP, "accel_feedforward": False}
"""The paper's LP (feed-forward is set off separately). It once named only the peer model and the
sidestep, so the avoidance rows, and later the slide and the lag distance, crept into the
reproduced experiments as showctl's defaults grew."""


def fig7_show(speed_mps: float, duration_s: float = 25.0) -> CompiledShow:
    """Two drones 5 m apart (y = ∓2.5 m) at 1.25 m and 1.75 m fly to the same goal in the x-y
    plane (the origin) at ``speed_mps``; d_safe 2 m (min separation 1.5 + inflation 0.5)."""
    a = constant_speed_line(np.array([0, -2.5, 1.25, 0]), np.array([0, 0, 1.25, 0]), speed_mps, duration_s)
    b = constant_speed_line(np.array([0, 2.5, 1.75, 0]), np.array([0, 0, 1.75, 0]), speed_mps, duration_s)
    stage = Stage(geofence=Geofence(min_m=(-6, -6, 0), max_m=(6, 6, 4)), fence_margin_m=0.5,
                  min_separation_m=1.5, inflation_m=0.5, a_max_mps2=(0.2, 0.2, 0.2))
    return make_show([a, b], stage=stage, name=f"fig7-{speed_mps:g}mps", names=("uav1", "uav2"))


@dataclass
class Fig7Row:
    preset: str
    safety_model: str
    speed_mps: float
    min_distance_m: float
    max_violation_m: float
    late_peak_to_peak_m: float
    """Peak-to-peak of the distance over the last 10 s: oscillation."""


def run_fig7(presets=("paper", "ideal"), speeds=(1.0, 2.0, 3.0), models=("position", "velocity"), seed: int = 0,
             duration_s: float = 25.0, predict_velocity: bool = False):
    """Returns rows and, per (preset, model, speed), the time series (t, distance)."""
    rows: list[Fig7Row] = []
    series: dict[tuple[str, str, float], tuple[np.ndarray, np.ndarray]] = {}
    for preset in presets:
        for model in models:
            for v in speeds:
                show = fig7_show(v, duration_s)
                res = simulate_show(show, SimulationConfig(faults=preset, seed=seed, safety_model=model,
                                                           feedforward=False, predict_velocity=predict_velocity,
                                                           controller_overrides=PAPER_CONTROLLER),
                                    keep_records=True)
                t = np.array([r.t_s for r in res.records])
                p = np.array([r.true_pose[:, :3] for r in res.records])
                d = np.linalg.norm(p[:, 0] - p[:, 1], axis=1)
                airborne = t >= 1.0
                late = t >= t[-1] - 10.0
                rows.append(Fig7Row(preset, model, v, float(d[airborne].min()),
                                    float(max(0.0, FIG7_D_SAFE_M - d[airborne].min())),
                                    float(np.ptp(d[late]))))
                series[(preset, model, v)] = (t, d)
    return rows, series


# --- Fig. 8–11: geofence / constraint tuning --------------------------------------------------

def geofence_show(speed_mps: float, duration_s: float = 12.0) -> CompiledShow:
    """One drone starts 3 m inside the controller's (inner) fence plane x = 3 m and flies at
    ``speed_mps`` towards a goal 1 m beyond it; the hard fence is 3 m further out."""
    traj = constant_speed_line(np.array([0, 0, 1.5, 0]), np.array([4.0, 0, 1.5, 0]), speed_mps, duration_s)
    stage = Stage(geofence=Geofence(min_m=(-9, -9, 0), max_m=(6, 9, 8)), fence_margin_m=3.0,
                  min_separation_m=1.0, inflation_m=0.0)
    return make_show([traj], stage=stage, name=f"geofence-{speed_mps:g}mps", names=("uav1",))


@dataclass
class GeofenceRow:
    preset: str
    a_max_mps2: float
    speed_mps: float
    trials: int
    violation_median_m: float
    violation_min_m: float
    violation_max_m: float


def _violation(res) -> tuple[np.ndarray, np.ndarray, float]:
    t = np.array([r.t_s for r in res.records])
    x = np.array([r.true_pose[0, 0] for r in res.records])
    dist = 3.0 - x  # signed distance to the inner-fence plane x = 3 m (negative: violated)
    return t, dist, float(max(0.0, -dist.min()))


def run_geofence(presets=("paper", "ideal"), a_values=(0.2, 0.4, 0.6, 0.8), speeds=(1.0, 2.0, 3.0),
                 trials: int = 10, seed: int = 0, predict_velocity: bool = False):
    """Fig. 9 (a_max sweep at 3 m/s), Fig. 10 (distance over time), Fig. 11 (speed sweep at 0.2)."""
    rows: list[GeofenceRow] = []
    series: dict[tuple[str, float, float], tuple[np.ndarray, np.ndarray]] = {}
    cases = [(a, 3.0) for a in a_values] + [(0.2, v) for v in speeds if v != 3.0]
    for preset in presets:
        for a, v in cases:
            viol = []
            for k in range(trials):
                res = simulate_show(geofence_show(v), SimulationConfig(
                    faults=preset, seed=seed + k, a_max_mps2=(a, a, a), feedforward=False,
                    predict_velocity=predict_velocity, controller_overrides=PAPER_CONTROLLER), keep_records=True)
                t, dist, worst = _violation(res)
                viol.append(worst)
                if k == 0:
                    series[(preset, a, v)] = (t, dist)
            viol = np.array(viol)
            rows.append(GeofenceRow(preset, a, v, trials, float(np.median(viol)), float(viol.min()), float(viol.max())))
    return rows, series


def rows_as_dicts(rows) -> list[dict]:
    return [asdict(r) for r in rows]
