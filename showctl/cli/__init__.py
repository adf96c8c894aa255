"""The ``showctl`` command line: a thin shell over the pure core.

Each command lives in its own module here and registers itself on :data:`app`. This module maps
typed errors to messages and exit codes: a :class:`~showctl.errors.ShowctlError` prints its
message and hint (no traceback) and exits with its ``exit_code`` (2 for bad input).
"""

from __future__ import annotations

import sys

import typer
from rich.console import Console
from rich.text import Text

from showctl.errors import ShowctlError

app = typer.Typer(
    name="showctl",
    help="Compile, validate, rehearse and fly choreographed drone shows "
    "(one linear-programming controller per drone, after Dancing UAVs, ICUAS 2017).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks: medians and ratios measured in one process.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")

err_console = Console(stderr=True)


def fail(exc: ShowctlError) -> typer.Exit:
    """Print a typed error the way a crew should see it and return the Exit to raise."""
    # the message is shown as written: a name with "[/]" in it is not rich markup, and its
    # control characters (a newline too) are written visibly (showctl.ui.text); the hint on its own line
    from showctl.ui.text import text

    body, hint = str(exc), getattr(exc, "hint", None)
    tail = f"\n  hint: {hint}" if hint else ""
    if tail and body.endswith(tail):
        body = body[: -len(tail)]
    else:
        tail = ""
    msg = Text.assemble(("error:", "bold red"), " ", text(f"{exc.__class__.__name__}: {body}"))
    err_console.print(msg.append("\n  hint: ").append_text(text(hint)) if tail else msg)
    return typer.Exit(exc.exit_code)


def _register() -> None:
    # Imported for their side effect of registering commands; kept lazy in each module.
    for optional in ("bench_lp", "bench_swarm", "bench_safety", "compile_cmd", "simulate_cmd", "validate_cmd", "report_cmd", "fly_cmd", "experiment_cmd", "virtual_cmd", "sitl_cmd", "fleet_cmd", "keys_cmd", "bench_security"):
        try:
            __import__(f"showctl.cli.{optional}")
        except ModuleNotFoundError as exc:
            if exc.name != f"showctl.cli.{optional}":
                raise


_register()


def main() -> None:
    """Console entry point."""
    try:
        app()
    except ShowctlError as exc:  # raised outside a command's own handler
        raise SystemExit(fail(exc).exit_code) from None
    except KeyboardInterrupt:
        sys.exit(130)
