"""``showctl bench lp``: the paper's Fig. 12 solver-time experiment."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from showctl.cli import bench_app, fail
from showctl.errors import ShowctlError


@bench_app.command("lp")
def bench_lp(
    n: int = typer.Option(1000, "--n", min=1, help="Random LPs per size."),
    sizes: str = typer.Option("5,50,500,5000", help="Comma-separated numbers of safe-distance constraints."),
    backend: list[str] = typer.Option(None, "--backend", "-b", help="Backends to time (default: all installed)."),
    prune: bool = typer.Option(False, help="Exact pruning of provably redundant rows before solving."),
    seed: int = typer.Option(0, help="Seed of the random LPs."),
    batch: bool = typer.Option(True, help="Time batched backends (vertex) on batches of LPs built and solved in one "
                               "call each, as the controller runs them (--no-batch: one LP at a time)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """Solve time of random LPs (paper Fig. 12), per backend: median and p95 per LP, building and
    solving shown apart.

    Random inputs: own position uniform in a 20 x 20 x 10 m box, desired pose within 2 m,
    velocities up to 3 m/s, the other drones uniform in a cube around the drone at about one per
    8 m^3; velocity-level constraints, d_safe 1 m, a_max 0.2 m/s^2. A batched backend reports its
    batch's time divided by its LPs: each LP is one drone with its own peers, up to 100,000 peer rows
    per batch built in one build_batch call and solved in one solve_batch call (medians over at
    least 5 batches).
    """
    from showctl.bench.lp import run_lp_bench
    from showctl.control.backends import available_backends, get_backend

    try:
        names = backend or available_backends()
        for name in names:
            get_backend(name)  # unknown or missing backend: clear error before timing anything
        size_list = [int(s) for s in sizes.split(",") if s.strip()]
    except ShowctlError as exc:
        raise fail(exc) from None
    except ValueError:
        raise typer.BadParameter("sizes must be integers separated by commas") from None
    console = Console()
    total = len(size_list) * len(names) * n
    with Progress(console=Console(stderr=True), transient=True, disable=as_json) as progress:
        task = progress.add_task("solving random LPs", total=total)
        rows = run_lp_bench(size_list, n, names, seed=seed, prune=prune, progress=lambda k: progress.advance(task, k),
                            batch=batch)
    if as_json:
        print(json.dumps({"prune": prune, "n": n, "batch": batch, "rows": [r.as_dict() for r in rows]}, indent=2))
        return
    table = Table(title=f"LP solve time per LP (ms), {n} random LPs per size{', pruned' if prune else ''}; "
                        "a batched backend: its batch's time / its LPs")
    for col in ("backend", "LPs/batch", "constraints", "rows solved", "build p50", "build p95", "solve p50", "solve p95",
                "total p50", "failed"):
        table.add_column(col, justify="right" if col != "backend" else "left")
    for r in rows:
        table.add_row(
            r.backend, str(r.batch_size), str(r.n_constraints), f"{r.rows_after_pruning:.0f}",
            f"{r.build_median_ms:.3f}", f"{r.build_p95_ms:.3f}", f"{r.solve_median_ms:.3f}",
            f"{r.solve_p95_ms:.3f}", f"{r.total_median_ms:.3f}", str(r.failures),
        )
    console.print(table)
