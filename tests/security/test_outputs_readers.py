"""Readers turn every archive or decompression error into exit 2 with the file and the reason
(issue 20, item 7): a compiled ``.showc`` (gzip) with a damaged deflate stream, cut short, not
gzip, or expanding past the limit. (MCAP: tests/flightlog/test_reader_properties.py and
test_log_damage.py; .skyc and CSV: tests/formats/test_reader_properties.py.)"""

from __future__ import annotations

import gzip
import random
from pathlib import Path

import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.compiled import CompiledShow
from showctl.errors import ShowError

SHOWS = Path(__file__).resolve().parents[2] / "shows"


@pytest.fixture(scope="module")
def showc(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    from showctl.choreo import load_show

    p = tmp_path_factory.mktemp("showc") / "intro.showc"
    load_show(SHOWS / "intro_5.yaml").save(p)
    return p.read_bytes()


def _load(path: Path, data: bytes) -> CompiledShow | ShowError:
    path.write_bytes(data)
    try:
        return CompiledShow.load(path)
    except ShowError as exc:
        assert exc.message and exc.file == str(path)
        return exc


def test_every_flipped_byte_of_a_showc_gives_a_show_or_a_show_error(tmp_path: Path, showc: bytes) -> None:
    """zlib.error escaped from 30 of 300 random flips before."""
    rng = random.Random(0)
    for _ in range(150):
        bad = bytearray(showc)
        bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
        _load(tmp_path / "x.showc", bytes(bad))


def test_damaged_cut_and_foreign_showc_files(tmp_path: Path, showc: bytes) -> None:
    bad = bytearray(showc)
    for i in range(12, min(60, len(bad) - 8)):
        bad[i] ^= 0xA5  # the deflate stream
    cases = {"deflate": bytes(bad), "cut": showc[: len(showc) // 2], "empty": b"", "text": b"hello",
             "json list": gzip.compress(b"[1, 2]"), "deep": gzip.compress(b"[" * 100_000)}
    for name, data in cases.items():
        out = _load(tmp_path / f"{name.replace(' ', '_')}.showc", data)
        assert isinstance(out, ShowError), name


def test_a_showc_bomb_is_stopped(tmp_path: Path, monkeypatch) -> None:
    import showctl.compiled as compiled

    monkeypatch.setattr(compiled, "MAX_SHOWC_BYTES", 1000)
    out = _load(tmp_path / "bomb.showc", gzip.compress(b" " * 5000))
    assert isinstance(out, ShowError) and "expands beyond" in out.message


@pytest.mark.parametrize("command", [["compile"], ["validate"], ["simulate", "--no-log"]])
def test_the_cli_exits_2_naming_the_file(tmp_path: Path, showc: bytes, command: list[str]) -> None:
    bad = bytearray(showc)
    for i in range(12, 60):
        bad[i] ^= 0xA5
    p = tmp_path / "damaged.showc"
    p.write_bytes(bytes(bad))
    r = CliRunner().invoke(app, [command[0], str(p), *command[1:]])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    text = " ".join(r.output.split())
    assert str(p) in text and "cannot read compiled show" in text
