"""The simulator as a Fleet backend: N simulated drones with sensors, latencies and faults.

One :class:`SimFleet` composes the pieces of :mod:`showctl.sim`: the truth model drawn around the
platform profile, the physics at ``physics_rate_hz`` (400 Hz by default), the command delay line,
the pose and velocity-estimate channels, dropouts, gusts and stopped drones. A single seed drives all
randomness through independent child generators (truth, pose noise, velocity noise, dropouts,
gusts), so the same seed gives bit-identical runs, and enabling one fault does not change the draws
of another.

Timing, per physics step k (t_k = k·dt): the command each drone holds enters the delay line; the
physics integrates [t_k, t_k+1] with the command sent ``latency`` earlier and the wind at t_k;
sensors due at t_k+1 measure the new true state, stamped t_k+1, delivered ``latency`` later.
``read_state(t)`` hands over what was delivered by t. With the ``ideal`` preset a read right after
``advance_to(t)`` returns the exact state at t with stamp t.

Before t = 0 the localization and the estimator are taken to have been running (``warm_sensors``):
the reading at t = 0 already holds a measurement of the resting initial state, stamped at the latest
sample time delivered by 0. With ``warm_sensors=False`` stamps are −inf until the first delivery.

Battery: ``1 − airborne time / profile.battery_flight_time_s`` (time on the ground is free); it
is reported but does not stop the drone. While a drone's link is lost its last value is reported.
"""

from __future__ import annotations

import functools
import math
import threading
from typing import Literal

import numpy as np

from showctl.errors import FleetError, ShapeError
from showctl.fleet.base import Fleet, FleetState
from showctl.platform.profile import PlatformProfile
from showctl.sim.faults import DropoutProcess, GustField, check_drone_indices
from showctl.sim.latency import CommandDelayLine
from showctl.sim.physics import PhysicsState, QuadPhysics
from showctl.sim.presets import SensorProfile, load_sensor_profile
from showctl.sim.sensors import DelayedChannel
from showctl.sim.truth import TruthModel, draw_truth

_EPS_S = 1e-9


def _synced(method):
    """Public methods first wait for a background advance (advance_in_background) to finish."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if getattr(self, "_bg_pending", False):
            self._bg_join()
        return method(self, *args, **kwargs)

    return wrapper
_FAILSAFE_BRAKE_S = 0.5  # time constant of a vehicle's own brake-to-hover failsafe (chosen)


class SimFleet(Fleet):
    """Simulated drones behind the :class:`~showctl.fleet.base.Fleet` interface.

    Args:
        homes_m: (N, 3) start positions, ENU metres; z ≤ ground_z_m starts on the ground, higher
            starts hovering (at rest in the air).
        profile: the platform profile (its ``command_mode`` is the fleet's).
        sensors: a :class:`SensorProfile` or a preset name (``ideal``, ``lab``, ``paper``,
            ``stage``, ``harsh``) or a YAML path.
        seed: seed of every random draw.
        physics_rate_hz: physics steps per second (above the control rate).
        names: drone names (default ``d00``, ``d01``, …).
        initial_yaw_rad: (N,) start yaw, default 0.
        ground_z_m: height of the ground plane.
        warm_sensors: sensors have been running before t = 0 (see module docstring).
        truth: the airframes to fly instead of drawing them from the preset's mismatch.
    """

    def __init__(
        self,
        homes_m: np.ndarray,
        profile: PlatformProfile,
        sensors: SensorProfile | str = "ideal",
        seed: int = 0,
        physics_rate_hz: float = 400.0,
        names: tuple[str, ...] | list[str] | None = None,
        initial_yaw_rad: np.ndarray | None = None,
        ground_z_m: float = 0.0,
        warm_sensors: bool = True,
        truth: TruthModel | None = None,
    ) -> None:
        homes = np.array(homes_m, dtype=float)
        if homes.ndim != 2 or homes.shape[1] != 3 or homes.shape[0] < 1:
            raise ShapeError(f"homes_m must be (N, 3) with N ≥ 1, got {homes.shape}")
        if not np.all(np.isfinite(homes)):
            raise ShapeError("homes_m must be finite")
        if not (physics_rate_hz > 0 and math.isfinite(physics_rate_hz)):
            raise ShapeError(f"physics_rate_hz must be positive, got {physics_rate_hz}")
        n = homes.shape[0]
        self.drone_names = tuple(names) if names is not None else tuple(f"d{i:02d}" for i in range(n))
        if len(self.drone_names) != n:
            raise ShapeError(f"{len(self.drone_names)} names for {n} drones")
        self.profile = profile
        self.command_mode = profile.command_mode
        self.sensors: SensorProfile = load_sensor_profile(sensors)
        sp = self.sensors
        check_drone_indices(n, list(sp.dropouts), list(sp.stops),
                            [g for g in sp.scheduled_gusts if g.drone is not None])
        self.dt_s = 1.0 / float(physics_rate_hz)
        self.seed = seed
        r_truth, r_pose, r_vel, r_drop, r_gust = (
            np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(seed).spawn(5)
        )
        if truth is None:
            truth = draw_truth(profile, n, sp.mismatch, r_truth)
        elif truth.n_drones != n:
            raise ShapeError(f"truth model has {truth.n_drones} drones, the fleet {n}")
        self.truth = truth
        state = PhysicsState.at_rest(homes, initial_yaw_rad, ground_z_m)
        self.physics = QuadPhysics(state, truth, self.dt_s, profile.command_mode, ground_z_m)
        latency = profile.command_latency_s if sp.command_latency_s is None else sp.command_latency_s
        self.command_latency_s = float(latency)
        self._held = np.zeros((n, 4))
        self._delay = CommandDelayLine(self._held, latency, self.dt_s)

        ps, vs = sp.pose, sp.velocity
        self._pose = DelayedChannel(n, ps.rate_hz, np.array([ps.sigma_m] * 3 + [ps.sigma_yaw_rad]),
                                    ps.latency_s, ps.latency_jitter_s, 3, r_pose)
        self._vel = DelayedChannel(n, vs.rate_hz,
                                   np.array([vs.sigma_mps] * 3 + [vs.sigma_yaw_rate_radps]),
                                   vs.latency_s, vs.latency_jitter_s, None, r_vel)
        self._dropouts = DropoutProcess(n, list(sp.dropouts), sp.random_dropouts, r_drop)
        self._gusts = GustField(n, sp.gusts, list(sp.scheduled_gusts), r_gust)

        # Stopped drones: from stop time on, commands are ignored; motors/link per mode.
        self._stop_t = np.full(n, np.inf)
        self._stop_motors = np.zeros(n, dtype=bool)
        self._stop_hover = np.zeros(n, dtype=bool)
        self._stop_link = np.zeros(n, dtype=bool)
        for f in sp.stops:
            self.stop_responding(f.drone, f.t_s, f.mode, f.link_lost)

        self._bg_pending = False
        self._bg_thread: threading.Thread | None = None
        self._bg_go = threading.Event()
        self._bg_done = threading.Event()
        self._bg_target: float | None = None
        self._bg_error: BaseException | None = None
        self._k = 0
        self._last_read_s = -np.inf
        self._airborne_s = np.zeros(n)
        self._battery_last = np.ones(n)
        self._closed = False

        # Measurements at t = 0 (slot 0 of each sensor clock), and optionally a warm history.
        if warm_sensors:
            self._pose.preload(_warm_stamp(ps.rate_hz, ps.latency_s, self.dt_s), state.pose())
            self._vel.preload(_warm_stamp(vs.rate_hz, vs.latency_s, self.dt_s), state.velocity4())
        self._measure(0.0)

    # --- Fleet interface ----------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Current physics time, s."""
        if self._bg_pending:
            self._bg_join()
        return self._k * self.dt_s

    @property
    def state(self) -> PhysicsState:
        """The true physical state (live object; do not modify)."""
        if self._bg_pending:
            self._bg_join()
        return self.physics.state

    def advance_in_background(self, t_s: float) -> None:
        """Start integrating up to ``t_s`` in the fleet's own thread and return at once.

        Virtual drones fly on their own time: ``fly`` calls this when its loop goes to sleep until
        the next tick, so the physics of the virtual drones is not part of the tick's work. Every
        other call waits for the integration to finish first, so the results are exactly those of
        ``advance_to(t_s)`` called at the next tick."""
        self._check_open()
        if self._bg_pending:
            self._bg_join()
        if self._bg_thread is None:
            self._bg_thread = threading.Thread(target=self._bg_loop, name="showctl-virtual-drones", daemon=True)
            self._bg_thread.start()
        self._bg_target = float(t_s)
        self._bg_done.clear()
        self._bg_pending = True
        self._bg_go.set()

    def _bg_loop(self) -> None:
        while True:
            self._bg_go.wait()
            self._bg_go.clear()
            target = self._bg_target
            if target is None:
                return
            try:
                self._advance(target)
            except BaseException as exc:  # handed to the caller at the next synced call
                self._bg_error = exc
            finally:
                self._bg_done.set()

    def _bg_join(self) -> None:
        self._bg_done.wait()
        self._bg_pending = False
        if self._bg_error is not None:
            exc, self._bg_error = self._bg_error, None
            raise exc

    def _advance(self, t_s: float) -> None:
        target = int(math.floor(t_s / self.dt_s + 1e-6))
        while self._k < target:
            self._step_once()

    @_synced
    def advance_to(self, t_s: float) -> None:
        """Integrate the physics up to ``t_s`` (to the last physics step at or before it)."""
        self._check_open()
        self._advance(t_s)

    @_synced
    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` from the current physics time."""
        self.advance_to(self.t_s + dt_s)

    @_synced
    def read_state(self, t_s: float) -> FleetState:
        """What has arrived by ``t_s`` (advances the physics to ``t_s`` first).

        ``true_pose``/``true_velocity`` are the state at the last physics step at or before ``t_s``
        (exactly ``t_s`` on the physics grid, which 40 Hz ticks at 400 Hz are)."""
        self._check_open()
        self._check_time(t_s, "read")
        self.advance_to(t_s)
        self._last_read_s = t_s
        self._pose.deliver(t_s)
        self._vel.deliver(t_s)
        s = self.physics.state
        link = self._link_ok(t_s)
        battery = np.clip(1.0 - self._airborne_s / self.profile.battery_flight_time_s, 0.0, 1.0)
        self._battery_last = np.where(link, battery, self._battery_last)
        return FleetState(
            t_s=float(t_s),
            pose=self._pose.latest.copy(),
            pose_stamp_s=self._pose.latest_stamp_s.copy(),
            velocity=self._vel.latest.copy(),
            velocity_stamp_s=self._vel.latest_stamp_s.copy(),
            true_pose=s.pose(),
            true_velocity=s.velocity4(),
            link_ok=link,
            battery_frac=self._battery_last.copy(),
            on_ground=s.on_ground.copy(),
        )

    @_synced
    def send(self, t_s: float, commands: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Hold ``commands`` (N, 4) for the drones in ``mask`` from ``t_s`` on (vectorized).

        A row with NaN or inf is rejected (the drone keeps its last command), as an autopilot
        rejects a malformed setpoint; stopped drones ignore new commands."""
        self._check_open()
        cmd, m = self.check_commands(commands, mask)
        self._check_time(t_s, "send")
        self.advance_to(t_s)
        m = m & (t_s < self._stop_t - _EPS_S)  # stopped drones ignore new commands
        m &= np.isfinite(cmd).all(axis=1)  # a vehicle rejects a malformed setpoint, keeps the last
        self._held = np.where(m[:, None], cmd, self._held)

    @_synced
    def send_one(self, t_s: float, drone: int, command: np.ndarray) -> None:
        mask = np.zeros(self.n_drones, dtype=bool)
        mask[drone] = True
        cmd = self._held.copy()
        cmd[drone] = np.asarray(command, dtype=float)
        self.send(t_s, cmd, mask)

    def close(self) -> None:
        if self._bg_pending:
            try:
                self._bg_join()
            except Exception:
                pass
        if self._bg_thread is not None:
            self._bg_target = None
            self._bg_go.set()
            self._bg_thread.join(timeout=2.0)
            self._bg_thread = None
        self._closed = True

    # --- fault helpers ------------------------------------------------------------------------
    @_synced
    def stop_responding(
        self,
        drone: int,
        t_s: float,
        mode: Literal["hold_last", "hover", "motors_off"] = "hold_last",
        link_lost: bool = True,
    ) -> None:
        """From ``t_s`` ``drone`` ignores new commands and keeps its last one (``hold_last``),
        brakes itself to a hover in place (``hover``: the vehicle's own failsafe, a velocity loop
        on its own estimate with zero setpoint) or its motors stop and it falls (``motors_off``);
        ``link_lost`` also drops its link and telemetry (velocity estimate, battery)."""
        self._check_index(drone)
        if mode not in ("hold_last", "hover", "motors_off"):
            raise ShapeError(f"unknown stop mode {mode!r}")
        self._stop_t[drone] = min(self._stop_t[drone], float(t_s))
        self._stop_motors[drone] |= mode == "motors_off"
        self._stop_hover[drone] |= mode == "hover"
        self._stop_link[drone] |= bool(link_lost)

    @_synced
    def schedule_dropout(self, drone: int, start_s: float, end_s: float) -> None:
        """No localization pose for ``drone`` measured in [start_s, end_s)."""
        self._check_index(drone)
        self._dropouts.add(drone, start_s, end_s)

    @_synced
    def schedule_gust(
        self,
        drone: int | None,
        start_s: float,
        accel_mps2: tuple[float, float],
        rise_s: float = 0.5,
        decay_s: float = 1.5,
    ) -> None:
        """A gust of peak ``accel_mps2`` [east, north] on ``drone`` (None = all) from ``start_s``."""
        self._gusts.add(drone, start_s, accel_mps2, rise_s, decay_s)

    @property
    def random_dropouts(self) -> list[tuple[int, float, float]]:
        """Random dropout windows drawn so far: (drone, start_s, end_s)."""
        return list(self._dropouts.random_windows)

    @property
    def gust_events(self) -> list[tuple[int, float, float, float]]:
        """Gusts so far: (drone, start_s, peak_east_mps2, peak_north_mps2)."""
        return list(self._gusts.events)

    # --- internals ----------------------------------------------------------------------------
    def _step_once(self) -> None:
        t0 = self._k * self.dt_s
        stop_now = self._stop_motors & (self._stop_t <= t0 + _EPS_S) & self.physics.state.motors_on
        if stop_now.any():
            self.physics.stop_motors(stop_now)
        applied = self._delay.push(self._held)
        hover = self._stop_hover & (self._stop_t <= t0 + _EPS_S)
        if hover.any():
            applied = np.where(hover[:, None], self._failsafe_hover_command(), applied)
        self.physics.step(applied, self._gusts.accel(t0))
        self._airborne_s += np.where(self.physics.state.on_ground, 0.0, self.dt_s)
        self._k += 1
        t1 = self._k * self.dt_s
        self._measure(t1)
        # Reads never go back before the physics time, so what has arrived by now can be handed
        # over now: the in-flight queues hold one latency's worth, however long between reads.
        self._pose.deliver(t1)
        self._vel.deliver(t1)

    def _failsafe_hover_command(self) -> np.ndarray:
        """(N, 4) the vehicles' own brake-and-hover command (used for drones in ``hover`` stop).

        The autopilot knows its airframe (truth parameters) and its velocity: it asks for the body
        acceleration −v_b/τ (τ = 0.5 s), tilt = atan((a + k·v_b)/G), level altitude, no turn.
        """
        s, tr = self.physics.state, self.truth
        if self.command_mode == "velocity":
            return np.zeros((self.n_drones, 4))
        c, sn = np.cos(s.yaw_rad), np.sin(s.yaw_rad)
        v = s.velocity_mps
        vb = np.column_stack([c * v[:, 0] + sn * v[:, 1], c * v[:, 1] - sn * v[:, 0]])
        a_want = -vb / _FAILSAFE_BRAKE_S
        tilt = np.arctan((a_want + tr.drag_per_s * vb) / tr.tilt_gain_mps2)
        out = np.zeros((self.n_drones, 4))
        out[:, :2] = tilt
        return out

    def _measure(self, t_s: float) -> None:
        s = self.physics.state
        if self._pose.due(t_s, _EPS_S):
            blocked = self._dropouts.blocked(t_s)
            self._pose.measure(t_s, s.pose(), ~blocked if blocked.any() else None)
        if self._vel.due(t_s, _EPS_S):
            link = self._link_ok(t_s)
            self._vel.measure(t_s, s.velocity4(), None if link.all() else link)

    def _link_ok(self, t_s: float) -> np.ndarray:
        return ~(self._stop_link & (self._stop_t <= t_s + _EPS_S))

    def _check_time(self, t_s: float, what: str) -> None:
        if not math.isfinite(t_s):
            raise FleetError(f"{what} at a non-finite time {t_s}")
        # the physics rounds a time within 1e-6 of a step up to it (_advance): a read at that
        # time is not going back (seen: a virtual MAVLink server died at 49.27 s on it)
        eps = max(_EPS_S, 1e-6 * self.dt_s)
        if t_s < self.t_s - eps or t_s < self._last_read_s - _EPS_S:
            raise FleetError(
                f"{what} at t = {t_s:.6f} s, but the simulator is at {self.t_s:.6f} s "
                f"(last read {self._last_read_s:.6f} s): time cannot go back"
            )

    def _check_index(self, drone: int) -> None:
        if not 0 <= drone < self.n_drones:
            raise ShapeError(f"drone index {drone} out of range for {self.n_drones} drones")

    def _check_open(self) -> None:
        if self._closed:
            raise FleetError("the simulated fleet is closed")


def _warm_stamp(rate_hz: float | None, latency_s: float, dt_s: float) -> float:
    """Stamp of the latest measurement delivered by t = 0 from a sensor running since long ago."""
    period = dt_s if rate_hz is None else 1.0 / rate_hz
    return -math.ceil(latency_s / period - 1e-9) * period
