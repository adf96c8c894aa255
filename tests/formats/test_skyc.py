"""Skybrush .skyc export and import: round trips, the real file, hostile archives."""

from __future__ import annotations

import copy
import io
import json
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from showctl.errors import ShowError
from showctl.formats import skyc
from showctl.formats.skyc import read_skyc, skyc_document, velocity_jumps, write_skyc
from showctl.platform import load_profile

from .conftest import SKYC_REFERENCE


def _zip(members: dict[str, bytes | str]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _reference_members() -> dict[str, bytes]:
    with zipfile.ZipFile(SKYC_REFERENCE) as zf:
        return {n: zf.read(n) for n in zf.namelist() if not n.endswith("/")}


def _minimal_show_json(**over) -> dict:
    doc = {
        "version": 1,
        "swarm": {"drones": [{"type": "generic", "settings": {
            "home": [0.0, 0.0, 0.0],
            "trajectory": {"version": 1, "points": [[0, [0, 0, 0], []], [2, [0, 0, 2], []]]},
        }}]},
    }
    doc.update(over)
    return doc


# --- export → import -------------------------------------------------------------------------
def test_round_trip_reproduces_positions_within_1mm(circle_show, tmp_path):
    path = write_skyc(circle_show, tmp_path / "circle.skyc")
    back = read_skyc(path, profile=circle_show.profile)
    t = np.linspace(circle_show.start_s - 0.5, circle_show.end_s + 0.5, 5001)
    err = np.linalg.norm(
        back.trajectories.evaluate(t)[..., :3] - circle_show.trajectories.evaluate(t)[..., :3], axis=-1
    )
    assert err.max() < 1e-3
    assert back.drone_names == circle_show.drone_names
    np.testing.assert_allclose(back.homes_m, circle_show.homes_m, atol=1e-6)
    assert back.stage.geofence.min_m == pytest.approx(circle_show.stage.geofence.min_m)
    assert back.stage.geofence.max_m == pytest.approx(circle_show.stage.geofence.max_m)
    assert back.stage.min_separation_m == circle_show.stage.min_separation_m
    assert back.origin == "imported:skyc" and back.name == "circle test"
    assert back.warnings == ()
    assert back.metadata["skyc_validation"]["maxVelocityXY"] == circle_show.profile.max_horizontal_speed_mps
    # the resampled curves match velocity at every knot: no jumps anywhere, ground to ground
    assert velocity_jumps(back, tolerance_mps=1e-3) == []
    assert [s.label for s in back.sources] == ["d0 trajectory", "d1 trajectory", "d2 trajectory"]


def test_written_document_is_skybrush_shaped_in_the_stage_frame(circle_show, tmp_path):
    path = write_skyc(circle_show, tmp_path / "c.skyc")
    with zipfile.ZipFile(path) as zf:
        assert zf.namelist() == ["show.json"]
        doc = json.loads(zf.read("show.json"))
    assert doc["version"] == 1 and doc["environment"] == {"type": "indoor"}
    assert doc["meta"]["title"] == "circle test"
    own = doc["meta"]["showctl"]  # the time origin and the frame, stated
    assert own["time_origin"]["kind"] == "music" and own["time_origin"]["show_time_s"] == 0.0
    assert own["frame"]["name"] == "stage" and own["segment_times"] == "whole milliseconds"
    val = doc["settings"]["validation"]
    assert val["minDistance"] == 1.2 and val["maxAltitude"] == 8.0
    assert val["maxVelocityZ"] == 0.8 and val["maxVelocityZUp"] == 1.0
    drones = doc["swarm"]["drones"]
    assert len(drones) == 3 and all(d["type"] == "generic" for d in drones)
    s0 = drones[0]["settings"]
    assert s0["name"] == "d0"
    # indoor: the stage frame unchanged, as Skybrush uploads it (and as the Crazyswarm CSV holds it):
    # home of d0 is stage (3, 0, 0), 3 m to the audience's right
    assert s0["home"] == pytest.approx([3.0, 0.0, 0.0])
    traj = s0["trajectory"]
    assert traj["version"] == 1 and traj["takeoffTime"] == 0.0
    assert traj["points"][0] == [0.0, pytest.approx([3.0, 0.0, 0.0]), []]
    times = [p[0] for p in traj["points"]]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert all(abs(round(t * 1000) - t * 1000) < 1e-6 for t in times)  # whole milliseconds
    assert all(len(p[2]) in (0, 2) for p in traj["points"])
    # geofence box x ∈ [−6, 7], y ∈ [−5, 6]: its first corner unchanged
    poly = doc["settings"]["geofence"]["polygons"][0]
    assert poly["isInclusion"] is True
    assert poly["points"][0] == pytest.approx([-6.0, -5.0, 0.0])


def test_resampling_uses_fewer_segments_for_cubics(circle_show):
    doc = skyc_document(circle_show)
    n_points = [len(d["settings"]["trajectory"]["points"]) for d in doc["swarm"]["drones"]]
    # take-off and landing are quintic; each needs more than one cubic, but far fewer than 100
    assert all(10 < n < 200 for n in n_points)


def test_imported_file_round_trips_exactly(tmp_path):
    show = read_skyc(SKYC_REFERENCE)
    again = read_skyc(write_skyc(show, tmp_path / "again.skyc"))
    t = np.linspace(show.start_s - 1, show.end_s + 1, 2001)
    np.testing.assert_allclose(again.trajectories.evaluate(t), show.trajectories.evaluate(t), atol=1e-6)
    assert [v[:2] for v in velocity_jumps(again)] == [v[:2] for v in velocity_jumps(show)]


# --- the real Skybrush file ------------------------------------------------------------------
def test_real_skybrush_file_loads():
    show = read_skyc(SKYC_REFERENCE, profile=load_profile("generic_velocity"))
    assert show.n_drones == 3
    assert show.drone_names == ("drone_01", "drone_02", "drone_03")
    assert show.duration_s > 0
    assert show.start_s == pytest.approx(11.66)  # drone_01's takeoffTime
    # settings.home NWU (17.5, 10, 0) = 10 m west, 17.5 m north = ENU (−10, 17.5, 0)
    np.testing.assert_allclose(show.homes_m, [[-10, 17.5, 0], [-10, 12.5, 0], [-10, 7.5, 0]])
    # the first point NWU (17.5, 10, 1.0) at takeoffTime: not on the ground
    np.testing.assert_allclose(show.trajectories.trajectories[0].evaluate(11.66), [-10, 17.5, 1.0, 0.0])
    assert show.trajectories.trajectories[2].end_s == pytest.approx(12.21 + 10.0)
    assert any("geofence" in w for w in show.warnings)
    assert show.origin == "imported:skyc" and show.name == "Test show for Skybrush Live Demo"
    assert show.profile.name == "generic_velocity"
    assert show.stage.min_separation_m == 0.8  # no validation block: the default
    assert "skyc_validation" not in show.metadata
    assert [s.label for s in show.sources] == [f"drone_0{i} trajectory" for i in (1, 2, 3)]
    assert all(s.file == str(SKYC_REFERENCE) for s in show.sources)
    assert show.trajectories.source_at(15.0).tolist() == [0, 1, 2]
    # the default fence holds every point and home with the 1 m pad
    pts = show.trajectories.evaluate(np.linspace(show.start_s, show.end_s, 400))[..., :3]
    assert np.all(show.stage.geofence.signed_distance(pts) >= 1.0 - 1e-9)
    assert np.all(show.stage.geofence.signed_distance(show.homes_m) >= 1.0 - 1e-9)


def test_velocity_jumps_of_the_real_file():
    jumps = [j for j in velocity_jumps(read_skyc(SKYC_REFERENCE)) if j[0] == 0]
    # drone_01 climbs 0.72 m per 0.5 s (1.44 m/s) from rest at 11.66 s, its last segment climbs
    # 0.33 m in 0.5 s (0.66 m/s, a change of 0.78 m/s at 21.16 s) and it stops at 21.66 s.
    assert [(d, round(t, 6), round(v, 6)) for d, t, v in jumps] == [
        (0, 11.66, 1.44), (0, 21.16, 0.78), (0, 21.66, 0.66)
    ]
    # the 6.04 → 6.75 step (1.42 m/s) differs by 0.02 m/s: listed only below the default tolerance
    fine = [j for j in velocity_jumps(read_skyc(SKYC_REFERENCE), 0.01) if j[0] == 0]
    assert len(fine) == 5


# --- import of optional content ----------------------------------------------------------------
def test_names_validation_geofence_and_bezier_segments(tmp_path):
    doc = _minimal_show_json(
        settings={
            "validation": {"minDistance": 1.5, "maxAltitude": 6.0},
            "geofence": {"version": 1, "polygons": [
                {"isInclusion": True, "points": [[-4, -4], [4, -4], [4, 4], [-4, 4]]}]},
        }
    )
    st_ = doc["swarm"]["drones"][0]["settings"]
    st_["name"] = "alpha"
    # quadratic then cubic: NWU control points
    st_["trajectory"]["points"] += [[3, [1, 0, 2], [[0.5, 0, 2.5]]], [4, [1, 1, 2], [[1, 0.3, 2], [1, 0.6, 2]]]]
    p = tmp_path / "s.skyc"
    p.write_bytes(_zip({"show.json": json.dumps(doc)}))
    show = read_skyc(p)
    assert show.drone_names == ("alpha",)
    assert show.stage.min_separation_m == 1.5
    assert show.stage.geofence.min_m == (-4.0, -4.0, -1.0) and show.stage.geofence.max_m == (4.0, 4.0, 6.0)
    assert show.metadata["skyc_validation"] == {"minDistance": 1.5, "maxAltitude": 6.0}
    tr = show.trajectories.trajectories[0]
    # quadratic midpoint: (P0 + 2 P1 + P2) / 4 in NWU = (0.5, 0, 2.25) → ENU (0, 0.5, 2.25)
    np.testing.assert_allclose(tr.evaluate(2.5)[:3], [0.0, 0.5, 2.25], atol=1e-12)
    # cubic midpoint: (P0 + 3 P1 + 3 P2 + P3) / 8, y = (0 + 0.9 + 1.8 + 1) / 8 = 0.4625:
    # NWU (1, 0.4625, 2) → ENU (−0.4625, 1, 2)
    np.testing.assert_allclose(tr.evaluate(3.5)[:3], [-0.4625, 1.0, 2.0], atol=1e-12)


def test_yaw_control_is_read(tmp_path):
    doc = _minimal_show_json()
    doc["swarm"]["drones"][0]["settings"]["yawControl"] = {"version": 1, "setpoints": [[0, 0], [1, 90]]}
    p = tmp_path / "y.skyc"
    p.write_bytes(_zip({"show.json": json.dumps(doc)}))
    show = read_skyc(p)
    tr = show.trajectories.trajectories[0]
    # NWU yaw 0 (facing north) = ENU π/2; 90° CCW later = facing west = ENU π
    assert tr.evaluate(0.0)[3] == pytest.approx(np.pi / 2)
    assert tr.evaluate(0.5)[3] == pytest.approx(3 * np.pi / 4)
    assert tr.evaluate(1.5)[3] == pytest.approx(np.pi)
    np.testing.assert_allclose(tr.evaluate(1.5)[:3], [0, 0, 1.5])  # position unchanged by the split
    assert any("yaw" in w for w in show.warnings)


def test_zero_duration_segment_without_motion_is_dropped(tmp_path):
    doc = _minimal_show_json()
    doc["swarm"]["drones"][0]["settings"]["trajectory"]["points"].append([2, [0, 0, 2], []])
    p = tmp_path / "z.skyc"
    p.write_bytes(_zip({"show.json": json.dumps(doc)}))
    tr = read_skyc(p).trajectories.trajectories[0]
    assert tr.n_pieces == 1 and tr.end_s == 2.0


def test_refs_are_followed_inside_the_archive(tmp_path):
    members = _reference_members()
    p = tmp_path / "copy.skyc"
    p.write_bytes(_zip(members))
    assert read_skyc(p).n_drones == 3


# --- hostile and corrupt input ---------------------------------------------------------------
def _expect_show_error(tmp_path, data: bytes, match: str | None = None) -> ShowError:
    p = tmp_path / "bad.skyc"
    p.write_bytes(data)
    with pytest.raises(ShowError, match=match) as err:
        read_skyc(p)
    assert err.value.file == str(p) and err.value.hint
    return err.value


def test_not_a_zip(tmp_path):
    _expect_show_error(tmp_path, b"PK\x03\x04 this is not really a zip", "ZIP")
    _expect_show_error(tmp_path, b"")


def test_truncated_zip(tmp_path):
    _expect_show_error(tmp_path, SKYC_REFERENCE.read_bytes()[:700])


def test_missing_file(tmp_path):
    with pytest.raises(ShowError):
        read_skyc(tmp_path / "nope.skyc")


def test_no_show_json(tmp_path):
    _expect_show_error(tmp_path, _zip({"other.json": "{}"}), "show.json")


@pytest.mark.parametrize("ref", ["../../../etc/passwd#", "/etc/passwd#", "drones/../../x.json#",
                                 "C:\\\\windows#", "http://example.com/t.json#"])
def test_ref_cannot_escape_the_archive(tmp_path, ref):
    doc = _minimal_show_json()
    doc["swarm"]["drones"][0]["settings"]["trajectory"] = {"$ref": ref}
    _expect_show_error(tmp_path, _zip({"show.json": json.dumps(doc), "x.json": "{}"}))


def test_member_named_with_traversal_is_never_used_or_extracted(tmp_path):
    doc = _minimal_show_json()
    data = _zip({"../show.json": json.dumps(doc)})
    _expect_show_error(tmp_path, data, "show.json")
    assert not (tmp_path.parent / "show.json").exists()


def test_zip_bomb_is_stopped(tmp_path, monkeypatch):
    monkeypatch.setattr(skyc, "MAX_MEMBER_BYTES", 10_000)
    bomb = _zip({"show.json": " " * 200_000 + json.dumps(_minimal_show_json())})
    _expect_show_error(tmp_path, bomb, "bytes")


def test_lying_size_header_is_stopped(tmp_path, monkeypatch):
    # A header that claims a small size while the data inflates larger: the read limit catches it.
    monkeypatch.setattr(skyc, "MAX_MEMBER_BYTES", 10_000)
    real = _zip({"show.json": " " * 50_000 + "{}"})
    info = zipfile.ZipFile(io.BytesIO(real)).infolist()[0]
    patched = bytearray(real)
    small = (100).to_bytes(4, "little")
    patched[22:26] = small  # local header uncompressed size
    cd = real.rfind(b"PK\x01\x02")
    patched[cd + 24 : cd + 28] = small  # central directory uncompressed size
    assert info.file_size == 50_002
    _expect_show_error(tmp_path, bytes(patched))


def test_too_many_members(tmp_path, monkeypatch):
    monkeypatch.setattr(skyc, "MAX_MEMBERS", 3)
    _expect_show_error(tmp_path, _zip({f"f{i}": "" for i in range(5)}), "members")


@pytest.mark.parametrize(
    "text",
    ["not json", "[1, 2", '{"version": NaN}', "[" * 100_000 + "]" * 100_000, "\udcff".encode("utf-8", "surrogatepass")],
)
def test_corrupt_json(tmp_path, text):
    _expect_show_error(tmp_path, _zip({"show.json": text}))


def _mutations():
    d = _minimal_show_json

    def with_points(pts):
        doc = d()
        doc["swarm"]["drones"][0]["settings"]["trajectory"]["points"] = pts
        return doc

    def with_settings(**kv):
        doc = d()
        doc["swarm"]["drones"][0]["settings"].update(kv)
        return doc

    two = d()
    two["swarm"]["drones"].append(copy.deepcopy(two["swarm"]["drones"][0]))
    for dr in two["swarm"]["drones"]:
        dr["settings"]["name"] = "same"
    return [
        d(version=2),
        d(swarm={"drones": []}),
        d(swarm={"drones": "many"}),
        d(swarm=[1, 2]),
        with_points([]),
        with_points([[0, [0, 0, 0], []], [-1, [0, 0, 1], []]]),          # time goes back
        with_points([[0, [0, 0, 0], []], [0, [0, 0, 5], []]]),           # teleport
        with_points([[0, [0, 0, 0], []], [1e-9, [0, 0, 5], []]]),        # teleport in a nanosecond
        with_points([[0, [0, 0, 1e9], []]]),                             # a million km up
        with_points([[1e300, [0, 0, 0], []]]),
        with_settings(trajectory={"version": 1, "takeoffTime": 1e300, "points": [[0, [0, 0, 0], []]]}),
        with_points([[0, [0, 0], []]]),                                  # 2-D point
        with_points([[0, [0, 0, "x"], []]]),
        with_points([[0, [0, 0, 1e400], []]]),                           # inf
        with_points([[True, [0, 0, 0], []]]),
        with_points([[0, [0, 0, 0], []], [1, [0, 0, 1], [[0, 0, 0]] * 3]]),  # quartic
        with_points("points"),
        with_settings(trajectory={"version": 9, "points": [[0, [0, 0, 0], []]]}),
        with_settings(home=[0, 0]),
        with_settings(name=5),
        with_settings(yawControl={"version": 1, "setpoints": [[1, 0], [0, 5]]}),
        d(settings={"validation": {"minDistance": -1}}),
        d(settings={"validation": {"minDistance": "far"}}),
        d(settings={"geofence": {"version": 1, "polygons": [{"isInclusion": True, "points": [[0, 0]]}]}}),
        d(settings={"geofence": {"version": 1, "polygons": [
            {"isInclusion": True, "points": [[0, 0], [0.5, 0], [0.5, 0.5]]}]}}),  # too small for a fence
        d(settings=[]),
        two,
    ]


@pytest.mark.parametrize("doc", _mutations())
def test_malformed_show_json(tmp_path, doc):
    _expect_show_error(tmp_path, _zip({"show.json": json.dumps(doc)}))


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=5),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids, max_size=4),
    max_leaves=12,
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_show_json_gives_show_or_show_error(tmp_path, data):
    members = _reference_members()
    doc = json.loads(members["show.json"])
    if data.draw(st.booleans()):  # inline one trajectory so the fuzzer reaches the points too
        doc["swarm"]["drones"][0]["settings"]["trajectory"] = json.loads(members["drones/drone_01/trajectory.json"])
    paths = [p for p in _paths(doc) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        node = doc
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = data.draw(_json)
        except (KeyError, IndexError, TypeError):
            continue
    members["show.json"] = json.dumps(doc).encode()
    p = tmp_path / "fuzz.skyc"
    p.write_bytes(_zip(members))
    try:
        show = read_skyc(p)
    except ShowError:
        return
    assert show.n_drones >= 1 and np.isfinite(show.duration_s)


def test_unwritable_destination_is_a_show_error(circle_show, tmp_path):
    with pytest.raises(ShowError):
        write_skyc(circle_show, tmp_path / "no" / "such" / "dir" / "x.skyc")
