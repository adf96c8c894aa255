"""Synthetic compiled shows and tick records for flight-log and report tests.

Run as a script to measure how fast a 50-drone, 5-minute log loads:
``python tests/flightlog/flightlog_synth.py [N_DRONES] [DURATION_S]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from showctl.compiled import CompiledShow
from showctl.platform import PlatformProfile
from showctl.records import Active, DroneMode, LPStatus, TickRecord
from showctl.stage import Geofence, Music, Stage
from showctl.trajectory import Trajectory, TrajectorySet

RATE_HZ = 40.0


def line_trajectory(p0, p1, t0_s: float, t1_s: float) -> Trajectory:
    """A straight piece from p0 to p1 (x, y, z), yaw 0, degree 1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    c = np.zeros((1, 2, 4))
    c[0, 0, :3] = p0
    c[0, 1, :3] = (p1 - p0) / (t1_s - t0_s)
    return Trajectory(np.array([t0_s, t1_s]), c)


def make_show(n_drones: int = 4, duration_s: float = 10.0, music: bool = True,
              start_s: float = 0.0) -> CompiledShow:
    """N drones on a grid, each flying a straight line 1 m in +y over the show."""
    side = int(np.ceil(np.sqrt(n_drones)))
    starts = [(2.0 * (i % side) + 1.0, 2.0 * (i // side) + 1.0, 1.5) for i in range(n_drones)]
    trajs = [line_trajectory(p, (p[0], p[1] + 1.0, p[2]), start_s, start_s + duration_s) for p in starts]
    extent = 2.0 * side + 2.0
    stage = Stage(geofence=Geofence(min_m=(0.0, 0.0, 0.0), max_m=(extent, extent + 1.0, 4.0)),
                  min_separation_m=0.8, inflation_m=0.3)
    return CompiledShow(
        name="synthetic", drone_names=tuple(f"d{i:03d}" for i in range(n_drones)),
        trajectories=TrajectorySet(trajs), homes_m=np.array([(x, y, 0.0) for x, y, _ in starts]),
        stage=stage, profile=PlatformProfile(), music=Music(bpm=120) if music else None,
    )


def make_tick(show: CompiledShow, k: int, rng: np.random.Generator | None = None) -> TickRecord:
    """Tick k at 40 Hz: true pose = desired + noise; every field filled, some NaN."""
    rng = rng or np.random.default_rng(k)
    n = show.n_drones
    t = show.start_s + k / RATE_HZ
    des = show.trajectories.position(t)
    vel = show.trajectories.velocity(t)
    true_pose = des + rng.normal(0, 0.02, (n, 4))
    est_pose = true_pose + rng.normal(0, 0.01, (n, 4))
    status = np.full(n, int(LPStatus.OPTIMAL))
    status[k % n] = int(LPStatus.FALLBACK_NOT_OPTIMAL) if k % 7 == 0 else int(LPStatus.OPTIMAL)
    objective = rng.random(n)
    objective[status != LPStatus.OPTIMAL] = np.nan
    active = np.zeros(n, dtype=np.int64)
    active[0] = int(Active.PEER | Active.FENCE) if k % 2 else int(Active.TILT)
    return TickRecord(
        tick=k, t_s=t, true_pose=true_pose, true_velocity=vel + rng.normal(0, 0.01, (n, 4)),
        est_pose=est_pose, est_velocity=vel.copy(), pose_age_s=rng.random(n) * 0.05,
        localized=np.ones(n, dtype=bool), desired_pose=des, desired_velocity=vel,
        command=rng.normal(0, 0.1, (n, 4)), lp_velocity=vel + 0.01, status=status, active=active,
        objective=objective, max_slack=np.zeros(n), n_constraints=np.full(n, n + 5),
        solve_time_s=rng.gamma(4.0, 0.0005, n), mode=np.full(n, int(DroneMode.SHOW)),
        nearest_m=np.full(n, 2.0), deadline_missed=(k % 100 == 99),
    )


def write_synthetic_log(path: Path, n_drones: int, duration_s: float) -> int:
    from showctl.flightlog import FlightLogWriter

    show = make_show(n_drones, duration_s)
    n_ticks = int(duration_s * RATE_HZ)
    rng = np.random.default_rng(0)
    with FlightLogWriter(path, show, {"rate_hz": RATE_HZ}) as w:
        for k in range(n_ticks):
            w.write_tick(make_tick(show, k, rng))
    return n_ticks


if __name__ == "__main__":
    from showctl.flightlog import read_log

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    dur = float(sys.argv[2]) if len(sys.argv) > 2 else 300.0
    out = Path(sys.argv[3]) if len(sys.argv) > 3 else Path("/tmp/showctl-bench.mcap")
    t0 = time.perf_counter()
    n_ticks = write_synthetic_log(out, n, dur)
    t1 = time.perf_counter()
    log = read_log(out)
    t2 = time.perf_counter()
    print(f"{n} drones, {n_ticks} ticks: write {t1 - t0:.2f} s ({(t1 - t0) / n_ticks * 1e3:.2f} ms/tick), "
          f"file {out.stat().st_size / 1e6:.1f} MB, read_log {t2 - t1:.2f} s, truncated={log.truncated}")
