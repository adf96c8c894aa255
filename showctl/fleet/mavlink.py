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
    ARDUPILOT_FAILSAFE_PARAMS,
    PX4_FAILSAFE_PARAMS,
    FailsafeReport,
    classify_failsafe,
)
from showctl.fleet.mavlink_state import VehicleTracker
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
        self._specs = tuple(drones)
        self._profiles = tuple(resolve_profile(d, base_dir) for d in drones)
        self._links: list[_Link] = []
        self._stop = threading.Event()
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
                   connect_timeout_s=spec.connect_timeout_s)

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open every connection and start the receive and heartbeat threads."""
        if self._links:
            return
        try:
            for spec, prof in zip(self._specs, self._profiles):
                conn = open_connection(spec.connection, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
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

    def connect(self, timeout_s: float | None = None, read_speeds: bool = True) -> None:
        """Wait until every vehicle sent a HEARTBEAT and LOCAL_POSITION_NED, then read its
        WPNAV_SPEED_UP / WPNAV_SPEED_DN (cm/s) for the thrust scaling (attitude mode).

        Raises:
            FleetError: naming the drones that did not answer within ``timeout_s`` (real time;
                default ``connect_timeout_s``).
        """
        timeout_s = self.connect_timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + timeout_s
        missing = list(range(self.n_drones))
        while missing and time.monotonic() < deadline:
            missing = [i for i in missing if not self._ready(i)]
            if missing:
                self._stop.wait(0.02)
        if missing:
            names = ", ".join(self.drone_names[i] for i in missing)
            raise FleetError(f"no heartbeat and telemetry from {names} within {timeout_s:.1f} s",
                             hint="check FLEET.yaml connections, system ids and that the "
                             "vehicles stream LOCAL_POSITION_NED")
        if read_speeds and self.command_mode == "attitude":
            for i, link in enumerate(self._links):
                got = self.read_params(i, ("WPNAV_SPEED_UP", "WPNAV_SPEED_DN"),
                                       timeout_s=max(0.5, deadline - time.monotonic()))
                up, dn = got.get("WPNAV_SPEED_UP"), got.get("WPNAV_SPEED_DN")
                if up is not None and math.isfinite(up) and up > 0:
                    link.climb_max_mps = up / 100.0
                if dn is not None and math.isfinite(dn) and dn > 0:
                    link.descent_max_mps = abs(dn) / 100.0

    def _ready(self, i: int) -> bool:
        link = self._links[i]
        with link.cond:
            tr = link.tracker
            return tr.link_ok(self.clock()) and tr.lpn_count > 0 and math.isfinite(tr.yaw_enu_rad)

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

        The descriptor map is rebuilt each pass: a TCP link that reconnects gets a new socket."""
        while not self._stop.is_set():
            by_fd = {}
            polled = []
            for link in self._links:
                fd = getattr(link.conn, "fd", None)
                if isinstance(fd, int) and fd >= 0:
                    by_fd[fd] = link
                else:
                    polled.append(link)
            try:
                ready = select.select(list(by_fd), [], [], 0.05)[0] if by_fd else []
            except (OSError, ValueError):
                self._stop.wait(0.05)
                continue
            if not by_fd:
                self._stop.wait(0.01)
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
        """Send (N, 4) ``commands`` to the drones in ``mask``: encoded for all drones at once
        (vectorized frames), then one message per drone. Same rules as :meth:`send_one`."""
        self._check_open()
        cmd, m = self.check_commands(commands, mask)
        idx = np.flatnonzero(m)
        if idx.size == 0:
            return
        boot_ms = self._boot_ms()
        if self.command_mode == "attitude":
            yaw = np.empty(idx.size)
            now = self.clock()
            for k, i in enumerate(idx):
                with self._links[i].cond:
                    yaw[k] = self._links[i].tracker.predicted_yaw_enu_rad(now)
            up = np.array([self._links[i].climb_max_mps for i in idx])
            dn = np.array([self._links[i].descent_max_mps for i in idx])
            ok = np.isfinite(cmd[idx]).all(axis=1) & np.isfinite(yaw)
            q, r, thrust = codec.encode_attitude_commands(
                np.where(ok[:, None], cmd[idx], 0.0), np.where(ok, yaw, 0.0), up, dn)
            for k, i in enumerate(idx):
                link = self._links[i]
                if not ok[k]:
                    link.skipped_setpoints += 1
                    continue
                with link.send_lock:
                    link.conn.mav.set_attitude_target_send(
                        boot_ms, link.spec.system_id, link.spec.component_id,
                        codec.ATTITUDE_TYPE_MASK, q[k].tolist(), 0.0, 0.0, float(r[k]),
                        float(thrust[k]))
                link.sent_setpoints += 1
        else:
            for i in idx:
                self.send_one(t_s, int(i), cmd[i])

    def send_one(self, t_s: float, drone: int, command: np.ndarray) -> None:
        """Send one (4,) command in the fleet's mode; a non-finite command is not sent (the
        vehicle keeps its last setpoint, as the simulator does), nor an attitude command before
        the vehicle's yaw is known."""
        self._check_open()
        link = self._links[drone]
        u = np.asarray(command, dtype=float).reshape(4)
        if not np.all(np.isfinite(u)):
            link.skipped_setpoints += 1
            return
        boot_ms = self._boot_ms()
        sysid, comp = link.spec.system_id, link.spec.component_id
        if self.command_mode == "attitude":
            with link.cond:
                yaw = link.tracker.predicted_yaw_enu_rad(self.clock())
            if not math.isfinite(yaw):
                link.skipped_setpoints += 1
                return
            tgt = codec.encode_attitude_command(u, yaw, link.climb_max_mps, link.descent_max_mps)
            with link.send_lock:
                link.conn.mav.set_attitude_target_send(
                    boot_ms, sysid, comp, tgt.type_mask, [float(x) for x in tgt.q_wxyz],
                    *(float(x) for x in tgt.body_rates_frd_radps), tgt.thrust)
        else:
            vx, vy, vz, r = codec.encode_velocity_command(u)
            with link.send_lock:
                link.conn.mav.set_position_target_local_ned_send(
                    boot_ms, sysid, comp, codec.MAV_FRAME_LOCAL_NED, codec.VELOCITY_TYPE_MASK,
                    0.0, 0.0, 0.0, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, r)
        link.sent_setpoints += 1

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
        x, y, z, roll, pitch, yaw = codec.encode_vision_position(p)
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
        """Fleet checks for `fly`'s preflight: every vehicle's link-loss failsafe must hover or land
        in place (never return-to-launch through the swarm). Unsafe vehicles are reported as
        errors (``PreflightFinding``); safe vehicles add nothing."""
        from showctl.runtime.preflight import PreflightFinding

        return [PreflightFinding("fleet", "error", f"{rep.drone}: link-loss failsafe {rep.action}: {rep.detail}", rep.drone)
                for rep in self.read_failsafe() if not rep.ok]

    def prepare_show(self) -> None:
        """Arm every vehicle before the show clock starts (the controllers fly the take-off).
        Raises FleetError naming the vehicles that refused."""
        self.arm()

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
