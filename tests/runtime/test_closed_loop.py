"""Closed-loop behaviour of controller + simulator (issue 4, item 7)."""

import numpy as np
import pytest

from showctl.control import ControllerConfig, LPController
from showctl.fleet.sim import SimFleet
from showctl.records import DroneMode, EventKind
from showctl.runtime.runner import RunOptions, ShowRunner
from showctl.scenarios.shows import constant_trajectory, make_show
from showctl.scenarios.waypoints import min_jerk_trajectory
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory

STAGE = Stage(geofence=Geofence(min_m=(-8, -8, 0), max_m=(8, 8, 4)), min_separation_m=1.5, inflation_m=0.5)


def run(show, homes, faults="ideal", seed=0, settle_s=0.0, setup=None, **cfg_over):
    fleet = SimFleet(np.asarray(homes, float), show.profile, faults, seed=seed, ground_z_m=show.stage.ground_z_m)
    if setup:
        setup(fleet)
    cfg = ControllerConfig.from_stage(show.stage, show.profile, **cfg_over)
    runner = ShowRunner(show, fleet, LPController(cfg, "vertex"), RunOptions(settle_s=settle_s))
    summary, recs = runner.run(keep_records=True)
    return runner, summary, recs


def series(recs, field, drone=0, axis=None):
    a = np.array([getattr(r, field)[drone] for r in recs])
    return a if axis is None else a[:, axis]


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_hover_stays_within_2cm_for_10s_ideal():
    show = make_show([constant_trajectory([0, 0, 1.5, 0.3], 10.0)], stage=STAGE)
    _, _, recs = run(show, [[0, 0, 1.5]])
    err = np.linalg.norm(series(recs, "true_pose")[:, :3] - [0, 0, 1.5], axis=1)
    assert err.max() <= 0.02


def test_step_of_1m_overshoots_at_most_10pc_and_settles_within_3s():
    show = make_show([constant_trajectory([1.0, 0, 1.5, 0], 6.0)], stage=STAGE)
    _, _, recs = run(show, [[0, 0, 1.5]])
    t = np.array([r.t_s for r in recs])
    x = series(recs, "true_pose", axis=0)
    assert x.max() - 1.0 <= 0.10
    outside = np.flatnonzero(np.abs(x - 1.0) > 0.05)
    settle_t = t[outside.max() + 1]
    assert settle_t <= 3.0
    assert x[-1] == pytest.approx(1.0, abs=0.05)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_localization_loss_in_lab_hovers_then_returns_at_bounded_speed():
    show = make_show([constant_trajectory([0, 0, 1.5, 0], 14.0)], stage=STAGE)
    runner, _, recs = run(show, [[0, 0, 1.5]], faults="lab", seed=2,
                          setup=lambda f: f.schedule_dropout(0, 3.0, 8.0))
    t = np.array([r.t_s for r in recs])
    pos = series(recs, "true_pose")[:, :3]
    during = (t >= 3.0) & (t <= 8.3)
    drift = np.linalg.norm(pos[during] - pos[np.searchsorted(t, 3.0)], axis=1)
    assert drift.max() <= 0.3
    assert not series(recs, "localized")[(t > 3.3) & (t < 8.0)].any()
    kinds = [e.kind for e in runner.events]
    assert EventKind.LOCALIZATION_LOST in kinds and EventKind.LOCALIZATION_REGAINED in kinds
    after = t > 8.0
    speed = np.linalg.norm(series(recs, "true_velocity")[after, :3], axis=1)
    assert speed.max() <= show.profile.max_horizontal_speed_mps
    assert np.linalg.norm(pos[-1] - [0, 0, 1.5]) <= 0.05  # back on its trajectory


def _line(x0, x1, speed, z, t_end):
    """Constant speed from x0 towards x1 (degree-1 pieces), then hold."""
    dur = abs(x1 - x0) / speed
    c = np.zeros((2, 2, 4))
    c[0, 0] = [x0, 0, z, 0]
    c[0, 1, 0] = np.sign(x1 - x0) * speed
    c[1, 0] = [x1, 0, z, 0]
    return Trajectory(np.array([0.0, dur, t_end]), c)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_head_on_at_1mps_keeps_1_75m_and_settles_without_oscillating():
    # two drones 10 m apart fly at each other at 1 m/s each, d_safe 2 m, velocity level, a_max 0.2
    show = make_show([_line(-5, 5, 1.0, 1.5, 20.0), _line(5, -5, 1.0, 1.5, 20.0)], stage=STAGE)
    # the paper's peer model (positions only, no sidestep): the drones stop at d_safe and stay
    _, summary, recs = run(show, [[-5, 0, 1.5], [5, 0, 1.5]], peer_model="static", sidestep_gain=0.0,
                           avoidance="none")
    t = np.array([r.t_s for r in recs])
    d = np.linalg.norm(series(recs, "true_pose", 0)[:, :3] - series(recs, "true_pose", 1)[:, :3], axis=1)
    assert d.min() >= 1.75
    late = d[t >= 10.0]
    assert late.max() - late.min() < 0.05


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_takeoff_and_landing_on_homes_with_floor_at_ground():
    homes = np.array([[0, 0, 0.0], [2, 0, 0.0]])
    trajs = []
    for h in homes:
        up = [*h[:2], 1.5, 0]
        trajs.append(min_jerk_trajectory(np.array([0, 3, 6, 9]), np.array([[*h, 0], up, up, [*h, 0]], float)))
    show = make_show(trajs, stage=STAGE, homes_m=homes)
    assert show.stage.geofence.min_m[2] == 0.0  # the fence floor is the ground
    runner, summary, recs = run(show, homes, settle_s=5.0)
    top = series(recs, "true_pose", 0)[:, 2].max()
    assert top == pytest.approx(1.5, abs=0.15)  # vertical lag 0.3 s: ~0.11 m overshoot in a 3 s climb
    last = recs[-1]
    assert np.all(last.mode == int(DroneMode.LANDED))
    np.testing.assert_allclose(last.true_pose[:, :2], homes[:, :2], atol=0.1)
    np.testing.assert_allclose(last.true_pose[:, 2], 0.0, atol=1e-9)
    assert summary.hard_limits_ok


def test_same_seed_same_run():
    show = make_show([constant_trajectory([0.5, 0, 1.5, 0], 3.0), constant_trajectory([2.5, 0, 1.5, 0], 3.0)], stage=STAGE)
    homes = [[0, 0, 1.5], [3, 0, 1.5]]
    a = series(run(show, homes, faults="lab", seed=5)[2], "true_pose")
    b = series(run(show, homes, faults="lab", seed=5)[2], "true_pose")
    c = series(run(show, homes, faults="lab", seed=6)[2], "true_pose")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_head_on_default_controller_passes_safely():
    # showctl's default (shared velocities, right-hand sidestep) resolves the same meeting; the lines
    # end at 10 s and the drones are at the far ends by 9.5 s (at ±5.13 m at 11 s, ±5.00 m from 12 s),
    # so the show ends at 13 s (a 20 s hold at the ends proved nothing more)
    show = make_show([_line(-5, 5, 1.0, 1.5, 13.0), _line(5, -5, 1.0, 1.5, 13.0)], stage=STAGE)
    _, summary, recs = run(show, [[-5, 0, 1.5], [5, 0, 1.5]])
    p0, p1 = series(recs, "true_pose", 0)[:, :3], series(recs, "true_pose", 1)[:, :3]
    d = np.linalg.norm(p0 - p1, axis=1)
    assert d.min() >= 1.75
    assert p0[-1, 0] > 4.5 and p1[-1, 0] < -4.5  # they swapped places
