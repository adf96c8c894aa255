"""``showctl bench safety``: conflict scenarios, the paper's controller vs showctl's vs ORCA."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from showctl.cli import bench_app


@bench_app.command("safety")
def bench_safety(
    scenario: list[str] = typer.Option(None, "--scenario", "-s", help="Scenario names (default: all)."),
    faults: str = typer.Option("lab", help="Sensor/fault preset."),
    seed: int = typer.Option(0),
    orca: bool = typer.Option(True, "--orca/--no-orca", help="Also fly ORCA (pyrvo, 2-D) where installed."),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Fly the conflict scenarios (d_safe 1 m, hard minimum 0.8 m) with the paper's controller,
    showctl's default and ORCA: minimum separation, hard-limit violations, share arrived within
    2x the nominal time, mean arrival, path length, peak speed, tracking error."""
    from showctl.bench.safety import run_safety
    from showctl.scenarios.library import safety_scenarios

    scs = safety_scenarios()
    if scenario:
        scs = [s for s in scs if s.name in set(scenario)]
    total = len(scs) * (3 if orca else 2)
    with Progress(console=Console(stderr=True), transient=True, disable=as_json) as progress:
        task = progress.add_task("flying scenarios", total=total)
        rows = run_safety(scs, faults=faults, seed=seed, with_orca=orca, progress=lambda: progress.advance(task))
    if as_json:
        print(json.dumps({"faults": faults, "seed": seed, "rows": [r.as_dict() for r in rows]}, indent=2))
        return
    t = Table(title=f"closed-loop safety, faults {faults} (d_safe 1 m, hard minimum 0.8 m)")
    for c in ("scenario", "controller", "min sep m", "hard viol.", "arrived ≤2×", "mean arrival s", "path m",
              "peak m/s", "tracking RMS/max m"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r.scenario, r.controller, f"{r.min_separation_m:.2f}", str(r.hard_violations), f"{r.arrived_share:.0%}",
                  f"{r.mean_arrival_s:.1f}", f"{r.path_length_m:.1f}", f"{r.peak_speed_mps:.2f}",
                  f"{r.tracking_rms_m:.2f}/{r.tracking_max_m:.2f}")
    Console().print(t)
