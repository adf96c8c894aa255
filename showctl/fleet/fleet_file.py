"""FLEET.yaml: which real (or virtual) vehicles fly the show and how showctl reaches them.

Example::

    backend: mavlink
    heartbeat_timeout_s: 3.0
    io: process                       # process (default) | thread: where the links live
    drones:
      - name: d00
        connection: udpout:127.0.0.1:14560
        system_id: 1
        command_mode: attitude        # attitude | velocity
        profile: bebop2               # a built-in profile name or a profile .yaml path
        localization: vehicle         # vehicle | external
      - name: d01
        connection: udpout:127.0.0.1:14561
        system_id: 2
        command_mode: attitude
        profile: bebop2

Strict: unknown keys, duplicate names, duplicate system ids or connections, and a command mode that
contradicts the profile's are errors (:class:`~showctl.errors.ConfigError` with the file and a hint).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from showctl.errors import ConfigError
from showctl.fleet.origin import ShowOrigin
from showctl.platform.profile import PlatformProfile, load_profile

_CONNECTION = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):[^:\s]+:\d{1,5}$")


class DroneLink(BaseModel):
    """One vehicle of the fleet."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_\-]+$")
    """The drone's name as in the show (letters, digits, ``_``, ``-``)."""
    connection: str
    """pymavlink connection string: ``udpout:HOST:PORT`` (showctl sends first; the vehicle or a
    router listens), ``udpin:HOST:PORT`` (showctl listens), ``tcp:HOST:PORT``."""
    system_id: int = Field(ge=1, le=255)
    """The vehicle's MAVLink system id (ArduCopter MAV_SYSID, SYSID_THISMAV before 4.7; PX4 MAV_SYS_ID)."""
    component_id: int = Field(default=1, ge=1, le=255)
    """The autopilot's component id (1 = MAV_COMP_ID_AUTOPILOT1)."""
    command_mode: Literal["attitude", "velocity"]
    """``attitude`` → SET_ATTITUDE_TARGET (ArduCopter GUIDED_NOGPS); ``velocity`` →
    SET_POSITION_TARGET_LOCAL_NED (PX4 offboard, ArduCopter GUIDED)."""
    profile: str = "bebop2"
    """Platform profile: a built-in name or a profile .yaml path (relative to FLEET.yaml)."""
    localization: Literal["vehicle", "external"] = "vehicle"
    """``vehicle``: LOCAL_POSITION_NED, fresh only while EKF_STATUS_REPORT / ESTIMATOR_STATUS
    report a measured position; ``external``: showctl forwards a motion-capture / vision pose as
    VISION_POSITION_ESTIMATE and the pose's own stamps decide freshness."""
    ekf_origin: Literal["gps", "set"] = "gps"
    """With a fleet ``origin``: ``gps`` reads the vehicle's own EKF origin (GPS_GLOBAL_ORIGIN, taken
    from its first GPS fix) and places its local frame in the show frame; ``set`` sends it the show
    origin (SET_GPS_GLOBAL_ORIGIN), for vehicles without GPS (motion capture, vision)."""
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """``ekf_origin: set`` only: where the vehicle's local origin lies in the show frame, metres."""
    yaw_deg: float = 0.0
    """``ekf_origin: set`` only: heading of the vehicle's local east axis in the show frame, degrees CCW."""
    setup_connection: str | None = None
    """The vehicle's trusted link (its first serial port, SERIAL0: USB, or SITL's first port), used
    only to provision its MAVLink signing key (``showctl fleet sign``); never flown on, since
    ArduPilot accepts unsigned frames there."""

    @field_validator("setup_connection")
    @classmethod
    def _setup_connection(cls, value: str | None) -> str | None:
        if value is not None and not _CONNECTION.match(value) and not value.startswith("/dev/"):
            raise ValueError(f"setup_connection {value!r} is not udpin:/udpout:/tcp:HOST:PORT or a /dev/ serial device")
        return value

    @field_validator("connection")
    @classmethod
    def _connection(cls, value: str) -> str:
        if not _CONNECTION.match(value):
            raise ValueError(
                f"connection {value!r} is not udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
        port = int(value.rsplit(":", 1)[1])
        if not 0 < port < 65536:
            raise ValueError(f"port {port} out of range")
        return value


class SigningSpec(BaseModel):
    """MAVLink 2 signing of the whole fleet (see :mod:`showctl.fleet.signing`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    secret_file: str
    """The fleet secret (64 hex digits, mode 0600; ``showctl fleet secret PATH``), relative to
    FLEET.yaml; each vehicle's key is derived from it and the vehicle's system id."""


class FleetFile(BaseModel):
    """A whole FLEET.yaml."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["mavlink"] = "mavlink"
    """The fleet backend (only ``mavlink`` is read from a file; the simulator needs none)."""
    heartbeat_timeout_s: float = Field(default=3.0, gt=0, le=30)
    """No HEARTBEAT for this long → the drone's link is reported lost."""
    connect_timeout_s: float = Field(default=10.0, gt=0, le=120)
    """How long ``connect`` waits for every vehicle's first heartbeat and telemetry."""
    origin: ShowOrigin | None = None
    """The show frame on Earth (latitude, longitude, altitude AMSL, heading of +y). Without it each
    vehicle's LOCAL_POSITION_NED is taken as the show frame (virtual drones, one shared origin)."""
    ready_timeout_s: float = Field(default=90.0, gt=0, le=900)
    """How long ``connect`` waits for every vehicle's estimator and pre-arm checks (a GPS vehicle
    needs 30–40 s from boot)."""
    takeoff_height_m: float = Field(default=0.3, gt=0.05, le=5.0)
    """Velocity mode: the height of the autopilot's own take-off (MAV_CMD_NAV_TAKEOFF, needed
    before ArduCopter GUIDED acts on velocity setpoints); the LPs take over above it."""
    signing: SigningSpec | None = None
    """MAVLink 2 signing: showctl signs every frame and refuses unsigned ones. Without it anyone
    who reaches a vehicle's link can command it (preflight says so)."""
    io: Literal["process", "thread"] = "process"
    """Where the links live: ``process`` (default) — a child process owns the sockets, the parser
    and the trackers (:mod:`showctl.fleet.mavlink_process`; parsing 3,000 messages/s from 50
    vehicles stays off the control loop's interpreter lock); ``thread`` — threads of the control
    process (fewer processes; fine for a few vehicles)."""
    drones: tuple[DroneLink, ...] = Field(min_length=1)
    """The vehicles, in fleet order."""

    def signing_secret(self, base_dir: Path | None = None) -> bytes | None:
        """The fleet secret (read from ``signing.secret_file``), or None without signing."""
        if self.signing is None:
            return None
        from showctl.fleet.signing import load_fleet_secret

        p = Path(self.signing.secret_file)
        if base_dir is not None and not p.is_absolute():
            p = base_dir / p
        return load_fleet_secret(p)

    @model_validator(mode="after")
    def _unique(self) -> FleetFile:
        for attr in ("name", "system_id", "connection"):
            seen: set[object] = set()
            for d in self.drones:
                value = getattr(d, attr)
                if value in seen:
                    raise ValueError(f"two drones have the same {attr} {value!r}")
                seen.add(value)
        return self

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.drones)


def load_fleet_file(path: str | Path) -> FleetFile:
    """Read and validate FLEET.yaml; check every profile exists and agrees on the command mode.

    Raises:
        ConfigError: unreadable file, bad YAML, unknown or invalid fields (with the field path).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read fleet file {p}: {exc}",
                          hint="pass --fleet PATH to an existing FLEET.yaml") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    return parse_fleet(data, source=str(p), base_dir=p.parent)


def parse_fleet(data: object, source: str = "<fleet>", base_dir: Path | None = None) -> FleetFile:
    """Validate an already-parsed FLEET mapping (see :func:`load_fleet_file`)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a fleet file must be a mapping with a `drones:` list",
                          hint="see docs/mavlink.md for the FLEET.yaml format")
    try:
        fleet = FleetFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        raise ConfigError(
            f"{source}: {loc}: {err['msg']}",
            hint="fields per drone: " + ", ".join(DroneLink.model_fields)
            + "; see docs/mavlink.md",
        ) from None
    for d in fleet.drones:
        prof = resolve_profile(d, base_dir, source)
        if prof.command_mode != d.command_mode:
            raise ConfigError(
                f"{source}: drone {d.name}: command_mode {d.command_mode} but profile "
                f"{prof.name!r} is a {prof.command_mode} profile",
                hint="use a profile of the same command mode (e.g. generic_velocity for velocity)")
    return fleet


def resolve_profile(drone: DroneLink, base_dir: Path | None = None,
                    source: str = "<fleet>") -> PlatformProfile:
    """The drone's :class:`PlatformProfile` (a name, or a path relative to the fleet file)."""
    key = drone.profile
    if base_dir is not None and key.endswith((".yaml", ".yml")) and not Path(key).is_absolute():
        key = str(base_dir / key)
    try:
        return load_profile(key)
    except ConfigError as exc:
        raise ConfigError(f"{source}: drone {drone.name}: {exc.message}", hint=exc.hint) from None
