"""Closed-loop rehearsal (issue 6 item 3): the paper's safe-distance show has a positive Δd."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from showctl.choreo import load_show
from showctl.cli import app
from showctl.validate.rehearsal import rehearse

SHOWS = Path(__file__).resolve().parents[2] / "shows"


@pytest.mark.slow  # a whole rehearsal of fig6 (10-16 s); the quick command keeps the seeded-processes one
def test_rehearsal_of_paper_fig6_finds_positive_delta_d():
    # one run of the 25 s show (about 1000 ticks); the runs' bookkeeping is tested below
    show = load_show(SHOWS / "paper_fig6_safe_distance.yaml")
    res = rehearse(show, 1, faults="paper", seed=0, processes=1)
    assert [r.seed for r in res.runs] == [0] and res.complete
    assert res.worst_d_safe_violation_m > 0.0
    assert res.recommended_inflation_m == res.worst_d_safe_violation_m
    assert res.p99_d_safe_violation_m is None  # fewer than 100 runs: no percentile
    assert res.hard_limits_held


def test_validate_rehearse_json(tmp_path):
    # a real (not replaced) rehearsal through the CLI, of the cheapest show that flies (fig. 6
    # costs six times the ticks and is not statically clear)
    show = _up_and_down_pair().save(tmp_path / "up_and_down.showc")
    r = CliRunner().invoke(app, ["validate", str(show), "--rehearse", "1",
                                 "--faults", "lab", "--json", "--processes", "1"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["rehearsal"]["n_runs"] == 1 and data["rehearsal"]["n_flown"] == 1
    assert data["rehearsal"]["faults"] == "lab" and data["rehearsal"]["hard_limits_held"] is True
    assert data["rehearsal"]["worst_d_safe_violation_m"] >= 0


def test_validate_rehearse_bad_preset_exit_2():
    r = CliRunner().invoke(app, ["validate", str(SHOWS / "intro_5.yaml"), "--rehearse", "1", "--faults", "nope"])
    assert r.exit_code == 2
    assert "Traceback" not in r.output


# --- issue 15 item 11: the rehearsal is always shown, with a progress bar per rehearsal --------
# The CLI layer is tested with the simulator replaced (runs in-process with --processes 1): what
# is checked is what the command prints, not how the simulator flies.


from showctl.errors import SolverError  # noqa: E402
from showctl.validate import rehearsal as rehearsal_mod  # noqa: E402

from .shows import hover, make_show  # noqa: E402


def _up_and_down_pair():
    """Two drones 3 m apart climb to 0.8 m in 2 s and land in 2 s (0.75 m/s at most, within the
    profile's climb and descent speeds): ground to ground, so a run ends at 4 s (a show ending in
    the air is flown 8 s longer, until the simulation's settle time)."""
    from showctl.scenarios.waypoints import min_jerk_trajectory

    trajs = [min_jerk_trajectory(np.array([0.0, 2.0, 4.0]), np.array([[x, 0, 0, 0], [x, 0, 0.8, 0], [x, 0, 0, 0]], float))
             for x in (0.0, 3.0)]
    return make_show(trajs)


def test_rehearsal_runs_in_processes_and_each_run_is_reproducible_by_its_seed():
    show = _up_and_down_pair()
    res = rehearse(show, 2, faults="paper", seed=0, processes=2)
    assert [r.seed for r in res.runs] == [0, 1] and res.complete
    assert res.runs[0] != res.runs[1]  # the seeds draw different noise
    assert res.worst_d_safe_violation_m == max(r.d_safe_violation_m for r in res.runs)
    assert res.worst_min_separation_m == min(r.min_separation_m for r in res.runs)
    assert res.worst_tracking_m == max(r.tracking_max_m for r in res.runs)
    assert res.hard_limits_held == all(r.hard_limits_ok for r in res.runs)
    assert res.p99_d_safe_violation_m is None  # fewer than 100 runs: no percentile
    # each run is reproducible by its seed, in this process as in a worker
    again = rehearse(show, 1, faults="paper", seed=1, processes=1)
    assert again.runs[0] == res.runs[1]


def _quiet_run(args):  # a run that finds nothing: Δd 0, hard limits held
    _, _, seed, a_max = args
    delta = 0.0 if a_max is None else a_max[0]
    return rehearsal_mod.RehearsalRun(seed, delta, 0.0, 2.9887 - seed / 100, 0.0, True, 0.0114 + seed / 1000)


@pytest.fixture
def clear_show(tmp_path):
    return make_show([hover([0, 0, 2], 0, 5), hover([3, 0, 2], 0, 5)]).save(tmp_path / "clear.showc")


def _invoke(*args):
    return CliRunner().invoke(app, ["validate", *map(str, args), "--processes", "1"], env={"COLUMNS": "200"})


def test_rehearsal_table_printed_when_rehearsals_find_nothing(clear_show, monkeypatch):
    monkeypatch.setattr(rehearsal_mod, "_one_run", _quiet_run)
    r = _invoke(clear_show, "--rehearse", "2")
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert "CLEAR" in out and "Closed-loop rehearsal" in out
    row = lambda name: next(line for line in out.splitlines() if line.startswith("│ " + name))  # noqa: E731
    assert "2 (seeds 0–1)" in row("runs")
    assert "stage" in row("faults")
    assert "2.979 m" in row("worst separation") and "drone_" not in row("worst separation")
    assert "0.012 m" in row("worst tracking")


def test_rehearsal_progress_on_stderr_json_on_stdout(clear_show, monkeypatch):
    monkeypatch.setattr(rehearsal_mod, "_one_run", _quiet_run)
    r = _invoke(clear_show, "--rehearse", "2", "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)  # stdout is the JSON and nothing else
    assert data["rehearsal"]["worst_min_separation_m"] == pytest.approx(2.9787)
    assert data["rehearsal"]["worst_tracking_m"] == pytest.approx(0.0124)
    assert "rehearsing" in r.stderr and "2/2" in r.stderr


def test_tune_a_max_shows_one_progress_bar_per_rehearsal(clear_show, monkeypatch):
    monkeypatch.setattr(rehearsal_mod, "_one_run", _quiet_run)  # Δd = a_max: 0.1, 0.2 pass, 0.3 fails
    r = _invoke(clear_show, "--rehearse", "2", "--tune-a-max", "0.25", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["rehearsal"]["tune_a_max"]["best_a_max_mps2"] == 0.2
    bars = [line for line in r.stderr.splitlines() if "a_max" in line and "2/2" in line]
    assert [b.split("a_max ")[1].split()[0] for b in bars] == ["0.2", "0.1", "0.2", "0.3"], r.stderr


def test_rehearsal_run_that_cannot_fly_is_a_finding_not_a_pass(clear_show, monkeypatch):
    def broken(args):
        if args[2] == 1:
            raise SolverError("no LP backend")
        return _quiet_run(args)

    monkeypatch.setattr(rehearsal_mod, "_one_run", broken)
    r = _invoke(clear_show, "--rehearse", "2", "--json")
    assert r.exit_code == 1, r.output
    data = json.loads(r.stdout)
    assert data["clear"] is False
    f = [f for f in data["findings"] if f["kind"] == "rehearsal_incomplete"]
    assert len(f) == 1 and f[0]["severity"] == "error" and "no LP backend" in f[0]["message"]
    assert data["rehearsal"]["n_flown"] == 1 and data["rehearsal"]["failed"][0]["seed"] == 1


def test_rehearsal_tracking_beyond_the_stage_bound_is_a_warning(clear_show, monkeypatch):
    def sloppy(args):  # flies clear of everything but 0.45 m off its trajectory (bound: inflation 0.3 m)
        return rehearsal_mod.RehearsalRun(args[2], 0.0, 0.0, 2.9, 0.0, True, 0.45)

    monkeypatch.setattr(rehearsal_mod, "_one_run", sloppy)
    r = _invoke(clear_show, "--rehearse", "1", "--json")
    assert r.exit_code == 0, r.output
    f = [f for f in json.loads(r.stdout)["findings"] if f["kind"] == "rehearsal_tracking"]
    assert len(f) == 1 and f[0]["severity"] == "warning"
    assert f[0]["measured"] == 0.45 and f[0]["limit"] == 0.3
