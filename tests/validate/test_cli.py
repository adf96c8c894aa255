"""`showctl validate` and `showctl bench validate` through Typer's CliRunner."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from showctl.cli import app

from .shows import hover, line, make_show

runner = CliRunner()


@pytest.fixture
def clear_show(tmp_path):
    return make_show([hover([0, 0, 2], 0, 5), hover([3, 0, 2], 0, 5)]).save(tmp_path / "clear.showc")


@pytest.fixture
def crossing_show(tmp_path):
    show = make_show([line([-6.3, 0, 2], [3, 0, 0], 0, 4.2), line([6.3, 0.6, 2], [-3, 0, 0], 0, 4.2)])
    return show.save(tmp_path / "crossing.showc")


def test_clear_show_exits_0(clear_show):
    result = runner.invoke(app, ["validate", str(clear_show)])
    assert result.exit_code == 0, result.output
    assert "CLEAR" in result.output


def test_not_clear_show_exits_1_and_lists_the_finding(crossing_show):
    result = runner.invoke(app, ["validate", str(crossing_show)])
    assert result.exit_code == 1, result.output
    assert "NOT CLEAR" in result.output and "separation" in result.output


def test_json_parses(crossing_show):
    result = runner.invoke(app, ["validate", str(crossing_show), "--json"])
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert data["clear"] is False
    sep = [f for f in data["findings"] if f["kind"] == "separation"]
    assert sep[0]["measured"] == pytest.approx(0.6, abs=1e-9) and sep[0]["drones"] == ["d0", "d1"]


def test_missing_file_exits_2(tmp_path):
    result = runner.invoke(app, ["validate", str(tmp_path / "nope.showc")])
    assert result.exit_code == 2


def test_corrupt_file_exits_2(tmp_path):
    bad = tmp_path / "bad.showc"
    bad.write_text("{not json")
    result = runner.invoke(app, ["validate", str(bad)])
    assert result.exit_code == 2
    assert "ShowError" in result.output


def test_unknown_profile_exits_2(clear_show):
    result = runner.invoke(app, ["validate", str(clear_show), "--profile", "no-such-airframe"])
    assert result.exit_code == 2


def test_profile_option_changes_the_limits(tmp_path):
    # 3.2 m/s: within bebop2's 3.5 m/s, beyond generic_velocity's 3.0 m/s
    path = make_show([line([-8, 0, 2], [3.2, 0, 0], 0, 1), hover([5, 5, 2], 0, 1)]).save(tmp_path / "fast.showc")
    assert runner.invoke(app, ["validate", str(path), "--no-interference"]).exit_code == 0
    result = runner.invoke(app, ["validate", str(path), "--profile", "generic_velocity", "--json"])
    assert result.exit_code == 1
    assert "horizontal_speed" in {f["kind"] for f in json.loads(result.stdout)["findings"]}


def test_bench_validate_json_parses():
    result = runner.invoke(app, ["bench", "validate", "--drones", "27", "--duration", "20", "--repeats", "1", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["drones"] == 27 and data["clear"] is True
    assert data["median_s"]["static clearance (all checks)"] > 0


SHOWS = __import__("pathlib").Path(__file__).resolve().parents[2] / "shows"


def _compiler_available() -> bool:
    try:
        from showctl.choreo import load_show  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _compiler_available(), reason="showctl.choreo.load_show not installed")
def test_intro_show_from_yaml_is_clear():
    result = runner.invoke(app, ["validate", str(SHOWS / "intro_5.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["clear"] is True and data["n_drones"] == 5
    # findings point at the YAML lines of the moves
    assert all(f["source"] is None or "intro_5.yaml:" in f["source"] for f in data["findings"])


@pytest.mark.skipif(not _compiler_available(), reason="showctl.choreo.load_show not installed")
def test_paper_safe_distance_show_is_not_clear():
    # Fig. 6 of the paper sends two drones to the same goal: only the controller keeps them apart
    result = runner.invoke(app, ["validate", str(SHOWS / "paper_fig6_safe_distance.yaml"), "--json"])
    assert result.exit_code == 1, result.output
    kinds = {f["kind"] for f in json.loads(result.stdout)["findings"] if f["severity"] == "error"}
    assert "separation" in kinds
