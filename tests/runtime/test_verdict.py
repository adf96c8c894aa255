"""The flight verdict: "flown" only when measured true (showctl.runtime.verdict)."""

from __future__ import annotations

from showctl.fleet.mavlink_failsafe import judge_arducopter
from showctl.runtime.summary import RunSummary
from showctl.runtime.verdict import flight_verdict


def _summary(**kw) -> RunSummary:
    s = RunSummary(drone_names=["a", "b"], min_separation_m=2.0, min_separation_limit_m=0.8,
                   tracking_max_m=[0.1, 0.2], max_height_m=[1.5, 1.5], tracking_limit_m=0.3)
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def test_a_clean_flight_is_flown() -> None:
    v = flight_verdict(_summary(), landed=["a", "b"])
    assert v.flown and v.text == "FLOWN"


def test_drones_that_never_left_the_ground_fail_the_verdict() -> None:
    v = flight_verdict(_summary(max_height_m=[0.01, 1.5]), landed=["a", "b"])
    assert not v.flown and v.reasons == ("never left the ground: a",)


def test_every_reason_is_named() -> None:
    v = flight_verdict(_summary(tracking_max_m=[0.35, 0.1], min_separation_m=0.5, min_separation_pair=("a", "b")),
                       landed=["a"], released=["b"], left_armed=["a"])
    assert not v.flown
    text = " | ".join(v.reasons)
    assert "released to their autopilots mid-show: b" in text
    assert "hard minimum separation broken: a and b 0.500 m apart (limit 0.8 m)" in text
    assert "tracked worse than the bound 0.30 m: a 0.35 m" in text
    assert "left armed: a" in text
    assert "not on the ground at the end" not in text  # b was released, not missing


def test_a_drone_still_in_the_air_is_not_flown() -> None:
    v = flight_verdict(_summary(), landed=["a"])
    assert v.reasons == ("not on the ground at the end: b",)


def test_arducopter_preflight_judges_failsafes_and_flags_what_it_cannot_read() -> None:
    ok = {"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 5, "FS_OPTIONS": 16, "GUID_TIMEOUT": 3, "FENCE_ENABLE": 1,
          "FENCE_ACTION": 2, "BATT_MONITOR": 4, "BATT_FS_LOW_ACT": 1, "BATT_FS_CRT_ACT": 7}
    assert judge_arducopter("d1", "4.7.0-dev", ok) == []
    bad = {**ok, "FS_GCS_ENABLE": 1, "FENCE_ACTION": 1, "GUID_TIMEOUT": 10, "BATT_FS_CRT_ACT": 2}
    msgs = [f.message for f in judge_arducopter("d1", "4.7.0-dev", bad)]
    assert len(msgs) == 4 and all(f.severity == "error" for f in judge_arducopter("d1", "4.7.0-dev", bad))
    assert any("rtl" in m for m in msgs) and any("FENCE_ACTION = 1" in m for m in msgs)
    assert any("GUID_TIMEOUT = 10 s" in m for m in msgs) and any("BATT_FS_CRT_ACT = 2 (RTL)" in m for m in msgs)
    partial = {k: v for k, v in ok.items() if k != "GUID_TIMEOUT"}
    (f,) = judge_arducopter("d1", "4.7.0-dev", partial)
    assert f.severity == "error" and "not readable: GUID_TIMEOUT" in f.message and "could not run" in f.message


def test_an_error_message_with_markup_is_shown_as_written() -> None:
    """A user's string in an error ("[/]" in a path or name) is printed as written, exit 2, no
    rich.errors.MarkupError (issue 20 item 8)."""
    from typer.testing import CliRunner

    from showctl.cli import app

    r = CliRunner().invoke(app, ["compile", "/nonexistent/[bold]x[/].yaml"])
    assert r.exit_code == 2 and "[bold]x[/].yaml" in r.output, r.output


def test_the_late_tick_bound_is_the_runs_own_stage_not_only_the_default() -> None:
    """The runner and the conductor put the stage's bound in the summary; the verdict judges by it."""
    from showctl.runtime.summary import RunSummary
    from showctl.runtime.verdict import flight_verdict

    s = RunSummary(drone_names=["a"], max_height_m=[2.0], tracking_max_m=[0.0], ticks=100, deadline_misses=3)
    assert any("3 of 100 control ticks late" in r for r in flight_verdict(s, landed=["a"]).reasons)  # 1 % default
    s.max_late_tick_share = 0.05
    assert flight_verdict(s, landed=["a"]).flown
    assert not flight_verdict(s, landed=["a"], max_late_tick_share=0.01).flown  # an explicit bound wins
