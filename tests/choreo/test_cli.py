"""`showctl schema` and `showctl compile` through Typer's CliRunner."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.compiled import CompiledShow

from .conftest import SHOWS_DIR

runner = CliRunner()


def test_schema_is_json() -> None:
    res = runner.invoke(app, ["schema"])
    assert res.exit_code == 0
    schema = json.loads(res.stdout)
    assert {"show", "stage", "fleet", "sequence"} <= set(schema["properties"])
    assert "Step" in schema["$defs"]


def test_compile_summary_json_and_out(tmp_path: Path) -> None:
    out = tmp_path / "intro.showc"
    res = runner.invoke(app, ["compile", str(SHOWS_DIR / "intro_5.yaml"), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["n_drones"] == 5
    assert data["duration_s"] == pytest.approx(60.0) and data["duration_bars"] == pytest.approx(30.0)
    assert 0 < data["peak_tilt_rad"] < 0.35
    assert CompiledShow.load(out).n_drones == 5
    res = runner.invoke(app, ["compile", str(out)])
    assert res.exit_code == 0 and "intro_5" in res.stdout


def test_compile_rich_summary_lists_warnings() -> None:
    res = runner.invoke(app, ["compile", str(SHOWS_DIR / "paper_fig6_safe_distance.yaml")])
    assert res.exit_code == 0
    assert "peak tilt" in res.stdout and "warning" in res.stdout and "d_safe" in res.stdout


@pytest.mark.parametrize(
    "text,match",
    [
        ("show: x\nstage: {geofence: {min: [0, 0, 0], max: [1, 1, 1]}}\nfleet: {count: 1}\nsequence: [{takof: {}}]\n", "did you mean"),
        ("show: [\n", "syntax"),
        ("show: !!python/object:os.system x\n", "tag"),
    ],
)
def test_bad_input_exits_2_without_traceback(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    res = runner.invoke(app, ["compile", str(path)])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert match in res.output and "ShowError" in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def test_missing_file_and_bad_options(tmp_path: Path) -> None:
    res = runner.invoke(app, ["compile", str(tmp_path / "nope.yaml")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    res = runner.invoke(app, ["compile", str(SHOWS_DIR / "intro_5.yaml"), "--export", "gif"])
    assert res.exit_code == 2
    res = runner.invoke(app, ["compile", str(SHOWS_DIR / "intro_5.yaml"), "--profile", "nope"])
    assert res.exit_code == 2 and "ConfigError" in res.output


def test_export_skyc_lists_five_drones(tmp_path: Path) -> None:
    target = tmp_path / "intro.skyc"
    res = runner.invoke(app, ["compile", str(SHOWS_DIR / "intro_5.yaml"), "--export", "skyc", "--export-out", str(target)])
    assert res.exit_code == 0, res.output
    with zipfile.ZipFile(target) as z:
        assert len(json.loads(z.read("show.json"))["swarm"]["drones"]) == 5


def test_compile_real_skybrush_file_reports_velocity_jumps() -> None:
    from tests.formats.conftest import SKYC_REFERENCE as real

    assert real.exists(), f"reference file missing: {real}"
    res = runner.invoke(app, ["compile", str(real), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["n_drones"] == 3 and data["origin"].startswith("imported")
    assert data["peak_horizontal_accel_mps2"] is None and data["max_velocity_jump_mps"] >= 0
