"""A flight log that stops being written (full disk) during fly: the show flies on, the crew is told
at once (an event and a dashboard alarm), and the run is not ok — its last line says where the log
ends (issue 20, item 6). Simulated clock; the disk fills at a tick count, not at a time."""

from __future__ import annotations

import errno
import io
from pathlib import Path

import pytest

from showctl.flightlog import FlightLogWriter, read_log
from showctl.ui.dashboard import render, status_line
from tests.fly.conftest import make_session


class FillingDisk(io.RawIOBase):
    """A file that takes ``capacity`` bytes, then fails every write with ENOSPC."""

    def __init__(self, path: Path, capacity: int) -> None:
        self.path, self.capacity, self.buf = path, capacity, io.BytesIO()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.buf.tell()

    def write(self, b) -> int:  # type: ignore[override]
        if self.buf.tell() + len(b) > self.capacity:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.buf.write(b)

    def close(self) -> None:
        if not self.closed:
            self.path.write_bytes(self.buf.getvalue())
        super().close()


@pytest.fixture(scope="module")
def whole(hop_show, tmp_path_factory):
    """hop_5 flown once with a complete log: (its path, its size in bytes, the FlyResult); the
    disks below fill half way through a log this size (one flight shared by the module)."""
    path = tmp_path_factory.mktemp("whole") / "whole.mcap"
    writer = FlightLogWriter(path, hop_show, {"kind": "test"}, background=True)
    result = make_session(hop_show, writer=writer).run()
    return path, path.stat().st_size, result


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_a_full_disk_mid_show_alarms_the_crew_and_fails_the_run_but_not_the_flight(hop_show, tmp_path, whole):
    path = tmp_path / "full.mcap"
    capacity = whole[1] // 2  # the disk fills half way through the flight
    writer = FlightLogWriter(path, hop_show, {"kind": "test"}, stream=FillingDisk(path, capacity), background=True)
    alarms: list[str] = []

    def watch(rec, s):
        # the fast clock outruns the writer's thread; in real time it keeps up between ticks
        # (drain: the writer applies what it was handed — never done in the real loop)
        writer.drain(30.0)
        a = s.telemetry.view().extra.get("log_alarm")
        if a and not alarms:
            alarms.append(a)

    session = make_session(hop_show, writer=writer, on_tick=watch)
    result = session.run()
    assert result.verdict.flown, result.verdict.reasons  # the show itself was flown and landed
    assert not result.log_ok and not result.ok  # ... but the run is not ok: its log is incomplete
    h = result.log_health
    assert h.error and "No space left" in h.error and h.dropped_records > 0
    assert h.last_t_s is not None and h.last_t_s < result.end_s
    line = h.describe(flight_end_s=result.end_s)
    assert line.startswith("log incomplete: ends at") and f"of {result.end_s:.2f} s" in line
    # the crew was told during the flight: an event and the dashboard's alarm
    assert alarms and "log incomplete" in alarms[0]
    assert any("flight log: log incomplete" in e.message for e in result.events)
    view = session.telemetry.view()
    assert "LOG: log incomplete" in status_line(view)
    assert "LOG: log incomplete" in str(render(view).renderables[1])
    # what did reach the disk still reads
    got = read_log(path)
    assert got.n_ticks > 0 and got.t_s[-1] <= h.last_t_s + 1e-9


@pytest.mark.slow  # the background writer's case above is the one fly uses
def test_an_inline_writer_that_fails_stops_logging_and_says_so(hop_show, tmp_path, whole):
    path = tmp_path / "inline.mcap"
    capacity = whole[1] // 2
    writer = FlightLogWriter(path, hop_show, {"kind": "test"}, stream=FillingDisk(path, capacity), background=False)
    session = make_session(hop_show, writer=writer)
    result = session.run()
    assert result.verdict.flown and not result.log_ok and not result.ok
    assert any(e.message.startswith("flight log stopped") for e in result.events)
    assert "flight log stopped" in session.telemetry.view().extra["log_alarm"]
    assert result.log_path == path


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_a_complete_log_is_ok(whole):
    path, _, result = whole
    assert result.log_ok and result.ok and result.log_health.ok
    assert read_log(path).n_ticks == result.summary.ticks


def test_fly_never_writes_over_an_existing_log_or_its_show(tmp_path):
    """`fly --log EXISTING` is refused before anything flies (exit 2, the file untouched); the show
    file itself is never a log, even with --overwrite."""
    from typer.testing import CliRunner

    from showctl.cli import app
    from tests.fly.conftest import HOP

    old = tmp_path / "old.mcap"
    old.write_bytes(b"precious")
    r = CliRunner().invoke(app, ["fly", str(HOP), "--log", str(old), "--countdown", "0", "--no-dashboard"])
    assert r.exit_code == 2 and "already exists" in " ".join(r.output.split()) and old.read_bytes() == b"precious"
    show = tmp_path / "hop.yaml"
    show.write_bytes(HOP.read_bytes())
    r = CliRunner().invoke(app, ["fly", str(show), "--log", str(show), "--overwrite", "--countdown", "0"])
    assert r.exit_code == 2 and show.read_bytes() == HOP.read_bytes()
