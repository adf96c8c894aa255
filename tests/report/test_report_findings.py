"""Issue 17 item 6: the report's verdict fails on the stage's bounds, its findings are findings,
its events are grouped, and a report piped to a file keeps every number whole."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from typer.testing import CliRunner

from report_fixtures import N_TICKS, RATE_HZ, known_show, write_known_log
from showctl.cli import app
from showctl.flightlog import read_log
from showctl.records import Event, EventKind
from showctl.report import analyze
from showctl.report.analysis import GROUND_TOLERANCE_M, event_groups, fence
from showctl.runtime.summary import RunSummary
from showctl.runtime.verdict import flight_verdict
from showctl.stage import Stage

runner = CliRunner()


# --- the verdict and the stage's bounds ------------------------------------------------------------
def test_a_run_that_tracked_4_m_off_is_violated_with_the_bound_and_by_how_much(tmp_path: Path) -> None:
    """Before: CLEAR (the verdict judged separation and the fence only)."""
    a = analyze(read_log(write_known_log(tmp_path / "t.mcap", tracking_off_m=4.1)))
    assert a.verdict == "violated" and not a.flown
    (reason,) = a.verdict_reasons
    assert reason.startswith("tracking error over the stage's bound 0.30 m by 3.80 m: charlie 4.10 m at 1.50 s")
    assert any("tracked worse than the bound 0.30 m: charlie 4.10 m" in x for x in a.flown_reasons)
    assert runner.invoke(app, ["report", str(tmp_path / "t.mcap"), "--strict"]).exit_code == 1


def test_late_ticks_over_the_stage_share_fail_the_verdict_and_flown(tmp_path: Path) -> None:
    """Before: CLEAR and FLOWN with 60 of 200 ticks late."""
    a = analyze(read_log(write_known_log(tmp_path / "l.mcap", late_ticks=60)))
    assert a.solve.n_tick_deadline_misses == 60
    assert a.verdict == "violated"
    want = "60 of 200 control ticks late (30.0 %), over the bound 1 % (2 ticks) by 58"
    assert a.verdict_reasons == [want + " (deadline 25 ms)"]
    assert want in a.flown_reasons and not a.flown  # (the constructed run ends in the air, too)
    j = a.to_json_dict()
    assert j["limits"]["max_late_tick_share"] == 0.01 and j["limits"]["tracking_limit_m"] == pytest.approx(0.3)


def test_late_ticks_within_the_share_are_clear(tmp_path: Path) -> None:
    a = analyze(read_log(write_known_log(tmp_path / "ok.mcap", late_ticks=2)))  # 1 % of 200
    assert a.solve.n_tick_deadline_misses == 2 and a.verdict == "clear"
    assert not any("late" in x for x in a.flown_reasons)


def _summary(**kw) -> RunSummary:
    s = RunSummary(drone_names=["a", "b"], min_separation_m=2.0, min_separation_limit_m=0.8,
                   tracking_max_m=[0.1, 0.2], max_height_m=[1.5, 1.5], tracking_limit_m=0.3, ticks=2427)
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def test_flight_verdict_judges_late_ticks_against_the_stage_share() -> None:
    """fly/simulate and the report agree: the same bound, the same sentence."""
    assert Stage.model_fields["max_late_tick_share"].default == 0.01
    assert flight_verdict(_summary(deadline_misses=24), landed=["a", "b"]).flown
    v = flight_verdict(_summary(deadline_misses=276), landed=["a", "b"])
    assert v.reasons == ("276 of 2427 control ticks late (11.4 %), over the bound 1 % (24 ticks) by 252",)
    assert flight_verdict(_summary(deadline_misses=276), landed=["a", "b"], max_late_tick_share=0.2).flown


def test_the_bound_at_its_default_leaves_the_show_hash_unchanged() -> None:
    show = known_show()
    assert "max_late_tick_share" not in show.stage.model_dump(mode="json")
    other = show.stage.model_copy(update={"max_late_tick_share": 0.05})
    assert other.model_dump(mode="json")["max_late_tick_share"] == 0.05
    assert Stage.model_validate(other.model_dump(mode="json")).max_late_tick_share == 0.05


# --- findings only where they are findings ---------------------------------------------------------
def test_touch_down_is_not_a_fence_finding(tmp_path: Path) -> None:
    """Before: "closest to outer fence 0.050 m" (charlie 5 cm over the floor as it landed)."""
    a = analyze(read_log(write_known_log(tmp_path / "land.mcap", landing=True)))
    assert a.fence.face == "y_max" and a.fence.min_m == pytest.approx(0.771)  # bravo, a wall: a figure
    assert a.verdict == "clear"
    out = runner.invoke(app, ["report", str(tmp_path / "land.mcap")]).output
    assert "closest 0.0" not in out and "outer fence" in out


def _old_fence_min(p: np.ndarray, stage: Stage) -> float:
    """The judgement before the fix: the floor skipped only for a drone on the ground."""
    g = stage.geofence
    faces = np.concatenate([p - np.asarray(g.min_m), np.asarray(g.max_m) - p], axis=-1)
    faces[..., 2] = np.where(p[..., 2] - stage.ground_z_m <= GROUND_TOLERANCE_M, np.inf, faces[..., 2])
    return float(np.nanmin(faces.min(axis=-1)))


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (6, 3, 3), elements=st.floats(-1.0, 11.0)))
def test_an_excursion_is_judged_as_before(p) -> None:
    """Only distances above zero are left out: every run outside the fence is still outside, by as much."""
    stage = known_show().stage
    old = _old_fence_min(p, stage)
    new = fence(np.arange(p.shape[0]) / RATE_HZ, p, stage).min_m
    assert (new < 0) == (old < 0)
    if old < 0:
        assert new == pytest.approx(old)


# --- events grouped by drone and kind ------------------------------------------------------------------
def _events() -> list[Event]:
    ev = [Event(1.0 + 0.1 * k, EventKind.FALLBACK, (2,), f"solver error {k}", float(k), 0.0) for k in range(30)]
    ev += [Event(2.0 + k, EventKind.LOCALIZATION_LOST, (1,), "bravo lost its pose") for k in range(3)]
    ev += [Event(0.5 + k, EventKind.DEADLINE_MISS, (), "control tick late", 0.03 + 0.01 * k, 0.025) for k in range(4)]
    ev += [Event(3.0, EventKind.SEPARATION_VIOLATION, (0, 1), "alpha and bravo too close", 0.7, 0.8)]
    ev += [Event(2.5, EventKind.FALLBACK, (1,), "bravo solver error")]
    return ev


def test_events_are_grouped_by_drone_and_kind() -> None:
    groups = event_groups(_events())
    assert [(g.drones, g.kind.name, g.count) for g in groups] == [
        ((), "DEADLINE_MISS", 4), ((0, 1), "SEPARATION_VIOLATION", 1), ((1,), "LOCALIZATION_LOST", 3),
        ((1,), "FALLBACK", 1), ((2,), "FALLBACK", 30)]
    miss = groups[0]
    assert miss.first_s == 0.5 and miss.last_s == 3.5 and miss.value_min == pytest.approx(0.03)
    assert miss.value_max == pytest.approx(0.06) and miss.limit == 0.025


def test_the_report_shows_events_grouped(tmp_path: Path, monkeypatch) -> None:
    """Before: 39 rows in time order, the first 20 shown (charlie's fallbacks hid the rest)."""
    import dataclasses

    from showctl.report import plots
    from showctl.report.html import render_html

    monkeypatch.setattr(plots, "report_figures", lambda r: dict.fromkeys(
        ("min_distance", "fence_distance", "paths", "tracking", "solve_time", "localization", "constraint_activity"),
        b"png"))  # the tables are tested here, the plots elsewhere
    from showctl.report.terminal import events_table
    from rich.console import Console

    a = analyze(read_log(write_known_log(tmp_path / "e.mcap")))
    a = dataclasses.replace(a, safety_events=sorted(_events(), key=lambda e: e.t_s))
    console = Console(width=200, record=True)
    console.print(events_table(a))
    out = console.export_text()
    rows = [line for line in out.splitlines() if line.startswith("│")]
    assert len(rows) == 5, out
    assert re.search(r"│ charlie\s+│ FALLBACK\s+│\s+30 │ 1\.00 s", out), out
    assert re.search(r"│ \(fleet\)\s+│ DEADLINE_MISS\s+│\s+4 │", out), out
    assert "alpha, bravo" in out
    page = render_html([a])
    assert page.count("<td>FALLBACK</td>") == 2 and "39 events in 5 groups" in page
    assert [g["count"] for g in a.to_json_dict()["safety_event_groups"]] == [4, 1, 3, 1, 30]


# --- full numbers when piped ------------------------------------------------------------------------------
def test_a_report_piped_to_a_file_keeps_every_number_whole(tmp_path: Path, known_log: Path) -> None:
    """Before: at 80 columns the drones table cut its numbers ("0.0…")."""
    res = runner.invoke(app, ["report", str(known_log)], env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    assert "…" not in res.output
    data = json.loads(runner.invoke(app, ["report", str(known_log), "--json"]).output)
    for rms, mx in zip(data["tracking"]["rms_m"], data["tracking"]["max_m"]):
        assert re.search(rf"│ {rms:.3f} │ {mx:.3f} │", res.output), res.output
    for name in ("alpha", "bravo", "charlie"):
        assert re.search(rf"│ {name}\s+│ landed|│ {name}\s+│ in the air", res.output), res.output
    # no line is folded: each row of the drones table is one line
    assert len([ln for ln in res.output.splitlines() if re.match(r"│ (alpha|bravo|charlie) ", ln)]) >= 6


def test_two_logs_piped_keep_their_numbers(tmp_path: Path, known_log: Path) -> None:
    b = write_known_log(tmp_path / "b.mcap", tracking_off_m=4.1)
    res = runner.invoke(app, ["report", str(known_log), str(b)], env={"COLUMNS": "60"})
    assert res.exit_code == 0 and "…" not in res.output and "run B" in res.output and "comparison" in res.output
    assert "VIOLATED" in res.output and "by 3.80 m" in res.output
    assert N_TICKS == 200  # the fixture the figures above were read from
