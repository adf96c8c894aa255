"""``showctl fleet``: a real fleet's MAVLink 2 signing — make the fleet secret, provision the keys."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from showctl.cli import app, fail
from showctl.errors import ConfigError, ShowctlError
from showctl.ui.text import text

fleet_app = typer.Typer(help="A MAVLink fleet's signing keys (FLEET.yaml `signing:`).", no_args_is_help=True)
app.add_typer(fleet_app, name="fleet")


@fleet_app.command("secret")
def secret(path: Path = typer.Argument(..., help="Where to write the new fleet secret (never overwritten).")) -> None:
    """Make a fleet secret: 32 random bytes as hex, mode 0600. Each vehicle's key is derived from it
    and its system id; name it in FLEET.yaml as ``signing: {secret_file: PATH}``."""
    from showctl.fleet.signing import make_fleet_secret

    try:
        p = make_fleet_secret(path)
    except ShowctlError as exc:
        raise fail(exc) from None
    Console().print(text(f"fleet secret written to {p} (mode 600); keep it off the show network"))


@fleet_app.command("sign")
def sign(fleet_path: Path = typer.Argument(..., metavar="FLEET.yaml"),
         timeout_s: float = typer.Option(10.0, "--timeout", help="Per vehicle: wait for its heartbeat and its signed one, s.")) -> None:
    """Provision every vehicle of FLEET.yaml with its signing key, over its ``setup_connection``
    (its first serial port, SERIAL0: USB), and check that it then signs its heartbeats. The key
    travels in the clear: do it on the bench, never over the show network."""
    from showctl.fleet.fleet_file import load_fleet_file
    from showctl.fleet.signing import provision, vehicle_key

    console = Console()
    try:
        spec = load_fleet_file(fleet_path)
        secret_ = spec.signing_secret(fleet_path.parent)
        if secret_ is None:
            raise ConfigError(f"{fleet_path} has no `signing:` section",
                              hint="make a secret with `showctl fleet secret PATH` and add `signing: {secret_file: PATH}`")
        missing = [d.name for d in spec.drones if d.setup_connection is None]
        if missing:
            raise ConfigError(f"{fleet_path}: no setup_connection for {', '.join(missing)}",
                              hint="each drone needs the link to its first serial port (SERIAL0) to take a key")
        for d in spec.drones:
            provision(d.setup_connection, d.system_id, vehicle_key(secret_, d.system_id), timeout_s)
            console.print(text(f"  {d.name}: system {d.system_id} signs with its key"))
    except ShowctlError as exc:
        raise fail(exc) from None
    console.print(f"{len(spec.drones)} vehicles provisioned; fly them on a link other than SERIAL0", highlight=False,
                  markup=False)
