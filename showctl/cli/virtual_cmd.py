"""``showctl virtual-drones``: serve simulated MAVLink vehicles on loopback (a thin shell)."""

from __future__ import annotations

from pathlib import Path

import typer

from showctl.cli import app, fail
from showctl.errors import ShowctlError
from showctl.names import visible


@app.command("virtual-drones")
def virtual_drones(
    count: int = typer.Option(3, "--count", "-n", help="Number of drones."),
    port: int = typer.Option(14560, "--port", "-p", help="UDP port of drone 0; drone i listens on PORT+i."),
    faults: str = typer.Option("ideal", "--faults", help="Sensor/fault preset: ideal, lab, paper, stage, harsh, or a YAML file."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulation."),
    profile: str = typer.Option("bebop2", "--profile", help="Platform profile (its command mode is the drones')."),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on."),
    first_system_id: int = typer.Option(1, "--first-system-id", help="MAVLink system id of drone 0."),
    write_fleet: Path = typer.Option(None, "--write-fleet", help="Also write a FLEET.yaml that reaches these drones."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --write-fleet file."),
    duration: float = typer.Option(None, "--duration", help="Stop after this many seconds (default: until Ctrl-C)."),
) -> None:
    """Serve COUNT simulated drones speaking showctl's MAVLink subset, one UDP endpoint each.

    Point `showctl fly --fleet` at them with the FLEET.yaml from --write-fleet.
    """
    import threading

    from showctl.outputs import plan_output
    from showctl.virtual import VirtualDrones, fleet_yaml

    inputs = [Path(x) for x in (faults, profile) if Path(x).suffix.lower() in (".yaml", ".yml")]
    try:
        fleet_out = None if write_fleet is None else plan_output(write_fleet, inputs=inputs, overwrite=overwrite)
        server = VirtualDrones(count, port, profile=profile, faults=faults, seed=seed, host=host,
                               first_system_id=first_system_id)
    except ShowctlError as exc:
        raise fail(exc) from None
    mode = server.profile.command_mode
    if fleet_out is not None:
        try:
            fleet_out.write(fleet_yaml(count, port, mode, server.profile.name, first_system_id, host))
        except ShowctlError as exc:
            server.stop()
            raise fail(exc) from None
    typer.echo(visible(f"serving {count} virtual drones ({mode} mode, faults {faults}, seed {seed}) on "
                       f"udp {host}:{port}…{port + count - 1}, system ids {first_system_id}…"
                       f"{first_system_id + count - 1}"
                       + (f"; fleet file {write_fleet}" if write_fleet else "") + " — Ctrl-C to stop"))
    server.start()
    done = threading.Event()
    try:
        done.wait(duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    typer.echo("virtual drones stopped")
