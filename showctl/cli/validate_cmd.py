"""``showctl validate SHOW`` and ``showctl bench validate``: the shell over showctl.validate.

Exit codes: 0 clear, 1 not clear (an error finding), 2 bad input (the show cannot be loaded).
The core (:func:`showctl.validate.validate_show`) returns a report; this module only loads the
show, prints the report (rich table or ``--json``) and maps it to an exit code.

The closed-loop rehearsal (``--rehearse N --faults PRESET --tune-a-max``) runs after the static
checks (``_run_rehearsal``), stores its section in ``report.rehearsal`` and adds its findings; its
progress bars go to stderr, so ``--json`` keeps stdout for the JSON.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from rich.text import Text

from showctl.cli import app, bench_app, fail
from showctl.errors import ShowctlError, ShowError
from showctl.ui.text import Table, joined, text, visible

_MAX_NAMES = 4


def load_for_validation(path: Path, profile: str | None = None) -> Any:
    """Load a show file (YAML, .showc, .skyc) into a CompiledShow.

    Uses ``showctl.choreo.load_show`` when it exists; before the compiler lands, a ``.showc`` is
    read with ``CompiledShow.load`` (and ``--profile`` replaces its profile).

    Raises:
        ShowError, ConfigError: bad input (exit code 2).
    """
    if not path.exists():
        raise ShowError("show file not found", file=str(path), hint="check the path")
    try:
        from showctl.choreo import load_show  # type: ignore[attr-defined]
    except ImportError:
        load_show = None
    if load_show is not None:
        return load_show(path, profile=profile)
    if path.suffix != ".showc":
        raise ShowError(
            f"cannot load {path.suffix or 'this'} files: the choreography compiler is not installed",
            file=str(path), hint="pass a compiled .showc file",
        )
    from showctl.compiled import CompiledShow

    show = CompiledShow.load(path)
    if profile is not None:
        from showctl.platform import load_profile

        show = dataclasses.replace(show, profile=load_profile(profile))
    return show


@app.command()
def validate(
    show: Path = typer.Argument(..., help="Show file: YAML choreography, compiled .showc or Skybrush .skyc."),
    json_out: bool = typer.Option(False, "--json", help="Print the report as JSON on stdout."),
    profile: Optional[str] = typer.Option(None, "--profile", help="Platform profile name or .yaml file."),
    interference: bool = typer.Option(
        True, "--interference/--no-interference", help="Warn where the LP's safety constraints would be active."
    ),
    all_findings: bool = typer.Option(False, "--all", help="List every finding (default: the first 40)."),
    rehearse_n: int = typer.Option(0, "--rehearse", min=0, help="Also fly the show N times in the simulator with the LP controllers."),
    faults: str = typer.Option("stage", "--faults", help="Sensor/fault preset for the rehearsal."),
    seed: int = typer.Option(0, "--seed", help="First seed of the rehearsal runs."),
    processes: Optional[int] = typer.Option(None, "--processes", min=1, help="Parallel processes (default: all cores)."),
    tune_a_max: Optional[float] = typer.Option(None, "--tune-a-max", help="Find the largest a_max whose Δd stays under this bound (m)."),
) -> None:
    """Pre-show clearance: prove separation, check fence and limits, warn where the LP would act.

    A .skyc with its own settings.validation block is judged by that block only unless --profile
    names an airframe to judge it against as well.

    Exit code 0 when clear, 1 when not clear, 2 when the show cannot be loaded.
    """
    from showctl.validate import ValidateOptions, validate_show
    from showctl.validate.skyc_limits import judged_by_own_block

    try:
        compiled = load_for_validation(show, profile)
        own_block = judged_by_own_block(compiled, profile_given=profile is not None)
        report = validate_show(compiled, ValidateOptions(interference=interference, platform_limits=not own_block))
    except ShowctlError as exc:
        raise fail(exc) from None
    if rehearse_n > 0:
        try:
            _run_rehearsal(compiled, report, rehearse_n, faults, seed, processes, tune_a_max)
        except ShowctlError as exc:
            raise fail(exc) from None
    if json_out:
        typer.echo(json.dumps(_finite(report.to_json_dict())))
    else:
        render_report(report, Console(), limit=None if all_findings else 40)
    raise typer.Exit(0 if report.clear else 1)


def _a_max_text(a_max: Any) -> str:
    a = [float(x) for x in a_max]
    return f"{a[0]:g}" if len(set(a)) == 1 else "/".join(f"{x:g}" for x in a)


def _run_rehearsal(compiled: Any, report: Any, n: int, faults: str, seed: int, processes: int | None,
                   tune_bound: float | None) -> None:
    """Closed-loop rehearsal with one progress bar per rehearsal (on stderr, also under --json);
    fills ``report.rehearsal`` and adds the findings: an error when a hard limit broke in any run
    or a run could not be flown, a warning when tracking exceeded the stage's bound."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from showctl.sim.presets import load_sensor_profile
    from showctl.validate.rehearsal import rehearse, tune_a_max
    from showctl.validate.report import Finding

    load_sensor_profile(faults)  # a bad preset fails before any process starts
    columns = (TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True)) as progress:

        def bar(a_max: Any) -> Any:
            task = progress.add_task(visible(f"rehearsing {n} runs, faults {faults}, a_max {_a_max_text(a_max)}"), total=n)
            return lambda: progress.advance(task)

        res = rehearse(compiled, n, faults, seed, processes, progress=bar(compiled.stage.a_max_mps2))
        data = res.to_json_dict()
        if tune_bound is not None:
            best, tried = tune_a_max(compiled, tune_bound, n, faults, seed, processes=processes,
                                     progress_for=lambda a: bar((a, a, a)))
            data["tune_a_max"] = {"bound_m": tune_bound, "best_a_max_mps2": best,
                                  "tried": [{"a_max_mps2": a, "worst_d_safe_violation_m": d} for a, d in tried]}
    report.rehearsal = data
    if res.failed:
        first = res.failed[0]
        report.findings.append(Finding(
            kind="rehearsal_incomplete", severity="error",
            message=f"{len(res.failed)} of {n} rehearsal runs ({faults}) could not be flown "
                    f"(seed {first.seed}: {first.error}); the show is not rehearsed",
            hint="fix the cause and rehearse again; the figures cover only the runs that flew",
        ))
    if not res.hard_limits_held:
        bad = [r for r in res.runs if not r.hard_limits_ok]
        worst = min(r.min_separation_m for r in bad)
        report.findings.append(Finding(
            kind="rehearsal_hard_limit", severity="error",
            message=f"{len(bad)} of {n} rehearsal runs ({faults}) broke a hard limit; closest {worst:.2f} m",
            measured=worst, limit=res.min_separation_m, unit="m",
            hint=f"raise the inflation to at least {res.recommended_inflation_m:.2f} m, lower a_max, or slow the move",
        ))
    track, bound = res.worst_tracking_m, res.tracking_limit_m
    if track is not None and bound is not None and track > bound:
        report.findings.append(Finding(
            kind="rehearsal_tracking", severity="warning",
            message=f"in rehearsal a drone strayed {track:.3f} m from its trajectory (tracking bound {bound:g} m)",
            measured=track, limit=bound, unit="m",
            hint="the controller cannot follow the show closely: slow the moves, raise a_max, or widen the spacing",
        ))


def render_report(report: Any, console: Console, limit: int | None = 40) -> None:
    """The report as rich tables: a verdict line, the measured peaks, then the findings.

    A measured value is printed with enough decimals to differ visibly from its limit. Every name,
    message and path is shown as written (:mod:`showctl.ui.text`: Text, never markup)."""
    from showctl.validate.report import shown as visible

    verdict = Text("CLEAR", style="bold green") if report.clear else Text("NOT CLEAR", style="bold red")
    console.print(Text.assemble(
        verdict, text(f"  {report.show} ({report.origin}): {report.n_drones} drones, {report.duration_s:.1f} s, "
                      f"{len(report.errors)} error(s), {len(report.warnings)} warning(s)")))
    peaks = Table(title="Measured over the whole show", show_lines=False)
    for col in ("check", "value", "limit", "t (s)", "drones", "note"):
        peaks.add_column(col)
    for p in report.peaks:
        v = f"{p.value:.3f}" if p.limit is None else visible(p.value, p.limit)
        value = f"{v} {p.unit}" if p.exact else f"{'≥' if p.kind == 'separation' else '≤'} {v} {p.unit}"
        peaks.add_row(p.kind, value, "" if p.limit is None else f"{p.limit:.3f}",
                      "" if p.t_s is None else f"{p.t_s:.2f}", ", ".join(p.drones[:2]), p.note)
    if report.not_checked:
        console.print(Text.assemble(("not checked:", "yellow"), " ", text(", ".join(report.not_checked))))
    console.print(peaks)
    if report.findings:
        _render_findings(report, console, limit)
    if report.rehearsal is not None:
        _render_rehearsal(report.rehearsal, console)


def _render_findings(report: Any, console: Console, limit: int | None) -> None:
    from showctl.validate.report import shown as visible

    table = Table(title="Findings")
    for col in ("", "kind", "t (s)", "bar:beat", "drones", "measured", "limit", "source"):
        table.add_column(col)
    shown = report.findings if limit is None else report.findings[:limit]
    for f in shown:
        names = joined(f.drones[:_MAX_NAMES]) + (f" +{len(f.drones) - _MAX_NAMES}" if len(f.drones) > _MAX_NAMES else "")
        t = "" if f.t_s is None else f"{f.t_s:.2f}" + ("" if f.t_end_s is None else f"–{f.t_end_s:.2f}")
        table.add_row(
            Text("error", style="red") if f.severity == "error" else Text("warn", style="yellow"),
            f.kind, t, f.bar_beat or "", names,
            "" if f.measured is None else f"{f.measured:.3f} {f.unit}" if f.limit is None
            else f"{visible(f.measured, f.limit)} {f.unit}",
            "" if f.limit is None else f"{f.limit:.3f} {f.unit}",
            f.source or "",
        )
    console.print(table)
    if limit is not None and len(report.findings) > limit:
        console.print(f"… {len(report.findings) - limit} more (use --all or --json)", markup=False, highlight=False)
    for f in report.errors[:10]:
        line = Text.assemble(("•", "red"), " ", text(f.message))
        console.print(line.append("\n  hint: ").append_text(text(f.hint)) if f.hint else line)


def _render_rehearsal(r: dict, console: Console) -> None:
    """The rehearsal table, whatever it found: runs, faults, worst separation and tracking, Δd."""
    t = Table(title=f"Closed-loop rehearsal: {r['n_runs']} runs, faults {r['faults']}, a_max {_a_max_text(r['a_max_mps2'])}")
    t.add_column("figure")
    t.add_column("value")
    m = lambda v: "— (no run flew)" if v is None else f"{v:.3f} m"  # noqa: E731
    p99 = lambda v: "— (needs ≥ 100 runs)" if v is None else f"{v:.3f} m"  # noqa: E731
    last = r["seed"] + r["n_runs"] - 1
    runs = Text(f"{r['n_runs']} (seeds {r['seed']}–{last})")
    if r["n_flown"] != r["n_runs"]:
        runs.append(f"; {r['n_runs'] - r['n_flown']} could not be flown", style="red")
    t.add_row("runs", runs)
    t.add_row("faults", r["faults"])
    t.add_row("worst separation (closest pair, any run)",
              f"{m(r['worst_min_separation_m'])}; hard minimum {r['min_separation_m']:.3f} m")
    bound = r.get("tracking_limit_m")
    t.add_row("worst tracking error (any drone, any run)",
              m(r["worst_tracking_m"]) + ("" if bound is None else f"; bound {bound:.3f} m"))
    t.add_row("d_safe (controller)", f"{r['d_safe_m']:.2f} m")
    t.add_row("worst d_safe violation Δd", m(r["worst_d_safe_violation_m"]))
    t.add_row("p99 of per-run Δd", p99(r["p99_d_safe_violation_m"]))
    t.add_row("worst inner-fence excursion", m(r["worst_inner_fence_excursion_m"]))
    t.add_row("p99 of per-run fence excursion", p99(r["p99_inner_fence_excursion_m"]))
    t.add_row("recommended inflation (Δd)", m(r["recommended_inflation_m"]))
    held = r["hard_limits_held"] and r["n_flown"] > 0
    t.add_row("hard limits held in every run", (Text("yes", style="green") if r["complete"]
                                                else Text("in the runs that flew", style="yellow"))
              if held else Text("no", style="red"))
    if "tune_a_max" in r:
        tu = r["tune_a_max"]
        tried = ", ".join(f"{x['a_max_mps2']:g}→" + ("not flown" if x["worst_d_safe_violation_m"] is None
                                                     else f"{x['worst_d_safe_violation_m']:.2f} m") for x in tu["tried"])
        t.add_row(f"largest a_max with Δd ≤ {tu['bound_m']} m", f"{tu['best_a_max_mps2']} (tried {tried})")
    console.print(t)


def _finite(obj: Any) -> Any:
    """JSON has no inf/NaN: replace them with None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


@bench_app.command("validate")
def bench_validate(
    drones: int = typer.Option(1000, "--drones", min=2, help="Number of drones."),
    duration_s: float = typer.Option(600.0, "--duration", min=10.0, help="Show length, seconds."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Timed runs (the median is reported)."),
    seed: int = typer.Option(0, "--seed"),
    json_out: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
) -> None:
    """Time the static clearance of a synthetic lattice show (budget: 1000 drones, 10 min, ≤ 10 s)."""
    from showctl.validate import ValidateOptions, validate_show
    from showctl.validate.synthetic import lattice_show

    show = lattice_show(drones, duration_s, seed=seed)
    runs: dict[str, list[float]] = {"static clearance (all checks)": [], "without interference": []}
    report = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = validate_show(show)
        t1 = time.perf_counter()
        validate_show(show, ValidateOptions(interference=False))
        t2 = time.perf_counter()
        runs["static clearance (all checks)"].append(t1 - t0)
        runs["without interference"].append(t2 - t1)
    assert report is not None
    pieces = sum(t.n_pieces for t in show.trajectories.trajectories)
    data = {
        "drones": drones, "duration_s": duration_s, "pieces": pieces, "repeats": repeats,
        "median_s": {k: statistics.median(v) for k, v in runs.items()},
        "runs_s": runs, "budget_s": 10.0, "clear": report.clear,
        "errors": len(report.errors), "warnings": len(report.warnings), "stats": report.stats,
    }
    if json_out:
        typer.echo(json.dumps(_finite(data)))
        return
    table = Table(title=f"validate: {drones} drones, {duration_s:.0f} s, {pieces} pieces (median of {repeats})")
    table.add_column("what")
    table.add_column("median (s)", justify="right")
    table.add_column("runs (s)")
    for k, v in runs.items():
        table.add_row(k, f"{statistics.median(v):.2f}", ", ".join(f"{x:.2f}" for x in v))
    console = Console()
    console.print(table)
    console.print(
        f"report: {'clear' if report.clear else 'NOT clear'}, {len(report.errors)} error(s), "
        f"{len(report.warnings)} warning(s); separation samples {report.stats.get('separation_samples', 0):.0f}, "
        f"candidate intervals {report.stats.get('separation_candidates', 0):.0f}, "
        f"interference pairs {report.stats.get('interference_pairs', 0):.0f}", highlight=False,
    )
