"""Boot ArduCopter SITL instances (the real firmware on a simulated airframe) for a show.

Each instance runs in its own working directory (it writes ``eeprom.bin``, logs and terrain files
there) with its own MAVLink system id, at its own home (latitude, longitude, altitude AMSL,
heading). Every serial port is a UDP client to loopback, so nothing listens on a public address
and nothing waits for a client before the firmware starts:

- SERIAL1 → ``127.0.0.1:<gcs port>``: the link showctl flies on (``udpin:`` in FLEET.yaml);
- SERIAL0 → a loopback port this launcher holds (bound, never read): the firmware's privileged
  first link (it accepts unsigned frames even with signing set up), kept away from the flying link;
- SERIAL2 → ``127.0.0.1:<aux port>``: a second ground station's link (:attr:`SitlInstance.aux_connection`:
  tests play the pilot who takes a vehicle over, and read the vehicles' own state after a flight);
- the RC input port is the one socket SITL binds on every address (UDP, for RC overrides); it is a
  free port per instance.

Instances are stopped by their process id (SIGTERM, then SIGKILL), never by name.
"""

from __future__ import annotations

import contextlib

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from showctl.errors import ConfigError, FleetError
from showctl.fleet.origin import ShowOrigin

SITL_ENV = "ARDUPILOT_SITL"
"""Environment variable naming the arducopter SITL binary."""

SHOW_SAFE_PARAMS: dict[str, float] = {
    "FS_GCS_ENABLE": 5.0,
}
"""What ``sitl up`` sets beyond the firmware's defaults: a lost ground link lands in place
(ArduCopter 4.7: FS_GCS_ENABLE 5 = always land; the default 0 leaves the failsafe off and fly's
preflight refuses it)."""


def find_sitl_binary(explicit: str | os.PathLike | None = None) -> Path | None:
    """The SITL binary: ``explicit``, else ``$ARDUPILOT_SITL``, else ``../shared/sitl/arducopter``
    beside the repository (or the working directory). None when there is none."""
    cands: list[Path] = []
    if explicit:
        cands.append(Path(explicit))
    env = os.environ.get(SITL_ENV)
    if env:
        cands.append(Path(env))
    repo = Path(__file__).resolve().parents[2]
    cands += [repo.parent / "shared" / "sitl" / "arducopter", Path.cwd().parent / "shared" / "sitl" / "arducopter"]
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK):
            return c.resolve()
    return None


def _defaults_beside(binary: Path) -> list[Path]:
    parm = binary.parent / "copter-defaults.parm"
    return [parm] if parm.is_file() else []


def _udp_socket(host: str = "127.0.0.1", port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, port))
    return s


def _clear_signing(setup_connection: str, system_id: int, timeout_s: float) -> None:
    """SETUP_SIGNING with an all-zero key and timestamp over SERIAL0: the vehicle signs no more."""
    import os

    from pymavlink import mavutil

    os.environ.setdefault("MAVLINK20", "1")
    conn = mavutil.mavlink_connection(setup_connection, source_system=250, source_component=190)
    try:
        if conn.wait_heartbeat(timeout=timeout_s) is None:
            raise FleetError(f"system {system_id}: no heartbeat on {setup_connection}")
        conn.mav.setup_signing_send(int(system_id), 0, bytes(32), 0)
    finally:
        conn.close()


def _free_udp_port(host: str) -> int:
    s = _udp_socket(host)
    try:
        return int(s.getsockname()[1])
    finally:
        s.close()


@dataclass
class SitlInstance:
    """One ArduCopter SITL process.

    Args:
        binary: the arducopter SITL binary.
        workdir: its working directory (made; wiped of ``eeprom.bin`` for a clean boot).
        system_id: MAV_SYSID.
        home: (latitude_deg, longitude_deg, altitude_m AMSL, heading_deg).
        params: parameters set at boot (a defaults file of its own, after the firmware's).
        speedup: SIM_SPEEDUP (1 = real time; showctl flies in real time).
    """

    binary: Path
    workdir: Path
    system_id: int
    home: tuple[float, float, float, float]
    params: Mapping[str, float] = field(default_factory=dict)
    speedup: float = 1.0
    defaults: Sequence[Path] | None = None
    gcs_port: int = 0
    aux_port: int = 0
    setup_port: int = 0
    proc: subprocess.Popen | None = None
    _held: list[socket.socket] = field(default_factory=list)

    @property
    def connection(self) -> str:
        """The pymavlink connection string showctl flies on (SERIAL1)."""
        return f"udpin:127.0.0.1:{self.gcs_port}"

    @property
    def aux_connection(self) -> str:
        """A second link to the vehicle (SERIAL2), for another ground station."""
        return f"udpin:127.0.0.1:{self.aux_port}"

    @property
    def setup_connection(self) -> str:
        """The vehicle's first serial port (SERIAL0), the trusted link keys are provisioned on
        (held by this launcher between uses: see :meth:`provision_signing`)."""
        return f"udpin:127.0.0.1:{self.setup_port}"

    @contextlib.contextmanager
    def setup_link(self) -> Iterator[str]:
        """SERIAL0 free for the caller: yields its pymavlink connection string; the launcher holds
        the port again afterwards."""
        self._release()
        try:
            yield self.setup_connection
        finally:
            self._held = [_udp_socket(port=self.setup_port)]

    def provision_signing(self, key: bytes | None, timeout_s: float = 10.0) -> None:
        """Give the vehicle its MAVLink signing key over SERIAL0 (``None``: an all-zero key and
        timestamp, which turns its signing off again)."""
        from showctl.fleet import signing

        with self.setup_link() as link:
            if key is None:
                _clear_signing(link, self.system_id, timeout_s)
            else:
                signing.provision(link, self.system_id, key, timeout_s)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def log_path(self) -> Path:
        return self.workdir / "sitl.log"

    def start(self) -> SitlInstance:
        """Start the process (returns at once; the estimator needs ~30–40 s to use GPS)."""
        if self.proc is not None:
            return self
        self.workdir.mkdir(parents=True, exist_ok=True)
        (self.workdir / "eeprom.bin").unlink(missing_ok=True)
        parm = self.workdir / "showctl.parm"
        parm.write_text("".join(f"{k} {float(v):g}\n" for k, v in sorted(self.params.items())), encoding="ascii")
        defaults = list(_defaults_beside(self.binary) if self.defaults is None else self.defaults) + [parm]
        s0 = _udp_socket(port=self.setup_port)
        self._held = [s0]
        self.setup_port = s0.getsockname()[1]
        if not self.gcs_port:
            self.gcs_port = _free_udp_port("127.0.0.1")
        if not self.aux_port:
            self.aux_port = _free_udp_port("127.0.0.1")
        rc_port = _free_udp_port("0.0.0.0")
        lat, lon, alt, hdg = self.home
        cmd = [str(self.binary), "--model", "+", "--speedup", f"{self.speedup:g}",
               "--defaults", ",".join(str(p) for p in defaults), "--sysid", str(int(self.system_id)),
               "--home", f"{lat:.9f},{lon:.9f},{alt:.3f},{hdg:.2f}",
               "--serial0", f"udpclient:127.0.0.1:{self.setup_port}",
               "--serial1", f"udpclient:127.0.0.1:{self.gcs_port}",
               "--serial2", f"udpclient:127.0.0.1:{self.aux_port}",
               "--rc-in-port", str(rc_port)]
        log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(cmd, cwd=self.workdir, stdout=log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:
            self._release()
            raise FleetError(f"cannot start SITL {self.binary}: {exc}") from None
        finally:
            log.close()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 3.0) -> None:
        """SIGTERM by process id, SIGKILL after ``timeout_s``; release the held ports."""
        p = self.proc
        if p is not None and p.poll() is None:
            try:
                os.kill(p.pid, signal.SIGTERM)
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=timeout_s)
            except ProcessLookupError:
                pass
        self._release()

    def _release(self) -> None:
        for s in self._held:
            s.close()
        self._held = []

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class SitlFleet:
    """N SITL instances for a show, booted together, and the FLEET.yaml that flies them.

    Args:
        origin: the show origin (FLEET.yaml's ``origin``).
        homes_show_m: (N, 3) each vehicle's home in the show frame (the show's homes).
        names: the drones' names (the show's).
        heading_deg: the vehicles' initial compass heading (all the same).
        params: parameters for every instance (``SHOW_SAFE_PARAMS`` by default).
        root: parent of the instances' working directories (default: a new temporary directory,
            removed on :meth:`stop`).
    """

    origin: ShowOrigin
    homes_show_m: Sequence[Sequence[float]]
    names: Sequence[str]
    binary: Path | None = None
    heading_deg: float = 0.0
    params: Mapping[str, float] | None = None
    root: Path | None = None
    speedup: float = 1.0
    first_system_id: int = 1
    instances: list[SitlInstance] = field(default_factory=list)
    _own_root: bool = False

    def start(self) -> SitlFleet:
        """Start every instance (in parallel: they boot on their own)."""
        binary = self.binary or find_sitl_binary()
        if binary is None:
            raise ConfigError("no ArduCopter SITL binary found",
                              hint=f"set ${SITL_ENV} to an arducopter SITL build (see ../shared/sitl/README.md)")
        self.binary = binary
        if len(self.homes_show_m) != len(self.names):
            raise ConfigError(f"{len(self.names)} names for {len(self.homes_show_m)} homes")
        if self.root is None:
            self.root = Path(tempfile.mkdtemp(prefix="showctl-sitl-"))
            self._own_root = True
        params = dict(SHOW_SAFE_PARAMS if self.params is None else self.params)
        try:
            for i, (name, home) in enumerate(zip(self.names, self.homes_show_m)):
                lat, lon, alt = self.origin.geodetic(home)
                inst = SitlInstance(binary, self.root / f"{i:02d}-{name}", self.first_system_id + i,
                                    (lat, lon, alt, self.heading_deg), params, self.speedup)
                self.instances.append(inst.start())
        except BaseException:
            self.stop()
            raise
        return self

    def check_running(self, settle_s: float = 1.0) -> None:
        """Raise FleetError naming any instance that exited (with its log's tail)."""
        deadline = time.monotonic() + settle_s
        while time.monotonic() < deadline:
            dead = [i for i in self.instances if not i.alive()]
            if dead:
                d = dead[0]
                raise FleetError(f"SITL instance {d.workdir.name} exited (code {d.proc.returncode if d.proc else '?'})",
                                 hint=d.log_tail())
            time.sleep(0.05)

    def fleet_dict(self, command_mode: str = "velocity", profile: str = "sitl-copter",
                   connect_timeout_s: float = 90.0, extra: Mapping | None = None) -> dict:
        """FLEET.yaml contents for these instances (origin, one drone per instance; ``extra``
        top-level fields such as ``signing``)."""
        return {
            "backend": "mavlink",
            "connect_timeout_s": connect_timeout_s,
            "origin": self.origin.model_dump(),
            **dict(extra or {}),
            "drones": [{"name": n, "connection": inst.connection, "system_id": inst.system_id,
                        "command_mode": command_mode, "profile": profile}
                       for n, inst in zip(self.names, self.instances)],
        }

    def write_fleet_file(self, path: str | os.PathLike, **kw) -> Path:
        p = Path(path)
        p.write_text("# written by showctl sitl up: ArduCopter SITL instances on loopback\n"
                     + yaml.safe_dump(self.fleet_dict(**kw), sort_keys=False), encoding="utf-8")
        return p

    def stop(self) -> None:
        """Stop every instance by its process id; remove the temporary root it made."""
        for inst in self.instances:
            inst.stop()
        if self._own_root and self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> SitlFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
