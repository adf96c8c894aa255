"""The Crazyswarm export fits the Crazyflie: ≤ 31 pieces a drone within 2 cm, refitted curves
validated again, pieces packed as the firmware's poly4d into its 4096-byte trajectory memory."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.formats import crazyswarm as cs
from showctl.formats.crazyswarm import (
    CrazyflieMemoryError,
    RefitNotClearError,
    crazyswarm_export,
    read_crazyswarm,
    read_sidecar,
    write_crazyswarm,
)
from showctl.formats.poly4d import MAX_PIECES, POLY4D_BYTES, TRAJECTORY_MEMORY_BYTES, pack_poly4d, unpack_poly4d
from showctl.formats.refit import horner_float32

from .conftest import SHOWS


def test_poly4d_layout_golden():
    d = np.array([1.5])
    c = np.zeros((1, 8, 4))
    c[0, :, 0] = np.arange(8)  # x^j = j
    c[0, 0, 1] = -2.0  # y^0
    c[0, 7, 3] = 0.25  # yaw^7
    mem = pack_poly4d(d, c)
    assert len(mem) == TRAJECTORY_MEMORY_BYTES and MAX_PIECES == 31 and POLY4D_BYTES == 132
    vals = struct.unpack("<33f", mem[:POLY4D_BYTES])
    assert vals[:8] == tuple(range(8))  # p[0][0..7]: x
    assert vals[8] == -2.0 and vals[31] == 0.25 and vals[32] == 1.5  # p[1][0], p[3][7], duration
    assert mem[POLY4D_BYTES:] == bytes(TRAJECTORY_MEMORY_BYTES - POLY4D_BYTES)
    with pytest.raises(Exception, match="memory holds 4096"):
        pack_poly4d(np.ones(32), np.zeros((32, 8, 4)))


def _memory_positions(export, i: int, t_s: np.ndarray) -> np.ndarray:
    """Drone i's poses at export times t, from its pieces packed into the trajectory memory and
    decoded back, evaluated in float32 as the firmware does: (T, 4)."""
    mem = pack_poly4d(export.durations_s[i], export.coeffs[i])
    d, c = unpack_poly4d(mem, export.durations_s[i].size)
    breaks = np.concatenate([[0.0], np.cumsum(d.astype(np.float32))])
    k = np.clip(np.searchsorted(breaks, t_s, side="right") - 1, 0, d.size - 1)
    tau = np.minimum(t_s - breaks[k], d[k])
    return horner_float32(c[k].astype(np.float32), tau[:, None])[:, 0].astype(float)


def _check_fits(show, export) -> tuple[int, float]:
    assert export.refitted and export.piece_counts.max() <= 31
    assert export.clearance is not None and export.clearance.clear
    worst = 0.0
    t = np.arange(0.0, show.end_s + 1e-9, 0.01)  # every 10 ms from the music's start
    ref = show.trajectories.evaluate(t)
    for i in range(show.n_drones):
        got = _memory_positions(export, i, t)
        worst = max(worst, float(np.linalg.norm(got[:, :3] - ref[:, i, :3], axis=1).max()))
    assert worst <= 0.02
    return int(export.piece_counts.max()), worst


def test_intro_5_fits_31_pieces_within_2cm_and_validates_clear(intro_5, intro_5_export, tmp_path):
    assert max(t.n_pieces for t in intro_5.trajectories.trajectories) == 71  # what would not fit
    export = intro_5_export
    pieces, worst = _check_fits(intro_5, export)
    assert pieces <= 16 and worst == pytest.approx(export.max_position_error_m.max(), abs=1e-4)
    # durations on the whole-millisecond grid, from the music's start to each drone's end
    for d, traj in zip(export.durations_s, intro_5.trajectories.trajectories):
        np.testing.assert_allclose(d * 1000, np.round(d * 1000), atol=1e-6)
        assert d.sum() == pytest.approx(traj.end_s, abs=1e-3)
    # the files say the same, and the sidecar states origin, frame and the figures
    *paths, side = write_crazyswarm(intro_5, tmp_path, export=export)
    doc = read_sidecar(tmp_path)
    assert side.name == cs.SIDECAR_NAME and doc["time_origin"]["kind"] == "music"
    assert doc["frame"]["name"] == "stage" and doc["refit_clearance"] == "CLEAR"
    assert [x["pieces"] for x in doc["drones"]] == export.piece_counts.tolist()
    back = read_crazyswarm(paths[0])
    assert back.n_pieces == export.durations_s[0].size


@pytest.mark.slow
def test_formations_50_fits_31_pieces_within_2cm_and_validates_clear():
    from showctl.choreo import load_show

    show = load_show(SHOWS / "formations_50.yaml")
    _check_fits(show, crazyswarm_export(show))


def test_refit_keeps_take_off_and_landing_exact(intro_5, intro_5_export):
    export = intro_5_export
    traj = intro_5.trajectories.trajectories[0]
    got = export.trajectories()[0]
    t_up = np.linspace(traj.start_s, traj.breaks_s[1], 50)  # the take-off piece
    np.testing.assert_allclose(got.evaluate(t_up), traj.evaluate(t_up), atol=1e-9)
    assert got.evaluate(np.linspace(0, intro_5.end_s, 6001))[:, 2].min() >= -1e-9  # never below the floor


def test_a_drone_that_cannot_fit_is_named_with_its_count_and_the_limit(intro_5):
    with pytest.raises(CrazyflieMemoryError) as err:
        crazyswarm_export(intro_5, max_pieces=4)
    msg = str(err.value)
    assert "'ana'" in msg and "72 compiled pieces" in msg and "limit is 4" in msg and err.value.hint
    assert err.value.exit_code == 2


def test_max_pieces_for_other_firmware_copies_the_compiled_pieces(intro_5):
    export = crazyswarm_export(intro_5, max_pieces=100)
    assert not export.refitted and export.piece_counts.tolist() == [72] * 5  # 71 + the hold from t = 0
    assert export.max_position_error_m.max() < 1e-5  # float32 rounding only


def test_the_refitted_curves_are_what_is_validated(circle_show, monkeypatch):
    import showctl.validate as validate
    from showctl.validate.report import ClearanceReport, Finding

    seen = []

    def spy(show, options=None):
        seen.append(show)
        return ClearanceReport(show=show.name, origin=show.origin, n_drones=show.n_drones, duration_s=1.0,
                               findings=[Finding(kind="geofence", severity="error", message="outside the fence")])

    monkeypatch.setattr(validate, "validate_show", spy)
    with pytest.raises(RefitNotClearError, match="outside the fence"):
        crazyswarm_export(circle_show, max_pieces=6)  # 10 compiled pieces a drone: refitted
    (checked,) = seen
    assert checked.trajectories.degree == 7 and checked.trajectories.trajectories[0].n_pieces <= 6
    assert checked.trajectories.trajectories[0].start_s == 0.0  # from the time origin
    assert checked.homes_m is circle_show.homes_m and checked.stage is circle_show.stage


@pytest.mark.slow
def test_cli_reports_the_refit(tmp_path):
    show = tmp_path / "intro_5.yaml"
    show.write_text((SHOWS / "intro_5.yaml").read_text())
    r = CliRunner().invoke(app, ["compile", str(show), "--export", "crazyswarm", "--json"])
    assert r.exit_code == 0, r.output
    fig = json.loads(r.output)["export"]
    assert fig["refitted"] and fig["pieces_max"] <= 31 and fig["max_position_error_m"] <= 0.02
    assert fig["refit_clearance"] == "CLEAR" and fig["time_origin"]["show_time_s"] == 0.0
    r = CliRunner().invoke(app, ["compile", str(show), "--export", "crazyswarm"])
    assert r.exit_code == 0 and "refitted show validated CLEAR" in r.output.replace("\n", " ")


def test_cli_refuses_what_cannot_fit(tmp_path):
    show = tmp_path / "intro_5.yaml"
    show.write_text((SHOWS / "intro_5.yaml").read_text())
    r = CliRunner().invoke(app, ["compile", str(show), "--export", "crazyswarm", "--max-pieces", "4",
                                 "--export-out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "CrazyflieMemoryError" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x").exists()
