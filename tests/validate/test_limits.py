"""Each static check: a failing and a passing show, with hand-computed measurements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.platform import PlatformProfile
from showctl.stage import Geofence, Music, Stage
from showctl.validate import validate_show

from .shows import hover, kinds, line, make_show, only, poly

FENCE = Geofence(min_m=(-10, -10, 0), max_m=(10, 10, 6))
BULGE = ([[4, 0, 2, 0], [2, 0, 0, 0], [-1, 0, 0, 0]],)


def solo(*pieces, breaks=(0.0, 1.0), **kw):
    """One drone flying the given piece(s), and a far-away hovering second drone."""
    return make_show([poly(list(breaks), *pieces, source=2), hover([-8, -8, 2], breaks[0], breaks[-1])], **kw)


# --- geofence (exact extreme between samples) ------------------------------------------------
def test_geofence_bulge_is_measured_exactly():
    # x(τ) = 4 + 2τ − τ² on [0, 2] peaks at τ = 1 with x = 5; the fence ends at x = 4.8: 0.2 m out
    stage = Stage(geofence=Geofence(min_m=(-10, -10, 0), max_m=(4.8, 10, 6)))
    report = validate_show(solo(*BULGE, breaks=(0.0, 2.0), stage=stage))
    f = only(report, "geofence")
    assert f.severity == "error" and f.drones == ["d0"]
    assert f.measured == pytest.approx(0.2, abs=1e-9)
    assert f.t_s == pytest.approx(1.0, abs=1e-6)
    assert f.source == "show.yaml:12:5 (move 2)"


def test_geofence_inside_is_clear():
    stage = Stage(geofence=Geofence(min_m=(-10, -10, 0), max_m=(5.5, 10, 6)))
    report = validate_show(solo(*BULGE, breaks=(0.0, 2.0), stage=stage))
    assert "geofence" not in kinds(report)
    assert report.clear
    peak = next(p for p in report.peaks if p.kind == "fence_clearance")
    assert peak.value == pytest.approx(0.5, abs=1e-9)  # x = 5 against 5.5


# --- ground ----------------------------------------------------------------------------------
def test_dip_below_ground():
    # z(τ) = 0.5 − 2.4τ + 2.4τ²: minimum at τ = 0.5 is −0.1
    stage = Stage(geofence=Geofence(min_m=(-10, -10, -1), max_m=(10, 10, 6)))
    f = only(validate_show(solo([[0, 0, 0.5, 0], [0, 0, -2.4, 0], [0, 0, 2.4, 0]], stage=stage)), "ground")
    assert f.measured == pytest.approx(0.1, abs=1e-9) and f.t_s == pytest.approx(0.5)


def test_above_ground_is_clear():
    report = validate_show(solo([[0, 0, 0.7, 0], [0, 0, -2.4, 0], [0, 0, 2.4, 0]]))
    assert "ground" not in kinds(report)


# --- speeds, acceleration, yaw rate ---------------------------------------------------------
@pytest.mark.parametrize(
    ("kind", "velocity", "measured"),
    [
        ("horizontal_speed", [3.2, 2.4, 0], 4.0),  # |(3.2, 2.4)| = 4.0 > 3.5
        ("climb_speed", [0, 0, 1.2], 1.2),  # > 1.0
        ("descent_speed", [0, 0, -0.9], 0.9),  # > 0.8
    ],
)
def test_speed_limits_fail(kind, velocity, measured):
    report = validate_show(solo([[0, 0, 3, 0], [*velocity, 0]]))
    f = only(report, kind)
    assert f.severity == "error" and f.measured == pytest.approx(measured, abs=1e-9)
    assert not report.clear


@pytest.mark.parametrize("velocity", [[2.4, 1.8, 0], [0, 0, 0.9], [0, 0, -0.7]])
def test_speed_limits_pass(velocity):
    report = validate_show(solo([[0, 0, 3, 0], [*velocity, 0]]))
    assert not kinds(report, "error") & {"horizontal_speed", "climb_speed", "descent_speed"}


def test_horizontal_acceleration():
    # x = 1.5 τ² → a = 3 m/s² > 2.5 (speed reaches 3 m/s, within 3.5)
    f = only(validate_show(solo([[0, 0, 3, 0], [0, 0, 0, 0], [1.5, 0, 0, 0]])), "horizontal_accel")
    assert f.measured == pytest.approx(3.0, abs=1e-9)
    report = validate_show(solo([[0, 0, 3, 0], [0, 0, 0, 0], [1.0, 0, 0, 0]]))
    assert "horizontal_accel" not in kinds(report)


def test_yaw_rate():
    f = only(validate_show(solo([[0, 0, 3, 0], [0, 0, 0, -2.0]])), "yaw_rate")
    assert f.measured == pytest.approx(2.0) and f.limit == pytest.approx(math.radians(100))
    assert "yaw_rate" not in kinds(validate_show(solo([[0, 0, 3, 0], [0, 0, 0, 1.5]])))


# --- tilt from the dynamic model -------------------------------------------------------------
def test_tilt_needed_by_acceleration_plus_drag():
    # a = 2.4 m/s² from rest for 1 s: at the end v = 2.4, |a + k v| = 2.4 (1 + 0.57634)
    # tilt = atan(3.7832 / 9.81) = 0.36832 rad = 21.1° > 20°
    k = PlatformProfile().drag_per_s[0]
    expected = math.atan(2.4 * (1 + k) / 9.81)
    f = only(validate_show(solo([[0, 0, 3, 0], [0, 0, 0, 0], [1.2, 0, 0, 0]])), "tilt")
    assert f.measured == pytest.approx(expected, abs=1e-9)
    assert f.t_s == pytest.approx(1.0)
    assert expected > math.radians(20)


def test_tilt_uses_the_body_axes():
    # flying along +y with yaw 90°: it is body x (forward) that tilts, with drag k_x
    k = PlatformProfile().drag_per_s[0]
    report = validate_show(solo([[0, 0, 3, math.pi / 2], [0, 0, 0, 0], [0, 1.2, 0, 0]]))
    assert only(report, "tilt").measured == pytest.approx(math.atan(2.4 * (1 + k) / 9.81), abs=1e-9)


def test_gentle_acceleration_needs_little_tilt():
    report = validate_show(solo([[0, 0, 3, 0], [0, 0, 0, 0], [0.75, 0, 0, 0]]))
    assert "tilt" not in kinds(report)
    peak = next(p for p in report.peaks if p.kind == "tilt")
    kx, ky = PlatformProfile().drag_per_s
    # the pieces were cleared by the yaw-free bound atan(|a_h + k v_h| / G) with the larger drag
    # (body y); the true need (body x, yaw 0) is atan(1.5 (1 + k_x) / 9.81)
    assert not peak.exact
    assert peak.value == pytest.approx(math.atan(1.5 * (1 + ky) / 9.81), abs=1e-9)
    assert peak.value >= math.atan(1.5 * (1 + kx) / 9.81)


# --- battery ---------------------------------------------------------------------------------
def test_battery_budget():
    long = make_show([hover([0, 0, 2], 0, 1400), hover([3, 0, 2], 0, 1400)])
    f = only(validate_show(long, ), "battery")
    assert f.measured == pytest.approx(1400 + 180) and f.limit == 1500
    short = make_show([hover([0, 0, 2], 0, 1300), hover([3, 0, 2], 0, 1300)])
    assert "battery" not in kinds(validate_show(short))


# --- spots -----------------------------------------------------------------------------------
def test_takeoff_spots_too_close():
    show = make_show([hover([0, 0, 0], 0, 5), hover([0.5, 0, 0], 0, 5)], stage=Stage(geofence=FENCE))
    report = validate_show(show)
    assert {"home_spacing", "takeoff_spacing", "landing_spacing", "separation"} <= kinds(report, "error")
    assert only(report, "takeoff_spacing").measured == pytest.approx(0.5)


def test_start_away_from_home_and_landing_elsewhere():
    trajs = [line([0, 0, 0], [0.5, 0, 0], 0, 4), hover([5, 5, 0], 0, 4)]
    homes = np.array([[0.0, 0.0, 0.0], [5.0, 5.3, 0.0]])
    report = validate_show(make_show(trajs, homes=homes))
    assert only(report, "start_not_home").severity == "error"
    assert only(report, "start_not_home").measured == pytest.approx(0.3)
    end = only(report, "end_not_home")
    assert end.severity == "warning" and end.measured == pytest.approx(2.0)


def test_spots_spaced_and_at_home_are_clear():
    report = validate_show(make_show([hover([0, 0, 0], 0, 5), hover([2, 0, 0], 0, 5)]))
    assert report.clear
    assert not kinds(report) & {"home_spacing", "takeoff_spacing", "landing_spacing", "start_not_home"}


# --- joints ----------------------------------------------------------------------------------
def jumpy(origin: str):
    # x: 1 m/s on [0, 1], then 2.5 m/s from the same point: a 1.5 m/s velocity jump at t = 1
    return make_show(
        [poly([0, 1, 2], [[0, 0, 2, 0], [1, 0, 0, 0]], [[1, 0, 2, 0], [2.5, 0, 0, 0]], source=[1, 4]),
         hover([-8, -8, 2], 0, 2)],
        origin=origin,
    )


def test_velocity_jump_in_an_imported_show_is_a_warning():
    report = validate_show(jumpy("imported:skyc"))
    f = only(report, "velocity_jump")
    assert f.severity == "warning" and f.measured == pytest.approx(1.5) and f.t_s == 1.0
    assert f.source == "show.yaml:14:5 (move 4)"
    assert report.clear


def test_velocity_jump_in_a_compiled_show_is_an_error():
    assert only(validate_show(jumpy("compiled")), "velocity_jump").severity == "error"


def test_position_jump_is_an_error():
    show = make_show([poly([0, 1, 2], [[0, 0, 2, 0]], [[0.5, 0, 2, 0]]), hover([-8, -8, 2], 0, 2)],
                     origin="imported:skyc")
    assert only(validate_show(show), "position_jump").measured == pytest.approx(0.5)


def test_smooth_joint_has_no_finding():
    show = make_show([poly([0, 1, 2], [[0, 0, 2, 0], [1, 0, 0, 0]], [[1, 0, 2, 0], [1, 0, 0, 0]]),
                      hover([-8, -8, 2], 0, 2)], origin="imported:skyc")
    assert not kinds(validate_show(show)) & {"velocity_jump", "position_jump"}


# --- the .skyc's own thresholds --------------------------------------------------------------
def test_skyc_thresholds_are_checked():
    meta = {"skyc_validation": {"maxVelocityXY": 2.0, "maxAltitude": 2.5, "minDistance": 2.0,
                                "maxVelocityZ": 0.5, "maxAccelerationXY": 1.0}}
    # d0 flies at 3 m/s (horizontal) at z = 3; d1 hovers 1.5 m from d0's start
    show = make_show([line([0, 0, 3], [3, 0, 0], 0, 1), hover([0, 1.5, 2], 0, 1)],
                     origin="imported:skyc", metadata=meta)
    report = validate_show(show)
    assert only(report, "skyc:maxVelocityXY").measured == pytest.approx(3.0)
    assert only(report, "skyc:maxAltitude").measured == pytest.approx(3.0)
    f = only(report, "skyc:minDistance")
    assert f.measured == pytest.approx(np.hypot(1.5, 1.0)) and f.limit == 2.0  # at t = 0
    assert "separation" not in kinds(report)
    assert not report.clear


def test_skyc_thresholds_met_are_clear():
    meta = {"skyc_validation": {"maxVelocityXY": 4.0, "maxAltitude": 4.0, "minDistance": 1.5}}
    show = make_show([line([0, 0, 3], [3, 0, 0], 0, 1), hover([0, 3, 2], 0, 1)],
                     origin="imported:skyc", metadata=meta)
    report = validate_show(show)
    assert not {k for k in kinds(report) if k.startswith("skyc:")}
    assert report.clear


# --- the report ------------------------------------------------------------------------------
def test_bar_beat_is_given_when_the_show_has_music():
    music = Music(bpm=120, beats_per_bar=4, offset_s=0.0)
    f = only(validate_show(solo([[0, 0, 3, 0], [4.0, 0, 0, 0]], music=music)), "horizontal_speed")
    assert f.bar_beat == music.format(f.t_s)


def test_clear_report_json_roundtrip():
    import json

    report = validate_show(make_show([hover([0, 0, 2], 0, 5), hover([3, 0, 2], 0, 5)]))
    data = json.loads(json.dumps(report.to_json_dict()))
    assert data["clear"] is True and data["findings"] == []
    assert {p["kind"] for p in data["peaks"]} >= {"separation", "horizontal_speed", "tilt", "flight_time"}
