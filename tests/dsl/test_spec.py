"""The language's models: strictness, suggestions, locations, formations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from showctl.dsl import formation_points, load_spec
from showctl.dsl.formations import FormationSizeError, FormationSpec, rotation_matrix
from showctl.errors import ShowError

BASE = """\
show: t
stage:
  geofence: {min: [-5, -5, 0], max: [5, 5, 4]}
fleet:
  count: 2
  home: [[-1, 0, 0], [1, 0, 0]]
sequence:
  - takeoff: {height: 1, duration: 3s}
  - land: {duration: 3s}
"""


def test_minimal_show_loads() -> None:
    spec = load_spec(BASE)
    assert spec.fleet.drone_names == ("d00", "d01")
    assert spec.sequence[0].kind == "takeoff"
    assert spec.stage.to_stage().d_safe_m == pytest.approx(1.1)


def test_unknown_key_suggests_and_points_at_the_key() -> None:
    text = BASE.replace("{height: 1, duration: 3s}", "{height: 1, duraton: 3s}")
    with pytest.raises(ShowError) as err:
        load_spec(text)
    e = err.value
    assert "unknown key 'duraton'" in e.message and "did you mean 'duration'" in e.message
    assert e.hint == "did you mean 'duration'?"
    assert (e.line, e.column) == (8, 26)  # the "d" of duraton


def test_unknown_top_level_and_move_keys() -> None:
    with pytest.raises(ShowError, match="did you mean 'sequence'"):
        load_spec(BASE.replace("sequence:", "sequense:"))
    with pytest.raises(ShowError, match="did you mean 'takeoff'") as err:
        load_spec(BASE.replace("- takeoff:", "- takeof:"))
    assert err.value.line == 8


def test_missing_key() -> None:
    text = BASE.replace("  geofence: {min: [-5, -5, 0], max: [5, 5, 4]}\n", "  min_separation: 1\n")
    with pytest.raises(ShowError, match="geofence") as err:
        load_spec(text)
    assert err.value.line == 3 and err.value.hint == "add the missing key"


@pytest.mark.parametrize("bad", [".nan", ".inf", "-.inf"])
def test_nan_and_inf_rejected(bad: str) -> None:
    with pytest.raises(ShowError) as err:
        load_spec(BASE.replace("height: 1,", f"height: {bad},"))
    assert err.value.line == 8


def test_inverted_geofence_and_empty_fleet() -> None:
    with pytest.raises(ShowError, match="below max") as err:
        load_spec(BASE.replace("max: [5, 5, 4]", "max: [5, -6, 4]"))
    assert err.value.line == 3
    with pytest.raises(ShowError, match="count"):
        load_spec(BASE.replace("count: 2", "count: 0"))
    with pytest.raises(ShowError, match="2 homes listed for 3"):
        load_spec(BASE.replace("count: 2", "count: 3"))


def test_zero_and_negative_durations_fail_at_compile_with_line() -> None:
    from showctl.choreo import compile_show

    for bad in ("0s", "-2s"):
        with pytest.raises(ShowError, match="positive") as err:
            compile_show(BASE.replace("duration: 3s}\n  - land", f"duration: {bad}}}\n  - land"))
        assert err.value.line == 8


def test_step_needs_exactly_one_move() -> None:
    with pytest.raises(ShowError, match="exactly one move"):
        load_spec(BASE.replace("  - land: {duration: 3s}", "  - land: {duration: 3s}\n    hold: 2s"))


def test_formation_line_circle_grid() -> None:
    line = FormationSpec.model_validate({"line": {"start": [0, 0, 1], "end": [4, 0, 1]}})
    np.testing.assert_allclose(formation_points(line, 3), [[0, 0, 1], [2, 0, 1], [4, 0, 1]])
    circle = FormationSpec.model_validate({"circle": {"radius": 2, "center": [0, 0, 1]}})
    pts = formation_points(circle, 4)
    np.testing.assert_allclose(pts, [[2, 0, 1], [0, 2, 1], [-2, 0, 1], [0, -2, 1]], atol=1e-12)
    grid = FormationSpec.model_validate({"grid": {"rows": 2, "cols": 3, "spacing": 2}})
    pts = formation_points(grid, 5)
    assert pts.shape == (6, 3)
    np.testing.assert_allclose(pts[0], [-2, -1, 0])
    np.testing.assert_allclose(pts[-1], [2, 1, 0])


def test_placement_center_rotation_scale() -> None:
    f = FormationSpec.model_validate(
        {"points": [[1, 0, 0]], "center": [10, 0, 2], "rotation": 90, "scale": 2}
    )
    # R_z(90°)·(2·[1, 0, 0]) = [0, 2, 0], then + centre.
    np.testing.assert_allclose(formation_points(f, 1), [[10, 2, 2]], atol=1e-12)
    r = rotation_matrix(_rot(roll=90))
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # roll stands the xy plane up


def _rot(**kw):  # type: ignore[no-untyped-def]
    from showctl.dsl.formations import RotationSpec

    return RotationSpec(**kw)


def test_helix_points_equally_spaced_along_the_curve() -> None:
    spiral = FormationSpec.model_validate({"spiral": {"radius": 1, "radius_end": 10, "turns": 3}})
    pts = formation_points(spiral, 60)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert gaps.max() / gaps.min() < 1.1
    helix = FormationSpec.model_validate({"helix": {"radius": 2, "turns": 1, "height": 3}})
    pts = formation_points(helix, 5)
    np.testing.assert_allclose(pts[:, 2], [0, 0.75, 1.5, 2.25, 3.0])
    np.testing.assert_allclose(pts[1, :2], [0, 2], atol=1e-9)


def test_too_few_points() -> None:
    f = FormationSpec.model_validate({"points": [[0, 0, 1], [2, 0, 1]]})
    with pytest.raises(FormationSizeError, match="2 points for 3 drones"):
        formation_points(f, 3)


def test_csv_formation(tmp_path: Path) -> None:
    (tmp_path / "pts.csv").write_text("name,z,x,y\na,1,0,0\nb,2,3,4\n")
    f = FormationSpec.model_validate({"csv": "pts.csv"})
    np.testing.assert_allclose(formation_points(f, 2, tmp_path), [[0, 0, 1], [3, 4, 2]])
    (tmp_path / "bad.csv").write_text("1,2\n")
    with pytest.raises(FormationSizeError):
        formation_points(FormationSpec.model_validate({"csv": {"file": "bad.csv"}}), 1, tmp_path)
    with pytest.raises(FormationSizeError, match="cannot read"):
        formation_points(FormationSpec.model_validate({"csv": "missing.csv"}), 1, tmp_path)


def test_formation_needs_one_shape() -> None:
    with pytest.raises(ShowError, match="exactly one shape"):
        load_spec(BASE + "formations:\n  x: {center: [0, 0, 1]}\n")


def test_schema_is_json() -> None:
    import json

    from showctl.dsl import ShowSpec

    schema = json.loads(json.dumps(ShowSpec.model_json_schema()))
    assert "sequence" in schema["properties"]
    assert math.isfinite(len(schema["$defs"]))
