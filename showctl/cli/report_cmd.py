"""``showctl report LOG.mcap [LOG2.mcap] [--html FILE] [--json]``: the post-show report."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from showctl.cli import app, fail
from showctl.errors import LogError, ShowctlError


@app.command("report")
def report(
    logs: Annotated[list[Path], typer.Argument(help="A flight log (.mcap); give two to compare them (A then B).",
                                               show_default=False)],
    html: Annotated[Path | None, typer.Option("--html", help="Write one self-contained HTML page here.")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing --html file (never a log).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the analysis as JSON (for machines) instead of tables.")] = False,
    strict: Annotated[bool, typer.Option("--strict", help="Exit with code 1 when a run's verdict is not clear.")] = False,
    agents: Annotated[Path | None, typer.Option(
        "--agents", help="A distributed flight's agents' logs are here (default: the folder the conductor's "
                         "log names, LOG-agents beside it).", show_default=False)] = None,
    conductor_only: Annotated[bool, typer.Option(
        "--conductor-only", help="Read a distributed flight's conductor log alone, without its agents' logs.")] = False,
) -> None:
    """Did anyone come close, where did the controller step in, did localization drop, was the
    solver on time? Reads a flight log written by `showctl simulate` or `showctl fly`.

    Verdicts: clear, violated, incomplete (a cut, damaged or gapped log: the missing time ranges
    are named), no data. --strict exits 1 unless every verdict is clear; an unreadable file or a
    refused output exits 2.

    A `fly --distributed` conductor's log is read with its agents' own logs as one flight: each
    drone's rows from its own log, its landing included when the conductor died first."""
    from rich.console import Console

    from showctl.flightlog import read_flight
    from showctl.report import analyze, compare

    from showctl.outputs import plan_output

    try:
        if not 1 <= len(logs) <= 2:
            raise LogError(f"give one or two flight logs, not {len(logs)}",
                           hint="`showctl report RUN.mcap` or `showctl report REHEARSAL.mcap SHOW.mcap`")
        # checked before reading: the page may never replace a log (issue 20: `--html x.mcap`
        # replaced the flight log with HTML)
        page = plan_output(html, inputs=logs, overwrite=overwrite) if html is not None else None
        runs = [analyze(read_flight(p, agents, with_agents=not conductor_only)) for p in logs]
        comparison = compare(runs[0], runs[1]) if len(runs) == 2 else None
        if page is not None:
            from showctl.report.html import render_html

            html = page.write(render_html(runs, comparison))
    except ShowctlError as exc:
        raise fail(exc) from None

    if as_json:
        out = runs[0].to_json_dict() if comparison is None else {
            "a": runs[0].to_json_dict(), "b": runs[1].to_json_dict(), "comparison": comparison.to_json_dict()}
        if html is not None:
            out["html"] = str(html)
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
    else:
        from showctl.report.terminal import natural_width, render_comparison, render_run
        from showctl.ui.text import text

        console = Console()
        pages = [render_run(r) for r in runs] + ([render_comparison(comparison)] if comparison is not None else [])
        if not console.is_terminal:  # a file or a pipe: whole lines, every number in full
            console = Console(width=natural_width(console, pages))
        for tag, page in zip(("run A", "run B", "comparison") if comparison else ("",), pages):
            if tag:
                console.rule(tag)
            console.print(page)
        if html is not None:
            console.print(text(f"HTML report written to {html}"))  # a user's path, shown as written
    if strict and not all(r.is_clear for r in runs):  # incomplete, violated and no data all fail
        raise typer.Exit(1)
