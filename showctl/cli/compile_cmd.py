"""``showctl schema`` and ``showctl compile``: the language's JSON Schema and the compiler."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from showctl.cli import app, bench_app, fail
from showctl.errors import ShowctlError


@app.command()
def schema() -> None:
    """Print the JSON Schema of the show language (for editor completion and checking)."""
    from showctl.dsl import ShowSpec

    data = ShowSpec.model_json_schema()
    data["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    data["title"] = "showctl show"
    typer.echo(json.dumps(data, indent=2))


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


def _export(show, kind: str, plan) -> list[Path]:  # type: ignore[no-untyped-def]
    """Write the export planned by :func:`_plan_export`; the files written."""
    if kind == "skyc":
        from showctl.formats.skyc import skyc_bytes

        return [plan.write(skyc_bytes(show))]
    from showctl.formats.crazyswarm import write_crazyswarm

    with plan.staging() as tmp:
        return plan.publish_dir(write_crazyswarm(show, tmp))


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
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON"),
) -> None:
    """Compile a show and print its summary (drones, duration, peak speed, acceleration, tilt).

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
        if out_plan is not None:
            written.append(out_plan.write(compiled.to_bytes()))
        if export_plan is not None:
            try:
                written.extend(_export(compiled, export, export_plan))
            except ModuleNotFoundError as exc:
                raise ShowctlError(f"the {export} exporter is not available ({exc.name})",
                                   hint="install showctl completely (showctl.formats)") from None
    except ShowctlError as exc:
        raise fail(exc) from None
    except OSError as exc:
        raise fail(ShowctlError(f"cannot write output: {exc}")) from None
    if as_json:
        data = {"name": compiled.name, **metrics.to_dict(), "warnings": list(compiled.warnings),
                "written": [str(p) for p in written]}
        typer.echo(json.dumps(data, indent=2))
        return
    render_summary(compiled, metrics, written)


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
        console.print(f"[yellow]warning:[/] {w}", highlight=False)
    for f in written:
        console.print(f"wrote {f}", highlight=False)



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
