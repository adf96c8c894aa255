"""``showctl schema`` and ``showctl compile``: the language's JSON Schema and the compiler."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.text import Text

from showctl.ui.text import Table, text

from showctl.cli import app, bench_app, fail
from showctl.errors import ShowctlError


@app.command()
def schema(
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Write the schema to this file (refused if it "
                                       "exists, unless --overwrite) instead of printing it"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace --out if it exists"),
) -> None:
    """Print the JSON Schema of the show language (for editor completion and checking).

    It is generated from the models the compiler loads shows with, and shipped as
    showctl/data/show.schema.json; point a show at it with a first line
    `# yaml-language-server: $schema=PATH` (the sample shows do).
    """
    from showctl.dsl.schema import schema_text
    from showctl.outputs import OutputError, plan_output

    if out is None:
        typer.echo(schema_text(), nl=False)
        return
    try:
        written = plan_output(out, overwrite=overwrite).write(schema_text())
    except (OutputError, ShowctlError) as exc:
        raise fail(exc) from None
    typer.echo(f"wrote {written}")


def _profile_file(profile: str | None) -> Path | None:
    """A ``--profile`` that names a file (an input of the command), else None."""
    if profile is None:
        return None
    path = Path(profile)
    return path if path.suffix.lower() in (".yaml", ".yml") else None


def _plan_export(kind: str, target: Optional[Path], show_path: Path, inputs: list[Path | None],
                 overwrite: bool):  # type: ignore[no-untyped-def]
    """Where ``--export`` writes: ``--export-out``, else ``SHOW.skyc`` / ``SHOW_crazyswarm/``
    beside the show (a default name: a free one is taken when that exists)."""
    from showctl.outputs import plan_output

    if kind == "skyc":
        return plan_output(target, show_path.with_suffix(".skyc"), inputs=inputs, overwrite=overwrite)
    return plan_output(target, show_path.with_name(show_path.stem + "_crazyswarm"), inputs=inputs,
                       overwrite=overwrite, kind="dir")


def _export(show, kind: str, plan, options: dict) -> tuple[list[Path], dict]:  # type: ignore[no-untyped-def]
    """Write the export planned by :func:`_plan_export`; the files written and the export's figures."""
    if kind == "skyc":
        from showctl.formats.origin import STAGE_FRAME, resolve_time_origin
        from showctl.formats.skyc import skyc_bytes

        origin = resolve_time_origin(show, options.get("time_origin"))
        figures = {"format": "skyc", "time_origin": origin.describe(), "frame": STAGE_FRAME,
                   "segment_times": "whole milliseconds"}
        return [plan.write(skyc_bytes(show, time_origin=origin))], figures
    from showctl.formats.crazyswarm import crazyswarm_export, write_crazyswarm

    export = crazyswarm_export(show, **options)
    with plan.staging() as tmp:
        return plan.publish_dir(write_crazyswarm(show, tmp, export=export)), export.summary()


@app.command("compile")
def compile_(
    show: Path = typer.Argument(..., help="Show file: .yaml choreography, .showc or Skybrush .skyc"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Write the compiled show (.showc) here"),
    export: Optional[str] = typer.Option(None, "--export", help="Also export: skyc or crazyswarm"),
    export_out: Optional[Path] = typer.Option(None, "--export-out", help="Export file (skyc) or directory (crazyswarm); "
                                              "default SHOW.skyc or SHOW_crazyswarm/ beside the show (a free name)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace --out / --export-out files that exist "
                                   "(never the show itself)"),
    profile: Optional[str] = typer.Option(None, "--profile", help="Platform profile name or YAML path"),
    time_origin: Optional[str] = typer.Option(None, "--time-origin", help="The export's t = 0: music (the music's "
                                              "start, default), start (the first move) or a show time in seconds"),
    max_pieces: int = typer.Option(31, "--max-pieces", min=1, max=1_000_000, help="crazyswarm: pieces per drone "
                                   "(the Crazyflie's trajectory memory holds 31; more for other firmware)"),
    refit_tolerance: float = typer.Option(0.02, "--refit-tolerance", min=1e-4, max=1.0, help="crazyswarm: position "
                                          "tolerance (m) when a drone's pieces are refitted to fit --max-pieces"),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON"),
) -> None:
    """Compile a show and print its summary (drones, duration, peak speed, acceleration, tilt).

    Exports state their time origin and frame (.skyc: meta.showctl; crazyswarm: showctl-export.json).

    A Crazyswarm export fits --max-pieces per drone, refitted within --refit-tolerance and validated again.

    Outputs never replace an input; a named output that exists is refused without --overwrite.
    """
    from showctl.choreo import load_show
    from showctl.choreo.metrics import show_metrics
    from showctl.outputs import OutputError, plan_output

    if export is not None and export not in ("skyc", "crazyswarm"):
        raise fail(ShowctlError(f"unknown export format {export!r}", hint="use --export skyc or --export crazyswarm")) from None
    inputs: list[Path | None] = [show, _profile_file(profile)]
    try:
        # checked before compiling: a refused output costs nothing and destroys nothing
        out_plan = plan_output(out, inputs=inputs, overwrite=overwrite) if out is not None else None
        export_plan = _plan_export(export, export_out, show, inputs, overwrite) if export is not None else None
        if out_plan is not None and export_plan is not None and \
                out_plan.path.absolute() == export_plan.path.absolute():
            raise OutputError(f"--out and --export-out both name {out_plan.path}", hint="give them different names")
        compiled = load_show(show, profile=profile)
        metrics = show_metrics(compiled)
        written: list[Path] = []
        figures: dict | None = None
        if out_plan is not None:
            written.append(out_plan.write(compiled.to_bytes()))
        if export_plan is not None:
            options = {"time_origin": time_origin}
            if export == "crazyswarm":
                options.update(max_pieces=max_pieces, tolerance_m=refit_tolerance)
            try:
                files, figures = _export(compiled, export, export_plan, options)
                written.extend(files)
            except ModuleNotFoundError as exc:
                raise ShowctlError(f"the {export} exporter is not available ({exc.name})",
                                   hint="install showctl completely (showctl.formats)") from None
    except ShowctlError as exc:
        raise fail(exc) from None
    except OSError as exc:
        raise fail(ShowctlError(f"cannot write output: {exc}")) from None
    if as_json:
        data = {"name": compiled.name, **metrics.to_dict(), "warnings": list(compiled.warnings),
                "written": [str(p) for p in written], "export": figures}
        typer.echo(json.dumps(data, indent=2))
        return
    render_summary(compiled, metrics, written)
    if figures is not None:
        Console().print(export_line(figures), highlight=False)


def export_line(figures: dict) -> str:
    """One line saying what an export promises: time origin, frame, and for a refit its figures."""
    origin = figures["time_origin"]["description"]
    line = f"{figures['format']}: {origin}; stage frame (x audience-right, y upstage, z up)"
    if figures["format"] == "crazyswarm":
        pieces = f"{figures['pieces_min']}–{figures['pieces_max']} pieces per drone (limit {figures['max_pieces']})"
        if figures["refitted"]:
            line += (f"; refitted: {pieces}, max error {figures['max_position_error_m'] * 100:.2f} cm "
                     f"(tolerance {figures['tolerance_m'] * 100:g} cm), yaw {math.degrees(figures['max_yaw_error_rad']):.2f}°; "
                     f"refitted show validated {figures.get('refit_clearance', 'not')}")
        else:
            line += f"; compiled pieces copied exactly: {pieces}"
    return line


def render_summary(show, m, written: list[Path], console: Console | None = None) -> None:  # type: ignore[no-untyped-def]
    """Print the summary table, warnings and written files."""
    console = console or Console()
    p = show.profile
    t = Table(title=f"{show.name} ({show.origin})", show_header=True, header_style="bold")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_column("limit", justify="right")
    dur = f"{m.duration_s:.2f} s"
    if m.duration_bars is not None:
        dur += f" = {m.duration_bars:.2f} bars"
    t.add_row("drones", str(m.n_drones), "")
    t.add_row("duration", dur, "")
    t.add_row("peak horizontal speed", f"{m.peak_horizontal_speed_mps:.2f} m/s", f"{p.max_horizontal_speed_mps:g} m/s")
    t.add_row("peak climb / descent", f"{m.peak_climb_speed_mps:.2f} / {m.peak_descent_speed_mps:.2f} m/s",
              f"{p.max_climb_speed_mps:g} / {p.max_descent_speed_mps:g} m/s")
    if m.peak_horizontal_accel_mps2 is not None:
        t.add_row("peak horizontal accel", f"{m.peak_horizontal_accel_mps2:.2f} m/s²", f"{p.max_horizontal_accel_mps2:g} m/s²")
        t.add_row("peak vertical accel", f"{m.peak_vertical_accel_mps2:.2f} m/s²", "")
        t.add_row("peak tilt (eq. 20)", f"{math.degrees(m.peak_tilt_rad or 0.0):.1f}°", f"{math.degrees(p.max_tilt_rad):.1f}°")
    else:
        t.add_row("largest velocity jump", f"{m.max_velocity_jump_mps:.2f} m/s", "")
    t.add_row("peak yaw rate", f"{math.degrees(m.peak_yaw_rate_radps):.0f}°/s", f"{math.degrees(p.max_yaw_rate_radps):.0f}°/s")
    t.add_row("max altitude", f"{m.max_altitude_m:.2f} m", f"{show.stage.geofence.max_m[2]:g} m (fence)")
    t.add_row("d_safe / min separation", f"{show.stage.d_safe_m:.2f} / {show.stage.min_separation_m:.2f} m", "")
    console.print(t)
    for w in show.warnings:
        console.print(Text.assemble(("warning:", "yellow"), " ", text(w)))  # names in warnings: as written
    for f in written:
        console.print(text(f"wrote {f}"))



@bench_app.command("compile")
def bench_compile(
    show: Path = typer.Argument(Path("shows/swarm_500.yaml"), help="Show to compile"),
    repeat: int = typer.Option(3, "--repeat", "-n", min=1, max=100, help="Compilations to time"),
) -> None:
    """Median wall time of compiling a show (the 500-drone show must take <= 5 s)."""
    import statistics
    import time

    from showctl.choreo import compile_show

    times = []
    try:
        for _ in range(repeat):
            t0 = time.perf_counter()
            compiled = compile_show(show)
            times.append(time.perf_counter() - t0)
    except ShowctlError as exc:
        raise fail(exc) from None
    pieces = sum(t.n_pieces for t in compiled.trajectories.trajectories)
    typer.echo(
        f"compile {show}: {compiled.n_drones} drones, {pieces} pieces, "
        f"median {statistics.median(times):.3f} s (min {min(times):.3f} s, n={repeat})"
    )
