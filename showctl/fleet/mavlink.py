"""MAVLink vehicles behind the :class:`~showctl.fleet.base.Fleet` interface (pymavlink).

One pymavlink connection per drone (FLEET.yaml, :mod:`showctl.fleet.fleet_file`), one receive
thread waiting on all of them (``select``; one thread rather than N keeps the GIL free for the
control loop) feeding per drone a pure :class:`~showctl.fleet.mavlink_state.VehicleTracker`, one
thread sending the ground station's HEARTBEAT at 1 Hz. Frames are converted here, once, with
:mod:`showctl.fleet.mavlink_codec` (NED/FRD on the wire, ENU/FLU inside).

- ``command_mode: attitude`` → SET_ATTITUDE_TARGET: quaternion of (roll = −tilt_left,
  pitch = −tilt_fwd, the drone's *current* yaw), body yaw rate −ψ̇, thrust = climb rate scaled by
  the vehicle's own WPNAV_SPEED_UP / WPNAV_SPEED_DN (read at connect; the profile's climb and
  descent speeds when a vehicle does not answer) — ArduCopter GUIDED_NOGPS.
- ``command_mode: velocity`` → SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED, type_mask
  :data:`~showctl.fleet.mavlink_codec.VELOCITY_TYPE_MASK` (velocity and yaw rate only).
- Arm, take-off, land, force-disarm (emergency stop) through COMMAND_LONG with COMMAND_ACK.

Show time is injected: ``clock()`` returns show seconds (default: seconds since the fleet was
made). Arrival times, the vehicle-clock offset and the heartbeat timeout use it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from showctl.errors import ConfigError, FleetError
from showctl.fleet import mavlink_codec as codec
from showctl.fleet.base import DroneReading, Fleet
from showctl.fleet.fleet_file import DroneLink, FleetFile, load_fleet_file, resolve_profile
from showctl.fleet.mavlink_failsafe import (
    ARDUCOPTER_SHOW_PARAMS,
    ARDUPILOT_FAILSAFE_PARAMS,
    PX4_FAILSAFE_PARAMS,
    FailsafeReport,
    classify_failsafe,
    judge_arducopter,
)
from showctl.fleet.mavlink_state import VehicleTracker
from showctl.fleet.origin import ShowOrigin, VehicleFrame
from showctl.platform.profile import PlatformProfile

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_RESULT_IN_PROGRESS = 5


def mavutil_module() -> Any:
    """pymavlink's ``mavutil`` with MAVLink 2 selected (MAVLINK20=1 before the first import)."""
    os.environ.setdefault("MAVLINK20", "1")
    try:
        from pymavlink import mavutil
    except ModuleNotFoundError:  # pragma: no cover - depends on the install
        raise FleetError("pymavlink is not installed",
                         hint="pip install 'showctl[mavlink]'") from None
    return mavutil


def open_connection(connection: str, source_system: int, source_component: int) -> Any:
    """A pymavlink connection (ardupilotmega dialect, MAVLink 2); FleetError if it cannot open."""
    mavutil = mavutil_module()
    try:
        return mavutil.mavlink_connection(connection, source_system=source_system,
                                          source_component=source_component,
                                          dialect="ardupilotmega", autoreconnect=True)
    except (OSError, ValueError) as exc:
        raise FleetError(f"cannot open MAVLink connection {connection!r}: {exc}",
                         hint="check the address and that the port is free") from None


@dataclass
class _Link:
    """One vehicle: its connection, tracker and the replies waited for (guarded by ``cond``)."""

    spec: DroneLink
    profile: PlatformProfile
    conn: Any
    tracker: VehicleTracker
    cond: threading.Condition = field(default_factory=threading.Condition)
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    climb_max_mps: float = math.nan
    descent_max_mps: float = math.nan
    foreign_messages: int = 0
    bad_data: int = 0
    sent_setpoints: int = 0
    skipped_setpoints: int = 0
    frame: VehicleFrame = field(default_factory=VehicleFrame.identity)
    """The vehicle's local frame in the show frame (identity without a fleet origin)."""
    yaw_target_enu: float = math.nan
    """Attitude mode: the heading target the quaternion carries (local ENU), integrated from ψ̇."""
    last_attitude_send_s: float = math.nan
    commanding: bool = False
    """showctl set the guided mode: from then on a mode change is the vehicle leaving showctl."""
    released: str | None = None
    """Why the vehicle is no longer commanded (left the guided mode); None while it is."""
    takeoff: str = "ground"
    """Velocity mode: ground → requested (NAV_TAKEOFF sent) → flying (setpoints flow)."""
    takeoff_since_s: float = math.nan
    landing_handed: bool = False
    armed_by_us: bool = False
    events: list[str] = field(default_factory=list)


class MavlinkFleet(Fleet):
    """N MAVLink vehicles, one connection each.

    Args:
        drones: the vehicles (from FLEET.yaml); all must share one command mode.
        clock: show time in seconds (injected; default seconds since construction).
        heartbeat_timeout_s: link lost after this long without a vehicle HEARTBEAT.
        base_dir: directory profile paths are relative to.
        gcs_heartbeat_period_s: period of showctl's own HEARTBEAT (1 s, what autopilots expect).
        start: open the links and start the threads now (else call :meth:`start`).
        connect_timeout_s: default wait of :meth:`connect`.
    """

    def __init__(
        self,
        drones: Sequence[DroneLink],
        clock: Callable[[], float] | None = None,
        heartbeat_timeout_s: float = 3.0,
        base_dir: Path | None = None,
        gcs_heartbeat_period_s: float = 1.0,
        start: bool = True,
        connect_timeout_s: float = 10.0,
        origin: ShowOrigin | None = None,
        ready_timeout_s: float = 90.0,
        takeoff_height_m: float = 0.3,
        signing_secret: bytes | None = None,
    ) -> None:
        if not drones:
            raise ConfigError("a MAVLink fleet needs at least one drone")
        modes = {d.command_mode for d in drones}
        if len(modes) != 1:
            raise ConfigError(
                "one fleet flies one command mode, FLEET.yaml mixes " + " and ".join(sorted(modes)),
                hint="split attitude and velocity vehicles into separate fleets")
        self.drone_names = tuple(d.name for d in drones)
        self.command_mode = drones[0].command_mode
        if clock is None:
            t0 = time.monotonic()
            clock = lambda: time.monotonic() - t0  # noqa: E731
        self.clock = clock
        self._caller_offset_s = 0.0  # a caller on the fleet's own clock gets its stamps unchanged
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.gcs_heartbeat_period_s = float(gcs_heartbeat_period_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.origin = origin
        self.ready_timeout_s = float(ready_timeout_s)
        self.takeoff_height_m = float(takeoff_height_m)
        self.signing_secret = signing_secret
        """MAVLink 2 signing (:mod:`showctl.fleet.signing`): every frame sent is signed with the
        vehicle's key and unsigned or wrongly signed frames received are dropped."""
        self.takeoff_trigger_mps = 0.03
        """Velocity mode: a grounded vehicle is sent NAV_TAKEOFF once its LP asks to climb this fast
        (the LP's step from a vehicle at rest is at most a·Δt, 0.06 m/s at 2.5 m/s² and 40 Hz)."""
        self.guided_mode = (codec.ARDUCOPTER_MODE_GUIDED_NOGPS if self.command_mode == "attitude"
                            else codec.ARDUCOPTER_MODE_GUIDED)
        self._takeoff_threads: list[threading.Thread] = []
        self._specs = tuple(drones)
        self._profiles = tuple(resolve_profile(d, base_dir) for d in drones)
        self._links: list[_Link] = []
        self._stop = threading.Event()
        self._io_lock = threading.Lock()
        self.rx_batch_s = 0.003 if len(drones) > 4 else 0.0
        """The receive thread's batching wait (see :meth:`_receive_loop`); none for a few vehicles."""
        """Held by a batch of sends and by a pass of the receive thread (see :meth:`send`)."""
        self._hb_thread: threading.Thread | None = None
        self._rx_thread: threading.Thread | None = None
        self._closed = False
        self._boot_mono_s = time.monotonic()  # showctl's own "boot" clock for time_boot_ms
        if start:
            self.start()

    @classmethod
    def from_file(cls, path: str | Path, clock: Callable[[], float] | None = None,
                  start: bool = True) -> MavlinkFleet:
        """A fleet from a FLEET.yaml (see :mod:`showctl.fleet.fleet_file`)."""
        spec: FleetFile = load_fleet_file(path)
        return cls(spec.drones, clock=clock, heartbeat_timeout_s=spec.heartbeat_timeout_s,
                   base_dir=Path(path).parent, start=start,
                   connect_timeout_s=spec.connect_timeout_s, origin=spec.origin,
                   ready_timeout_s=spec.ready_timeout_s, takeoff_height_m=spec.takeoff_height_m,
                   signing_secret=spec.signing_secret(Path(path).parent))

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open every connection and start the receive and heartbeat threads."""
        if self._links:
            return
        try:
            for i, (spec, prof) in enumerate(zip(self._specs, self._profiles)):
                conn = open_connection(spec.connection, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
                if self.signing_secret is not None:
                    from showctl.fleet.signing import enable_signing, vehicle_key

                    enable_signing(conn, vehicle_key(self.signing_secret, spec.system_id), link_id=i % 256)
                link = _Link(spec=spec, profile=prof, conn=conn,
                             tracker=VehicleTracker(spec.localization, self.heartbeat_timeout_s),
                             climb_max_mps=prof.max_climb_speed_mps,
                             descent_max_mps=prof.max_descent_speed_mps)
                self._links.append(link)
        except FleetError:
            self.close()
            raise
        self._rx_thread = threading.Thread(target=self._receive_loop, name="mavlink-rx",
                                           daemon=True)
        self._rx_thread.start()
        self._send_heartbeats()
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, name="mavlink-gcs-hb",
                                           daemon=True)
        self._hb_thread.start()

    def connect(self, timeout_s: float | None = None, read_speeds: bool = True,
                ready_timeout_s: float | None = None) -> None:
        """Bring every vehicle to the point where a show can be flown, each step confirmed by it:

        1. a HEARTBEAT from every vehicle (``timeout_s``, default ``connect_timeout_s``);
        2. the telemetry showctl needs at its rates (MAV_CMD_SET_MESSAGE_INTERVAL, each ACKed);
        3. AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE; the preflight judges parameters by it);
        4. attitude mode: WPNAV_SPEED_UP / WPNAV_SPEED_DN (cm/s) for the thrust scaling;
        5. the estimator ready: EKF_STATUS_REPORT vouching for a measured position and the
           SYS_STATUS pre-arm health bit set (``ready_timeout_s``; no fixed sleep);
        6. with a fleet origin: each vehicle's frame in the show frame (its GPS_GLOBAL_ORIGIN, or
           SET_GPS_GLOBAL_ORIGIN for ``ekf_origin: set``).

        Raises:
            FleetError: naming the drones and the step that failed.
        """
        timeout_s = self.connect_timeout_s if timeout_s is None else float(timeout_s)
        ready_timeout_s = self.ready_timeout_s if ready_timeout_s is None else float(ready_timeout_s)
        missing = self._wait_links(lambda link: link.tracker.heartbeats > 0, timeout_s)
        if missing:
            if self.signing_secret is not None:
                raise FleetError(f"no signed heartbeat from {', '.join(missing)} within {timeout_s:.1f} s "
                                 "(unsigned and wrongly signed frames are refused)",
                                 hint="provision the vehicles with this fleet's keys (`showctl fleet sign FLEET.yaml`), "
                                 "and check the connections and system ids")
            raise FleetError(f"no heartbeat from {', '.join(missing)} within {timeout_s:.1f} s",
                             hint="check FLEET.yaml connections and system ids, and that the vehicles are on")
        everyone = list(range(self.n_drones))
        for msg_id, hz in codec.TELEMETRY_RATES_HZ.items():
            got = self.command_long_many(everyone, codec.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz), 2.0)
            bad = [f"{self.drone_names[i]} ({'no ACK' if r is None else f'MAV_RESULT {r}'})"
                   for i, r in got.items() if r != codec.MAV_RESULT_ACCEPTED]
            if bad:
                raise FleetError(f"telemetry message {msg_id} at {hz:g} Hz refused: {', '.join(bad)}",
                                 hint="the vehicle must support MAV_CMD_SET_MESSAGE_INTERVAL (ArduPilot ≥ 4.0, PX4)")
        self.command_long_many(everyone, codec.MAV_CMD_REQUEST_MESSAGE, (codec.MSG_ID_AUTOPILOT_VERSION,), 2.0)
        if read_speeds and self.command_mode == "attitude":
            for i, link in enumerate(self._links):
                got = self.read_params(i, ("WPNAV_SPEED_UP", "WPNAV_SPEED_DN"), timeout_s=2.0)
                up, dn = got.get("WPNAV_SPEED_UP"), got.get("WPNAV_SPEED_DN")
                if up is not None and math.isfinite(up) and up > 0:
                    link.climb_max_mps = up / 100.0
                if dn is not None and math.isfinite(dn) and dn > 0:
                    link.descent_max_mps = abs(dn) / 100.0
        missing = self._wait_links(self._link_ready, ready_timeout_s)
        if missing:
            detail = []
            for i in (self.drone_names.index(n) for n in missing):
                tr = self._links[i].tracker
                why = [w for w, bad in (("estimator not vouching for a position", not tr.estimator_ok),
                                        ("pre-arm checks failing", tr.prearm_ok is not True),
                                        ("no LOCAL_POSITION_NED", tr.lpn_count == 0)) if bad]
                detail.append(f"{self.drone_names[i]} ({', '.join(why) or 'no yaw'})")
            raise FleetError(f"not ready within {ready_timeout_s:.0f} s: {'; '.join(detail)}",
                             hint="a GPS vehicle needs 30-40 s from boot for its estimator; raise "
                             "ready_timeout_s in FLEET.yaml or check the vehicle's pre-arm messages")
        if self.origin is not None:
            self._place_vehicles(self.origin, timeout_s=max(2.0, timeout_s))

    velocity_reference = "command"
    """Velocity mode: ArduCopter GUIDED shapes the velocity target with its own acceleration and
    jerk limits, so the LP steps from the target it last sent (see ShowRunner)."""

    def zero_heights(self, ground_z_m: float = 0.0) -> dict[str, float]:
        """Put each vehicle standing on the ground at show height ``ground_z_m``: the vertical
        offset of its frame is taken from its own height at rest, as ArduPilot's relative altitude
        is (a GPS origin's altitude is metres off; the barometric height from the ground is not).
        Vehicles not on the ground keep their offset. Returns drone → the correction applied, m."""
        out = {}
        for name, link in zip(self.drone_names, self._links):
            with link.cond:
                tr = link.tracker
                if not (tr.on_ground() and math.isfinite(tr.position_enu_m[2])):
                    continue
                z_show = link.frame.pose_to_show(np.concatenate([tr.position_enu_m, [0.0]]))[2]
            dz = float(ground_z_m - z_show)
            off = link.frame.offset_m
            link.frame = VehicleFrame((off[0], off[1], off[2] + dz), link.frame.yaw_rad)
            out[name] = dz
        return out

    def _wait_links(self, pred: Callable[[_Link], bool], timeout_s: float) -> list[str]:
        """Wait (real time) until ``pred(link)`` holds for every link; the names of those that never did."""
        deadline = time.monotonic() + timeout_s
        missing = list(range(self.n_drones))
        while True:
            missing = [i for i in missing if not self._check(i, pred)]
            if not missing or time.monotonic() >= deadline:
                return [self.drone_names[i] for i in missing]
            self._stop.wait(0.02)

    def _check(self, i: int, pred: Callable[[_Link], bool]) -> bool:
        link = self._links[i]
        with link.cond:
            return bool(pred(link))

    def _link_ready(self, link: _Link) -> bool:
        tr = link.tracker
        return (tr.link_ok(self.clock()) and tr.lpn_count > 0 and math.isfinite(tr.yaw_enu_rad)
                and tr.ready)

    def _place_vehicles(self, origin: ShowOrigin, timeout_s: float) -> None:
        """Each vehicle's local frame in the show frame (see :mod:`showctl.fleet.origin`)."""
        gps = [i for i, link in enumerate(self._links) if link.spec.ekf_origin == "gps"]
        for i, link in enumerate(self._links):
            if link.spec.ekf_origin == "set":
                with link.send_lock:
                    link.conn.mav.set_gps_global_origin_send(
                        link.spec.system_id, int(round(origin.latitude_deg * 1e7)),
                        int(round(origin.longitude_deg * 1e7)), int(round(origin.altitude_m * 1000)),
                        int(time.time() * 1e6))
                link.frame = VehicleFrame(tuple(float(x) for x in link.spec.offset_m),  # type: ignore[arg-type]
                                          math.radians(link.spec.yaw_deg))
        if not gps:
            return
        for i in gps:
            with self._links[i].cond:
                self._links[i].tracker.gps_origin = None
        deadline = time.monotonic() + timeout_s
        pending = list(gps)
        while pending and time.monotonic() < deadline:
            self.command_long_many(pending, codec.MAV_CMD_REQUEST_MESSAGE, (codec.MSG_ID_GPS_GLOBAL_ORIGIN,),
                                   timeout_s=1.0, retries=1)
            self._stop.wait(0.2)
            pending = [i for i in pending if self._links[i].tracker.gps_origin is None]
        if pending:
            raise FleetError("no GPS_GLOBAL_ORIGIN from " + ", ".join(self.drone_names[i] for i in pending),
                             hint="a GPS vehicle sets its EKF origin at its first fix; for vehicles "
                             "without GPS use ekf_origin: set in FLEET.yaml")
        for i in gps:
            link = self._links[i]
            lat, lon, alt = link.tracker.gps_origin  # type: ignore[misc]
            link.frame = VehicleFrame.from_ekf_origin(origin, lat, lon, alt)

    def close(self) -> None:
        """Stop the threads (bounded joins) and close the connections."""
        self._closed = True
        self._stop.set()
        if self._rx_thread is not None:
            self._rx_thread.join(timeout=1.0)
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        for link in self._links:
            try:
                link.conn.close()
            except OSError:
                pass

    # --- threads -----------------------------------------------------------------------------
    def _receive_loop(self) -> None:
        """One thread for every link: wait on all sockets, drain the ready ones (bounded).

        The descriptor map is rebuilt each second (a TCP link that reconnects gets a new socket).
        After a wake-up the thread waits ``rx_batch_s`` before draining, so that one pass reads
        what many vehicles sent (50 vehicles send ~3,000 datagrams/s: one pass per datagram cost
        half a core in select calls and map rebuilding); telemetry is stamped by the vehicles'
        clocks, so the few ms of batching delay no judgement."""
        by_fd: dict = {}
        polled: list = []
        next_map = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_map:
                by_fd, polled = {}, []
                for link in self._links:
                    fd = getattr(link.conn, "fd", None)
                    if isinstance(fd, int) and fd >= 0:
                        by_fd[fd] = link
                    else:
                        polled.append(link)
                fds = list(by_fd)
                next_map = now + 1.0
            try:
                ready = select.select(fds, [], [], 0.05)[0] if fds else []
            except (OSError, ValueError):
                next_map = 0.0
                self._stop.wait(0.05)
                continue
            if not fds:
                self._stop.wait(0.01)
            elif ready and self.rx_batch_s > 0 and len(ready) < len(fds):
                self._stop.wait(self.rx_batch_s)
                try:
                    ready = select.select(fds, [], [], 0)[0]
                except (OSError, ValueError):
                    next_map = 0.0
                    continue
            with self._io_lock:
                for link in [by_fd[fd] for fd in ready] + polled:
                    self._drain(link)

    def _drain(self, link: _Link, max_chunks: int = 64) -> None:
        """Read and dispatch what is waiting on one link (raw chunks parsed by the dialect)."""
        for _ in range(max_chunks):
            try:
                data = link.conn.recv()
            except (OSError, ValueError):
                return
            if not data:
                return
            try:
                msgs = link.conn.mav.parse_buffer(bytes(data) if not isinstance(data, bytes) else data)
            except Exception:  # noqa: BLE001 - pymavlink raises bare MAVError on garbage
                link.bad_data += 1
                continue
            if msgs:
                self._dispatch(link, msgs)

    def _dispatch(self, link: _Link, msgs: list) -> None:
        sysid, compid = link.spec.system_id, link.spec.component_id
        arrival = self.clock()
        with link.cond:
            for msg in msgs:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    link.bad_data += 1
                    continue
                if msg.get_srcSystem() != sysid or msg.get_srcComponent() != compid:
                    # Another vehicle, or another component of this one (a companion computer's
                    # HEARTBEAT must not keep a dead autopilot's link "up"; a gimbal's ATTITUDE
                    # is not the airframe's).
                    link.foreign_messages += 1
                    continue
                if kind == "COMMAND_ACK":
                    link.acks[int(msg.command)] = (int(msg.result), arrival)
                    link.cond.notify_all()
                elif kind == "PARAM_VALUE":
                    name = msg.param_id
                    if isinstance(name, bytes):
                        name = name.decode("ascii", "replace")
                    link.params[name.rstrip("\x00")] = float(msg.param_value)
                    link.cond.notify_all()
                else:
                    link.tracker.on_message(msg, arrival)
                    if kind == "HEARTBEAT":
                        self._watch_mode(link)

    def _watch_mode(self, link: _Link) -> None:
        """A vehicle showctl commands that leaves the guided mode (a pilot's switch, the firmware's
        own failsafe) is released: no more setpoints; its telemetry still feeds its peers."""
        mode = link.tracker.custom_mode
        if not link.commanding or link.released is not None or mode == self.guided_mode:
            return
        if link.landing_handed and mode == codec.ARDUCOPTER_MODE_LAND:
            return
        link.released = (f"left {codec.mode_name(self.guided_mode)} for {codec.mode_name(mode)}"
                         " (pilot or failsafe): no longer commanded")
        link.events.append(link.released)

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self.gcs_heartbeat_period_s):
            self._send_heartbeats()

    def _send_heartbeats(self) -> None:
        for link in self._links:
            with link.send_lock:
                link.conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                             MAV_STATE_ACTIVE)

    # --- Fleet interface ---------------------------------------------------------------------
    def read_one(self, t_s: float, drone: int) -> DroneReading:
        """What has arrived from ``drone`` by now, with stamps in the caller's time ``t_s``.

        The fleet keeps every arrival and stamp in its own clock; a reading is taken at the
        fleet's now and its stamps are moved by (t_s − now), so ages are right whatever clock the
        caller runs (the show clock starts only after connect and preflight). Stamps are clipped
        to ``t_s`` (never future)."""
        link = self._links[drone]
        now = self.clock()
        with link.cond:
            r = link.tracker.reading(now)
        if not link.frame.is_identity:
            pose = r.pose if link.spec.localization == "external" else link.frame.pose_to_show(r.pose)
            r = dataclasses.replace(r, pose=pose,
                                    velocity=link.frame.velocity_to_show(r.velocity))
        # the caller's clock minus the fleet's, held while it stays within 5 ms so that a frozen
        # stamp stays frozen (both clocks are monotonic and run at the same rate)
        offset = t_s - now
        if abs(offset - self._caller_offset_s) > 0.005:
            self._caller_offset_s = offset
        shift = self._caller_offset_s
        if shift != 0.0:
            r = DroneReading(pose=r.pose, pose_stamp_s=r.pose_stamp_s + shift, velocity=r.velocity,
                             velocity_stamp_s=r.velocity_stamp_s + shift, link_ok=r.link_ok,
                             battery_frac=r.battery_frac, on_ground=r.on_ground)
        if r.pose_stamp_s > t_s or r.velocity_stamp_s > t_s:
            r = DroneReading(pose=r.pose, pose_stamp_s=min(r.pose_stamp_s, t_s), velocity=r.velocity,
                             velocity_stamp_s=min(r.velocity_stamp_s, t_s), link_ok=r.link_ok,
                             battery_frac=r.battery_frac, on_ground=r.on_ground)
        return r

    def send(self, t_s: float, commands: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Send (N, 4) show-frame ``commands`` to the drones in ``mask``, one message per drone.

        Not sent: a non-finite command (the vehicle keeps its last setpoint), a vehicle released
        from showctl (it left the guided mode) or whose landing was handed to its autopilot, and,
        in velocity mode, a vehicle still on the ground or in its autopilot's take-off: ArduCopter
        GUIDED does not act on velocity setpoints while landed, so the first climbing command
        (≥ ``takeoff_trigger_mps``) starts MAV_CMD_NAV_TAKEOFF to ``takeoff_height_m`` instead and
        the LP's setpoints flow once the vehicle reports itself in the air."""
        self._check_open()
        cmd, m = self.check_commands(commands, mask)
        # one batch under the I/O lock: each sendto releases the GIL, and with the receive thread
        # parsing (3,000 messages/s from 50 vehicles) every reacquisition waited up to the
        # interpreter's switch interval — 78 ms per tick for 50 sends; the receive thread waits
        # for the batch instead (a few ms)
        with self._io_lock:
            for i in np.flatnonzero(m):
                self.send_one(t_s, int(i), cmd[i])

    def send_one(self, t_s: float, drone: int, command: np.ndarray) -> None:
        """Send one (4,) show-frame command in the fleet's mode (rules of :meth:`send`)."""
        self._check_open()
        link = self._links[drone]
        u = np.asarray(command, dtype=float).reshape(4)
        if link.released is not None or link.landing_handed or not np.all(np.isfinite(u)):
            link.skipped_setpoints += 1
            return
        boot_ms = self._boot_ms()
        sysid, comp = link.spec.system_id, link.spec.component_id
        if self.command_mode == "attitude":
            now_mono = time.monotonic()
            with link.cond:
                yaw = link.tracker.predicted_yaw_enu_rad(self.clock())
            if not math.isfinite(yaw):
                link.skipped_setpoints += 1
                return
            dt = 0.0 if not math.isfinite(link.last_attitude_send_s) else min(0.1, now_mono - link.last_attitude_send_s)
            link.last_attitude_send_s = now_mono
            link.yaw_target_enu = float(codec.advance_yaw_target(
                np.array([link.yaw_target_enu]), np.array([yaw]), np.array([u[3]]), dt)[0])
            tgt = codec.encode_attitude_command(u, link.yaw_target_enu, link.climb_max_mps, link.descent_max_mps)
            with link.send_lock:
                link.conn.mav.set_attitude_target_send(
                    boot_ms, sysid, comp, tgt.type_mask, [float(x) for x in tgt.q_wxyz],
                    *(float(x) for x in tgt.body_rates_frd_radps), tgt.thrust)
        else:
            if link.takeoff != "flying":
                self._velocity_takeoff(drone, u)
                if link.takeoff != "flying":
                    link.skipped_setpoints += 1
                    return
            vx, vy, vz, r = codec.encode_velocity_command(link.frame.velocity_to_local(u))
            with link.send_lock:
                link.conn.mav.set_position_target_local_ned_send(
                    boot_ms, sysid, comp, codec.MAV_FRAME_LOCAL_NED, codec.VELOCITY_TYPE_MASK,
                    0.0, 0.0, 0.0, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, r)
        link.sent_setpoints += 1

    def _velocity_takeoff(self, drone: int, u: np.ndarray) -> None:
        """The take-off state machine of one velocity-mode vehicle (never blocks the tick)."""
        link = self._links[drone]
        with link.cond:
            tr = link.tracker
            in_air = tr.landed_state == codec.LANDED_IN_AIR
            z_local = float(tr.position_enu_m[2])
            armed = tr.armed
        if link.takeoff == "ground":
            if in_air:  # already flying (e.g. a vehicle taken over after a restart)
                link.takeoff = "flying"
            elif armed and u[2] >= self.takeoff_trigger_mps:
                link.takeoff = "requested"
                link.takeoff_since_s = time.monotonic()
                th = threading.Thread(target=self._takeoff_command, args=(drone,), daemon=True,
                                      name=f"mavlink-takeoff-{self.drone_names[drone]}")
                self._takeoff_threads.append(th)
                th.start()
        elif link.takeoff == "requested":
            h = self.takeoff_height_m
            # ArduCopter reports IN_AIR when its take-off completes; some vehicles settle a few cm
            # short of the target (measured on SITL: 0.26 of 0.30 m, landed_state TAKEOFF)
            slow = time.monotonic() - link.takeoff_since_s > 3.0 and math.isfinite(z_local) and z_local >= 0.5 * h
            if in_air or slow or (math.isfinite(z_local) and z_local >= 0.8 * h):
                link.takeoff = "flying"
                link.events.append(f"take-off complete at {z_local:.2f} m: the LP flies")

    def _takeoff_command(self, drone: int) -> None:
        link = self._links[drone]
        try:
            r = self.command_long(drone, codec.MAV_CMD_NAV_TAKEOFF,
                                  (0, 0, 0, math.nan, 0, 0, self.takeoff_height_m), timeout_s=1.5)
        except FleetError:
            return
        if r == codec.MAV_RESULT_ACCEPTED:
            link.events.append(f"autopilot take-off to {self.takeoff_height_m:.2f} m")
        else:
            link.events.append(f"take-off refused ({'no ACK' if r is None else f'MAV_RESULT {r}'}): retrying")
            link.takeoff = "ground"

    # --- external localization ---------------------------------------------------------------
    def forward_external_pose(self, drone: int, stamp_s: float, pose_enu: np.ndarray) -> bool:
        """Forward a motion-capture / vision pose [x, y, z, ψ] (ENU) measured at show time
        ``stamp_s`` to ``drone`` as VISION_POSITION_ESTIMATE; with ``localization: external`` it
        also becomes the pose the LP uses, with this stamp.

        Returns:
            True when sent (False: non-finite pose, stamp not increasing, or vehicle clock unknown).
        """
        self._check_open()
        link = self._links[drone]
        p = np.asarray(pose_enu, dtype=float).reshape(4)
        with link.cond:
            tr = link.tracker
            if not (np.all(np.isfinite(p)) and stamp_s > tr.external_stamp_s and tr.clock.known):
                return False
            tr.on_external_pose(stamp_s, p)
            usec = int(max(0.0, stamp_s - tr.clock.offset_s) * 1e6)  # in the vehicle's clock
        x, y, z, roll, pitch, yaw = codec.encode_vision_position(link.frame.pose_to_local(p))
        with link.send_lock:
            link.conn.mav.vision_position_estimate_send(usec, x, y, z, roll, pitch, yaw)
        return True

    # --- commands ------------------------------------------------------------------------------
    def command_long(self, drone: int, command: int, params: Sequence[float] = (),
                     timeout_s: float = 2.0, retries: int = 3) -> int | None:
        """Send COMMAND_LONG to one drone and wait for its COMMAND_ACK (see
        :meth:`command_long_many`). Returns the MAV_RESULT or None (no ACK within ``timeout_s``)."""
        return self.command_long_many([drone], command, params, timeout_s, retries)[int(drone)]

    def command_long_many(self, drones: Sequence[int], command: int, params: Sequence[float] = (),
                          timeout_s: float = 2.0, retries: int = 3) -> dict[int, int | None]:
        """Send COMMAND_LONG to every drone at once, then collect the ACKs under one deadline.

        Drones that have not answered get the command again (``confirmation`` = attempt number)
        after ``timeout_s / retries``; a MAV_RESULT_IN_PROGRESS ACK is not final. Every drone is
        reached within one pass of sends, however many links are dead.

        Returns:
            drone index → MAV_RESULT, or None when no final ACK arrived within ``timeout_s``.
        """
        self._check_open()
        cmd = int(command)
        p = ([float(x) for x in params] + [0.0] * 7)[:7]
        idx = [int(i) for i in drones]
        out: dict[int, int | None] = {i: None for i in idx}
        for i in idx:
            with self._links[i].cond:
                self._links[i].acks.pop(cmd, None)
        per_try = timeout_s / max(1, retries)
        for attempt in range(max(1, retries)):
            pending = [i for i in idx if out[i] is None]
            if not pending:
                break
            for i in pending:
                link = self._links[i]
                with link.send_lock:
                    link.conn.mav.command_long_send(link.spec.system_id, link.spec.component_id,
                                                    cmd, attempt, *p)
            deadline = time.monotonic() + per_try
            for i in pending:
                link = self._links[i]
                with link.cond:
                    while True:
                        got = link.acks.get(cmd)
                        if got is not None and got[0] != MAV_RESULT_IN_PROGRESS:
                            out[i] = link.acks.pop(cmd)[0]
                            break
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        link.cond.wait(left)
        return out

    def _all(self, drones: Sequence[int] | None) -> list[int]:
        return list(range(self.n_drones)) if drones is None else [int(i) for i in drones]

    def _command_all(self, drones: Sequence[int] | None, what: str, command: int,
                     params: Sequence[float], timeout_s: float) -> None:
        results = self.command_long_many(self._all(drones), command, params, timeout_s)
        failed = [f"{self.drone_names[i]} ({'no ACK' if r is None else f'MAV_RESULT {r}'})"
                  for i, r in results.items() if r != codec.MAV_RESULT_ACCEPTED]
        if failed:
            raise FleetError(f"{what} refused or unanswered: {', '.join(failed)}",
                             hint="check the vehicles' mode, pre-arm checks and link")

    def arm(self, drones: Sequence[int] | None = None, timeout_s: float = 2.0) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1). Raises FleetError naming the drones that refused."""
        self._command_all(drones, "arm", codec.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), timeout_s)

    def disarm(self, drones: Sequence[int] | None = None, timeout_s: float = 2.0) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(0): refused by a vehicle in the air."""
        self._command_all(drones, "disarm", codec.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), timeout_s)

    def takeoff(self, height_m: float, drones: Sequence[int] | None = None,
                timeout_s: float = 2.0) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``height_m`` above home (param7)."""
        self._command_all(drones, "take-off", codec.MAV_CMD_NAV_TAKEOFF,
                          (0, 0, 0, math.nan, 0, 0, float(height_m)), timeout_s)

    def land(self, drones: Sequence[int] | None = None, timeout_s: float = 2.0) -> None:
        """MAV_CMD_NAV_LAND in place (lat/lon 0 = here)."""
        self._command_all(drones, "land", codec.MAV_CMD_NAV_LAND,
                          (0, 0, 0, math.nan, 0, 0, 0), timeout_s)

    def set_mode(self, custom_mode: int, drones: Sequence[int] | None = None,
                 timeout_s: float = 2.0) -> None:
        """MAV_CMD_DO_SET_MODE with a custom mode (ArduCopter GUIDED = 4, GUIDED_NOGPS = 20)."""
        self._command_all(drones, "set mode", codec.MAV_CMD_DO_SET_MODE,
                          (1.0, float(custom_mode)), timeout_s)

    def emergency_stop(self, drones: Sequence[int] | None = None,
                       timeout_s: float = 0.5) -> dict[str, int | None]:
        """Cut the motors *now*: force-disarm (param2 = 21196), the drones fall. Sent to every
        drone before any ACK is awaited, repeated for those that do not answer. Never raises.

        Returns:
            drone name → MAV_RESULT (None = no ACK).
        """
        try:
            results = self.command_long_many(self._all(drones), codec.MAV_CMD_COMPONENT_ARM_DISARM,
                                             (0.0, codec.FORCE_DISARM_MAGIC), timeout_s, retries=3)
        except FleetError:  # closed: nothing left to stop through this fleet
            return {self.drone_names[i]: None for i in self._all(drones)}
        return {self.drone_names[i]: r for i, r in results.items()}

    # --- parameters ---------------------------------------------------------------------------
    def read_params(self, drone: int, names: Sequence[str], timeout_s: float = 2.0) -> dict[str, float]:
        """PARAM_REQUEST_READ each name; return those answered within ``timeout_s`` (real time)."""
        self._check_open()
        link = self._links[drone]
        with link.cond:
            for n in names:
                link.params.pop(n, None)
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while True:
            now = time.monotonic()
            with link.cond:
                missing = [n for n in names if n not in link.params]
            if not missing or now >= deadline:
                break
            if now >= next_send:
                for n in missing:
                    with link.send_lock:
                        link.conn.mav.param_request_read_send(
                            link.spec.system_id, link.spec.component_id, n.encode("ascii"), -1)
                next_send = now + 0.3
            with link.cond:
                link.cond.wait(min(0.05, max(0.0, deadline - now)))
        with link.cond:
            return {n: link.params[n] for n in names if n in link.params}

    def read_failsafe(self, drones: Sequence[int] | None = None,
                      timeout_s: float = 2.0) -> list[FailsafeReport]:
        """Read and judge each vehicle's link-loss failsafe (preflight: must be hover or land in
        place, never RTL). See :mod:`showctl.fleet.mavlink_failsafe`."""
        reports = []
        for i in self._all(drones):
            params = self.read_params(i, ARDUPILOT_FAILSAFE_PARAMS, timeout_s)
            if "FS_GCS_ENABLE" not in params:
                params.update(self.read_params(i, PX4_FAILSAFE_PARAMS, timeout_s))
            reports.append(classify_failsafe(self.drone_names[i], params))
        return reports

    # --- introspection -------------------------------------------------------------------------
    def vertical_speeds_mps(self, drone: int) -> tuple[float, float]:
        """(climb, descent) speeds used for the thrust scaling of ``drone``, m/s."""
        link = self._links[drone]
        return link.climb_max_mps, link.descent_max_mps

    def tracker(self, drone: int) -> VehicleTracker:
        """The drone's tracker (read it under no assumptions; it is updated by a thread)."""
        return self._links[drone].tracker

    def preflight_checks(self) -> list[Any]:
        """Fleet checks for `fly`'s preflight, judged by each vehicle's firmware: an ArduPilot
        vehicle (AUTOPILOT_VERSION answered) by :func:`judge_arducopter`; others by their
        link-loss failsafe alone. A vehicle that sent no AUTOPILOT_VERSION is a finding."""
        from showctl.runtime.preflight import PreflightFinding

        out = []
        if self.signing_secret is None:
            out.append(PreflightFinding("fleet", "warning", "MAVLink signing is off: any process that reaches a "
                                        "vehicle's link can arm, disarm or steer it (FLEET.yaml `signing:`)", None))
        else:
            for name in self.unsigned_accepted():
                out.append(PreflightFinding("fleet", "error", f"{name}: its flight link answers unsigned commands "
                                            "(its first serial port SERIAL0, or a vehicle without this fleet's key): "
                                            "fly on another serial link", name))
        for i in range(self.n_drones):
            name = self.drone_names[i]
            tr = self._links[i].tracker
            fw = codec.firmware_version_text(tr.flight_sw_version)
            if tr.flight_sw_version < 0:
                out.append(PreflightFinding("fleet", "warning", f"{name}: no AUTOPILOT_VERSION: firmware unknown", name))
            params = self.read_params(i, ARDUCOPTER_SHOW_PARAMS, timeout_s=2.0)
            if params:
                out += [PreflightFinding("fleet", f.severity, f.message, name) for f in judge_arducopter(name, fw, params)]
                continue
            rep = self.read_failsafe([i])[0]
            if not rep.ok:
                out.append(PreflightFinding("fleet", "error", f"{name}: link-loss failsafe {rep.action}: {rep.detail}", name))
        return out

    def unsigned_accepted(self, timeout_s: float = 1.5) -> list[str]:
        """Signed fleets: the drones whose flight link answers an unsigned command.

        Sends each vehicle one unsigned MAV_CMD_REQUEST_MESSAGE (AUTOPILOT_VERSION) and waits
        ``timeout_s`` for its COMMAND_ACK (signed, as every frame this fleet accepts). ArduPilot
        answers unsigned frames only on its first serial port (SERIAL0) or before it holds a key.
        (Frames sent by other threads meanwhile go out unsigned too and are dropped: the window
        is one ACK wait, well inside the GCS failsafe's timeout.)"""
        if self.signing_secret is None:
            return [self.drone_names[i] for i in range(self.n_drones)]
        everyone = list(range(self.n_drones))
        for link in self._links:
            link.conn.mav.signing.sign_outgoing = False
        try:
            got = self.command_long_many(everyone, codec.MAV_CMD_REQUEST_MESSAGE, (codec.MSG_ID_AUTOPILOT_VERSION,),
                                         timeout_s, retries=0)
        finally:
            for link in self._links:
                link.conn.mav.signing.sign_outgoing = True
        return [self.drone_names[i] for i, r in got.items() if r is not None]

    def prepare_show(self, timeout_s: float = 3.0) -> None:
        """Put every vehicle in the guided mode of the fleet's command mode (GUIDED for velocity,
        GUIDED_NOGPS for attitude) and see it in each heartbeat. From then on a mode change is the
        vehicle leaving showctl (:meth:`released`). Raises FleetError naming the vehicles that
        refused or did not switch."""
        self.set_mode(self.guided_mode, timeout_s=timeout_s)
        missing = self._wait_links(lambda link: link.tracker.custom_mode == self.guided_mode, timeout_s)
        if missing:
            raise FleetError(f"{', '.join(missing)} did not report {codec.mode_name(self.guided_mode)} "
                             f"in its heartbeat within {timeout_s:.0f} s")
        for link in self._links:
            link.commanding = True

    def arm_for_show(self, timeout_s: float = 3.0) -> None:
        """Arm every vehicle and see the armed flag in each heartbeat. Called shortly before show
        time 0 (the firmware disarms a vehicle left on the ground armed for DISARM_DELAY, 10 s).
        Raises FleetError naming the vehicles that refused (with their pre-arm messages)."""
        try:
            self.arm(timeout_s=timeout_s)
        except FleetError as exc:
            texts = [f"{self.drone_names[i]}: {t}" for i, link in enumerate(self._links)
                     for _, _, t in link.tracker.status_texts[-3:] if "arm" in t.lower()]
            raise FleetError(str(exc), hint="; ".join(texts) or exc.hint) from None
        missing = self._wait_links(lambda link: link.tracker.armed, timeout_s)
        if missing:
            raise FleetError(f"{', '.join(missing)} accepted arming but its heartbeat does not say armed")
        for link in self._links:
            link.armed_by_us = True

    # --- the show's life cycle, as the runner sees it ---------------------------------------------
    def released(self) -> np.ndarray:
        """(N,) bool: vehicles no longer commanded because they left the guided mode."""
        return np.array([link.released is not None for link in self._links], dtype=bool)

    def taking_off(self) -> np.ndarray:
        """(N,) bool: velocity-mode vehicles in their autopilot's own take-off (NAV_TAKEOFF sent,
        the LP not yet flying them): their tracking is not the LP's and is not judged."""
        return np.array([link.takeoff == "requested" for link in self._links], dtype=bool)

    def poll_events(self) -> list[tuple[int, str]]:
        """(drone, message) of what happened on the vehicles since the last call: take-offs, mode
        changes, the autopilot's warnings (STATUSTEXT severity ≤ WARNING)."""
        out: list[tuple[int, str]] = []
        for i, link in enumerate(self._links):
            with link.cond:
                texts, link.tracker.status_texts = link.tracker.status_texts, []
                events, link.events = link.events, []
            out += [(i, f"{self.drone_names[i]}: {e}") for e in events]
            out += [(i, f"{self.drone_names[i]} autopilot: {t}") for _, sev, t in texts if sev <= 4]
        return out

    def hand_over_landing(self, drones: Sequence[int]) -> None:
        """The runner hands these drones' last centimetres to their autopilots: LAND mode (the
        firmware descends, touches down and disarms by itself); no more setpoints for them."""
        idx = [int(i) for i in drones if not self._links[int(i)].landing_handed]
        if not idx:
            return
        for i in idx:
            self._links[i].landing_handed = True
        threading.Thread(target=self._land_mode, args=(idx,), daemon=True, name="mavlink-land").start()

    def _land_mode(self, idx: list[int]) -> None:
        try:
            got = self.command_long_many(idx, codec.MAV_CMD_DO_SET_MODE, (1.0, float(codec.ARDUCOPTER_MODE_LAND)), 2.0)
        except FleetError:
            return
        for i, r in got.items():
            self._links[i].events.append("LAND mode" if r == codec.MAV_RESULT_ACCEPTED else
                                         f"LAND mode refused ({'no ACK' if r is None else f'MAV_RESULT {r}'})")

    def land(self, drones: Sequence[int] | None = None, timeout_s: float = 2.0) -> None:
        """Land in place through the autopilot (LAND mode; the vehicles then disarm themselves)."""
        idx = self._all(drones)
        for i in idx:
            self._links[i].landing_handed = True
        self._command_all(idx, "land", codec.MAV_CMD_DO_SET_MODE,
                          (1.0, float(codec.ARDUCOPTER_MODE_LAND)), timeout_s)

    def wait_disarmed(self, timeout_s: float = 15.0) -> list[str]:
        """Wait (real time) until every vehicle showctl armed says disarmed; the names of those
        still armed (each is handed LAND mode first if it is not landing already)."""
        armed = [i for i, link in enumerate(self._links) if link.armed_by_us and link.tracker.armed
                 and link.released is None]
        rest = [i for i in armed if not self._links[i].landing_handed]
        if rest:
            try:
                self.land(rest)
            except FleetError:
                pass
        left = self._wait_links(lambda link: not (link.armed_by_us and link.tracker.armed
                                                  and link.released is None), timeout_s)
        return left

    def vehicle_status_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N,) each: the autopilot's custom mode (−1 before a heartbeat), armed (1/0, −1
        unknown) and its estimator vouching for a position (1/0, −1 unknown), for the log's ticks."""
        n = self.n_drones
        mode = np.full(n, -1, dtype=np.int64)
        armed = np.full(n, -1, dtype=np.int64)
        est = np.full(n, -1, dtype=np.int64)
        for i, link in enumerate(self._links):
            tr = link.tracker
            if tr.heartbeats > 0:
                mode[i] = int(tr.custom_mode)
                armed[i] = int(bool(tr.armed))
            if tr.ekf_flags is not None and tr.ekf_flags >= 0:
                est[i] = int(bool(tr.estimator_ok))
        return mode, armed, est

    def vehicle_status(self, drone: int) -> dict[str, Any]:
        """Mode, armed flag, estimator health and battery of one vehicle (for the log and the dashboard)."""
        link = self._links[drone]
        with link.cond:
            tr = link.tracker
            return {"mode": codec.mode_name(tr.custom_mode) if tr.custom_mode >= 0 else "?",
                    "armed": tr.armed, "estimator_ok": tr.estimator_ok, "ekf_flags": tr.ekf_flags,
                    "battery_frac": tr.battery_frac, "released": link.released,
                    "firmware": codec.firmware_version_text(tr.flight_sw_version)}

    def armed(self, drone: int) -> bool:
        with self._links[drone].cond:
            return self._links[drone].tracker.armed

    def _boot_ms(self) -> int:
        """``time_boot_ms`` of outgoing setpoints: ms since this fleet started (monotonic; show
        time can be negative during a countdown)."""
        return int((time.monotonic() - self._boot_mono_s) * 1000.0) & 0xFFFFFFFF

    def _check_open(self) -> None:
        if self._closed:
            raise FleetError("the MAVLink fleet is closed")
