"""FlySession on virtual drones: keys, quit, failsafes (FastClock or a fake clock: no sleeps).

Each run is hundreds of closed-loop ticks, so a test flies the shortest show that shows its
behaviour: hop_5 (take off, hold a bar, land; 10.5 s) where the drones only need to be in the air,
short_5 (a ring; 18.5 s) where they must be moving along their trajectories (resume). The
undisturbed hop_5 flight is flown once (``flown_hop``)."""

import numpy as np
import pytest

from showctl.control.fallback import braking_command
from showctl.records import DroneMode, EventKind, LPStatus
from showctl.runtime.fly import FlyOptions, OperatorAction
from tests.fly.conftest import Recorder, make_session

SHOW, HOLD, LANDING, LANDED, LOST, STOPPED = (int(m) for m in (DroneMode.SHOW, DroneMode.HOLD, DroneMode.LANDING,
                                                              DroneMode.LANDED, DroneMode.LOST, DroneMode.STOPPED))


def by_time(recs, t):
    return next(r for r in recs if r.t_s >= t - 1e-9)


def test_whole_show_lands_everyone(hop_show, flown_hop):
    _, recs, res = flown_hop
    assert res.ok and len(res.landed) == 5 and not res.lost
    assert np.all(recs[-1].mode == LANDED)
    assert recs[-1].t_s >= hop_show.end_s


@pytest.mark.slow  # 18 s of show closed loop; hold and resume reach the drones in test_actions_from_another_thread...
def test_hold_then_resume_rejoins_at_a_bounded_speed(short_show):
    rec = Recorder()
    s = make_session(short_show, keys=[(6.0, "h"), (9.0, "r")], on_tick=rec)
    res = s.run()
    assert len(res.landed) == 5 and not res.lost and res.summary.hard_limits_ok
    # held for 3 s and walked back at 0.5 m/s: the show was not flown as choreographed, and the
    # verdict says so (the tracking against the trajectory), nothing else
    assert not res.ok and len(res.verdict.reasons) == 1 and res.verdict.reasons[0].startswith("tracked worse")
    # hold reaches every drone at the next tick
    after = by_time(rec.recs, 6.0 + 2 * s.runner.options.dt_s)
    assert np.all(after.mode == HOLD)
    held = [r for r in rec.recs if 6.5 <= r.t_s < 9.0]
    assert all(np.all(r.mode == HOLD) for r in held)
    # they brake (within the LP's limits) and hover where they were when the key came
    assert np.linalg.norm(held[-1].true_velocity[:, :3], axis=1).max() < 0.05
    assert np.allclose(held[-1].desired_pose, held[0].desired_pose)
    assert np.linalg.norm(held[-1].true_pose[:, :3] - held[0].desired_pose[:, :3], axis=1).max() < 0.1
    # resume: back in the show; the target walks to the trajectory no faster than the bound
    resumed = [r for r in rec.recs if 9.1 <= r.t_s < 11.0]
    assert all(np.all(r.mode == SHOW) for r in resumed)
    targets = np.array([r.desired_pose[:, :3] for r in resumed])
    step = np.linalg.norm(np.diff(targets, axis=0), axis=2) / s.runner.options.dt_s
    assert step.max() <= s.options.rejoin_speed_mps + 1e-6
    ops = [e.message for e in res.events if e.kind == EventKind.OPERATOR]
    assert any(m.startswith("hold") for m in ops) and any(m.startswith("resume") for m in ops)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_land_all_lands_in_place_through_the_controllers(hop_show):
    rec = Recorder()
    s = make_session(hop_show, keys=[(5.0, "l")], on_tick=rec)  # in the hold bar, at 1.2 m
    res = s.run()
    assert res.ok
    nxt = by_time(rec.recs, 5.0 + 2 * s.runner.options.dt_s)
    assert np.all(nxt.mode == LANDING)
    assert np.all(nxt.status == int(LPStatus.OPTIMAL))  # the LPs fly the descent (separation kept)
    assert rec.recs[-1].t_s >= hop_show.end_s  # the show clock runs on; nobody takes off again
    assert np.all(rec.recs[-1].mode == LANDED)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_quit_lands_everyone_then_ends_before_the_show_end(hop_show):
    rec = Recorder()
    s = make_session(hop_show, keys=[(5.0, "q")], on_tick=rec)  # in the hold bar, at 1.2 m
    res = s.run()
    assert res.quit and res.ok
    last = rec.recs[-1]
    assert last.t_s < hop_show.end_s
    assert np.all(last.mode == LANDED) and np.all(s.runner.last_state.on_ground)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_per_drone_hold_and_land(hop_show):
    rec = Recorder()
    s = make_session(hop_show, keys=[(6.0, "1h"), (7.0, "3l")], on_tick=rec)
    res = s.run()
    r = by_time(rec.recs, 7.1)
    assert r.mode[1] == HOLD and r.mode[3] == LANDING
    assert r.mode[0] == SHOW and r.mode[2] == SHOW and r.mode[4] == SHOW
    assert res.ok  # the held drone is landed in place after the show


def test_emergency_stop_needs_confirmation_and_cuts_motors(hop_show):
    rec = Recorder()
    s = make_session(hop_show, keys=[(5.0, "!"), (5.5, "x"), (6.0, "2!"), (6.5, "!")], on_tick=rec)
    res = s.run()
    assert np.all(by_time(rec.recs, 6.2).mode == SHOW)  # cancelled, then not yet confirmed
    r = by_time(rec.recs, 6.6)
    assert r.mode[2] == STOPPED and np.sum(r.mode == STOPPED) == 1
    assert s.fleet.physics.state.on_ground[2]  # it fell
    assert rec.recs[-1].mode[2] == STOPPED
    assert len(res.landed) == 5  # on the ground, all of them; the run ended
    assert any("EMERGENCY STOP" in e.message for e in res.events)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_stop_all(hop_show):
    s = make_session(hop_show, keys=[(6.0, "!!")])
    res = s.run()
    assert np.all(s.runner.mode == STOPPED) and len(res.landed) == 5


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_lost_link_is_reported_and_the_others_keep_clear(hop_show):
    rec = Recorder()
    s = make_session(hop_show, on_tick=rec, setup=lambda f: f.stop_responding(2, 6.0, "hover", link_lost=True))
    res = s.run()
    assert [e for e in res.events if e.kind == EventKind.LINK_LOST and 2 in e.drones]
    assert res.lost == ["cleo"] and not res.ok
    r = by_time(rec.recs, 6.0 + s.options.link_lost_after_s + 0.1)
    assert r.mode[2] == LOST
    snap = s.runner.bus.snapshot(r.t_s)
    k = list(snap.ids).index(2)
    assert snap.margin_m is not None and snap.margin_m[k] > 0  # the margin grows with its age
    others = [i for i in range(5) if i != 2]
    assert np.all(rec.recs[-1].mode[others] == LANDED)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_a_drone_outside_the_outer_fence_is_landed():
    from showctl.scenarios.shows import constant_trajectory, make_show
    from showctl.stage import Geofence, Stage

    stage = Stage(geofence=Geofence(min_m=(-5, -5, 0), max_m=(5, 5, 4)), min_separation_m=0.8, inflation_m=0.2)
    show = make_show([constant_trajectory([0, 0, 1.5, 0], 4.0), constant_trajectory([5.6, 0, 1.5, 0], 4.0)], stage=stage)
    rec = Recorder()
    s = make_session(show, on_tick=rec)
    res = s.run()
    r = by_time(rec.recs, 0.1)
    assert r.mode[1] == LANDING and r.mode[0] == SHOW
    assert any("outside the outer fence" in e.message for e in res.events)
    assert res.summary.landed == 2


class LateClock:
    """Fake real-time clock: every tick in [t0, t1) starts ``late_s`` late."""

    realtime = True

    def __init__(self, t0, t1, late_s):
        self.t0, self.t1, self.late_s = t0, t1, late_s

    def wait_until(self, t_s):
        return self.late_s if self.t0 <= t_s < self.t1 else 0.0

    def now_s(self):
        return 0.0


def test_a_missed_deadline_reuses_the_command_once_then_hovers(hop_show):
    rec = Recorder()
    # late in the middle of the climb (hop_5 takes off from 0.5 s to 4.5 s): the LP's commands
    # climb, the braking command does not
    s = make_session(hop_show, clock=LateClock(2.0, 2.2, 0.03), on_tick=rec)
    res = s.run()
    late = [r for r in rec.recs if r.deadline_missed]
    assert len(late) >= 3
    first, second = late[0], late[1]
    misses = [e for e in res.events if e.kind == EventKind.DEADLINE_MISS]
    assert "reused" in misses[0].message and "hovering" in misses[1].message
    brake = braking_command(second.est_pose, second.est_velocity, hop_show.profile)
    assert np.allclose(second.command, brake)
    assert not np.allclose(first.command, braking_command(first.est_pose, first.est_velocity, hop_show.profile))
    assert res.ok


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_actions_from_another_thread_reach_every_drone_within_one_tick(hop_show):
    rec = Recorder()
    sent = {}

    def on_tick(r, session):
        rec(r, session)
        if r.t_s >= 6.0 and "t" not in sent:
            sent["t"] = r.t_s
            session.submit(OperatorAction("land"))

    s = make_session(hop_show, on_tick=on_tick)
    s.run()
    nxt = [r for r in rec.recs if r.t_s > sent["t"]][0]
    assert np.all(nxt.mode == LANDING)
