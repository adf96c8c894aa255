"""``showctl simulate``: rehearse a show on simulated drones with the LP controllers."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from showctl.cli import app, fail
from showctl.errors import ConfigError, ShowctlError
from showctl.ui.text import text, visible


def parse_overrides(items: list[str] | None) -> dict:
    """``key=value`` pairs (values parsed as YAML scalars) into a dict."""
    import yaml

    out = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not key=value", hint="for example --set max_tilt_rad=0.3")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def parse_a_max(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    parts = [float(x) for x in text.split(",")]
    if len(parts) == 1:
        parts *= 3
    if len(parts) != 3 or any(p <= 0 for p in parts):
        raise ConfigError(f"--a-max {text!r} must be one or three positive numbers", hint="--a-max 0.2 or --a-max 0.2,0.2,0.1")
    return tuple(parts)  # type: ignore[return-value]


def _input_files(show_path: Path, *names: str | None) -> list[Path]:
    """The command's input files: the show and any option that names a YAML file."""
    out = [show_path]
    for n in names:
        if n is not None and Path(n).suffix.lower() in (".yaml", ".yml"):
            out.append(Path(n))
    return out


@app.command()
def simulate(
    show_path: Path = typer.Argument(..., metavar="SHOW", help="Show file: .yaml, compiled .showc or Skybrush .skyc."),
    faults: str = typer.Option("lab", "--faults", help="Sensor/fault preset: ideal, lab, paper, stage, harsh, or a YAML file."),
    seed: int = typer.Option(0, help="Seed of every random draw (same seed, same run)."),
    safety_model: str = typer.Option(None, "--safety-model", help="Override: velocity or position."),
    a_max: str = typer.Option(None, "--a-max", help="Override a_max (m/s²): one value or x,y,z."),
    d_safe: float = typer.Option(None, "--d-safe", help="Override the controller's d_safe (m)."),
    feedforward: bool = typer.Option(None, "--feedforward/--no-feedforward", help="Velocity feed-forward (default on)."),
    profile_set: list[str] = typer.Option(None, "--set", help="Platform profile override key=value (repeatable)."),
    profile: str = typer.Option(None, "--profile", help="Platform profile for imported shows."),
    backend: str = typer.Option("vertex", help="LP backend (vertex, highs, scipy, clp)."),
    log: Path = typer.Option(None, "--log", help="Flight log to write (default runs/<show>-<faults>-s<seed>.mcap, "
                             "or the first free runs/<show>-<faults>-s<seed>-N.mcap)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --log file (never an input)."),
    no_log: bool = typer.Option(False, "--no-log", help="Do not write a flight log."),
    end: float = typer.Option(None, "--end", help="Stop at this show time (s)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Rehearse SHOW on simulated drones (one LP controller per drone) and print a summary.

    Exit code 0 only for a show that was flown (showctl/runtime/verdict.py: every drone took off,
    held the hard limits — minimum separation and the outer fence; d_safe is the controller's aim,
    not a limit —, tracked within the stage's tracking_bound and landed); 1 otherwise, with the
    reasons; 2 for bad input.
    """
    from showctl.choreo import load_show
    from showctl.outputs import plan_output
    from showctl.runtime.simulation import SimulationConfig, simulate_show
    from showctl.ui.summary import summary_renderable

    console = Console()
    try:
        show = load_show(show_path, profile=profile)
        if safety_model not in (None, "velocity", "position"):
            raise ConfigError(f"--safety-model {safety_model!r}", hint="velocity or position")
        log_path = None
        if not no_log:  # checked before the rehearsal: an existing log is never replaced silently
            plan = plan_output(log, Path("runs") / f"{show_path.stem}-{Path(faults).stem}-s{seed}.mcap",
                               inputs=_input_files(show_path, faults, profile), overwrite=overwrite, kind="log",
                               make_parents=True)
            log_path = plan.prepare_log()
        cfg = SimulationConfig(
            faults=faults, seed=seed, safety_model=safety_model, a_max_mps2=parse_a_max(a_max), d_safe_m=d_safe,
            feedforward=feedforward, profile_overrides=parse_overrides(profile_set), backend=backend,
            log_path=log_path, end_s=end,
        )
        cfg.controller_config(show)  # bad overrides fail before the run
        total = (show.end_s if end is None else min(end, show.end_s)) + 0.5
        with Progress(TextColumn("simulating", style="bold"), TextColumn("{task.description}", markup=False), BarColumn(),
                      TextColumn("{task.completed:.1f}/{task.total:.1f} s show time"), TimeElapsedColumn(),
                      console=Console(stderr=True), transient=True, disable=as_json) as progress:
            task = progress.add_task(visible(show.name), total=total)
            res = simulate_show(show, cfg, on_tick=lambda rec: progress.update(task, completed=min(rec.t_s, total)))
    except ShowctlError as exc:
        raise fail(exc) from None
    s = res.summary
    from showctl.runtime.verdict import flight_verdict

    names = list(s.drone_names)
    cut = end is not None and end < show.end_s  # a rehearsal cut short: landing not judged
    verdict = flight_verdict(s, landed=None if cut else (names if s.landed == len(names) else []))
    if not cut and s.landed != len(names):
        verdict = type(verdict)(False, tuple(r for r in verdict.reasons if not r.startswith("not on the ground"))
                                + (f"{len(names) - s.landed} of {len(names)} drones not on the ground at the end",))
    if as_json:
        out = s.as_dict()
        out["verdict"] = verdict.as_dict()
        out["log"] = None if res.log_path is None else str(res.log_path)
        out["events"] = [e.to_json_dict() for e in res.events[:200]]
        print(json.dumps(out, indent=2))
    else:
        console.print(summary_renderable(s, title=f"simulate {show.name} — faults {faults}, seed {seed}"))
        console.print(text(verdict.text, style="bold green" if verdict.flown else "bold red"), soft_wrap=True)
        if res.log_path is not None:
            console.print(text(f"flight log: {res.log_path}"), soft_wrap=True)
    if not verdict.flown:
        raise typer.Exit(1)
