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
pre-arm check: the autopilot's 1 Hz checks for the mode it is in), ATTITUDE, LOCAL_POSITION_NED,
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

Two links per vehicle, as ArduPilot's serial ports: the flight link (SERIAL1, above) and, with
``setup_port``, a trusted setup link playing SERIAL0: the vehicle is a UDP client of
``HOST:setup_port+i`` (as SITL's ``--serial0 udpclient:``), so a ground station listens there
(``udpin:HOST:setup_port+i``, :attr:`VirtualDrones.setup_connections`). Each link has its own
streams and answers on itself; HEARTBEAT and STATUSTEXT go out on both.

MAVLink 2 signing, as ArduPilot (``GCS_Signing.cpp``, measured on SITL): before a key is set
every frame is accepted on every link, SETUP_SIGNING included. SETUP_SIGNING (for this system)
stores the key and its timestamp; from then on the vehicle signs every frame on every link (link
id = the channel: 0 setup, 1 flight), starting one minute past the stored timestamp and raised to
the GPS time in whole seconds (the virtual GPS has a fix from boot: ``unix_clock``). The setup
link accepts anything; the flight link drops unsigned frames (RADIO_STATUS and RADIO excepted)
and frames that fail the signature check, unread and unanswered, each counted as a refusal
(:attr:`Refusal.UNSIGNED`, :attr:`Refusal.BAD_SIGNATURE`). The check is the C library's
(``mavlink_signature_check``): the signature first, then the timestamp against the stream's
(link id, system, component) last one, so a frame with a wrong key changes nothing. An
all-zero key with timestamp 0 turns signing off.

Time: ``clock()`` (injected; default ``time.monotonic``); the simulation runs at ``clock() − start``.
Run it in a thread (:meth:`start` / :meth:`stop`) or step it yourself (:meth:`serve_once`).
"""

from __future__ import annotations

import hashlib
import math
import struct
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
class _Port:
    """One MAVLink link of a vehicle (an ArduPilot channel), with its own streams.

    ``channel`` 1 is the flight link (SERIAL1), 0 the trusted setup link (SERIAL0: it accepts
    unsigned frames even with a key set)."""

    conn: Any
    channel: int
    streams: dict[int, _Due] = field(default_factory=dict)
    once: set[int] = field(default_factory=set)
    sig_failure: str = ""
    """Why the last signed frame failed its check (for the refusal's detail)."""

    @property
    def name(self) -> str:
        return f"SERIAL{self.channel}"


@dataclass
class _Vehicle:
    index: int
    system_id: int
    ports: list[_Port]
    """The flight link first, then the setup link (when the server has one)."""
    autopilot: VirtualAutopilot
    boot_offset_s: float
    origin_enu_m: np.ndarray
    vision_count: int = 0
    last_vision_enu: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))
    last_vision_usec: int = -1
    received: int = 0
    sent_lpn: int = 0
    sent: Counter = field(default_factory=Counter)
    silent: bool = False

    @property
    def conn(self) -> Any:
        """The flight link's connection."""
        return self.ports[0].conn

    @property
    def streams(self) -> dict[int, _Due]:
        """The flight link's streams."""
        return self.ports[0].streams


def _signature_check(port: _Port) -> Callable[[bytearray, int, int], bool]:
    """ArduPilot's ``mavlink_signature_check`` for ``port``'s pymavlink parser.

    pymavlink records a frame's timestamp for its stream before it compares the signature, so
    one frame with a wrong key and a far-future timestamp would lock the real sender out; the
    C library (the firmware's) compares the signature first. Same tests otherwise: a new stream
    more than a minute behind the vehicle's timestamp is refused, a known one must increase.
    """
    def check(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        signing = port.conn.mav.signing
        digest = hashlib.sha256(bytes(signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            port.sig_failure = "signed with another key"
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is None and timestamp + ap.SIGNING_NEW_STREAM_LAG < signing.timestamp:
            port.sig_failure = "a new stream more than a minute behind the vehicle's timestamp"
            return False
        if last is not None and timestamp <= last:
            port.sig_failure = "a timestamp already seen (replay)"
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    return check


def _accept_unsigned(channel: int) -> Callable[[Any, int], bool]:
    """ArduPilot's ``accept_unsigned_callback`` for one channel."""
    if channel == ap.SIGNING_CHANNEL_TRUSTED:
        return lambda mav, msg_id: True
    return lambda mav, msg_id: int(msg_id) in ap.UNSIGNED_ACCEPTED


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
        attitude_ready_s: simulated time at which the attitude and sensor checks pass (arming
            in modes that need no position; SITL: 20-30 s, its position at about 40 s); None:
            ``estimator_start_s``.
        setup_port: with a port, each vehicle also has a trusted setup link playing SERIAL0:
            it sends to ``host:setup_port + i`` (listen there: :attr:`setup_connections`).
            None (default): the flight link only.
        unix_clock: wall clock (Unix seconds) for the vehicles' GPS time, which raises their
            signing timestamps.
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
        attitude_ready_s: float | None = None,
        setup_port: int | None = None,
        unix_clock: Callable[[], float] = time.time,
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
        if attitude_ready_s is not None and not (math.isfinite(attitude_ready_s) and attitude_ready_s >= 0):
            raise ConfigError(f"attitude_ready_s must be ≥ 0, got {attitude_ready_s}")
        if setup_port is not None:
            if not (0 < setup_port and setup_port + count - 1 < 65536):
                raise ConfigError(f"setup ports {setup_port}…{setup_port + count - 1} out of range")
            if setup_port < port + count and port < setup_port + count:
                raise ConfigError(f"setup ports {setup_port}… overlap the flight ports {port}…{port + count - 1}")
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        homes = (np.column_stack([np.arange(count) * 1.5, np.zeros(count), np.zeros(count)])
                 if homes_m is None else np.asarray(homes_m, dtype=float))
        self.sim = SimFleet(homes, self.profile, sensors=faults, seed=seed,
                            physics_rate_hz=physics_rate_hz, initial_yaw_rad=initial_yaw_rad,
                            names=[f"v{i:02d}" for i in range(count)])
        self.count, self.port, self.host = count, port, host
        self.setup_port = setup_port
        self.unix_clock = unix_clock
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
                ports = [_Port(self._open(f"udpin:{host}:{port + i}", sysid), ap.SIGNING_CHANNEL_FLIGHT)]
                if setup_port is not None:
                    ports.append(_Port(self._open(f"udpout:{host}:{setup_port + i}", sysid),
                                       ap.SIGNING_CHANNEL_TRUSTED))
                p = dict(base_params)
                p[ap.sysid_param(firmware)] = float(sysid)
                pilot = VirtualAutopilot(
                    command_mode=self.profile.command_mode, params=p, firmware=firmware,
                    estimator_start_s=float(estimator_start_s),
                    attitude_ready_s=None if attitude_ready_s is None else float(attitude_ready_s),
                    max_tilt_rad=min(self.profile.max_tilt_rad, math.radians(15)),
                    max_yaw_rate_radps=self.profile.max_yaw_rate_radps)
                origin = homes[i].copy() if ekf_origin == "per_vehicle" else np.zeros(3)
                v = _Vehicle(i, sysid, ports, pilot, boot_offset_s=7.0 + 1.3 * i, origin_enu_m=origin)
                self.vehicles.append(v)
                for port_ in ports:
                    port_.streams[ap.MSG_HEARTBEAT] = _Due(self.heartbeat_rate_hz)
                if streams_on_boot:
                    for msg_id, rate in self._boot_rates.items():
                        v.streams[msg_id] = _Due(rate)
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

    @staticmethod
    def _open(connection: str, system_id: int) -> Any:
        """One vehicle-side link; robust parsing turns garbage and refused signatures into
        BAD_DATA instead of exceptions (the server counts the refused ones)."""
        conn = open_connection(connection, system_id, 1)
        conn.mav.robust_parsing = True
        return conn

    @property
    def connections(self) -> list[str]:
        """The ground side of each vehicle's flight link (``udpout:HOST:PORT+i``)."""
        return [f"udpout:{self.host}:{self.port + i}" for i in range(self.count)]

    @property
    def setup_connections(self) -> list[str]:
        """The ground side of each vehicle's setup link (SERIAL0, ``udpin:HOST:SETUP_PORT+i``),
        where keys are provisioned (:func:`showctl.fleet.signing.provision`); empty without
        ``setup_port``."""
        if self.setup_port is None:
            return []
        return [f"udpin:{self.host}:{self.setup_port + i}" for i in range(self.count)]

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
            for port_ in v.ports:
                try:
                    port_.conn.close()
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
            # SimFleet advances to a physics step up to 1e-6 steps *after* t (it rounds), then
            # refuses a send at t (its tolerance is 1e-9 s): serve at that step instead
            dt = self.sim.dt_s
            t = max(t, dt * math.floor(t / dt + 1e-6))
            st = self.sim.read_state(t)
            est_p, est_v, fresh = self._estimate(t, st)
            gps_unix_s = self.unix_clock()
            for v in self.vehicles:
                v.autopilot.position_ok = bool(fresh[v.index])
                for port_ in v.ports:
                    self._receive(v, port_, t, float(st.true_pose[v.index, 3]),
                                  bool(st.on_ground[v.index]))
                if v.autopilot.signing_key is not None:
                    self._gps_signing_time(v, gps_unix_s)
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

    def _receive(self, v: _Vehicle, port: _Port, t: float, yaw_now: float, on_ground: bool) -> None:
        for _ in range(200):  # bounded drain per service step
            try:
                msg = port.conn.recv_msg()
            except (OSError, ValueError):
                return
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if getattr(msg, "reason", "") == "Invalid signature":
                    self._refuse_frame(v, port, t, msg.data)
                continue
            v.received += 1
            self._handle(v, port, msg, kind, t, yaw_now, on_ground)

    def _refuse_frame(self, v: _Vehicle, port: _Port, t: float, frame: bytes) -> None:
        """A frame the signing check dropped: count it with its message name and the link."""
        frame = bytes(frame)
        signed = len(frame) > 9 and frame[0] == 0xFD and bool(frame[2] & 1)
        if frame[:1] == b"\xfd" and len(frame) > 9:
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        else:
            msg_id = frame[5] if len(frame) > 5 else -1
        cls = mavutil_module().mavlink.mavlink_map.get(msg_id)
        what = cls.msgname if cls is not None else f"message {msg_id}"
        if signed:
            reason, detail = ap.Refusal.BAD_SIGNATURE, f"{port.name}: {port.sig_failure}"
        else:
            reason, detail = ap.Refusal.UNSIGNED, f"{port.name}: unsigned on a signed link"
        v.autopilot._refuse(t, what, reason, detail)

    def _apply_signing(self, v: _Vehicle) -> None:
        """Every link of ``v`` signs (or stops signing) with the autopilot's key."""
        key = v.autopilot.signing_key
        for port in v.ports:
            if key is None:
                port.conn.disable_signing()
                continue
            port.conn.setup_signing(key, sign_outgoing=True,
                                    allow_unsigned_callback=_accept_unsigned(port.channel),
                                    initial_timestamp=v.autopilot.signing_key_timestamp
                                    + ap.SIGNING_LOAD_AHEAD, link_id=port.channel)
            port.conn.mav.check_signature = _signature_check(port)

    def _gps_signing_time(self, v: _Vehicle, unix_s: float) -> None:
        """``update_signing_timestamp``: the signing timestamp is at least the GPS time, in whole
        seconds."""
        gps = max(0, int(unix_s) - ap.SIGNING_EPOCH_UNIX_S) * 100_000
        for port in v.ports:
            signing = port.conn.mav.signing
            if signing.secret_key is not None and gps > signing.timestamp:
                signing.timestamp = gps

    def _for_me(self, v: _Vehicle, msg: Any) -> bool:
        return getattr(msg, "target_system", v.system_id) in (0, v.system_id)

    def _handle(self, v: _Vehicle, port: _Port, msg: Any, kind: str, t: float, yaw_now: float,
                on_ground: bool) -> None:
        pilot, mav = v.autopilot, port.conn.mav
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
                result = self._message_command(v, port, t, command, params)
            else:
                result = pilot.command_long(t, command, params, on_ground)
            if not v.silent:
                mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                     msg.get_srcComponent())
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET", "PARAM_REQUEST_LIST") and self._for_me(v, msg):
            self._param(v, port, msg, kind)
        elif kind == "SETUP_SIGNING" and self._for_me(v, msg):
            # it reached us: unsigned before a key is set, or through the link's signing rules
            pilot.setup_signing(t, bytes(msg.secret_key), int(msg.initial_timestamp))
            self._apply_signing(v)
        elif kind == "VISION_POSITION_ESTIMATE":
            v.vision_count += 1
            # NED → ENU: (x, y, z) = (y_ned, x_ned, −z_ned), ψ = π/2 − ψ_NED
            v.last_vision_enu = np.array([msg.y, msg.x, -msg.z,
                                          math.remainder(math.pi / 2 - msg.yaw, 2 * math.pi)])
            v.last_vision_usec = int(msg.usec)

    def _param(self, v: _Vehicle, port: _Port, msg: Any, kind: str) -> None:
        pilot, mav = v.autopilot, port.conn.mav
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

    def _message_command(self, v: _Vehicle, port: _Port, t: float, command: int,
                         p: tuple[float, ...]) -> int:
        """SET_MESSAGE_INTERVAL / REQUEST_MESSAGE → MAV_RESULT (the server owns the streams, one
        set per link)."""
        msg_id = int(round(p[0]))
        pilot = v.autopilot
        what = f"COMMAND_LONG {command}"
        if command == ap.MAV_CMD_REQUEST_MESSAGE:
            if msg_id not in ap.REQUESTABLE:
                pilot._refuse(t, what, ap.Refusal.UNKNOWN_MESSAGE_ID, f"message {msg_id}")
                return ap.MAV_RESULT_FAILED
            port.once.add(msg_id)
            return ap.MAV_RESULT_ACCEPTED
        if msg_id not in ap.STREAMABLE:
            pilot._refuse(t, what, ap.Refusal.UNKNOWN_MESSAGE_ID, f"message {msg_id}")
            pilot.statustexts.append((ap.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})"))
            return ap.MAV_RESULT_DENIED
        interval_us = float(p[1])
        if interval_us < 0:
            port.streams.pop(msg_id, None)
        else:
            period_s = interval_us / 1e6 if interval_us > 0 else ap.DEFAULT_INTERVAL_S
            port.streams[msg_id] = _Due(1.0 / max(period_s, 1e-3))
        return ap.MAV_RESULT_ACCEPTED

    def _transmit(self, t: float, st: Any, est_p: np.ndarray, est_v: np.ndarray,
                  fresh: np.ndarray) -> None:
        self._lla_now = None  # every vehicle's geodetic position, computed once when first needed
        for v in self.vehicles:
            pilot = v.autopilot
            texts, pilot.statustexts = pilot.statustexts, []
            for port in v.ports:
                due = {m for m, sched in port.streams.items() if sched.due(t)} | port.once
                port.once = set()
                if v.silent:
                    continue
                mav = port.conn.mav
                for severity, text in texts:
                    mav.statustext_send(severity, text.encode("ascii", "replace")[:50])
                for msg_id in sorted(due):
                    if self._send(v, mav, msg_id, t, st, est_p, est_v, fresh) and port is v.ports[0]:
                        v.sent[msg_id] += 1

    def _send(self, v: _Vehicle, mav: Any, msg_id: int, t: float, st: Any, est_p: np.ndarray,
              est_v: np.ndarray, fresh: np.ndarray) -> bool:
        """Send one message on the link of ``mav``; False when there is nothing to send yet
        (e.g. no origin)."""
        i, pilot = v.index, v.autopilot
        boot_ms = int(round((t + v.boot_offset_s) * 1000.0))
        prearm = pilot.prearm_bit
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
            if mav is v.conn.mav:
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
                if prearm:  # the 1 Hz checks for the mode the vehicle is in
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
               localization: str = "vehicle", names: Sequence[str] | None = None,
               setup_port: int | None = None) -> str:
    """The FLEET.yaml text that reaches a :class:`VirtualDrones` server (with ``setup_port``,
    each drone's ``setup_connection`` too)."""
    names = list(names) if names is not None else [f"v{i:02d}" for i in range(count)]
    lines = ["backend: mavlink", "drones:"]
    for i in range(count):
        lines += [f"  - name: {names[i]}", f"    connection: udpout:{host}:{port + i}",
                  f"    system_id: {first_system_id + i}", f"    command_mode: {command_mode}",
                  f"    profile: {profile}", f"    localization: {localization}"]
        if setup_port is not None:
            lines.append(f"    setup_connection: udpin:{host}:{setup_port + i}")
    return "\n".join(lines) + "\n"
