"""``showctl bench swarm`` and ``showctl bench sim``: closed-loop throughput."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.table import Table

from showctl.cli import bench_app


def _table(rows, title: str) -> Table:
    t = Table(title=title)
    for c in ("scenario", "drones", "ticks", "wall s", "drone-steps/s", "real-time ×", "controller share", "re-search share"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r.scenario, str(r.n_drones), str(r.ticks), f"{r.wall_s:.2f}", f"{r.drone_steps_per_s:,.0f}",
                  f"{r.realtime_factor:.2f}", f"{r.controller_share:.0%}", f"{r.lp_redo_share:.2%}")
    return t


@bench_app.command("swarm")
def bench_swarm(
    n: list[int] = typer.Option([100, 1000], "--n", help="Swarm sizes (repeatable)."),
    seconds: float = typer.Option(4.0, help="Show seconds timed per run (after the start offset)."),
    faults: str = typer.Option("lab"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Closed loop of N drones (simulator at 400 Hz + one LP controller per drone at 40 Hz):
    an antipodal swap on a circle large enough for N (timed a quarter into the move, drones 2 m
    apart at speed) and a dense formation
    translating together. Reports drone-steps per second (40,000 = 1000 drones in real time)."""
    from showctl.bench.swarm import run_scenario_bench, swap_for
    from showctl.scenarios.library import dense_formation

    rows = []
    for size in n:
        sc = swap_for(size)
        # a quarter into the move: the circle has shrunk to 0.79 R (spacing ≈ 2 m, twice d_safe), the
        # drones fly at ~2.6 m/s and their constraints are in play; later the nominal paths of a
        # planar swap overlap (N drones cannot all pass the centre at once)
        move = float(sc.nominal_s.mean()) - 1.0
        rows.append(run_scenario_bench(sc, seconds, faults=faults, start_s=1.0 + 0.25 * move))
        rows.append(run_scenario_bench(dense_formation(size), seconds, faults=faults, start_s=2.0))
    if as_json:
        print(json.dumps({"rows": [r.as_dict() for r in rows]}, indent=2))
    else:
        Console().print(_table(rows, "closed-loop throughput (sim 400 Hz + LP 40 Hz)"))


@bench_app.command("sim")
def bench_sim(
    n: list[int] = typer.Option([5, 50, 500], "--n", help="Numbers of drones (repeatable)."),
    seconds: float = typer.Option(5.0, help="Show seconds per run."),
    faults: str = typer.Option("lab"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Real-time factor of the closed loop (simulator + controllers) for a formation of N drones."""
    from showctl.bench.swarm import run_scenario_bench
    from showctl.scenarios.library import dense_formation

    rows = [run_scenario_bench(dense_formation(size), seconds, faults=faults, start_s=1.0) for size in n]
    if as_json:
        print(json.dumps({"rows": [r.as_dict() for r in rows]}, indent=2))
    else:
        Console().print(_table(rows, "closed-loop real-time factor"))
