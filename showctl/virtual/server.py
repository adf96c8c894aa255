"""Virtual drones that speak showctl's MAVLink subset on loopback, flown by the simulator.

:class:`VirtualDrones` runs N simulated drones (one :class:`~showctl.fleet.sim.SimFleet`, its
physics, sensors and faults) and serves each on its own UDP endpoint ``udpin:HOST:PORT+i`` with
its own system id (``first_system_id + i``). Point a FLEET.yaml at them with
``connection: udpout:127.0.0.1:PORT+i``.

Sent per drone (rates in Hz, constructor arguments): HEARTBEAT (``heartbeat_rate_hz``, 1),
LOCAL_POSITION_NED and ATTITUDE (``telemetry_rate_hz``, 50), EKF_STATUS_REPORT
(``health_rate_hz``, 20), EXTENDED_SYS_STATE (5), BATTERY_STATUS and SYS_STATUS (1).

The virtual vehicle's estimator: the simulator's localization feed (the *virtual positioning
system*, with its rate, noise, latency and dropouts) predicted forward with the velocity estimate:
``p̂(t) = p_feed + v̂ · (t − stamp_feed)``. During a dropout it keeps publishing that prediction —
dead reckoning, as an autopilot does — while EKF_STATUS_REPORT drops EKF_POS_HORIZ_REL and
reports a horizontal test ratio above 1 once the feed is ``vision_timeout_s`` old.

Received: HEARTBEAT (the GCS failsafe watches it), SET_ATTITUDE_TARGET (decoded back NED/FRD →
ENU/FLU, thrust → climb rate with the vehicle's WPNAV speeds), SET_POSITION_TARGET_LOCAL_NED,
COMMAND_LONG (arm, disarm, force disarm, take-off, land, set mode) answered with COMMAND_ACK,
PARAM_REQUEST_READ / PARAM_SET answered with PARAM_VALUE, VISION_POSITION_ESTIMATE (recorded).
A vehicle takes the setpoints of its simulator's command mode and rejects the other kind.

Time: ``clock()`` (injected; default ``time.monotonic``); the simulation runs at ``clock() − start``.
Run it in a thread (:meth:`start` / :meth:`stop`) or step it yourself (:meth:`serve_once`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showctl.errors import ConfigError, FleetError
from showctl.fleet import mavlink_codec as codec
from showctl.fleet.mavlink import mavutil_module, open_connection
from showctl.fleet.sim import SimFleet
from showctl.platform.profile import PlatformProfile, load_profile
from showctl.sim.presets import SensorProfile
from showctl.virtual.autopilot import DEFAULT_PARAMS, VirtualAutopilot

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
MAV_PARAM_TYPE_REAL32 = 9


@dataclass
class _Vehicle:
    index: int
    system_id: int
    conn: Any
    autopilot: VirtualAutopilot
    boot_offset_s: float
    vision_count: int = 0
    last_vision_enu: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))
    last_vision_usec: int = -1
    received: int = 0
    sent_lpn: int = 0
    silent: bool = False


class _Due:
    """A periodic schedule: ``due(t)`` is True once per period."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.next_s = -math.inf

    def due(self, t_s: float) -> bool:
        if t_s + 1e-9 < self.next_s:
            return False
        self.next_s = max(self.next_s + self.period_s, t_s) if math.isfinite(self.next_s) \
            else t_s + self.period_s
        return True


class VirtualDrones:
    """N simulated MAVLink vehicles on ``host:port … port+N−1``.

    Args:
        count: N.
        port: UDP port of drone 0 (drone i listens on ``port + i``).
        profile: platform profile (name or object); its command mode is the vehicles'.
        faults: sensor/fault preset (``ideal``, ``lab``, ``paper``, ``stage``, ``harsh``), YAML path
            or :class:`SensorProfile`.
        seed: the simulator's seed.
        homes_m: (N, 3) ENU start positions (default: a row along x, 1.5 m apart, on the ground).
        first_system_id: system id of drone 0.
        params: parameters of every vehicle (defaults :data:`DEFAULT_PARAMS`, with WPNAV speeds
            from the profile); per-drone changes via :meth:`set_param`.
        clock: wall clock (injected); the simulation's time is ``clock() − start``.
        host: address to bind (loopback by default).
        physics_rate_hz: the simulator's physics rate.
        vision_timeout_s: the virtual EKF reports the position unhealthy once the feed is older.
        initial_yaw_rad: (N,) start yaws (ENU), default 0.
    """

    def __init__(
        self,
        count: int,
        port: int,
        profile: PlatformProfile | str = "bebop2",
        faults: SensorProfile | str = "ideal",
        seed: int = 0,
        homes_m: np.ndarray | None = None,
        first_system_id: int = 1,
        params: dict[str, float] | None = None,
        clock: Callable[[], float] = time.monotonic,
        host: str = "127.0.0.1",
        physics_rate_hz: float = 200.0,
        telemetry_rate_hz: float = 50.0,
        health_rate_hz: float = 20.0,
        heartbeat_rate_hz: float = 1.0,
        vision_timeout_s: float = 0.2,
        initial_yaw_rad: np.ndarray | None = None,
    ) -> None:
        if count < 1:
            raise ConfigError(f"--count must be ≥ 1, got {count}")
        if not (0 < port and port + count - 1 < 65536):
            raise ConfigError(f"ports {port}…{port + count - 1} out of range")
        if first_system_id < 1 or first_system_id + count - 1 > 255:
            raise ConfigError("system ids must stay within 1…255")
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        homes = (np.column_stack([np.arange(count) * 1.5, np.zeros(count), np.zeros(count)])
                 if homes_m is None else np.asarray(homes_m, dtype=float))
        self.sim = SimFleet(homes, self.profile, sensors=faults, seed=seed,
                            physics_rate_hz=physics_rate_hz, initial_yaw_rad=initial_yaw_rad,
                            names=[f"v{i:02d}" for i in range(count)])
        self.count, self.port, self.host = count, port, host
        self.clock = clock
        self.vision_timeout_s = float(vision_timeout_s)
        base_params = dict(DEFAULT_PARAMS)
        base_params["WPNAV_SPEED_UP"] = round(self.profile.max_climb_speed_mps * 100.0, 3)
        base_params["WPNAV_SPEED_DN"] = round(self.profile.max_descent_speed_mps * 100.0, 3)
        base_params.update(params or {})
        mavutil_module()
        self.vehicles: list[_Vehicle] = []
        try:
            for i in range(count):
                sysid = first_system_id + i
                conn = open_connection(f"udpin:{host}:{port + i}", sysid, 1)
                p = dict(base_params)
                p["SYSID_THISMAV"] = float(sysid)
                ap = VirtualAutopilot(command_mode=self.profile.command_mode, params=p,
                                      max_tilt_rad=min(self.profile.max_tilt_rad, math.radians(15)))
                self.vehicles.append(_Vehicle(i, sysid, conn, ap, boot_offset_s=7.0 + 1.3 * i))
        except FleetError:
            self.close()
            raise
        self._sched = {
            "hb": _Due(heartbeat_rate_hz), "tel": _Due(telemetry_rate_hz),
            "health": _Due(health_rate_hz), "ext": _Due(5.0), "bat": _Due(1.0),
        }
        self._start_wall_s: float | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.loops = 0

    # --- lifecycle -----------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulation time now (0 before the first :meth:`serve_once`)."""
        if self._start_wall_s is None:
            return 0.0
        return self.clock() - self._start_wall_s

    def start(self) -> VirtualDrones:
        """Serve in a background thread until :meth:`stop`."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="virtual-drones", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop serving (the drones fall silent: their links time out) and close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for v in self.vehicles:
            try:
                v.conn.close()
            except OSError:
                pass

    def __enter__(self) -> VirtualDrones:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self, period_s: float = 0.002) -> None:
        while not self._stop.is_set():
            self.serve_once()
            self._stop.wait(period_s)

    def run_forever(self) -> None:
        """Serve in the calling thread until KeyboardInterrupt or :meth:`stop`."""
        try:
            self._run()
        finally:
            self.close()

    # --- faults and settings -------------------------------------------------------------------
    def schedule_dropout(self, drone: int, start_s: float, end_s: float) -> None:
        """The virtual positioning feed loses ``drone`` in [start_s, end_s) (simulation time)."""
        with self._lock:
            self.sim.schedule_dropout(drone, start_s, end_s)

    def set_param(self, drone: int, name: str, value: float) -> None:
        with self._lock:
            self.vehicles[drone].autopilot.params[name] = float(value)

    def silence(self, drone: int, silent: bool = True) -> None:
        """Stop (or resume) all transmissions of one drone (its link times out; it keeps flying)."""
        with self._lock:
            self.vehicles[drone].silent = silent

    def truth(self) -> np.ndarray:
        """(N, 4) true poses [x, y, z, ψ] now (ENU)."""
        with self._lock:
            return self.sim.state.pose()

    def autopilot(self, drone: int) -> VirtualAutopilot:
        return self.vehicles[drone].autopilot

    # --- one service step ------------------------------------------------------------------------
    def serve_once(self) -> float:
        """Receive everything pending, step the simulation to now, send what is due.

        Returns:
            the simulation time served, s.
        """
        with self._lock:
            if self._closed:
                return self.t_s
            if self._start_wall_s is None:
                self._start_wall_s = self.clock()
            t = max(self.t_s, self.sim.t_s)
            st = self.sim.read_state(t)
            est_p, est_v, fresh = self._estimate(t, st)
            for v in self.vehicles:
                self._receive(v, t, float(st.true_pose[v.index, 3]), bool(st.on_ground[v.index]))
            cmds = np.array([
                v.autopilot.sim_command(t, float(est_p[v.index, 2]), est_v[v.index, :3],
                                        float(st.true_pose[v.index, 3]), bool(st.on_ground[v.index]))
                for v in self.vehicles])
            stopped = [v.index for v in self.vehicles if v.autopilot.phase == "stopped"]
            for i in stopped:
                if self.sim.state.motors_on[i]:
                    self.sim.stop_responding(i, t, mode="motors_off", link_lost=False)
            self.sim.send(t, cmds)
            self._transmit(t, st, est_p, est_v, fresh)
            self.loops += 1
            return t

    def _estimate(self, t: float, st: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The vehicles' estimator: feed pose predicted with the velocity estimate."""
        age = t - st.pose_stamp_s
        vel = np.where(np.isfinite(st.velocity), st.velocity, 0.0)
        pos = st.pose[:, :3] + vel[:, :3] * np.where(np.isfinite(age), age, 0.0)[:, None]
        pos = np.where(np.isfinite(pos), pos, st.true_pose[:, :3])
        return pos, vel, age <= self.vision_timeout_s

    def _receive(self, v: _Vehicle, t: float, yaw_now: float, on_ground: bool) -> None:
        for _ in range(200):  # bounded drain per service step
            try:
                msg = v.conn.recv_msg()
            except (OSError, ValueError):
                return
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            v.received += 1
            self._handle(v, msg, kind, t, yaw_now, on_ground)

    def _for_me(self, v: _Vehicle, msg: Any) -> bool:
        return getattr(msg, "target_system", v.system_id) in (0, v.system_id)

    def _handle(self, v: _Vehicle, msg: Any, kind: str, t: float, yaw_now: float,
                on_ground: bool) -> None:
        ap, mav = v.autopilot, v.conn.mav
        if kind == "HEARTBEAT":
            if msg.type == 6:
                ap.gcs_heartbeat(t)
        elif kind == "SET_ATTITUDE_TARGET" and self._for_me(v, msg):
            ap.attitude_target(t, np.array(msg.q, dtype=float), msg.body_yaw_rate, msg.thrust,
                               int(msg.type_mask), yaw_now)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_me(v, msg):
            ap.velocity_target(t, int(msg.coordinate_frame), int(msg.type_mask), msg.vx, msg.vy,
                               msg.vz, msg.yaw_rate)
        elif kind == "COMMAND_LONG" and self._for_me(v, msg):
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            result = ap.command_long(t, int(msg.command), params, on_ground)
            if not v.silent:
                mav.command_ack_send(int(msg.command), result, 0, 0, msg.get_srcSystem(),
                                     msg.get_srcComponent())
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET") and self._for_me(v, msg):
            name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
            name = name.rstrip("\x00")
            names = sorted(ap.params)
            if kind == "PARAM_SET" and name in ap.params:
                ap.params[name] = float(msg.param_value)
            if kind == "PARAM_REQUEST_READ" and not name and 0 <= msg.param_index < len(names):
                name = names[msg.param_index]
            if name in ap.params and not v.silent:
                mav.param_value_send(name.encode("ascii"), float(ap.params[name]),
                                     MAV_PARAM_TYPE_REAL32, len(names), names.index(name))
        elif kind == "VISION_POSITION_ESTIMATE":
            v.vision_count += 1
            v.last_vision_enu = codec.decode_vision_position(msg.x, msg.y, msg.z, msg.yaw)
            v.last_vision_usec = int(msg.usec)

    def _transmit(self, t: float, st: Any, est_p: np.ndarray, est_v: np.ndarray,
                  fresh: np.ndarray) -> None:
        s = self._sched
        hb, tel, health = s["hb"].due(t), s["tel"].due(t), s["health"].due(t)
        ext, bat = s["ext"].due(t), s["bat"].due(t)
        phys = self.sim.state
        for v in self.vehicles:
            if v.silent:
                continue
            i, ap, mav = v.index, v.autopilot, v.conn.mav
            boot_ms = int(round((t + v.boot_offset_s) * 1000.0))
            on_ground = bool(st.on_ground[i])
            if hb:
                base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
                mav.heartbeat_send(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                   ap.custom_mode, MAV_STATE_ACTIVE if ap.armed else MAV_STATE_STANDBY)
            if tel:
                mav.local_position_ned_send(boot_ms, *codec.encode_local_position(est_p[i], est_v[i, :3]))
                tilt = phys.tilt_rad[i]
                mav.attitude_send(boot_ms, *codec.encode_attitude(
                    float(tilt[0]), float(tilt[1]), float(phys.yaw_rad[i]), float(est_v[i, 3])))
                v.sent_lpn += 1
            if health:
                if fresh[i]:
                    flags, ratio = codec.EKF_HEALTHY_FLAGS, 0.1
                else:
                    flags, ratio = codec.EKF_DEAD_RECKONING_FLAGS, 1.5
                mav.ekf_status_report_send(flags, 0.1, ratio, 0.1, 0.1, 0.0, 0.0)
            if ext:
                mav.extended_sys_state_send(0, ap.landed_state(on_ground))
            if bat:
                pct = int(round(100.0 * float(st.battery_frac[i]))) if np.isfinite(st.battery_frac[i]) else -1
                mav.battery_status_send(0, 0, 0, 32767, [65535] * 10, -1, -1, -1, pct)
                mav.sys_status_send(0, 0, 0, 0, 12000, -1, pct, 0, 0, 0, 0, 0, 0)


def fleet_yaml(count: int, port: int, command_mode: str = "attitude", profile: str = "bebop2",
               first_system_id: int = 1, host: str = "127.0.0.1",
               localization: str = "vehicle", names: Sequence[str] | None = None) -> str:
    """The FLEET.yaml text that reaches a :class:`VirtualDrones` server."""
    names = list(names) if names is not None else [f"v{i:02d}" for i in range(count)]
    lines = ["backend: mavlink", "drones:"]
    for i in range(count):
        lines += [f"  - name: {names[i]}", f"    connection: udpout:{host}:{port + i}",
                  f"    system_id: {first_system_id + i}", f"    command_mode: {command_mode}",
                  f"    profile: {profile}", f"    localization: {localization}"]
    return "\n".join(lines) + "\n"
