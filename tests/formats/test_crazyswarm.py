"""Crazyswarm CSV export and import."""

from __future__ import annotations

import numpy as np
import pytest

from showctl.compiled import CompiledShow
from showctl.errors import ShowError
from showctl.formats.crazyswarm import (
    HEADER,
    crazyswarm_pieces,
    format_crazyswarm_csv,
    read_crazyswarm,
    write_crazyswarm,
)
from showctl.platform import load_profile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet

from .conftest import CSV_REFERENCE


def _single_show(traj: Trajectory, name: str = "cf1") -> CompiledShow:
    return CompiledShow(
        name="one", drone_names=(name,), trajectories=TrajectorySet([traj]),
        homes_m=traj.evaluate(traj.start_s)[None, :3],
        stage=Stage(geofence=Geofence(min_m=(-3.0, -3.0, -1.0), max_m=(3.0, 3.0, 3.0))),
        profile=load_profile(),
    )


def test_reads_the_real_figure8():
    traj = read_crazyswarm(CSV_REFERENCE)
    assert traj.n_pieces == 10 and traj.degree == 7
    assert traj.breaks_s[1] == pytest.approx(1.05)  # the first row's duration
    assert traj.coeffs[0, 4, 0] == pytest.approx(0.830443)  # x^4 of row 1
    assert traj.coeffs[0, 4, 1] == pytest.approx(-1.356107)  # y^4 of row 1
    assert traj.coeffs[1, 0, 0] == pytest.approx(0.396058)  # x^0 of row 2
    np.testing.assert_allclose(traj.evaluate(0.0), [0, 0, 0, 0], atol=1e-12)
    # The file's pieces join: the column mapping is right (a transposed read would not join).
    b = traj.breaks_s[1:-1]
    np.testing.assert_allclose(traj.evaluate(b - 1e-9), traj.evaluate(b + 1e-9), atol=2e-4)


def test_real_figure8_reexports_byte_for_byte(tmp_path):
    traj = read_crazyswarm(CSV_REFERENCE)
    original = CSV_REFERENCE.read_text()
    assert format_crazyswarm_csv(*crazyswarm_pieces(traj), float_format="%f") == original
    path, _sidecar = write_crazyswarm(_single_show(traj), tmp_path, float_format="%f")
    assert path.read_bytes() == CSV_REFERENCE.read_bytes()


def test_show_round_trip_is_exact(circle_show, tmp_path):
    *paths, sidecar = write_crazyswarm(circle_show, tmp_path / "out")
    assert [p.name for p in paths] == ["d0.csv", "d1.csv", "d2.csv"] and sidecar.name == "showctl-export.json"
    assert paths[0].read_text().splitlines()[0] == ",".join(HEADER) + ","
    t = np.linspace(circle_show.start_s, circle_show.end_s, 997)
    for path, traj in zip(paths, circle_show.trajectories.trajectories):
        back = read_crazyswarm(path)  # t = 0 is the music's start: show time, unshifted
        np.testing.assert_array_equal(back.breaks_s[-1], traj.end_s)
        np.testing.assert_allclose(back.evaluate(t), traj.evaluate(t), atol=1e-9)


def test_late_starting_drone_gets_a_leading_hold(tmp_path):
    c = np.zeros((1, 2, 4))
    c[0, 0] = [1.0, 2.0, 0.0, 0.0]
    c[0, 1, 2] = 0.5
    early = Trajectory(np.array([0.0, 4.0]), c)
    late = Trajectory(np.array([1.5, 3.5]), c)
    show = CompiledShow(
        name="two", drone_names=("a", "b"), trajectories=TrajectorySet([early, late]),
        homes_m=np.array([[1.0, 2.0, 0.0], [1.0, 2.0, 0.0]]),
        stage=Stage(geofence=Geofence(min_m=(-3.0, -3.0, -1.0), max_m=(3.0, 3.0, 3.0))),
        profile=load_profile(),
    )
    _, pb, _ = write_crazyswarm(show, tmp_path)
    back = read_crazyswarm(pb)
    np.testing.assert_allclose(back.breaks_s, [0.0, 1.5, 3.5])
    np.testing.assert_allclose(back.evaluate(2.5), late.evaluate(2.5))


def test_degree_nine_piece_is_refitted_within_tolerance():
    c = np.zeros((2, 10, 4))
    c[0, 9, 0] = 0.01  # x = 0.01 τ⁹ over 2 s
    c[0, 1, 1] = 1.0
    c[1, 0, 0] = 0.01 * 2**9
    c[1, 0, 1] = 2.0
    traj = Trajectory(np.array([0.0, 2.0, 3.0]), c)
    dur, coeffs = crazyswarm_pieces(traj, tolerance_m=1e-6)
    assert coeffs.shape[1:] == (8, 4) and dur.size > 2
    assert dur.sum() == pytest.approx(3.0)
    refit = Trajectory(np.concatenate([[0.0], np.cumsum(dur)]), coeffs)
    t = np.linspace(0, 3, 3001)
    assert np.abs(refit.evaluate(t) - traj.evaluate(t)).max() < 1e-6
    # value and three derivatives still join at every new break (t = 2 is the original joint)
    b = refit.breaks_s[1:-1]
    b = b[np.abs(b - 2.0) > 1e-9]
    assert b.size >= 1
    for d in range(4):
        np.testing.assert_allclose(refit.evaluate(b - 1e-10, d), refit.evaluate(b + 1e-10, d), atol=1e-6)


def test_unsafe_names_stay_inside_the_output_dir(tmp_path):
    c = np.zeros((1, 1, 4))
    p, _ = write_crazyswarm(_single_show(Trajectory(np.array([0.0, 1.0]), c), "../../evil/x"), tmp_path)
    assert p.parent == tmp_path and p.name == "evil_x.csv"


@pytest.mark.parametrize(
    "text, line",
    [("hello,world\n1,2\n", 1),
     (",".join(HEADER) + ",\n" + "1.0," + "x," * 32 + "\n", 2),
     (",".join(HEADER) + ",\n" + "-1.0," + "0," * 32 + "\n", 2),
     (",".join(HEADER) + ",\n" + "1.0," + "0," * 20 + "\n", 2),
     (",".join(HEADER) + ",\n" + "1.0," + "0," * 31 + "nan,\n", 2),
     (",".join(HEADER) + ",\n", None)],
)
def test_bad_csv_is_a_show_error(tmp_path, text, line):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ShowError) as err:
        read_crazyswarm(p)
    assert err.value.file == str(p) and err.value.line == line and err.value.hint


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ShowError):
        read_crazyswarm(tmp_path / "nope.csv")
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ShowError):
        read_crazyswarm(p)
