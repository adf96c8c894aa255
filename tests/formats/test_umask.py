"""Exported files get the user's umask (issue 17 item 7): 0o666 & ~umask for files, as ``open``
gives, through every temporary-file-and-rename writer an export uses."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.formats.crazyswarm import write_crazyswarm
from showctl.formats.skyc import write_skyc


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.fixture(params=[0o002, 0o077])
def umask(request):
    old = os.umask(request.param)
    try:
        yield request.param
    finally:
        os.umask(old)


def test_library_writers_give_the_umask_mode(circle_show, tmp_path, umask):
    want = 0o666 & ~umask
    assert _mode(write_skyc(circle_show, tmp_path / "c.skyc")) == want
    files = write_crazyswarm(circle_show, tmp_path / "cs", max_pieces=100)
    assert [_mode(p) for p in files] == [want] * len(files)  # the CSVs and the sidecar


def test_cli_exports_give_the_umask_mode(circle_show, tmp_path, umask):
    want = 0o666 & ~umask
    src = circle_show.save(tmp_path / "c.showc")
    r = CliRunner().invoke(app, ["compile", str(src), "--export", "skyc", "--export-out", str(tmp_path / "o.skyc"),
                                 "--out", str(tmp_path / "o.showc")])
    assert r.exit_code == 0, r.output
    assert _mode(tmp_path / "o.skyc") == want and _mode(tmp_path / "o.showc") == want
    r = CliRunner().invoke(app, ["compile", str(src), "--export", "crazyswarm", "--max-pieces", "100",
                                 "--export-out", str(tmp_path / "cs")])
    assert r.exit_code == 0, r.output
    files = sorted((tmp_path / "cs").iterdir())
    assert len(files) == 4 and all(_mode(p) == want for p in files)  # staged, then moved into place
    assert _mode(tmp_path / "cs") == 0o777 & ~umask
    r = CliRunner().invoke(app, ["schema", "--out", str(tmp_path / "s.json")])
    assert r.exit_code == 0 and _mode(tmp_path / "s.json") == want
