"""Constructed runs with known figures for the report tests (a uniquely named module: test
directories here have no __init__.py, so a shared name like ``conftest`` would be ambiguous)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flightlog"))

from flightlog_synth import line_trajectory  # noqa: E402

from showctl.compiled import CompiledShow  # noqa: E402
from showctl.flightlog import FlightLogWriter  # noqa: E402
from showctl.platform import PlatformProfile  # noqa: E402
from showctl.records import Active, DroneMode, Event, EventKind, LPStatus, TickRecord  # noqa: E402
from showctl.stage import Geofence, Music, Stage  # noqa: E402
from showctl.trajectory import TrajectorySet  # noqa: E402

KNOWN_MIN_M = 1.234
KNOWN_TICK = 57
N_TICKS = 200
RATE_HZ = 40.0


def known_distance_m(k: np.ndarray | int) -> np.ndarray:
    """alpha–bravo distance at tick k: exactly KNOWN_MIN_M at KNOWN_TICK, more elsewhere (≤ +2 m)."""
    return KNOWN_MIN_M + 2.0 * (1.0 - np.exp(-(((np.asarray(k, dtype=float) - KNOWN_TICK) / 20.0) ** 2)))


def known_show(min_separation_m: float = 0.8) -> CompiledShow:
    trajs = [line_trajectory((3.0, 5.0, 1.5), (3.0, 6.0, 1.5), 0.0, N_TICKS / RATE_HZ),
             line_trajectory((6.0, 5.0, 1.5), (6.0, 6.0, 1.5), 0.0, N_TICKS / RATE_HZ),
             line_trajectory((8.0, 2.0, 2.0), (8.0, 3.0, 2.0), 0.0, N_TICKS / RATE_HZ)]
    return CompiledShow(
        name="known", drone_names=("alpha", "bravo", "charlie"), trajectories=TrajectorySet(trajs),
        homes_m=np.array([[3.0, 5.0, 0.0], [6.0, 5.0, 0.0], [8.0, 2.0, 0.0]]),
        stage=Stage(geofence=Geofence(min_m=(0.0, 0.0, 0.0), max_m=(10.0, 10.0, 4.0)),
                    min_separation_m=min_separation_m, inflation_m=0.3),
        profile=PlatformProfile(), music=Music(bpm=120),
    )


def known_ticks(show: CompiledShow, fence_excursion: bool = False, truth: bool = True,
                tracking_off_m: float = 0.0, late_ticks: int = 1, landing: bool = False) -> list[TickRecord]:
    """alpha and bravo close to exactly KNOWN_MIN_M at tick KNOWN_TICK, otherwise farther apart.

    alpha sits at the desired position + 0.1 m in x; bravo at alpha + (0, known_distance_m(k), 0),
    and bravo's desired position is where it flies (within the tracking bound); charlie far away,
    ``tracking_off_m`` off its desired position in −x at ticks 60–79 (it flies where the show says).
    Localization of bravo lost on ticks 100–119 and 150–154. solve times known. ``late_ticks``
    ticks finish late (tick 10 first, then every third). ``landing``: charlie comes down to
    touch-down (1 cm above the ground) over the last 40 ticks, as a show's landing does.
    """
    recs = []
    n = show.n_drones
    for k in range(N_TICKS):
        t = k / RATE_HZ
        des = show.trajectories.position(t)
        pose = des.copy()
        pose[0, 0] += 0.1  # alpha tracks 0.1 m off
        pose[1, :3] = pose[0, :3] + np.array([0.0, float(known_distance_m(k)), 0.0])
        des = des.copy()
        des[1, :3] = pose[1, :3]  # bravo flies where it is asked to
        if landing and k >= N_TICKS - 40:
            des[2, 2] = pose[2, 2] = 2.0 - 1.99 * (k - (N_TICKS - 40) + 1) / 40
        if 60 <= k < 80:
            pose[2, 0] -= tracking_off_m
        if fence_excursion and k == 120:
            pose[2, 0] = 10.25  # charlie 0.25 m past x_max
        localized = np.ones(n, dtype=bool)
        if 100 <= k < 120 or 150 <= k < 155:
            localized[1] = False
        status = np.zeros(n, dtype=np.int64)
        if k == 30:
            status[2] = LPStatus.FALLBACK_SOLVER_ERROR
        active = np.zeros(n, dtype=np.int64)
        if k < 50:
            active[0] = Active.PEER
        if k % 4 == 0:
            active[1] = Active.PEER | Active.GATE
        solve = np.array([0.001, 0.002, 0.030 if k == 10 else 0.003])
        true_pose = pose if truth else np.full_like(pose, np.nan)
        recs.append(TickRecord(
            tick=k, t_s=t, true_pose=true_pose, true_velocity=np.zeros((n, 4)), est_pose=pose.copy(),
            est_velocity=np.zeros((n, 4)), pose_age_s=np.where(localized, 0.01, 0.3), localized=localized,
            desired_pose=des, desired_velocity=np.zeros((n, 4)), command=np.zeros((n, 4)),
            lp_velocity=np.zeros((n, 4)), status=status, active=active, objective=np.zeros(n),
            max_slack=np.zeros(n), n_constraints=np.full(n, 8), solve_time_s=solve,
            mode=np.full(n, int(DroneMode.SHOW)), nearest_m=np.full(n, 2.0),
            deadline_missed=k >= 10 and (k - 10) % 3 == 0 and (k - 10) // 3 < late_ticks,
        ))
    return recs


def write_known_log(path: Path, min_separation_m: float = 0.8, fence_excursion: bool = False,
                    truth: bool = True, **ticks) -> Path:
    """The constructed run's log; ``ticks``: :func:`known_ticks`' other options."""
    show = known_show(min_separation_m)
    with FlightLogWriter(path, show, {"rate_hz": RATE_HZ}) as w:
        for rec in known_ticks(show, fence_excursion, truth, **ticks):
            w.write_tick(rec)
            if rec.tick == 100:
                w.write_event(Event(t_s=rec.t_s, kind=EventKind.LOCALIZATION_LOST, drones=(1,),
                                    message="bravo lost its pose <script>alert(1)</script>"))
            if rec.tick == 30:
                w.write_event(Event(t_s=rec.t_s, kind=EventKind.FALLBACK, drones=(2,), message="solver error"))
    return path

