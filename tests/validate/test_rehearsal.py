"""Closed-loop rehearsal (issue 6 item 3): the paper's safe-distance show has a positive Δd."""

import json
from pathlib import Path

from typer.testing import CliRunner

from showctl.choreo import load_show
from showctl.cli import app
from showctl.validate.rehearsal import rehearse

SHOWS = Path(__file__).resolve().parents[2] / "shows"


def test_rehearsal_of_paper_fig6_finds_positive_delta_d():
    show = load_show(SHOWS / "paper_fig6_safe_distance.yaml")
    res = rehearse(show, 2, faults="paper", seed=0, processes=2)
    assert [r.seed for r in res.runs] == [0, 1]
    assert res.worst_d_safe_violation_m > 0.0
    assert res.recommended_inflation_m == res.worst_d_safe_violation_m
    assert res.p99_d_safe_violation_m is None  # fewer than 100 runs: no percentile
    assert res.hard_limits_held
    # each run is reproducible by its seed
    again = rehearse(show, 1, faults="paper", seed=1, processes=1)
    assert again.runs[0].d_safe_violation_m == res.runs[1].d_safe_violation_m


def test_validate_rehearse_json():
    r = CliRunner().invoke(app, ["validate", str(SHOWS / "paper_fig6_safe_distance.yaml"), "--rehearse", "1",
                                 "--faults", "lab", "--json", "--processes", "1"])
    assert r.exit_code in (0, 1), r.output
    data = json.loads(r.output)
    assert data["rehearsal"]["n_runs"] == 1
    assert data["rehearsal"]["worst_d_safe_violation_m"] >= 0


def test_validate_rehearse_bad_preset_exit_2():
    r = CliRunner().invoke(app, ["validate", str(SHOWS / "intro_5.yaml"), "--rehearse", "1", "--faults", "nope"])
    assert r.exit_code == 2
    assert "Traceback" not in r.output
