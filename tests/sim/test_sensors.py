"""Sensors and faults through the SimFleet: rates, latencies, noise, dropouts, gusts, stops.

Rates and latencies are measured from the delivered stamps by reading at every physics step
(dt = 2.5 ms), so a latency shows as (first time a stamp is seen) − (stamp), exact to one step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from showctl.fleet.sim import SimFleet
from showctl.platform.profile import PlatformProfile
from showctl.sim.presets import PRESETS

P = PlatformProfile()
DT = 1.0 / 400.0


def hover_fleet(n, sensors, seed=0, z=1.0, **kw):
    homes = np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.full(n, z)])
    return SimFleet(homes, P, sensors, seed=seed, **kw)


def observe(fleet, seconds, step_s=DT):
    """Read at every step; return per-channel lists of (first_seen_s, stamp_s) for drone 0 and
    the readings."""
    seen_pose, seen_vel, states = [], [], []
    last_p, last_v = -np.inf, -np.inf
    for k in range(1, int(round(seconds / step_s)) + 1):
        t = k * step_s
        s = fleet.read_state(t)
        states.append(s)
        if s.pose_stamp_s[0] != last_p:
            last_p = s.pose_stamp_s[0]
            seen_pose.append((t, last_p))
        if s.velocity_stamp_s[0] != last_v:
            last_v = s.velocity_stamp_s[0]
            seen_vel.append((t, last_v))
    return np.array(seen_pose), np.array(seen_vel), states


@pytest.mark.parametrize(
    ("preset", "pose_hz", "pose_lat", "vel_hz", "vel_lat"),
    [("lab", 100.0, 0.020, 100.0, 0.020), ("paper", 24.0, 0.040, 5.0, 0.200)],
)
def test_rates_and_latencies_from_stamps(preset, pose_hz, pose_lat, vel_hz, vel_lat):
    f = hover_fleet(1, preset, warm_sensors=False)
    pose, vel, _ = observe(f, 5.0)
    for seen, hz, lat in ((pose, pose_hz, pose_lat), (vel, vel_hz, vel_lat)):
        first_seen, stamp = seen[:, 0], seen[:, 1]
        assert np.all(np.abs(first_seen - stamp - lat) <= DT / 2 + 1e-9)
        # Stamps sit on the physics step at or after each k/rate: within one step of the slot.
        k = np.arange(stamp.size)
        assert np.all((stamp - k / hz >= -1e-9) & (stamp - k / hz < DT + 1e-9))
        rate = (stamp.size - 1) / (stamp[-1] - stamp[0])
        assert rate == pytest.approx(hz, rel=0.01)


def test_ideal_delivers_exact_state_without_delay():
    f = hover_fleet(2, "ideal")
    f.send(0.0, np.array([[0.1, 0.0, 0.3, 0.2], [0.0, -0.1, 0.0, 0.0]]))
    s = f.read_state(0.5125)
    assert np.all(s.pose_stamp_s == 0.5125) and np.all(s.velocity_stamp_s == 0.5125)
    assert np.array_equal(s.pose, s.true_pose) and np.array_equal(s.velocity, s.true_velocity)


def test_noise_sigma_matches_preset_lab():
    """50 hovering drones, 2 s at 100 Hz: 10,000 samples per axis; σ's standard error ≈ 0.7 %."""
    f = hover_fleet(50, "lab", seed=11)
    true_pose = f.read_state(0.0).true_pose
    errs_p, errs_v = [], []
    lp = lv = -np.inf
    for k in range(1, 801):
        s = f.read_state(k * DT)
        if s.pose_stamp_s[0] != lp:
            lp = s.pose_stamp_s[0]
            errs_p.append(s.pose - true_pose)
        if s.velocity_stamp_s[0] != lv:
            lv = s.velocity_stamp_s[0]
            errs_v.append(s.velocity)  # truth is zero: the drones hover still
    ep, ev = np.concatenate(errs_p), np.concatenate(errs_v)
    assert ep.shape[0] >= 9900
    assert np.std(ep[:, :3], axis=0) == pytest.approx([0.01] * 3, rel=0.04)
    assert np.std(ep[:, 3]) == pytest.approx(0.01, rel=0.04)
    assert np.abs(np.mean(ep[:, :3], axis=0)).max() < 0.0005  # unbiased (5 standard errors)
    assert np.std(ev[:, :3], axis=0) == pytest.approx([0.02] * 3, rel=0.04)
    assert np.std(ev[:, 3]) == pytest.approx(0.02, rel=0.04)


def test_scheduled_dropout_stops_poses_but_not_velocity():
    f = hover_fleet(2, "lab", seed=1)
    f.schedule_dropout(0, 1.0, 2.0)
    for k in range(1, 121):
        t = k / 40.0
        s = f.read_state(t)
        if 1.0 + 0.02 < t < 2.0 + 0.02:
            assert s.pose_stamp_s[0] < 1.0  # nothing measured inside the window arrives
            assert s.pose_stamp_s[0] >= 0.98  # the last one before it stays
        else:
            assert t - s.pose_stamp_s[0] <= 0.02 + 0.01 + 1e-9
        assert t - s.velocity_stamp_s[0] <= 0.02 + 0.01 + 1e-9  # velocity keeps arriving
        assert t - s.pose_stamp_s[1] <= 0.02 + 0.01 + 1e-9  # the other drone is unaffected
    assert s.pose_stamp_s[0] >= 2.0


def test_random_dropouts_deliver_no_pose_measured_inside_a_window():
    sp = PRESETS["stage"].with_overrides({"random_dropouts": {"rate_per_min": 12.0, "mean_duration_s": 1.0}})
    f = hover_fleet(4, sp, seed=5)
    stamps, ages = [], []
    for k in range(1, 40 * 30 + 1):
        s = f.read_state(k / 40.0)
        stamps.append(s.pose_stamp_s)
        ages.append(s.pose_age_s())
    stamps, ages = np.array(stamps), np.array(ages)  # (T, N)
    windows = np.array(f.random_dropouts)  # (W, 3): drone, start, end
    assert len(windows) >= 4 * 4  # ≈ 6 per drone in 30 s
    for d, a, b in windows:
        st = stamps[:, int(d)]
        assert not np.any((a <= st) & (st < b))
    assert ages.max() > 1.0  # some windows are long enough to be seen
    assert np.median(ages) < 0.05  # and most of the time poses flow


def test_gust_displaces_a_hovering_drone_as_integrated_independently():
    """Level command, gust east 0.5 m/s² from t = 1 (rise 0.5 s, decay 1.5 s); compare with
    scipy's integration of v' = a(t) − k v (ideal sensors, truth = profile)."""
    f = hover_fleet(2, "ideal")
    f.schedule_gust(0, 1.0, (0.5, 0.0), rise_s=0.5, decay_s=1.5)
    f.send(0.0, np.zeros((2, 4)))
    s1 = f.read_state(1.0)
    assert np.array_equal(s1.true_pose[0], [0.0, 0.0, 1.0, 0.0])
    s = f.read_state(6.0)
    k = P.drag_per_s[0]

    def gust(t):
        tau = t - 1.0
        return 0.0 if tau < 0 else (0.5 * tau / 0.5 if tau < 0.5 else 0.5 * math.exp(-(tau - 0.5) / 1.5))

    sol = solve_ivp(lambda t, y: [y[1], gust(t) - k * y[1]], (0.0, 6.0), [0.0, 0.0],
                    rtol=1e-10, atol=1e-12, max_step=0.01)
    x_ref = sol.y[0, -1]
    assert x_ref > 0.5
    assert s.true_pose[0, 0] == pytest.approx(x_ref, rel=0.005)
    assert abs(s.true_pose[0, 1]) < 1e-12 and s.true_pose[0, 2] == pytest.approx(1.0, abs=1e-12)
    assert np.array_equal(s.true_pose[1], [3.0, 0.0, 1.0, 0.0])  # the other drone is untouched


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_random_gusts_push_hovering_drones():
    sp = PRESETS["harsh"].with_overrides({"gusts": {"steady_accel_mps2": (0.0, 0.0)}})
    f = hover_fleet(6, sp, seed=2)
    f.send(0.0, np.zeros((6, 4)))
    s = f.read_state(20.0)
    homes_xy = np.column_stack([np.arange(6) * 3.0, np.zeros(6)])
    drift = np.hypot(*(s.true_pose[:, :2] - homes_xy).T)
    assert len(f.gust_events) >= 3  # ≈ 3 per drone-minute: 6 expected in 20 s
    gusted = {d for d, t0, _, _ in f.gust_events if t0 < 19.0}
    assert all(drift[i] > 0.05 for i in gusted)
    assert all(drift[i] == 0.0 for i in set(range(6)) - {d for d, *_ in f.gust_events})


def test_hold_last_ignores_new_commands():
    sp = PRESETS["ideal"].with_stop(0, 1.0, "hold_last")
    f = hover_fleet(2, sp)
    f.send(0.5, np.array([[0, 0, 0.5, 0], [0, 0, 0.5, 0]]))
    f.send(1.5, np.zeros((2, 4)))
    s = f.read_state(4.0)
    assert s.true_velocity[0, 2] == pytest.approx(0.5, abs=1e-5)  # still climbing (e^-11.7 off)
    assert s.true_velocity[1, 2] == pytest.approx(0.0, abs=1e-3)
    assert s.link_ok.tolist() == [False, True]
    assert s.velocity_stamp_s[0] == pytest.approx(1.0 - DT)  # telemetry stopped at the fault
    assert s.pose_stamp_s[0] == 4.0  # the cameras still see it


def test_motors_off_falls_to_the_ground():
    f = hover_fleet(2, "ideal", z=2.0)
    f.stop_responding(1, 1.0, "motors_off", link_lost=False)
    f.send(0.0, np.zeros((2, 4)))
    s = f.read_state(1.5)
    assert s.true_pose[1, 2] == pytest.approx(2.0 - 0.5 * 9.81 * 0.25, abs=1e-9)
    s = f.read_state(3.0)
    assert s.on_ground.tolist() == [False, True] and s.true_pose[1, 2] == 0.0
    assert s.link_ok.all()
    f.send(3.0, np.array([[0, 0, 0, 0], [0, 0, 1.0, 0]]))
    assert f.read_state(4.0).true_pose[1, 2] == 0.0  # it does not take off again


def test_command_latency_delays_the_response():
    sp = PRESETS["ideal"].with_overrides({"command_latency_s": 0.05})
    f = hover_fleet(1, sp)
    f.send(0.0, np.array([[0.1, 0.0, 0.0, 0.0]]))
    f.advance_to(0.05)
    assert f.state.tilt_rad[0, 0] == 0.0
    f.advance_to(0.2)
    assert f.state.tilt_rad[0, 0] == pytest.approx(0.1 * (1 - math.exp(-1)), abs=1e-12)


def test_hover_failsafe_brakes_and_holds_altitude():
    sp = PRESETS["ideal"].with_stop(0, 2.0, "hover")
    f = hover_fleet(2, sp, z=1.5)
    f.send(0.0, np.array([[0.1, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.0]]))  # both accelerate east
    s2 = f.read_state(2.0)
    assert s2.true_velocity[0, 0] > 1.0
    f.send(3.0, np.array([[0.1, 0.0, 0.5, 0.0]] * 2))  # ignored by drone 0
    s = f.read_state(8.0)
    assert np.abs(s.true_velocity[0, :3]).max() < 0.02  # stopped
    assert s.true_pose[0, 0] - s2.true_pose[0, 0] < 2.0  # within a bounded braking distance
    assert s.true_pose[0, 2] == pytest.approx(1.5, abs=1e-9)
    assert s.true_velocity[1, 0] > 1.0 and s.true_pose[1, 2] > 3.0  # the other one obeys
    assert not s.link_ok[0]


def test_jitter_stays_within_its_bound_and_never_reorders():
    f = hover_fleet(1, "stage", seed=9, warm_sensors=False)
    pose, vel, _ = observe(f, 4.0)
    for seen, lat, jit in ((pose, 0.030, 0.005), (vel, 0.040, 0.010)):
        delay = seen[:, 0] - seen[:, 1]
        assert np.all(np.diff(seen[:, 1]) > 0)  # stamps only move forward
        assert delay.min() >= lat - 1e-9 and delay.max() <= lat + jit + DT + 1e-9
        assert delay.max() - delay.min() > jit / 2  # the jitter is there


def test_lab_fleet_flies_airframes_ten_percent_off():
    f = hover_fleet(8, "lab", seed=3)
    r = f.truth.drag_per_s / np.asarray(P.drag_per_s)
    assert np.allclose(np.abs(r - 1), 0.10)
    assert f.command_latency_s == 0.020
    g = hover_fleet(8, "ideal", seed=3)
    assert np.array_equal(g.truth.drag_per_s, np.tile(P.drag_per_s, (8, 1)))
    assert g.command_latency_s == 0.0
