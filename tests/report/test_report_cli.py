"""`showctl report` through Typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from report_fixtures import KNOWN_MIN_M, write_known_log
from showctl.cli import app

runner = CliRunner()


def test_report_terminal_json_and_html(tmp_path: Path, known_log: Path) -> None:
    res = runner.invoke(app, ["report", str(known_log)])
    assert res.exit_code == 0, res.output
    assert "CLEAR" in res.output and "1.234" in res.output and "alpha" in res.output

    res = runner.invoke(app, ["report", str(known_log), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["verdict"] == "clear"
    assert data["separation"]["min_m"] == pytest.approx(KNOWN_MIN_M)

    page = tmp_path / "report.html"
    res = runner.invoke(app, ["report", str(known_log), "--html", str(page)])
    assert res.exit_code == 0, res.output
    assert page.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


def test_report_compares_two_logs(tmp_path: Path, known_log: Path) -> None:
    b = write_known_log(tmp_path / "b.mcap", min_separation_m=1.3)
    res = runner.invoke(app, ["report", str(known_log), str(b), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["comparison"]["verdicts"] == {"a": "clear", "b": "violated"}
    res = runner.invoke(app, ["report", str(known_log), str(b)])
    assert res.exit_code == 0 and "comparison" in res.output
    res = runner.invoke(app, ["report", str(known_log), str(b), "--strict"])
    assert res.exit_code == 1


@pytest.mark.parametrize("content", [b"just text, not a log\n", b""])
def test_non_mcap_file_exits_2_without_traceback(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_bytes(content)
    res = runner.invoke(app, ["report", str(bad)])
    assert res.exit_code == 2
    assert isinstance(res.exception, SystemExit)
    assert "Traceback" not in res.output
    assert "not an MCAP file" in " ".join(res.output.split())  # rich wraps long lines


def test_missing_file_exits_2(tmp_path: Path) -> None:
    res = runner.invoke(app, ["report", str(tmp_path / "nope.mcap")])
    assert res.exit_code == 2 and isinstance(res.exception, SystemExit)


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_truncated_log_still_reports(tmp_path: Path, known_log: Path) -> None:
    data = known_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.4)])  # within the ticks (the summary and the copies follow them)
    page = tmp_path / "cut.html"
    res = runner.invoke(app, ["report", str(cut), "--html", str(page), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["log"]["truncated"] is True
    assert any("truncated" in n for n in out["notes"])
    # nothing violated in what was read, but the cut part was never judged: a failing verdict
    assert out["verdict"] == "incomplete" and out["flown"] is False
    assert runner.invoke(app, ["report", str(cut), "--strict"]).exit_code == 1
    assert "truncated" in page.read_text(encoding="utf-8")  # the page says so too


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_an_html_path_with_markup_is_shown_as_written(known_log, tmp_path):
    from typer.testing import CliRunner

    from showctl.cli import app

    page = tmp_path / "p[" / "].html"  # "p[/].html" inside tmp_path
    page.parent.mkdir()
    r = CliRunner().invoke(app, ["report", str(known_log), "--html", str(page)])
    assert r.exit_code == 0, r.output
    assert page.exists() and "p[/].html" in r.output.replace("\n", "")
