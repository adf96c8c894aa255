"""One frame rule for indoor exports: the stage frame, unchanged, in the .skyc and in the CSV
(docs/frames.md, "Indoor exports"), and the NWU golden vector for an outdoor .skyc."""

from __future__ import annotations

import io
import json
import math
import zipfile

import numpy as np
import pytest

from showctl.compiled import CompiledShow
from showctl.formats.crazyswarm import read_crazyswarm, write_crazyswarm
from showctl.formats.skyc import read_skyc, skyc_bytes
from showctl.platform import load_profile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet


def _hover_show() -> CompiledShow:
    """One drone at stage (1, 2, 3) facing upstage (ψ = π/2) from 0 to 4 s."""
    c = np.zeros((1, 1, 4))
    c[0, 0] = [1.0, 2.0, 3.0, math.pi / 2]
    return CompiledShow(
        name="hover", drone_names=("cf1",), trajectories=TrajectorySet([Trajectory(np.array([0.0, 4.0]), c)]),
        homes_m=np.array([[1.0, 2.0, 0.0]]),
        stage=Stage(geofence=Geofence(min_m=(-5.0, -5.0, 0.0), max_m=(5.0, 5.0, 5.0))), profile=load_profile(),
    )


def test_the_stage_frame_is_written_unchanged_in_both_formats(tmp_path):
    show = _hover_show()
    doc = json.loads(zipfile.ZipFile(io.BytesIO(skyc_bytes(show))).read("show.json"))
    s = doc["swarm"]["drones"][0]["settings"]
    assert doc["environment"]["type"] == "indoor" and doc["meta"]["showctl"]["frame"]["name"] == "stage"
    assert s["home"] == [1.0, 2.0, 0.0] and s["trajectory"]["points"][0][1] == [1.0, 2.0, 3.0]
    csv, _ = write_crazyswarm(show, tmp_path)
    row = csv.read_text().splitlines()[1].split(",")
    assert [float(row[1]), float(row[9]), float(row[17]), float(row[25])] == [1.0, 2.0, 3.0, math.pi / 2]


def test_both_read_back_to_the_same_stage_positions(tmp_path):
    show = _hover_show()
    (tmp_path / "h.skyc").write_bytes(skyc_bytes(show))
    a = read_skyc(tmp_path / "h.skyc").trajectories.evaluate(2.0)[0, :3]
    csv, _ = write_crazyswarm(show, tmp_path / "cs")
    b = read_crazyswarm(csv).evaluate(2.0)[:3]
    np.testing.assert_allclose(a, [1, 2, 3], atol=1e-9)
    np.testing.assert_allclose(b, [1, 2, 3], atol=1e-12)


@pytest.mark.parametrize("environment, expect", [
    ({"type": "indoor"}, [17.5, 10.0, 0.0]),  # Skybrush uploads an indoor show unchanged
    (None, [-10.0, 17.5, 0.0]),  # outdoor (the default): NWU (17.5, 10, 0) is ENU (−10, 17.5, 0)
])
def test_a_skybrush_file_is_read_by_its_environment(tmp_path, environment, expect):
    doc = {"version": 1, "swarm": {"drones": [{"type": "generic", "settings": {
        "home": [17.5, 10.0, 0.0], "trajectory": {"version": 1, "points": [[0, [17.5, 10.0, 0.0], []],
                                                                          [2, [17.5, 10.0, 2.0], []]]}}}]}}
    if environment:
        doc["environment"] = environment
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("show.json", json.dumps(doc))
    (tmp_path / "x.skyc").write_bytes(buf.getvalue())
    back = read_skyc(tmp_path / "x.skyc")
    np.testing.assert_allclose(back.homes_m[0], expect)
    assert back.metadata["skyc_frame"] == ("stage" if environment else "nwu")
