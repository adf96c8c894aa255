"""``showctl sitl up``: boot ArduCopter SITL vehicles at a show's homes and write their FLEET.yaml."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer
from rich.console import Console

from showctl.cli import app, fail
from showctl.errors import ConfigError, ShowctlError
from showctl.ui.text import text

sitl_app = typer.Typer(help="Real ArduCopter firmware (SITL) to fly shows against.", no_args_is_help=True)
app.add_typer(sitl_app, name="sitl")


def parse_params(items: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` items → {NAME: VALUE} (ConfigError on a malformed item)."""
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {item!r} is not NAME=VALUE", hint="e.g. --param FS_GCS_ENABLE=5") from None
    return out


@sitl_app.command("up")
def up(
    show_path: Path = typer.Argument(..., metavar="SHOW", help="The show whose homes the vehicles boot at."),
    fleet_out: Path = typer.Option(Path("FLEET.yaml"), "--fleet-out", help="FLEET.yaml to write (refused if it exists)."),
    latitude: float = typer.Option(-35.363261, "--lat", help="Show origin latitude, degrees."),
    longitude: float = typer.Option(149.165230, "--lon", help="Show origin longitude, degrees."),
    altitude: float = typer.Option(584.0, "--alt", help="Show origin altitude AMSL, m."),
    heading: float = typer.Option(0.0, "--heading", help="Compass heading of the show's +y axis, degrees."),
    command_mode: str = typer.Option("velocity", "--mode", help="velocity (GUIDED) or attitude (GUIDED_NOGPS)."),
    param: list[str] = typer.Option(None, "--param", help="NAME=VALUE set at boot (repeatable; FS_GCS_ENABLE=5 by default)."),
    binary: Path = typer.Option(None, "--binary", help="arducopter SITL binary (default $ARDUPILOT_SITL or ../shared/sitl/)."),
    workdir: Path = typer.Option(None, "--workdir", help="Parent of the instances' directories (default a new temporary one)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --fleet-out."),
    signing_secret: Path = typer.Option(None, "--signing-secret", help="MAVLink 2 signing: provision every vehicle "
                                        "(over SERIAL0) with its key from this fleet secret (made if missing)."),
) -> None:
    """Boot one ArduCopter SITL instance per drone of SHOW, at its home, each with its own MAV_SYSID,
    every serial port on loopback; write FLEET.yaml (show origin included) and run until Ctrl-C.
    Then, in another terminal: ``showctl fly SHOW --fleet FLEET.yaml``."""
    from showctl.choreo import load_show
    from showctl.fleet.origin import ShowOrigin
    from showctl.sitl import SitlFleet
    from showctl.sitl.launcher import SHOW_SAFE_PARAMS

    console = Console()
    try:
        if command_mode not in ("velocity", "attitude"):
            raise ConfigError(f"--mode {command_mode!r}: velocity or attitude")
        if fleet_out.exists() and not overwrite:
            raise ConfigError(f"{fleet_out} exists", hint="pass --overwrite or another --fleet-out")
        show = load_show(show_path)
        origin = ShowOrigin(latitude_deg=latitude, longitude_deg=longitude, altitude_m=altitude, heading_deg=heading)
        params = {**SHOW_SAFE_PARAMS, **parse_params(param)}
        sitl = SitlFleet(origin, show.homes_m.tolist(), list(show.drone_names), binary=binary,
                         heading_deg=heading, params=params, root=workdir)
        sitl.start()
        try:
            sitl.check_running(1.5)
            profile = "sitl-copter" if command_mode == "velocity" else "bebop2"
            extra = {}
            if signing_secret is not None:
                from showctl.fleet.signing import load_fleet_secret, make_fleet_secret, vehicle_key

                if not signing_secret.exists():
                    make_fleet_secret(signing_secret)
                secret = load_fleet_secret(signing_secret)
                for inst in sitl.instances:
                    inst.provision_signing(vehicle_key(secret, inst.system_id))
                extra["signing"] = {"secret_file": str(signing_secret.resolve())}
            sitl.write_fleet_file(fleet_out, command_mode=command_mode, profile=profile, extra=extra)
        except BaseException:
            sitl.stop()
            raise
    except ShowctlError as exc:
        raise fail(exc) from None
    for name, inst in zip(show.drone_names, sitl.instances):
        console.print(text(f"  {name}: pid {inst.pid}, MAV_SYSID {inst.system_id}, {inst.connection}, {inst.workdir}"))
    console.print(text(f"{len(sitl.instances)} vehicles booting (their estimators need 30-40 s); fleet file {fleet_out}. "
                       "Ctrl-C stops them."))
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            dead = [i for i in sitl.instances if not i.alive()]
            if dead:
                console.print(text(f"SITL {dead[0].workdir.name} exited:\n{dead[0].log_tail()}", newlines=True))
                break
    finally:
        sitl.stop()
        console.print("stopped every SITL instance")
