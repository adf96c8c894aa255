"""``showctl experiment``: the paper's experiments in simulation, as tables and PNG plots."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console

from showctl.cli import app, fail
from showctl.errors import ShowctlError
from showctl.ui.text import Table, joined, text

experiment_app = typer.Typer(help="The paper's experiments (Section V) in simulation.", no_args_is_help=True)
app.add_typer(experiment_app, name="experiment")


DEFAULT_OUT = Path("runs/experiments")
"""Default folder of the plots; when it already holds plots of the same names, the first free
``runs/experiments-N`` is used instead (a default name never replaces anything)."""


def _presets(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def _plan(out: Path | None, overwrite: bool):  # type: ignore[no-untyped-def]
    from showctl.outputs import plan_output

    try:
        return plan_output(out, DEFAULT_OUT, overwrite=overwrite, kind="dir")
    except ShowctlError as exc:
        raise fail(exc) from None


def _publish(plan, plot) -> list[Path]:  # type: ignore[no-untyped-def]
    """Draw the plots into a staging folder beside the target, then move them into place."""
    try:
        with plan.staging() as tmp:
            return plan.publish_dir(plot(tmp))
    except ShowctlError as exc:
        raise fail(exc) from None


@experiment_app.command("fig7")
def fig7(
    presets: str = typer.Option("paper,ideal", help="Sensor presets, comma-separated."),
    out: Path = typer.Option(None, help="Folder for the PNG plots (default runs/experiments, or a free "
                             "runs/experiments-N)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace plots of the same names in --out."),
    seed: int = typer.Option(0),
    duration: float = typer.Option(25.0, help="Seconds per run."),
    paper_controller: bool = typer.Option(False, "--paper-controller", help="Use late velocity estimates as they arrive (no prediction), as the paper's controller."),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Fig. 6/7: two drones 5 m apart fly to the same goal at 1, 2 and 3 m/s (d_safe 2 m), position
    level against velocity level (a_max 0.2), feed-forward off: distance over time and the worst
    violation."""
    from showctl.experiments.paper import FIG7_D_SAFE_M, rows_as_dicts, run_fig7
    from showctl.experiments.plots import plot_fig7

    plan = _plan(out, overwrite)
    rows, series = run_fig7(presets=_presets(presets), seed=seed, duration_s=duration,
                            predict_velocity=not paper_controller)
    paths = _publish(plan, lambda folder: plot_fig7(series, folder, FIG7_D_SAFE_M))
    if as_json:
        print(json.dumps({"rows": rows_as_dicts(rows), "plots": [str(p) for p in paths]}, indent=2))
        return
    t = Table(title="Fig. 7 — safe distance (d_safe 2 m), feed-forward off")
    for c in ("preset", "model", "speed m/s", "min distance m", "max violation m", "late peak-to-peak m"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r.preset, r.safety_model, f"{r.speed_mps:g}", f"{r.min_distance_m:.2f}", f"{r.max_violation_m:.2f}",
                  f"{r.late_peak_to_peak_m:.2f}")
    Console().print(t)
    Console().print(text("plots: " + joined(paths)))


@experiment_app.command("geofence")
def geofence(
    presets: str = typer.Option("paper,ideal", help="Sensor presets, comma-separated."),
    trials: int = typer.Option(10, min=1, help="Trials (seeds) per case."),
    out: Path = typer.Option(None, help="Folder for the PNG plots (default runs/experiments, or a free "
                             "runs/experiments-N)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace plots of the same names in --out."),
    seed: int = typer.Option(0),
    paper_controller: bool = typer.Option(False, "--paper-controller", help="Use late velocity estimates as they arrive (no prediction), as the paper's controller."),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Fig. 8–11: one drone flies at 3 m/s towards a goal 1 m beyond a geofence plane, a_max 0.2
    to 0.8; then a_max 0.2 at 1, 2, 3 m/s. Maximum violation over the trials."""
    from showctl.experiments.paper import rows_as_dicts, run_geofence
    from showctl.experiments.plots import plot_geofence

    plan = _plan(out, overwrite)
    rows, series = run_geofence(presets=_presets(presets), trials=trials, seed=seed,
                                predict_velocity=not paper_controller)
    paths = _publish(plan, lambda folder: plot_geofence(rows, series, folder))
    if as_json:
        print(json.dumps({"rows": rows_as_dicts(rows), "plots": [str(p) for p in paths]}, indent=2))
        return
    t = Table(title=f"Fig. 9–11 — geofence violation, {trials} trials each, feed-forward off")
    for c in ("preset", "a_max m/s²", "speed m/s", "median m", "min m", "max m"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r.preset, f"{r.a_max_mps2:g}", f"{r.speed_mps:g}", f"{r.violation_median_m:.2f}",
                  f"{r.violation_min_m:.2f}", f"{r.violation_max_m:.2f}")
    Console().print(t)
    Console().print(text("plots: " + joined(paths)))
