"""Virtual drones that speak ArduCopter's MAVLink on loopback, flown by the simulator.

:class:`VirtualDrones` runs N simulated drones (one :class:`~showctl.fleet.sim.SimFleet`, its
physics, sensors and faults) and serves each on its own UDP endpoint ``udpin:HOST:PORT+i`` with
its own system id (``first_system_id + i``). Point a FLEET.yaml at them with
``connection: udpout:127.0.0.1:PORT+i``. Each vehicle's firmware is a
:class:`~showctl.virtual.autopilot.VirtualAutopilot` (an ArduCopter 4.7 look-alike).

Streams, as the SITL firmware on SERIAL1: only HEARTBEAT (1 Hz) until asked.
``MAV_CMD_SET_MESSAGE_INTERVAL`` (param1 message id, param2 interval µs; 0 = default rate,
−1 = off) is ACKed ACCEPTED and starts the stream; ``MAV_CMD_REQUEST_MESSAGE`` (param1 id) is
ACKed ACCEPTED and sends the message once. Unknown ids: DENIED (interval) and FAILED (request),
as measured on SITL. Messages: SYS_STATUS (bit 28,
pre-arm check, healthy once the estimator is ready), ATTITUDE, LOCAL_POSITION_NED,
GLOBAL_POSITION_INT, GPS_GLOBAL_ORIGIN, BATTERY_STATUS, AUTOPILOT_VERSION (request only),
EKF_STATUS_REPORT, HOME_POSITION, EXTENDED_SYS_STATE. ``streams_on_boot=True`` streams the old
set at the constructor's rates from the start instead (not firmware-like).

The virtual vehicle's estimator: before ``estimator_start_s`` (simulated time) EKF_STATUS_REPORT
says constant-position mode and pre-arm fails. Then it reports the simulator's localization feed
(the *virtual positioning system*, with its rate, noise, latency and dropouts) predicted forward
with the velocity estimate: ``p̂(t) = p_feed + v̂ · (t − stamp_feed)``. During a dropout it keeps
publishing that prediction (dead reckoning, as an autopilot does) while EKF_STATUS_REPORT drops
EKF_POS_HORIZ_REL and reports a horizontal test ratio above 1 once the feed is
``vision_timeout_s`` old.

Frames: the simulator's world is ENU about the show origin ``origin_lla`` (latitude and longitude
in degrees, altitude in metres above mean sea level). GLOBAL_POSITION_INT gives each position
through pymap3d; its ``alt`` is AMSL (the origin's altitude plus the ENU height: pymap3d's
ellipsoidal heights are used as AMSL, which is exact up to the geoid's slope, far below a
millimetre over a show site). ``ekf_origin="shared"``: every vehicle's EKF origin (GPS_GLOBAL_ORIGIN,
LOCAL_POSITION_NED) is the show origin, as for vehicles given one SET_GPS_GLOBAL_ORIGIN.
``ekf_origin="per_vehicle"``: each vehicle's origin is its own home, as GPS vehicles (and SITL
instances booted at their homes) have, so LOCAL_POSITION_NED starts at 0 for every vehicle.

Received: HEARTBEAT (the GCS failsafe watches those of system MAV_GCS_SYSID, any type),
SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG (arm, disarm, force disarm, take-off, land, set mode,
message interval, request message) answered with COMMAND_ACK, PARAM_REQUEST_READ /
PARAM_REQUEST_LIST / PARAM_SET answered with PARAM_VALUE (unknown names get nothing),
VISION_POSITION_ESTIMATE (recorded, not fused). Refusals are the autopilot's
(:attr:`VirtualAutopilot.refusal_counts`); its STATUSTEXTs are sent.

Time: ``clock()`` (injected; default ``time.monotonic``); the simulation runs at ``clock() − start``.
Run it in a thread (:meth:`start` / :meth:`stop`) or step it yourself (:meth:`serve_once`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from showctl.errors import ConfigError, FleetError
from showctl.fleet.mavlink import mavutil_module, open_connection
from showctl.fleet.sim import SimFleet
from showctl.platform.profile import PlatformProfile, load_profile
from showctl.sim.presets import SensorProfile
from showctl.virtual import ardupilot as ap
from showctl.virtual.autopilot import VirtualAutopilot

MAV_PARAM_TYPE_REAL32 = 9
DEFAULT_ORIGIN_LLA = (-35.363261, 149.165230, 584.0)
"""ArduPilot SITL's default home (CMAC, Canberra): latitude °, longitude °, altitude m AMSL."""


@dataclass
class _Vehicle:
    index: int
    system_id: int
    conn: Any
    autopilot: VirtualAutopilot
    boot_offset_s: float
    origin_enu_m: np.ndarray
    streams: dict[int, _Due] = field(default_factory=dict)
    once: set[int] = field(default_factory=set)
    vision_count: int = 0
    last_vision_enu: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))
    last_vision_usec: int = -1
    received: int = 0
    sent_lpn: int = 0
    sent: Counter = field(default_factory=Counter)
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
    """N simulated ArduCopter vehicles on ``host:port … port+N−1``.

    Args:
        count: N.
        port: UDP port of drone 0 (drone i listens on ``port + i``).
        profile: platform profile (name or object): the airframe the simulator flies. The
            vehicles take both setpoint kinds, as ArduCopter does; their WPNAV speeds are the
            profile's climb and descent speeds.
        faults: sensor/fault preset (``ideal``, ``lab``, ``paper``, ``stage``, ``harsh``), YAML path
            or :class:`SensorProfile`.
        seed: the simulator's seed.
        homes_m: (N, 3) ENU start positions (default: a row along x, 1.5 m apart, on the ground).
        first_system_id: system id of drone 0.
        params: parameter changes for every vehicle (defaults: ArduCopter 4.7's, with WPNAV
            speeds from the profile); per-drone changes via :meth:`set_param`.
        clock: wall clock (injected); the simulation's time is ``clock() − start``.
        host: address to bind (loopback by default).
        physics_rate_hz: the simulator's physics rate.
        telemetry_rate_hz, health_rate_hz: rates of the streams when ``streams_on_boot``.
        heartbeat_rate_hz: HEARTBEAT rate (1 Hz, as ArduCopter).
        vision_timeout_s: the virtual EKF reports the position unhealthy once the feed is older.
        initial_yaw_rad: (N,) start yaws (ENU), default 0.
        estimator_start_s: simulated time at which the estimators are ready (pre-arm passes);
            SITL takes 25–40 s, tests want a fraction of a second.
        firmware: ``"4.7"`` (MAV_SYSID, MAV_GCS_SYSID) or ``"4.6"`` (SYSID_THISMAV, SYSID_MYGCS).
        streams_on_boot: stream the old set from the start instead of waiting for
            SET_MESSAGE_INTERVAL (not firmware-like; for old clients).
        origin_lla: the show origin (latitude °, longitude °, altitude m AMSL).
        ekf_origin: ``"shared"`` (every vehicle's EKF origin is the show origin) or
            ``"per_vehicle"`` (each vehicle's is its home).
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
        *,
        estimator_start_s: float = 3.0,
        firmware: ap.Firmware = "4.7",
        streams_on_boot: bool = False,
        origin_lla: tuple[float, float, float] = DEFAULT_ORIGIN_LLA,
        ekf_origin: Literal["shared", "per_vehicle"] = "shared",
    ) -> None:
        if count < 1:
            raise ConfigError(f"--count must be ≥ 1, got {count}")
        if not (0 < port and port + count - 1 < 65536):
            raise ConfigError(f"ports {port}…{port + count - 1} out of range")
        if first_system_id < 1 or first_system_id + count - 1 > 255:
            raise ConfigError("system ids must stay within 1…255")
        if firmware not in ("4.7", "4.6"):
            raise ConfigError(f"unknown firmware generation {firmware!r}", hint="use 4.7 or 4.6")
        if ekf_origin not in ("shared", "per_vehicle"):
            raise ConfigError(f"unknown ekf_origin {ekf_origin!r}", hint="use shared or per_vehicle")
        if not (math.isfinite(estimator_start_s) and estimator_start_s >= 0):
            raise ConfigError(f"estimator_start_s must be ≥ 0, got {estimator_start_s}")
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        homes = (np.column_stack([np.arange(count) * 1.5, np.zeros(count), np.zeros(count)])
                 if homes_m is None else np.asarray(homes_m, dtype=float))
        self.sim = SimFleet(homes, self.profile, sensors=faults, seed=seed,
                            physics_rate_hz=physics_rate_hz, initial_yaw_rad=initial_yaw_rad,
                            names=[f"v{i:02d}" for i in range(count)])
        self.count, self.port, self.host = count, port, host
        self.homes_m = homes.copy()
        self.clock = clock
        self.firmware: ap.Firmware = firmware
        self.vision_timeout_s = float(vision_timeout_s)
        self.origin_lla = tuple(float(x) for x in origin_lla)
        self.ekf_origin = ekf_origin
        self.streams_on_boot = streams_on_boot
        self._boot_rates = {
            ap.MSG_LOCAL_POSITION_NED: telemetry_rate_hz, ap.MSG_ATTITUDE: telemetry_rate_hz,
            ap.MSG_EKF_STATUS_REPORT: health_rate_hz, ap.MSG_EXTENDED_SYS_STATE: 5.0,
            ap.MSG_BATTERY_STATUS: 1.0, ap.MSG_SYS_STATUS: 1.0,
        }
        self.heartbeat_rate_hz = float(heartbeat_rate_hz)
        base_params = ap.params_for(firmware)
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
                p[ap.sysid_param(firmware)] = float(sysid)
                pilot = VirtualAutopilot(
                    command_mode=self.profile.command_mode, params=p, firmware=firmware,
                    estimator_start_s=float(estimator_start_s),
                    max_tilt_rad=min(self.profile.max_tilt_rad, math.radians(15)),
                    max_yaw_rate_radps=self.profile.max_yaw_rate_radps)
                origin = homes[i].copy() if ekf_origin == "per_vehicle" else np.zeros(3)
                v = _Vehicle(i, sysid, conn, pilot, boot_offset_s=7.0 + 1.3 * i, origin_enu_m=origin)
                v.streams[ap.MSG_HEARTBEAT] = _Due(self.heartbeat_rate_hz)
                if streams_on_boot:
                    for msg_id, rate in self._boot_rates.items():
                        v.streams[msg_id] = _Due(rate)
                self.vehicles.append(v)
        except FleetError:
            self.close()
            raise
        self._start_wall_s: float | None = None
        self._lla_now: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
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

    # --- faults, settings, inspection ------------------------------------------------------------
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

    def refusal_counts(self) -> list[Counter]:
        """Per drone: refusals so far by :class:`~showctl.virtual.ardupilot.Refusal` (copies)."""
        with self._lock:
            return [Counter(v.autopilot.refusal_counts) for v in self.vehicles]

    def origin_lla_of(self, drone: int) -> tuple[float, float, float]:
        """The vehicle's EKF origin (GPS_GLOBAL_ORIGIN): latitude °, longitude °, altitude m AMSL."""
        return self._lla(self.vehicles[drone].origin_enu_m)

    def _lla(self, p_enu: np.ndarray) -> tuple[float, float, float]:
        import pymap3d

        lat0, lon0, h0 = self.origin_lla
        lat, lon, h = pymap3d.enu2geodetic(float(p_enu[0]), float(p_enu[1]), float(p_enu[2]),
                                           lat0, lon0, h0)
        return float(lat), float(lon), float(h)

    def _lla_many(self, p_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) ENU positions → latitudes, longitudes (°), altitudes (m AMSL), vectorized."""
        import pymap3d

        lat0, lon0, h0 = self.origin_lla
        p = np.asarray(p_enu, dtype=float)
        return pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], lat0, lon0, h0)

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
                v.autopilot.position_ok = bool(fresh[v.index])
                self._receive(v, t, float(st.true_pose[v.index, 3]), bool(st.on_ground[v.index]))
            cmds = np.array([
                v.autopilot.sim_command(t, float(est_p[v.index, 2]), est_v[v.index, :3],
                                        float(st.true_pose[v.index, 3]), bool(st.on_ground[v.index]),
                                        position_enu_m=est_p[v.index])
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
        pilot, mav = v.autopilot, v.conn.mav
        if kind == "HEARTBEAT":  # any type: ArduPilot watches the system id (MAV_GCS_SYSID)
            pilot.gcs_heartbeat(t, msg.get_srcSystem())
        elif kind == "SET_ATTITUDE_TARGET" and self._for_me(v, msg):
            pilot.attitude_target(t, np.array(msg.q, dtype=float), msg.body_yaw_rate, msg.thrust,
                                  int(msg.type_mask), yaw_now,
                                  body_rates_frd=(msg.body_roll_rate, msg.body_pitch_rate,
                                                  msg.body_yaw_rate))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_me(v, msg):
            pilot.velocity_target(t, int(msg.coordinate_frame), int(msg.type_mask), msg.vx, msg.vy,
                                  msg.vz, msg.yaw_rate, yaw=msg.yaw)
        elif kind == "COMMAND_LONG" and self._for_me(v, msg):
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            command = int(msg.command)
            if command in (ap.MAV_CMD_SET_MESSAGE_INTERVAL, ap.MAV_CMD_REQUEST_MESSAGE):
                result = self._message_command(v, t, command, params)
            else:
                result = pilot.command_long(t, command, params, on_ground)
            if not v.silent:
                mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                     msg.get_srcComponent())
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET", "PARAM_REQUEST_LIST") and self._for_me(v, msg):
            self._param(v, msg, kind)
        elif kind == "VISION_POSITION_ESTIMATE":
            v.vision_count += 1
            # NED → ENU: (x, y, z) = (y_ned, x_ned, −z_ned), ψ = π/2 − ψ_NED
            v.last_vision_enu = np.array([msg.y, msg.x, -msg.z,
                                          math.remainder(math.pi / 2 - msg.yaw, 2 * math.pi)])
            v.last_vision_usec = int(msg.usec)

    def _param(self, v: _Vehicle, msg: Any, kind: str) -> None:
        pilot, mav = v.autopilot, v.conn.mav
        names = sorted(pilot.params)
        if kind == "PARAM_REQUEST_LIST":
            wanted = names
        else:
            name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
            name = name.rstrip("\x00")
            if kind == "PARAM_SET" and name in pilot.params:
                pilot.params[name] = float(msg.param_value)
            if kind == "PARAM_REQUEST_READ" and not name and 0 <= msg.param_index < len(names):
                name = names[msg.param_index]
            wanted = [name] if name in pilot.params else []  # unknown names: no answer
        if v.silent:
            return
        for name in wanted:
            mav.param_value_send(name.encode("ascii"), float(pilot.params[name]),
                                 MAV_PARAM_TYPE_REAL32, len(names), names.index(name))

    def _message_command(self, v: _Vehicle, t: float, command: int, p: tuple[float, ...]) -> int:
        """SET_MESSAGE_INTERVAL / REQUEST_MESSAGE → MAV_RESULT (the server owns the streams)."""
        msg_id = int(round(p[0]))
        pilot = v.autopilot
        what = f"COMMAND_LONG {command}"
        if command == ap.MAV_CMD_REQUEST_MESSAGE:
            if msg_id not in ap.REQUESTABLE:
                pilot._refuse(t, what, ap.Refusal.UNKNOWN_MESSAGE_ID, f"message {msg_id}")
                return ap.MAV_RESULT_FAILED
            v.once.add(msg_id)
            return ap.MAV_RESULT_ACCEPTED
        if msg_id not in ap.STREAMABLE:
            pilot._refuse(t, what, ap.Refusal.UNKNOWN_MESSAGE_ID, f"message {msg_id}")
            pilot.statustexts.append((ap.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})"))
            return ap.MAV_RESULT_DENIED
        interval_us = float(p[1])
        if interval_us < 0:
            v.streams.pop(msg_id, None)
        else:
            period_s = interval_us / 1e6 if interval_us > 0 else ap.DEFAULT_INTERVAL_S
            v.streams[msg_id] = _Due(1.0 / max(period_s, 1e-3))
        return ap.MAV_RESULT_ACCEPTED

    def _transmit(self, t: float, st: Any, est_p: np.ndarray, est_v: np.ndarray,
                  fresh: np.ndarray) -> None:
        self._lla_now = None  # every vehicle's geodetic position, computed once when first needed
        for v in self.vehicles:
            due = {m for m, sched in v.streams.items() if sched.due(t)} | v.once
            v.once = set()
            pilot = v.autopilot
            texts, pilot.statustexts = pilot.statustexts, []
            if v.silent:
                continue
            mav = v.conn.mav
            for severity, text in texts:
                mav.statustext_send(severity, text.encode("ascii", "replace")[:50])
            for msg_id in sorted(due):
                if self._send(v, msg_id, t, st, est_p, est_v, fresh):
                    v.sent[msg_id] += 1

    def _send(self, v: _Vehicle, msg_id: int, t: float, st: Any, est_p: np.ndarray,
              est_v: np.ndarray, fresh: np.ndarray) -> bool:
        """Send one message; False when there is nothing to send yet (e.g. no origin)."""
        i, pilot, mav = v.index, v.autopilot, v.conn.mav
        boot_ms = int(round((t + v.boot_offset_s) * 1000.0))
        ready = pilot.estimator_ready(t)
        started = t >= pilot.estimator_start_s
        if msg_id == ap.MSG_HEARTBEAT:
            # 89 disarmed, 217 armed, whatever the mode (measured on SITL)
            base = ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ap.MAV_MODE_FLAG_STABILIZE_ENABLED \
                | ap.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | ap.MAV_MODE_FLAG_GUIDED_ENABLED
            if pilot.armed:
                base |= ap.MAV_MODE_FLAG_SAFETY_ARMED
            # GCS_MAVLINK_Copter::vehicle_system_status: CRITICAL on a failsafe, STANDBY while
            # landed (armed or not), else ACTIVE
            state = (ap.MAV_STATE_CRITICAL if pilot.gcs_failsafe
                     else ap.MAV_STATE_STANDBY if pilot.land_complete else ap.MAV_STATE_ACTIVE)
            if t < min(ap.BOOT_S, pilot.estimator_start_s) and not pilot.armed:
                state = ap.MAV_STATE_BOOT
            mav.heartbeat_send(ap.MAV_TYPE_QUADROTOR, ap.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                               pilot.custom_mode, state)
        elif msg_id == ap.MSG_LOCAL_POSITION_NED:
            p = est_p[i] - v.origin_enu_m
            vel = est_v[i, :3]
            mav.local_position_ned_send(boot_ms, float(p[1]), float(p[0]), float(-p[2]),
                                        float(vel[1]), float(vel[0]), float(-vel[2]))
            v.sent_lpn += 1
        elif msg_id == ap.MSG_ATTITUDE:
            phys = self.sim.state
            tilt_fwd, tilt_left = float(phys.tilt_rad[i][0]), float(phys.tilt_rad[i][1])
            roll, pitch = -tilt_left, -tilt_fwd
            yaw = math.remainder(math.pi / 2 - float(phys.yaw_rad[i]), 2 * math.pi)
            r_ned = -float(est_v[i, 3])  # a pure turn about the vertical: body rates by Euler kinematics
            mav.attitude_send(boot_ms, roll, pitch, yaw, -r_ned * math.sin(pitch),
                              r_ned * math.sin(roll) * math.cos(pitch),
                              r_ned * math.cos(roll) * math.cos(pitch))
        elif msg_id == ap.MSG_GLOBAL_POSITION_INT:
            if not started:
                return False
            if self._lla_now is None:
                self._lla_now = self._lla_many(est_p)
            lat, lon, alt = (float(x[i]) for x in self._lla_now)
            home = pilot.home_enu_m if pilot.home_enu_m is not None else self.homes_m[i]
            vel = est_v[i, :3]
            hdg = int(round(math.degrees(math.pi / 2 - float(self.sim.state.yaw_rad[i])) % 360 * 100))
            mav.global_position_int_send(boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                         int(round(alt * 1000)),
                                         int(round((est_p[i, 2] - home[2]) * 1000)),
                                         int(round(vel[1] * 100)), int(round(vel[0] * 100)),
                                         int(round(-vel[2] * 100)), hdg % 36000)
        elif msg_id == ap.MSG_GPS_GLOBAL_ORIGIN:
            if not started:
                return False  # no origin yet: ArduPilot sends nothing (the request is still ACKed)
            lat, lon, alt = self.origin_lla_of(i)
            mav.gps_global_origin_send(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                       int(round(alt * 1000)), int(round(t * 1e6)))
        elif msg_id == ap.MSG_HOME_POSITION:
            if not started:
                return False
            home = pilot.home_enu_m if pilot.home_enu_m is not None else self.homes_m[i]
            lat, lon, alt = self._lla(home)
            rel = home - v.origin_enu_m
            mav.home_position_send(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                   int(round(alt * 1000)), float(rel[1]), float(rel[0]),
                                   float(-rel[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                   int(round(t * 1e6)))
        elif msg_id == ap.MSG_EKF_STATUS_REPORT:
            if not started:
                flags, ratio = ap.EKF_FLAGS_WAITING, 0.0
            elif fresh[i]:
                flags, ratio = ap.EKF_FLAGS_HEALTHY, 0.1
            else:
                flags, ratio = ap.EKF_FLAGS_DEAD_RECKONING, 1.5
            mav.ekf_status_report_send(flags, 0.1, ratio, 0.1, 0.1, 0.0, 0.0)
        elif msg_id == ap.MSG_EXTENDED_SYS_STATE:
            mav.extended_sys_state_send(0, pilot.landed_state())
        elif msg_id in (ap.MSG_BATTERY_STATUS, ap.MSG_SYS_STATUS):
            frac = st.battery_frac[i]
            pct = int(round(100.0 * float(frac))) if np.isfinite(frac) else -1
            if msg_id == ap.MSG_BATTERY_STATUS:
                mav.battery_status_send(0, 0, 0, 32767, [65535] * 10, -1, -1, -1, pct)
            else:
                health = ap.SENSORS_PRESENT & ~ap.SENSOR_PREARM_CHECK
                if ready:
                    health |= ap.SENSOR_PREARM_CHECK
                if not started:
                    health &= ~(ap.SENSOR_GPS | ap.SENSOR_AHRS)
                mav.sys_status_send(ap.SENSORS_PRESENT, ap.SENSORS_PRESENT, health, 0, 12000, -1,
                                    pct, 0, 0, 0, 0, 0, 0)
        elif msg_id == ap.MSG_AUTOPILOT_VERSION:
            mav.autopilot_version_send(ap.CAPABILITIES, ap.FLIGHT_SW_VERSION[self.firmware], 0, 0, 0,
                                       [0] * 8, [0] * 8, [0] * 8, 0, 0, v.system_id)
        else:
            return False
        return True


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
