"""Property tests of the show readers (.skyc, Crazyswarm CSV): random bytes, a file of another kind
or a damaged archive give a ShowError naming the file (CLI: exit 2 and a message, never a
traceback) or a show — never another exception."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from showctl.cli import app
from showctl.compiled import CompiledShow
from showctl.errors import ShowError
from showctl.formats.crazyswarm import HEADER, read_crazyswarm, write_crazyswarm
from showctl.formats.skyc import read_skyc, write_skyc
from showctl.trajectory import Trajectory

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _skyc(path: Path, data: bytes) -> CompiledShow | ShowError:
    path.write_bytes(data)
    try:
        return read_skyc(path)
    except ShowError as exc:
        assert exc.message and exc.file == str(path)
        return exc


def _csv(path: Path, data: bytes) -> Trajectory | ShowError:
    path.write_bytes(data)
    try:
        return read_crazyswarm(path)
    except ShowError as exc:
        assert exc.message and exc.file == str(path)
        return exc


def _deflate_offset(raw: bytes) -> tuple[int, int]:
    """(start, size) of show.json's compressed bytes in a .skyc."""
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        info = zf.getinfo("show.json")
    name_len = int.from_bytes(raw[info.header_offset + 26: info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28: info.header_offset + 30], "little")
    return info.header_offset + 30 + name_len + extra_len, info.compress_size


@pytest.fixture(scope="module")
def skyc_bytes(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> bytes:
    show = request.getfixturevalue("circle_show")
    return write_skyc(show, tmp_path_factory.mktemp("skyc") / "c.skyc").read_bytes()


@pytest.fixture(scope="module")
def csv_bytes(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> bytes:
    show = request.getfixturevalue("circle_show")
    return write_crazyswarm(show, tmp_path_factory.mktemp("csv"))[0].read_bytes()


# --- .skyc ---------------------------------------------------------------------------------
def test_corrupt_deflate_stream_is_a_show_error(tmp_path: Path, skyc_bytes: bytes) -> None:
    """Issue 20 item 9: a damaged deflate stream crashed every command with zlib.error."""
    start, size = _deflate_offset(skyc_bytes)
    bad = bytearray(skyc_bytes)
    for i in range(start + 2, start + min(size, 40)):
        bad[i] ^= 0xA5
    out = _skyc(tmp_path / "bad.skyc", bytes(bad))
    assert isinstance(out, ShowError)
    assert "show.json" in out.message


@SETTINGS
@given(st.data())
def test_damaged_deflate_bytes_give_a_show_or_a_show_error(tmp_path: Path, skyc_bytes: bytes, data) -> None:
    start, size = _deflate_offset(skyc_bytes)
    bad = bytearray(skyc_bytes)
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(start, start + size - 1))
        bad[pos] = data.draw(st.integers(0, 255))
    _skyc(tmp_path / "d.skyc", bytes(bad))


@SETTINGS
@given(st.data())
def test_a_flipped_byte_anywhere_gives_a_show_or_a_show_error(tmp_path: Path, skyc_bytes: bytes, data) -> None:
    pos = data.draw(st.integers(0, len(skyc_bytes) - 1))
    bad = bytearray(skyc_bytes)
    bad[pos] ^= 1 << data.draw(st.integers(0, 7))
    _skyc(tmp_path / "f.skyc", bytes(bad))


@SETTINGS
@given(st.binary(max_size=1024))
@example(b"PK\x03\x04")
@example(b"PK\x05\x06" + b"\x00" * 18)
def test_random_bytes_are_not_a_skyc(tmp_path: Path, data: bytes) -> None:
    assert isinstance(_skyc(tmp_path / "r.skyc", data), ShowError)


@SETTINGS
@given(st.integers(0, 4096))
def test_a_cut_skyc_is_a_show_error(tmp_path: Path, skyc_bytes: bytes, n: int) -> None:
    assert isinstance(_skyc(tmp_path / "cut.skyc", skyc_bytes[: min(n, len(skyc_bytes) - 1)]), ShowError)


# --- Crazyswarm CSV ------------------------------------------------------------------------
@SETTINGS
@given(st.binary(max_size=1024))
def test_random_bytes_are_not_a_csv(tmp_path: Path, data: bytes) -> None:
    _csv(tmp_path / "r.csv", data)


@SETTINGS
@given(st.lists(st.lists(st.one_of(st.floats(), st.text(max_size=6), st.integers()), max_size=36), max_size=6))
def test_random_rows_under_the_header_give_a_trajectory_or_a_show_error(tmp_path: Path, rows) -> None:
    text = ",".join(HEADER) + ",\n" + "".join(",".join(str(v) for v in r) + ",\n" for r in rows)
    _csv(tmp_path / "rows.csv", text.encode("utf-8", "surrogatepass"))


@SETTINGS
@given(st.data())
def test_a_damaged_csv_gives_a_trajectory_or_a_show_error(tmp_path: Path, csv_bytes: bytes, data) -> None:
    bad = bytearray(csv_bytes)
    for _ in range(data.draw(st.integers(1, 4))):
        bad[data.draw(st.integers(0, len(bad) - 1))] = data.draw(st.integers(0, 255))
    _csv(tmp_path / "d.csv", bytes(bad))


def test_files_of_another_kind(tmp_path: Path, skyc_bytes: bytes, csv_bytes: bytes) -> None:
    mcap = b"\x89MCAP0\r\n\x01" + b"\x00" * 40
    for name, data in {"a.mcap": mcap, "b.csv": csv_bytes, "c.yaml": b"show: x\n"}.items():
        assert isinstance(_skyc(tmp_path / (name + ".skyc"), data), ShowError), name
    for name, data in {"a.mcap": mcap, "b.skyc": skyc_bytes, "c.yaml": b"show: x\n"}.items():
        assert isinstance(_csv(tmp_path / (name + ".csv"), data), ShowError), name


# --- the command line ----------------------------------------------------------------------
@pytest.mark.parametrize("command", [["validate"], ["compile"]])
def test_cli_on_a_corrupt_skyc_exits_2_with_a_message(tmp_path: Path, skyc_bytes: bytes, command) -> None:
    start, size = _deflate_offset(skyc_bytes)
    bad = bytearray(skyc_bytes)
    for i in range(start + 2, start + min(size, 40)):
        bad[i] ^= 0xA5
    p = tmp_path / "bad.skyc"
    p.write_bytes(bytes(bad))
    r = CliRunner().invoke(app, [*command, str(p)])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "bad.skyc" in r.output and "show.json" in r.output and "Traceback" not in r.output
