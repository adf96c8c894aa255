"""A killed writer loses only what it had not flushed; a cut file still reads up to the cut.

Loss is counted in records, which is what the writer guarantees whatever the speed of the machine:
inline, the ticks since the last flush (fewer than ``flush_every_ticks``); with the background
thread, also the operations still in its queue (at most ``QUEUE_OPS``). At 40 Hz in real time the
inline bound is 0.25 s of show. (Damaged files: tests/flightlog/test_reader_properties.py.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flightlog_synth import make_show, make_tick
from showctl.flightlog import FlightLogWriter, read_log
from showctl.records import Event, EventKind

HERE = Path(__file__).resolve().parent

CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {here!r})
    import numpy as np
    from flightlog_synth import make_show, make_tick
    from showctl.flightlog import FlightLogWriter
    show = make_show(20, 600.0)
    rng = np.random.default_rng(0)
    w = FlightLogWriter({path!r}, show, {{"rate_hz": 40.0}}, background={background!r},
                        flush_every_ticks={flush_ticks!r})
    k = 0
    while True:  # 40 Hz show time, as fast as it goes, until killed
        rec = make_tick(show, k, rng)
        w.write_tick(rec)
        print(rec.tick, flush=True)  # written (inline) or queued (background)
        k += 1
""")

FLUSH_TICKS = 10
"""flush_every_ticks of the child writer (its flush_interval_s, 0.25 s, is also 10 ticks at 40 Hz)."""
QUEUE_OPS = 256
"""The background writer's buffer (``buffer_ops``' default): at most this many operations (ticks,
display messages, flushes) are accepted and not yet written when the process dies."""


def _run_and_kill(path: Path, kill_after_ticks: int, background: bool = False) -> int:
    """Start a writer, SIGKILL it once it printed tick ``kill_after_ticks``; the last tick it printed."""
    code = CHILD.format(here=str(HERE), path=str(path), background=background, flush_ticks=FLUSH_TICKS)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    last = -1
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            last = int(line)
            if last >= kill_after_ticks:
                os.kill(proc.pid, signal.SIGKILL)
                break
        else:
            pytest.fail(f"writer ended on its own: {proc.stderr.read() if proc.stderr else ''}")
        rest = proc.stdout.read()  # lines printed before the kill landed
        for line in rest.splitlines():
            if line.strip():
                last = int(line)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return last


@pytest.mark.parametrize("background", [False, True])
def test_sigkilled_writer_loses_only_unflushed_ticks(tmp_path: Path, background: bool) -> None:
    path = tmp_path / "killed.mcap"
    last_printed = _run_and_kill(path, kill_after_ticks=240, background=background)
    log = read_log(path)
    assert log.truncated, "a killed writer leaves no footer"
    assert log.show is not None and log.show.n_drones == 20
    assert log.config == {"rate_hz": 40.0}
    assert log.n_ticks > 0
    lost = last_printed - int(log.tick[-1])
    bound = FLUSH_TICKS + (QUEUE_OPS if background else 0)
    assert 0 <= lost < bound, f"lost {lost} ticks (last printed {last_printed}, last logged {log.tick[-1]})"
    # what was recovered is a gap-free prefix of the run
    np.testing.assert_array_equal(log.tick, np.arange(log.n_ticks))
    # and it still reports (the HTML page of a truncated log: tests/report/test_report_cli.py)
    from showctl.report import analyze
    from showctl.report.terminal import render_run

    a = analyze(log)
    assert a.truncated and any("truncated" in n for n in a.notes)
    assert a.to_json_dict()["log"]["n_ticks"] == log.n_ticks
    import io

    from rich.console import Console

    out = io.StringIO()
    Console(file=out, width=100).print(render_run(a))
    assert "truncated" in out.getvalue()


def _complete_log(path: Path, n_ticks: int = 400) -> None:
    show = make_show(5, 20.0)
    rng = np.random.default_rng(0)
    with FlightLogWriter(path, show, {"rate_hz": 40.0}) as w:
        for k in range(n_ticks):
            w.write_tick(make_tick(show, k, rng))
            if k % 50 == 0:
                w.write_event(Event(t_s=k / 40, kind=EventKind.INFO, message=f"tick {k}"))


@pytest.mark.parametrize("keep", [0.97, 0.6, 0.25])
def test_cut_file_reads_a_prefix(tmp_path: Path, keep: float) -> None:
    full = tmp_path / "full.mcap"
    _complete_log(full)
    ref = read_log(full)
    assert not ref.truncated and ref.n_ticks == 400
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    log = read_log(cut)
    assert log.show is not None
    if not log.truncated:  # the cut fell in the summary: every tick is there, and the notes say so
        assert log.n_ticks == ref.n_ticks and any("summary" in n for n in log.notes)
        return
    assert log.truncation_reason
    assert 0 < log.n_ticks <= ref.n_ticks
    np.testing.assert_array_equal(log.t_s, ref.t_s[: log.n_ticks])
    np.testing.assert_array_equal(log.est_pose, ref.est_pose[: log.n_ticks])
    # flushes every 0.5 s of show: the cut loses about as much show as bytes, plus at most a chunk
    assert log.n_ticks >= keep * ref.n_ticks - 2 * 20 - 10


def test_cut_before_first_chunk_keeps_the_show(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _complete_log(full)
    data = full.read_bytes()
    first_chunk = data.index(b"\x06", len(data) // 1000)  # somewhere early: well before any tick chunk ends
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:first_chunk + 1])
    log = read_log(cut)
    assert log.truncated
    assert log.n_ticks == 0 and log.show is not None
    assert log.true_pose.shape == (0, 5, 4)
