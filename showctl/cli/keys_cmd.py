"""``showctl keys make | check``: the key directory of a distributed show (``docs/security.md``)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from showctl.cli import app, fail
from showctl.errors import ConfigError, ShowctlError
from showctl.ui.text import text

keys_app = typer.Typer(help="Signing keys and TLS certificates for `fly --distributed` and `agent`.",
                       no_args_is_help=True)
app.add_typer(keys_app, name="keys")


def _names(show_path: Path | None, drones: str | None) -> list[str]:
    if (show_path is None) == (drones is None):
        raise ConfigError("give the drones: --show SHOW.yaml or --drones a,b,c (one of them)")
    if show_path is not None:
        from showctl.choreo import load_show

        return list(load_show(show_path).drone_names)
    return [d.strip() for d in str(drones).split(",") if d.strip()]


@keys_app.command("make")
def make(
    key_dir: Path = typer.Argument(..., metavar="DIR", help="The key directory to create (refused if it holds keys)."),
    show_path: Path = typer.Option(None, "--show", help="Make keys for this show's drones."),
    drones: str = typer.Option(None, "--drones", help="...or for these drone names, comma-separated."),
    san: list[str] = typer.Option(None, "--san", help="An address or host name the parties listen on (repeat); "
                                                      "127.0.0.1, ::1 and localhost are always in."),
    days: float = typer.Option(30.0, "--days", help="Certificate validity, days."),
    tls: bool = typer.Option(True, "--tls/--no-tls", help="Also make the show's CA and TLS certificates."),
) -> None:
    """Make the conductor's and every drone's Ed25519 signing key and TLS certificate.

    Private files are written with mode 0600 (directories 0700); DIR/public.json is the public
    bundle every party verifies with. Give each ground station public.json, ca.crt and its own
    drones/<name>/ only; keep ca.key offline.
    """
    from showctl.security.keyring import fingerprint, make_keyring

    console = Console()
    try:
        names = _names(show_path, drones)
        bundle = make_keyring(key_dir, names, list(san or []), days=days, tls=tls,
                              title=show_path.stem if show_path is not None else "")
    except ShowctlError as exc:
        raise fail(exc) from None
    console.print(text(f"keys for the conductor and {len(names)} drones in {key_dir} "
                       f"({'Ed25519 signing keys and TLS certificates' if tls else 'Ed25519 signing keys'}, "
                       f"private files 0600)"))
    console.print(text(f"  conductor  {fingerprint(bundle.conductor)}"))
    for n in names:
        console.print(text(f"  {n:<10} {fingerprint(bundle.drones[n])}"))
    console.print(text(f"fly with: showctl fly SHOW --distributed --key-dir {key_dir} --listen tls/HOST:PORT"))


@keys_app.command("check")
def check(
    key_dir: Path = typer.Argument(..., metavar="DIR", help="The key directory."),
    show_path: Path = typer.Option(None, "--show", help="Check keys for this show's drones."),
    drones: str = typer.Option(None, "--drones", help="...or for these drone names, comma-separated."),
    party: str = typer.Option("conductor", "--party", help="Whose private keys to load and check (conductor or a drone)."),
) -> None:
    """Check a key directory: the party's private files (0600, matching the bundle, certificate
    from the show's CA) and every drone's public key and certificate. Exit 0 fine, 1 findings."""
    from showctl.security.keyring import check_bundle, load_keyring

    console = Console()
    try:
        names = _names(show_path, drones)
        ring = load_keyring(key_dir, party)
    except ShowctlError as exc:
        raise fail(exc) from None
    findings = check_bundle(ring.bundle, names, tls=ring.has_tls)
    for f in findings:
        console.print(text(f"  error keys: {f}"))
    if findings:
        console.print(f"keys NOT fine: {len(findings)} findings", highlight=False)
        raise typer.Exit(1)
    console.print(text(f"keys fine: {party}'s private keys and {len(names)} drones' public keys"
                       f"{' and certificates' if ring.has_tls else ''}"))
