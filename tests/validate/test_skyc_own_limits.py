"""Issue 15, defects 9 and 10: a real Skybrush show judged by its own validation block, with a
stated clearance tolerance.

The show is the real reference file (tests/validate/real_skyc.py) with a validation block added
and drone_02 moved: 3e-5 m (rounding, homes 4.99997 m apart) or 2 mm (a real violation).
"""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.formats.skyc import read_skyc
from showctl.stage import Stage
from showctl.validate import validate_show

from .real_skyc import REFERENCE, variant
from .shows import hover, line, make_show

pytestmark = pytest.mark.skipif(not REFERENCE.exists(), reason="shared/reference/formats not found")

runner = CliRunner()

CLEARANCE_KINDS = {"separation", "skyc:minDistance", "home_spacing", "takeoff_spacing", "landing_spacing"}
PLATFORM_KINDS = {"horizontal_speed", "climb_speed", "descent_speed", "horizontal_accel", "yaw_rate", "tilt", "battery"}
# limits the reference show meets: it climbs at 1.44 m/s (bebop2 allows 1.0), flies at 15.72 m
# at most, never moves horizontally
OWN_BLOCK = {"minDistance": 5.0, "maxAltitude": 20.0, "maxVelocityXY": 3.0, "maxVelocityZ": 2.0,
             "maxAccelerationXY": 2.0}


def _validate(path, *args: str) -> tuple[int, dict]:
    r = runner.invoke(app, ["validate", str(path), "--json", "--no-interference", *args])
    assert r.exit_code in (0, 1), r.output
    return r.exit_code, json.loads(r.stdout)


def _errors(data: dict) -> list[dict]:
    return [f for f in data["findings"] if f["severity"] == "error"]


# --- defect 9: tolerance ---------------------------------------------------------------------
def test_skyc_homes_4_99997_m_apart_meet_min_distance_5(tmp_path):
    path = variant(tmp_path, {"minDistance": 5.0}, shift_m=3e-5)
    show = read_skyc(path)
    assert show.stage.min_separation_m == 5.0
    report = validate_show(show)
    bad = [f.message for f in report.errors if f.kind in CLEARANCE_KINDS]
    assert bad == []
    sep = next(p for p in report.peaks if p.kind == "separation")
    assert sep.value == pytest.approx(4.99997, abs=1e-6)  # still measured and shown as it is


def test_skyc_pair_2_mm_short_of_min_distance_is_reported(tmp_path):
    path = variant(tmp_path, {"minDistance": 5.0}, shift_m=2e-3)
    report = validate_show(read_skyc(path))
    kinds = {f.kind for f in report.errors}
    assert {"separation", "home_spacing", "takeoff_spacing", "landing_spacing"} <= kinds
    for f in report.errors:
        if f.kind in CLEARANCE_KINDS:
            assert f.measured == pytest.approx(4.998, abs=1e-6)
            assert f.limit == 5.0


def _printed_distances(message: str) -> list[float]:
    return [float(x) for x in re.findall(r"(\d+\.\d+) m\b", message)]


def test_reported_clearance_violation_visibly_violates():
    # no tolerance: 4.99997 m breaks a 5 m minimum, and the message must show that it does
    stage = Stage(geofence={"min_m": (-10, -10, 0), "max_m": (10, 10, 6)}, min_separation_m=5.0,
                  clearance_tolerance_m=0.0)
    show = make_show([hover([0, 0, 2], 0, 5), hover([4.99997, 0, 2], 0, 5)], stage=stage)
    report = validate_show(show)
    found = {f.kind: f for f in report.errors}
    assert {"separation", "home_spacing", "takeoff_spacing", "landing_spacing"} <= set(found)
    for kind in ("separation", "home_spacing", "takeoff_spacing", "landing_spacing"):
        printed = _printed_distances(found[kind].message)
        assert printed and min(printed) < 5.0, found[kind].message


def test_cli_table_shows_the_violating_digits(tmp_path):
    stage = Stage(geofence={"min_m": (-10, -10, 0), "max_m": (10, 10, 6)}, min_separation_m=5.0,
                  clearance_tolerance_m=0.0)
    path = make_show([hover([0, 0, 2], 0, 5), hover([4.99997, 0, 2], 0, 5)], stage=stage).save(tmp_path / "s.showc")
    r = runner.invoke(app, ["validate", str(path), "--no-interference"], env={"COLUMNS": "200"})
    assert r.exit_code == 1
    assert "5.000 m apart" not in r.output and "closest 5.000 m" not in r.output
    # the findings table: measured then limit; the peaks table: value then limit
    assert re.search(r"│ 4\.99997 m\s*│ 5\.000 m\s*│", r.output), r.output
    assert re.search(r"separation\s*│ 4\.99997 m\s*│ 5\.000", r.output), r.output


# --- defect 10: a .skyc with its own block is judged by it ------------------------------------
def test_skyc_with_own_block_is_judged_by_it_only(tmp_path):
    code, data = _validate(variant(tmp_path, OWN_BLOCK))
    assert [f["message"] for f in _errors(data)] == []
    assert code == 0
    assert not PLATFORM_KINDS & {p["kind"] for p in data["peaks"]}
    # and the report says what it did not check, and why
    note = [f for f in data["findings"] if f["kind"] == "platform_not_checked"]
    assert len(note) == 1 and note[0]["severity"] == "warning"
    assert "--profile" in note[0]["message"] and "settings.validation" in note[0]["message"]


def test_skyc_with_own_block_and_a_profile_is_judged_by_both(tmp_path):
    code, data = _validate(variant(tmp_path, OWN_BLOCK), "--profile", "bebop2")
    assert code == 1
    assert {f["kind"] for f in _errors(data)} == {"climb_speed"}  # 1.44 m/s, bebop2 climbs at 1 m/s
    assert not [f for f in data["findings"] if f["kind"] == "platform_not_checked"]


def test_skyc_breaking_its_own_block_is_not_clear(tmp_path):
    code, data = _validate(variant(tmp_path, {**OWN_BLOCK, "maxVelocityZ": 1.2}))
    assert code == 1
    assert {f["kind"] for f in _errors(data)} == {"skyc:maxVelocityZ"}


def test_skyc_without_a_block_is_judged_by_the_default_profile(tmp_path):
    code, data = _validate(variant(tmp_path, None))
    assert code == 1
    assert {f["kind"] for f in _errors(data)} == {"climb_speed"}


def test_speed_violation_message_visibly_violates():
    # 3.50001 m/s on a 3.5 m/s profile is a violation (exact extreme); "3.5 m/s (limit 3.5)" hides it
    show = make_show([line([-8, 0, 2], [3.50001, 0, 0], 0, 1), hover([5, 5, 2], 0, 1)])
    f = next(f for f in validate_show(show).errors if f.kind == "horizontal_speed")
    printed = float(re.match(r"horizontal speed (\S+) m/s", f.message).group(1))
    assert printed > 3.5, f.message
