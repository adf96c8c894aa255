"""The LP controller flying virtual drones through MAVLink: a positioning dropout hovers the drone
(eq. 14) while its LOCAL_POSITION_NED keeps arriving; the other drone keeps flying."""

from __future__ import annotations

import threading
import time

import numpy as np

from showctl.control import ControlInputs, ControllerConfig, LPController, SharedStates
from showctl.platform.profile import load_profile
from tests.mavlink.conftest import virtual_fleet, wait_for
import pytest


def assert_stale_only_without_telemetry(at_s, fresh, tau, lpn_count, timeout_s: float, rate_hz: float = 20.0) -> None:
    """Wherever a drone was judged stale, fewer than half of its LOCAL_POSITION_NED messages
    (``rate_hz``, the rate the fleet asks for) arrived in the ``timeout_s`` before: its staleness is the link's, not a verdict
    on data that was there. (No share of late ticks is allowed or assumed.)"""
    for t in np.asarray(at_s)[~np.asarray(fresh, dtype=bool)]:
        window = (tau > t - timeout_s) & (tau <= t)
        arrived = lpn_count[window].max() - lpn_count[window].min()
        assert arrived < 0.5 * rate_hz * timeout_s, f"stale at {t:.2f} s with {arrived} poses in {timeout_s} s"


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_dropout_over_mavlink_makes_the_lp_hover_that_drone() -> None:
    profile = load_profile("bebop2")
    cfg = ControllerConfig(profile=profile, d_safe_m=1.0, floor_release_height_m=0.0)
    lp = LPController(cfg, backend="highs")
    homes = np.array([[0.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    with virtual_fleet(2, homes_m=homes) as (vd, fleet):
        fleet.prepare_show()  # GUIDED_NOGPS, seen in the heartbeat
        fleet.arm_for_show()
        climb = np.array([[0.0, 0.0, 1.0, 0.0]] * 2)  # attitude mode: the climb rate takes it off
        assert wait_for(lambda: (fleet.send(fleet.clock(), climb),
                                 bool(np.all(fleet.read_state(fleet.clock()).pose[:, 2] > 0.9)))[1], 15.0)
        fleet.send(fleet.clock(), np.zeros((2, 4)))
        t0 = fleet.clock()
        start = fleet.read_state(t0).pose[:, :3].copy()
        speed = 0.6  # both drones asked to fly east at 0.6 m/s
        log = []
        ev = threading.Event()

        def control_step() -> None:
            t = fleet.clock()
            s = fleet.read_state(t)
            tau = t - t0
            desired = np.column_stack([start[:, 0] + speed * tau, start[:, 1], start[:, 2], np.zeros(2)])
            dvel = np.tile([speed, 0.0, 0.0, 0.0], (2, 1))
            shared = SharedStates(np.arange(2), s.pose[:, :3], s.pose_stamp_s)
            res = lp.step(ControlInputs(t, np.arange(2), s.pose, s.velocity, s.pose_stamp_s,
                                        desired, dvel, shared))
            fleet.send(t, res.command)
            log.append((tau, res.fresh.copy(), s.velocity[:, 0].copy(), fleet.tracker(0).lpn_count,
                        fleet.tracker(1).lpn_count))
            ev.wait(cfg.dt_s)

        # Fly east until both drones cruise. The LP bounds the change of velocity per control step
        # (a·Δt), so how long the ramp takes in real time depends on how often this loop gets the
        # CPU: the dropout starts once they cruise, not at a fixed time (at 0.8 s of real time, a
        # loaded machine once had the drone at 0.23 m/s mean over the 'before' window).
        deadline = time.monotonic() + 20.0
        while not (log and np.all(log[-1][2] > 0.45)):
            assert time.monotonic() < deadline, "the drones never reached 0.45 m/s"
            control_step()
        cruise = len(log) - 1
        tau_drop = fleet.clock() - t0 + 0.3
        vd.schedule_dropout(0, vd.t_s + 0.3, vd.t_s + 10.0)
        # then on, until 1.8 s into the dropout and at least 10 steps a second into it
        while not (log[-1][0] > tau_drop + 1.8 and sum(x[0] > tau_drop + 1.0 for x in log) >= 10):
            assert time.monotonic() < deadline + 20.0, "the control loop stalled"
            control_step()
        fleet.emergency_stop()
    tau = np.array([x[0] for x in log])
    fresh = np.array([x[1] for x in log])
    vx = np.array([x[2] for x in log])
    lpn = np.array([x[3] for x in log])
    lpn1 = np.array([x[4] for x in log])
    before = (np.arange(tau.size) >= cruise) & (tau < tau_drop)  # cruising, before the dropout
    stale = tau > tau_drop + 1.0  # a second into the dropout: braked, hovering
    # fresh before the dropout, except where the machine held the telemetry back (shared cores)
    assert_stale_only_without_telemetry(tau[before], fresh[before, 0], tau, lpn, cfg.localization_timeout_s)
    assert_stale_only_without_telemetry(tau[before], fresh[before, 1], tau, lpn1, cfg.localization_timeout_s)
    assert not fresh[stale, 0].any()
    # the other drone's pose stays fresh, unless its own telemetry did not arrive: on shared cores
    # the link thread or the virtual drones can stall past the 0.2 s timeout (a machine's pause,
    # not drone 0's dropout leaking into drone 1)
    assert_stale_only_without_telemetry(tau[stale], fresh[stale, 1], tau, lpn1, cfg.localization_timeout_s)
    assert vx[before, 0].mean() > 0.3  # it was flying its trajectory
    assert np.all(np.abs(vx[stale, 0]) < 0.15)  # now it hovers (brakes, then holds)
    assert vx[stale, 1].mean() > 0.4  # the other drone flies on
    assert lpn[stale][-1] > lpn[stale][0] + 5  # while LOCAL_POSITION_NED keeps arriving (20 Hz)
