"""The tolerant Crazyswarm CSV reader on the upstream projects' own files, and what it refuses."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from showctl.errors import ShowError
from showctl.formats.crazyswarm import HEADER, read_crazyswarm

DATA = Path(__file__).parent / "data" / "crazyswarm"
GOOD = ["takeoff.csv", "traj0.csv", "figure8_ideal_traj.csv", "crossing2_pp1.csv"]


@pytest.mark.parametrize("name", GOOD)
def test_reads_the_upstream_examples(name: str) -> None:
    traj = read_crazyswarm(DATA / name)
    rows = [ln for ln in (DATA / name).read_text().splitlines()[1:] if ln.strip(", ") and not ln.startswith("#")]
    assert traj.n_pieces == len(rows) and traj.degree == 7
    if name == "traj0.csv":  # its first joint does not join in the file itself (x −0.118 → 0.177 m at 0.96 s)
        return
    # the pieces join (a misread column would not): position continuous to the files' rounding
    b = traj.breaks_s[1:-1]
    np.testing.assert_allclose(traj.evaluate(b - 1e-9)[:, :3], traj.evaluate(b + 1e-9)[:, :3], atol=2e-3)


def test_takeoff_golden() -> None:
    traj = read_crazyswarm(DATA / "takeoff.csv")  # "Duration" capitalised, no trailing comma
    assert traj.breaks_s[1] == pytest.approx(1.15839)
    assert traj.coeffs[0, 4, 2] == pytest.approx(1.06614)  # z^4 of row 1
    assert traj.evaluate(traj.end_s)[2] == pytest.approx(0.5, abs=2e-3)  # it takes off to 0.5 m


def test_comments_and_blank_lines_are_skipped() -> None:
    traj = read_crazyswarm(DATA / "figure8_ideal_traj.csv")
    assert traj.breaks_s[1] == pytest.approx(0.6)  # "#### wait on the ground", then a 0.6 s hold


def test_a_waypoints_file_is_named_as_such() -> None:
    with pytest.raises(ShowError, match="waypoints file") as err:
        read_crazyswarm(DATA / "waypoints.csv")
    assert (err.value.line, err.value.column) == (1, 1) and err.value.hint


def _csv(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "t.csv"
    p.write_text(text)
    return p


ROW = "1.5," + ",".join(["0"] * 32)


@pytest.mark.parametrize("text", [
    ",".join(HEADER) + "\n" + ROW + "\n",  # no trailing commas
    ",".join(HEADER).upper() + ",\n" + ROW + ",,\n",  # upper case, two trailing commas
    "\ufeff" + ",".join(HEADER) + ",\r\n\r\n" + ROW + ",\r\n,,,\r\n",  # BOM, CRLF, blank and comma lines
    "# made by hand\n" + ", ".join(HEADER) + "\n  " + ROW.replace(",", " , ") + "\n",  # comment, spaces
])
def test_header_and_row_variants(tmp_path: Path, text: str) -> None:
    traj = read_crazyswarm(_csv(tmp_path, text))
    assert traj.n_pieces == 1 and traj.end_s == 1.5


def test_columns_in_another_order_are_read_by_name(tmp_path: Path) -> None:
    cols = HEADER[1:] + HEADER[:1]  # duration last
    vals = ["0"] * 32 + ["2.0"]
    vals[cols.index("z^0")] = "1.25"
    traj = read_crazyswarm(_csv(tmp_path, ",".join(cols) + "\n" + ",".join(vals) + "\n"))
    assert traj.end_s == 2.0 and traj.evaluate(1.0)[2] == 1.25


@pytest.mark.parametrize("text, line, column, match", [
    (ROW + "\n" + ROW + "\n", 1, 1, "no header"),
    ("duration,x^0\n1,2\n", 1, 1, "missing column"),
    (",".join(HEADER) + ",speed\n", 1, len(",".join(HEADER)) + 2, "unknown column"),
    (",".join(HEADER) + "\n" + "1.5," + ",".join(["0"] * 20) + "\n", 2, None, "expected 33 values, got 21"),
    (",".join(HEADER) + "\n" + ROW + ",7\n", 2, None, "expected 33 values, got 34"),
    (",".join(HEADER) + "\n" + ROW.replace(",0,", ",abc,", 1) + "\n", 2, 5, "'abc' is not a number"),
    (",".join(HEADER) + "\n" + ROW.replace("1.5", "-1", 1) + "\n", 2, 1, "positive"),
    (",".join(HEADER) + "\n" + ROW[:-1] + "nan\n", 2, len(ROW), "finite"),
])
def test_what_it_cannot_read_is_located(tmp_path: Path, text: str, line: int, column: int | None, match: str) -> None:
    with pytest.raises(ShowError, match=match) as err:
        read_crazyswarm(_csv(tmp_path, text))
    assert err.value.line == line and err.value.hint
    if column is not None:
        assert err.value.column == column
    assert str(err.value).startswith(f"{tmp_path / 't.csv'}:{line}:")


@pytest.mark.skipif(not os.environ.get("SHOWCTL_CRAZYSWARM_EXAMPLES"), reason="SHOWCTL_CRAZYSWARM_EXAMPLES=DIR not set")
def test_every_example_under_a_folder() -> None:
    files = sorted(Path(os.environ["SHOWCTL_CRAZYSWARM_EXAMPLES"]).rglob("*.csv"))
    refused = []
    for f in files:
        try:
            read_crazyswarm(f)
        except ShowError as exc:
            refused.append(f"{f.name}: {exc.message}")
    assert all("waypoints file" in r for r in refused), refused
    print(f"{len(files) - len(refused)} of {len(files)} read; refused: {refused}")
