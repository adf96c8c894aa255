"""The Fleet interface and its simulator backend: shapes, masks, time, battery, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from showctl.errors import ConfigError, FleetError, ShapeError
from showctl.fleet.base import Fleet, FleetState
from showctl.fleet.sim import SimFleet
from showctl.platform.profile import PROFILES, PlatformProfile

P = PlatformProfile()
HOMES = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 1.0]])


def scripted_run(sensors, seed, seconds=5.0):
    f = SimFleet(HOMES, P, sensors, seed=seed)
    out = []
    for k in range(int(seconds * 40)):
        t = k / 40.0
        s = f.read_state(t)
        out.append(s)
        u = np.column_stack([0.1 * np.sin(t + np.arange(3)), 0.05 * np.cos(t) * np.ones(3),
                             np.full(3, 0.4 if t < 2 else -0.2), np.full(3, 0.3)])
        f.send(t, u, np.array([True, True, k % 2 == 0]))
    return out


def states_equal(a: FleetState, b: FleetState) -> bool:
    return all(
        np.array_equal(getattr(a, fld.name), getattr(b, fld.name), equal_nan=True)
        if isinstance(getattr(a, fld.name), np.ndarray) else getattr(a, fld.name) == getattr(b, fld.name)
        for fld in dataclasses.fields(a)
    )


@pytest.mark.parametrize("preset", ["harsh", "stage"])
def test_same_seed_bit_identical_run(preset):
    a, b = scripted_run(preset, 42), scripted_run(preset, 42)
    assert all(states_equal(x, y) for x, y in zip(a, b))
    c = scripted_run(preset, 43)
    assert not states_equal(a[-1], c[-1])


def test_state_shapes_and_read_only():
    f = SimFleet(HOMES, P, "lab", seed=0, names=["a", "b", "c"])
    assert f.drone_names == ("a", "b", "c") and f.n_drones == 3 and f.command_mode == "attitude"
    s = f.read_state(0.0)
    assert s.pose.shape == (3, 4) and s.velocity.shape == (3, 4) and s.pose_stamp_s.shape == (3,)
    assert s.on_ground.tolist() == [True, True, False]
    assert s.pose_stamp_s.tolist() == [-0.02] * 3  # warm sensors: the sample delivered by t = 0
    with pytest.raises(ValueError):
        s.pose[0, 0] = 1.0


def test_cold_sensors_have_no_pose_before_the_first_delivery():
    f = SimFleet(HOMES, P, "lab", seed=0, warm_sensors=False)
    s = f.read_state(0.0)
    assert np.all(np.isneginf(s.pose_stamp_s)) and np.all(np.isnan(s.pose))
    assert np.all(np.isinf(s.pose_age_s()))
    assert np.all(f.read_state(0.02).pose_stamp_s == 0.0)


def test_mask_keeps_the_last_command():
    f = SimFleet(HOMES, P, "ideal", seed=0)
    f.send(0.0, np.tile([0.0, 0.0, 0.5, 0.0], (3, 1)))
    f.send(1.0, np.zeros((3, 4)), np.array([True, False, False]))
    s = f.read_state(3.0)
    assert s.true_velocity[0, 2] == pytest.approx(0.0, abs=1e-2)
    assert s.true_velocity[1:, 2] == pytest.approx([0.5, 0.5], abs=1e-4)  # 0.5·e^-10 short


def test_velocity_mode_fleet():
    f = SimFleet(HOMES, PROFILES["generic_velocity"], "ideal", seed=0)
    assert f.command_mode == "velocity"
    f.send(0.0, np.tile([0.5, -0.5, 0.5, 0.0], (3, 1)))
    s = f.read_state(5.0)
    assert s.true_velocity[:, :3] == pytest.approx(np.tile([0.5, -0.5, 0.5], (3, 1)), abs=1e-6)


def test_battery_drains_with_flight_time_only():
    f = SimFleet(HOMES, P.with_overrides({"battery_flight_time_s": 100.0}), "ideal", seed=0)
    f.send(0.0, np.array([[0, 0, 0, 0], [0, 0, 0.5, 0], [0, 0, 0, 0]], dtype=float))
    s = f.read_state(10.0)
    # drone 0 rests on the ground; drone 1 takes off at once; drone 2 hovers for 10 s of 100 s
    assert s.battery_frac.tolist() == pytest.approx([1.0, 0.9, 0.9], abs=1e-9)


def test_time_cannot_go_back_and_closed_fleet_refuses():
    f = SimFleet(HOMES, P, "ideal", seed=0)
    f.read_state(1.0)
    with pytest.raises(FleetError):
        f.read_state(0.5)
    with pytest.raises(FleetError):
        f.send(0.5, np.zeros((3, 4)))
    f.close()
    with pytest.raises(FleetError):
        f.read_state(2.0)


def test_bad_inputs_raise():
    with pytest.raises(ShapeError):
        SimFleet(np.zeros((3, 2)), P)
    f = SimFleet(HOMES, P)
    with pytest.raises(ShapeError):
        f.send(0.0, np.zeros((2, 4)))
    with pytest.raises(ShapeError):
        f.send(0.0, np.zeros((3, 4)), np.array([1, 0, 1]))
    with pytest.raises(ShapeError):
        f.schedule_dropout(3, 0.0, 1.0)
    with pytest.raises(ConfigError):
        SimFleet(HOMES, P, "no-such-preset")
    from showctl.sim.presets import PRESETS

    with pytest.raises(ConfigError):
        SimFleet(HOMES, P, PRESETS["ideal"].with_dropout(5, 0.0, 1.0))


def test_step_and_advance_to():
    f = SimFleet(HOMES, P, "ideal", seed=0, physics_rate_hz=200.0)
    f.step(0.5)
    assert f.t_s == pytest.approx(0.5)
    f.advance_to(0.5012)  # not on the physics grid: stops at the last step before it
    assert f.t_s == pytest.approx(0.5)


class _PerDroneFleet(Fleet):
    """A backend with only the per-drone hook (like a MAVLink fleet)."""

    def __init__(self) -> None:
        self.drone_names = ("a", "b", "c")
        self.command_mode = "attitude"
        self.sent: list[tuple[int, list[float]]] = []

    def send_one(self, t_s, drone, command):
        self.sent.append((drone, list(command)))


def test_batch_send_delegates_to_the_per_drone_hook():
    f = _PerDroneFleet()
    cmds = np.arange(12.0).reshape(3, 4)
    with f:
        f.send(0.0, cmds, np.array([True, False, True]))
    assert f.sent == [(0, [0.0, 1.0, 2.0, 3.0]), (2, [8.0, 9.0, 10.0, 11.0])]


def test_fleet_state_checks_shapes():
    n = 2
    ok = dict(t_s=0.0, pose=np.zeros((n, 4)), pose_stamp_s=np.zeros(n), velocity=np.zeros((n, 4)),
              velocity_stamp_s=np.zeros(n), true_pose=np.zeros((n, 4)), true_velocity=np.zeros((n, 4)),
              link_ok=np.ones(n, bool), battery_frac=np.ones(n), on_ground=np.zeros(n, bool))
    FleetState(**ok)
    with pytest.raises(ShapeError):
        FleetState(**{**ok, "battery_frac": np.ones(3)})


def test_non_finite_command_row_is_rejected_and_the_last_kept():
    f = SimFleet(HOMES, P, "ideal", seed=0)
    f.send(0.0, np.tile([0.0, 0.0, 0.5, 0.0], (3, 1)))
    bad = np.zeros((3, 4))
    bad[1, 0] = np.nan
    f.send(1.0, bad)
    s = f.read_state(3.0)
    assert s.true_velocity[1, 2] == pytest.approx(0.5, abs=1e-4)  # kept climbing
    assert s.true_velocity[0, 2] == pytest.approx(0.0, abs=1e-2)


class _PerDroneReader(_PerDroneFleet):
    def read_one(self, t_s, drone):
        from showctl.fleet.base import DroneReading

        return DroneReading(pose=np.array([drone, 0.0, 1.0, 0.0]), pose_stamp_s=t_s - 0.04,
                            velocity=np.zeros(4), velocity_stamp_s=t_s - 0.2)


def test_read_state_stacks_the_per_drone_hook_and_drone_splits_it():
    s = _PerDroneReader().read_state(1.0)
    assert s.pose[:, 0].tolist() == [0.0, 1.0, 2.0]
    assert s.pose_age_s() == pytest.approx([0.04] * 3)
    assert np.all(np.isnan(s.true_pose)) and np.all(np.isnan(s.battery_frac))
    r = s.drone(2)
    assert r.pose.tolist() == [2.0, 0.0, 1.0, 0.0] and r.velocity_stamp_s == pytest.approx(0.8)
