"""No command destroys data (issue 20, item 4): outputs that are inputs are refused, named outputs
that exist are refused without --overwrite, default names take a free suffix, whole files appear
whole with the umask's mode, flight logs are created exclusively and never on a FIFO or device.

The commands are driven through Typer's CliRunner; the known cases of the issue each have a test:
``report x.mcap --html x.mcap``, ``compile s.yaml --out s.yaml`` / ``--export-out s.yaml`` and
``simulate --log EXISTING.mcap``."""

from __future__ import annotations

import os
import stat
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flightlog"))

from flightlog_synth import make_show, make_tick  # noqa: E402
from showctl.cli import app  # noqa: E402
from showctl.errors import LogError, ShowctlError  # noqa: E402
from showctl.flightlog import FlightLogWriter, read_log  # noqa: E402
from showctl.outputs import (Output, OutputError, check_not_input, free_name, open_log_file,  # noqa: E402
                             plan_output, same_file, write_atomic)

runner = CliRunner()

SHOW_YAML = """\
show: tiny
stage:
  geofence: {min: [-4, -4, 0], max: [4, 4, 3], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
fleet:
  platform: bebop2
  names: [a, b]
  home: {line: {start: [-1, 0, 0], end: [1, 0, 0]}}
sequence:
  - takeoff: {height: 1.0, duration: 2s}
  - land: {duration: 2.5s}
"""


@pytest.fixture
def show_yaml(tmp_path: Path) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(SHOW_YAML)
    return p


@pytest.fixture
def small_log(tmp_path: Path) -> Path:
    show = make_show(2, 2.0)
    path = tmp_path / "x.mcap"
    rng = np.random.default_rng(0)
    with FlightLogWriter(path, show, {"rate_hz": 40.0}) as w:
        for k in range(40):
            w.write_tick(make_tick(show, k, rng))
    return path


def _refused(res, *words: str) -> None:
    """The command exited 2 with a message (no traceback) holding every word."""
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output
    text = " ".join(res.output.split())  # the error console wraps long lines
    for w in words:
        assert w in text, (w, res.output)


def _mode_from_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


# --- the API -------------------------------------------------------------------------------
def test_same_file_sees_through_symlinks_and_hard_links(tmp_path: Path) -> None:
    a = tmp_path / "a.mcap"
    a.write_bytes(b"log")
    (tmp_path / "sym.html").symlink_to(a)
    os.link(a, tmp_path / "hard.html")
    assert same_file(a, tmp_path / "sym.html") and same_file(a, tmp_path / "hard.html")
    assert not same_file(a, tmp_path / "missing")
    for other in ("sym.html", "hard.html", "a.mcap"):
        with pytest.raises(OutputError, match="same file as the input") as exc:
            check_not_input(tmp_path / other, [a])
        assert exc.value.exit_code == 2 and exc.value.hint
        assert str(a) in exc.value.message and other in exc.value.message
    check_not_input(tmp_path / "new.html", [a])  # a new name is fine


def test_free_name_takes_the_next_suffix(tmp_path: Path) -> None:
    base = tmp_path / "runs" / "show-lab-s0.mcap"
    assert free_name(base) == base
    base.parent.mkdir()
    base.write_bytes(b"")
    assert free_name(base).name == "show-lab-s0-1.mcap"
    (base.parent / "show-lab-s0-1.mcap").write_bytes(b"")
    assert free_name(base).name == "show-lab-s0-2.mcap"


def test_write_atomic_gives_the_umask_mode_and_refuses_an_existing_name(tmp_path: Path) -> None:
    p = tmp_path / "page.html"
    write_atomic(p, "<p>one</p>")
    assert p.read_text() == "<p>one</p>"
    assert stat.S_IMODE(p.stat().st_mode) == _mode_from_umask()
    with pytest.raises(OutputError, match="already exists"):
        write_atomic(p, "<p>two</p>")
    assert p.read_text() == "<p>one</p>"
    write_atomic(p, b"<p>two</p>", replace=True)
    assert p.read_text() == "<p>two</p>"
    assert [x.name for x in tmp_path.iterdir()] == ["page.html"]  # no temporary file left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    p = tmp_path / "show.showc"
    p.write_bytes(b"old")

    def broken(f) -> None:
        f.write(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="No space left"):
        write_atomic(p, broken, replace=True)
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["show.showc"]


def test_only_regular_files_are_outputs(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "dir").mkdir()
    for target, what in ((fifo, "FIFO"), (tmp_path / "dir", "directory"), (Path("/dev/null"), "device")):
        for kind in ("file", "log"):
            with pytest.raises(OutputError, match=what):
                plan_output(target, kind=kind, overwrite=True)  # type: ignore[arg-type]
        with pytest.raises(OutputError, match=what):
            open_log_file(target, overwrite=True)


def test_plan_output_rules(tmp_path: Path) -> None:
    inp = tmp_path / "s.yaml"
    inp.write_text("x")
    with pytest.raises(OutputError, match="same file"):
        plan_output(inp, inputs=[inp], overwrite=True)  # --overwrite never allows an input
    old = tmp_path / "old.showc"
    old.write_bytes(b"x")
    with pytest.raises(OutputError, match="already exists") as exc:
        plan_output(old, inputs=[inp])
    assert "--overwrite" in (exc.value.hint or "")
    assert plan_output(old, inputs=[inp], overwrite=True).path == old
    # a default name equal to the input moves on to a free one
    plan = plan_output(None, inp, inputs=[inp])
    assert plan.path.name == "s-1.yaml" and not plan.explicit
    with pytest.raises(OutputError, match="does not exist"):
        plan_output(tmp_path / "no" / "dir" / "x.html")


def test_a_default_name_taken_meanwhile_moves_on(tmp_path: Path) -> None:
    plan = plan_output(None, tmp_path / "runs" / "a.html")
    (tmp_path / "runs" / "a.html").write_text("someone else's")  # created after planning
    written = plan.write("mine")
    assert written.name == "a-1.html" and written.read_text() == "mine"
    assert (tmp_path / "runs" / "a.html").read_text() == "someone else's"


def test_publish_dir_checks_every_name_before_moving_any(tmp_path: Path) -> None:
    out = tmp_path / "plots"
    out.mkdir()
    (out / "b.png").write_bytes(b"old b")
    plan = Output(out, kind="dir")
    with plan.staging() as tmp:
        (tmp / "a.png").write_bytes(b"new a")
        (tmp / "b.png").write_bytes(b"new b")
        with pytest.raises(OutputError, match="already holds b.png"):
            plan.publish_dir([tmp / "a.png", tmp / "b.png"])
    assert sorted(x.name for x in out.iterdir()) == ["b.png"] and (out / "b.png").read_bytes() == b"old b"
    default = Output(out, kind="dir", explicit=False)
    with default.staging() as tmp:
        (tmp / "b.png").write_bytes(b"new b")
        (written,) = default.publish_dir([tmp / "b.png"])
    assert written == tmp_path / "plots-1" / "b.png"
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]  # staging folders removed


# --- flight logs ---------------------------------------------------------------------------
def test_the_log_writer_creates_exclusively(tmp_path: Path, small_log: Path) -> None:
    show = make_show(2, 2.0)
    before = small_log.read_bytes()
    with pytest.raises(LogError, match="already exists"):
        FlightLogWriter(small_log, show, {})
    assert small_log.read_bytes() == before
    with FlightLogWriter(small_log, show, {}, overwrite=True) as w:
        w.write_tick(make_tick(show, 0))
    assert read_log(small_log).n_ticks == 1
    assert stat.S_IMODE(small_log.stat().st_mode) == _mode_from_umask()


def test_a_fifo_as_log_is_refused_clearly(tmp_path: Path) -> None:
    """Issue 20 item 9: `fly --log FIFO` crashed with `OSError: Illegal seek` in the writer."""
    fifo = tmp_path / "log.fifo"
    os.mkfifo(fifo)
    for overwrite in (False, True):
        with pytest.raises(LogError, match="FIFO") as exc:
            FlightLogWriter(fifo, make_show(2, 1.0), {}, overwrite=overwrite)
        assert exc.value.exit_code == 2
    assert stat.S_ISFIFO(fifo.stat().st_mode)  # left as it was
    with pytest.raises(LogError, match="directory"):
        FlightLogWriter(tmp_path, make_show(2, 1.0), {})


def test_a_dangling_symlink_as_log_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "elsewhere.mcap"
    (tmp_path / "link.mcap").symlink_to(target)
    with pytest.raises(LogError, match="symbolic link"):
        FlightLogWriter(tmp_path / "link.mcap", make_show(2, 1.0), {})
    assert not target.exists()


# --- the commands --------------------------------------------------------------------------
def test_report_never_writes_its_html_over_a_log(tmp_path: Path, small_log: Path) -> None:
    """Issue 20: `report x.mcap --html x.mcap` replaced the flight log with HTML (exit 0)."""
    before = small_log.read_bytes()
    _refused(runner.invoke(app, ["report", str(small_log), "--html", str(small_log)]), "same file as the input")
    _refused(runner.invoke(app, ["report", str(small_log), "--html", str(small_log), "--overwrite"]), "same file")
    link = tmp_path / "page.html"
    link.symlink_to(small_log)
    _refused(runner.invoke(app, ["report", str(small_log), "--html", str(link), "--overwrite"]), "through a link")
    assert small_log.read_bytes() == before


def test_report_html_exists_needs_overwrite(tmp_path: Path, small_log: Path) -> None:
    page = tmp_path / "r.html"
    page.write_text("keep me")
    _refused(runner.invoke(app, ["report", str(small_log), "--html", str(page)]), "already exists", "--overwrite")
    assert page.read_text() == "keep me"
    res = runner.invoke(app, ["report", str(small_log), "--html", str(page), "--overwrite"])
    assert res.exit_code == 0, res.output
    assert page.read_text().startswith("<!DOCTYPE html>")
    assert stat.S_IMODE(page.stat().st_mode) == _mode_from_umask()


def test_compile_never_writes_over_its_show(tmp_path: Path, show_yaml: Path) -> None:
    """Issue 20: `compile s.yaml --out s.yaml` and `--export-out s.yaml` overwrote the choreography."""
    for args in (["--out", str(show_yaml)], ["--export", "skyc", "--export-out", str(show_yaml)],
                 ["--out", str(show_yaml), "--overwrite"],
                 ["--export", "skyc", "--export-out", str(show_yaml), "--overwrite"]):
        _refused(runner.invoke(app, ["compile", str(show_yaml), *args]), "same file as the input")
        assert show_yaml.read_text() == SHOW_YAML


def test_compile_outputs_exist_need_overwrite(tmp_path: Path, show_yaml: Path) -> None:
    out = tmp_path / "s.showc"
    assert runner.invoke(app, ["compile", str(show_yaml), "--out", str(out)]).exit_code == 0
    first = out.read_bytes()
    _refused(runner.invoke(app, ["compile", str(show_yaml), "--out", str(out)]), "already exists")
    res = runner.invoke(app, ["compile", str(show_yaml), "--out", str(out), "--overwrite"])
    assert res.exit_code == 0, res.output
    assert out.read_bytes() == first  # the same show, deterministic bytes
    assert stat.S_IMODE(out.stat().st_mode) == _mode_from_umask()


def test_exported_skyc_gets_the_umask_mode_and_default_names_are_free(tmp_path: Path, show_yaml: Path) -> None:
    """Exported .skyc files were written 0600 (mkstemp)."""
    for expected in ("s.skyc", "s-1.skyc"):  # the default name, twice: the second run takes a free one
        res = runner.invoke(app, ["compile", str(show_yaml), "--export", "skyc"])
        assert res.exit_code == 0, res.output
        p = tmp_path / expected
        assert stat.S_IMODE(p.stat().st_mode) == _mode_from_umask()
        with zipfile.ZipFile(p) as z:
            assert z.namelist() == ["show.json"]
    # importing s.skyc and exporting by default never lands on s.skyc itself
    before = (tmp_path / "s.skyc").read_bytes()
    res = runner.invoke(app, ["compile", str(tmp_path / "s.skyc"), "--export", "skyc"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "s.skyc").read_bytes() == before and (tmp_path / "s-2.skyc").exists()


def test_crazyswarm_export_folder(tmp_path: Path, show_yaml: Path) -> None:
    out = tmp_path / "cs"
    assert runner.invoke(app, ["compile", str(show_yaml), "--export", "crazyswarm", "--export-out", str(out)]).exit_code == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["a.csv", "b.csv", "showctl-export.json"]  # the sidecar: time origin and frame
    (out / "a.csv").write_text("mine")
    _refused(runner.invoke(app, ["compile", str(show_yaml), "--export", "crazyswarm", "--export-out", str(out)]),
             "already holds a.csv")
    assert (out / "a.csv").read_text() == "mine"
    res = runner.invoke(app, ["compile", str(show_yaml), "--export", "crazyswarm", "--export-out", str(out),
                              "--overwrite"])
    assert res.exit_code == 0, res.output
    assert (out / "a.csv").read_text().startswith("duration")
    # the default folder, twice
    for expected in ("s_crazyswarm", "s_crazyswarm-1"):
        assert runner.invoke(app, ["compile", str(show_yaml), "--export", "crazyswarm"]).exit_code == 0
        assert sorted(p.name for p in (tmp_path / expected).iterdir()) == ["a.csv", "b.csv", "showctl-export.json"]


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_simulate_never_replaces_a_log_silently(tmp_path: Path, show_yaml: Path, monkeypatch) -> None:
    """Issue 20: `simulate --log EXISTING.mcap` silently overwrote a 3.7 MB log. The default name
    takes a free suffix, so the README's command runs twice."""
    monkeypatch.chdir(tmp_path)
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"precious")
    _refused(runner.invoke(app, ["simulate", str(show_yaml), "--faults", "ideal", "--log", str(existing)]),
             "already exists", "--overwrite")
    assert existing.read_bytes() == b"precious"
    _refused(runner.invoke(app, ["simulate", str(show_yaml), "--faults", "ideal", "--log", str(show_yaml),
                                 "--overwrite"]), "same file as the input")
    assert show_yaml.read_text() == SHOW_YAML
    for expected in ("s-ideal-s0.mcap", "s-ideal-s0-1.mcap"):
        res = runner.invoke(app, ["simulate", str(show_yaml), "--faults", "ideal", "--json"])
        assert res.exit_code in (0, 1), res.output
        log = tmp_path / "runs" / expected
        assert read_log(log).n_ticks > 0
        assert f'"log": "runs/{expected}"' in res.stdout
    res = runner.invoke(app, ["simulate", str(show_yaml), "--faults", "ideal", "--log", str(existing), "--overwrite"])
    assert res.exit_code in (0, 1), res.output
    assert read_log(existing).n_ticks > 0


def test_simulate_log_on_a_fifo_is_refused(tmp_path: Path, show_yaml: Path) -> None:
    fifo = tmp_path / "log.fifo"
    os.mkfifo(fifo)
    _refused(runner.invoke(app, ["simulate", str(show_yaml), "--log", str(fifo), "--overwrite"]), "FIFO")


def test_virtual_drones_fleet_file_exists_needs_overwrite(tmp_path: Path) -> None:
    fleet = tmp_path / "FLEET.yaml"
    fleet.write_text("mine")
    _refused(runner.invoke(app, ["virtual-drones", "--count", "1", "--port", "0", "--write-fleet", str(fleet),
                                 "--duration", "0"]), "already exists")
    assert fleet.read_text() == "mine"


def test_output_errors_are_showctl_errors() -> None:
    assert issubclass(OutputError, ShowctlError) and OutputError("x").exit_code == 2
