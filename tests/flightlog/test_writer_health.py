"""The background log writer never blocks the loop (issue 20, items 5 and 6).

A stream that blocks for ever and one that fails with ENOSPC: the producer's ``write_tick`` calls
never wait (10,000 of them finish from a thread while the sink is still blocked), what cannot be
written is dropped and counted, ``health()`` says so, ``on_error`` is called once, and the log
that reaches the disk names the dropped time range. Show time is simulated (ticks at k / 40 s);
nothing here measures speed: the waits are generous timeouts on events, never thresholds."""

from __future__ import annotations

import errno
import io
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from flightlog_synth import make_show, make_tick
from showctl.flightlog import FlightLogWriter, read_log
from showctl.flightlog.writer import LogHealth
from showctl.records import Event, EventKind

N_PRODUCED = 10_000
TIMEOUT_S = 120.0
"""Generous bound on joins and waits: only a blocked producer (the bug) reaches it."""


class Sink(io.RawIOBase):
    """A seekable in-memory file whose writes can be made to block or to fail.

    ``block()``: the next ``write`` waits until ``release()`` (``entered`` is set while it
    waits). ``fail(errno)``: every later ``write`` raises that OSError.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.buf = io.BytesIO()
        self.entered = threading.Event()
        self._release = threading.Event()
        self._release.set()
        self._errno: int | None = None
        self.writes_after_failure = 0

    def block(self) -> None:
        self._release.clear()

    def release(self) -> None:
        self._release.set()

    def fail(self, err: int) -> None:
        self._errno = err

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.buf.tell()

    def write(self, b) -> int:  # type: ignore[override]
        if self._errno is not None:
            self.writes_after_failure += 1
            raise OSError(self._errno, "No space left on device" if self._errno == errno.ENOSPC else "I/O error")
        if not self._release.is_set():
            self.entered.set()
            if not self._release.wait(TIMEOUT_S):
                raise OSError(errno.EIO, "test sink never released")
        return self.buf.write(b)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if not self.closed:
            self.path.write_bytes(self.buf.getvalue())  # what reached the "disk"
        super().close()


def _produce(w: FlightLogWriter, show, start: int, n: int) -> threading.Thread:
    """Call write_tick n times from a thread (the loop), ticks start … start + n − 1."""
    rng = np.random.default_rng(start)
    recs = [make_tick(show, k, rng) for k in range(start, start + min(n, 200))]

    def run() -> None:
        for i in range(n):
            rec = recs[i % len(recs)]
            rec.tick, rec.t_s = start + i, show.start_s + (start + i) / 40.0
            w.write_tick(rec)

    th = threading.Thread(target=run, name="producer", daemon=True)
    th.start()
    return th


def test_a_stalled_disk_never_blocks_the_producer(tmp_path: Path) -> None:
    show = make_show(3, 600.0)
    path = tmp_path / "stalled.mcap"
    sink = Sink(path)
    told: list[str] = []
    told_event = threading.Event()

    def on_error(msg: str) -> None:
        told.append(msg)
        told_event.set()

    w = FlightLogWriter(path, show, {"rate_hz": 40.0}, stream=sink, background=True, on_error=on_error,
                        buffer_ops=64)
    first = _produce(w, show, 0, 40)  # one second that reaches the disk
    first.join(TIMEOUT_S)
    w.flush()
    assert w.drain(TIMEOUT_S)
    sink.block()
    w.write_tick(make_tick(show, 40))
    w.flush()  # the writer thread now waits in write() for ever
    assert sink.entered.wait(TIMEOUT_S), "the writer thread never reached the blocked sink"

    producer = _produce(w, show, 41, N_PRODUCED)
    producer.join(TIMEOUT_S)
    assert not producer.is_alive(), "write_tick blocked on the stalled disk"
    assert not sink._release.is_set() and sink.entered.is_set()  # the sink is still blocked

    h = w.health()
    assert isinstance(h, LogHealth) and not h.ok and h.error is None
    assert h.dropped_records >= N_PRODUCED - 64  # all but what the bounded buffer holds
    assert told_event.wait(TIMEOUT_S) and len(told) == 1 and "fell behind" in told[0]

    sink.release()  # the disk comes back: the buffered ticks, then a note of the gap, are written
    assert w.drain(TIMEOUT_S)
    w.write_tick(make_tick(show, 41 + N_PRODUCED))
    final = w.close(timeout_s=TIMEOUT_S)
    assert len(told) == 1
    assert final.error is None and final.dropped_records == h.dropped_records
    assert final.last_t_s == pytest.approx((41 + N_PRODUCED) / 40.0)
    log = read_log(path)
    assert log.truncated and log.missing_s
    lost = sorted(set(range(42 + N_PRODUCED)) - set(log.tick.tolist()))
    assert len(lost) == final.dropped_records
    # every lost tick lies inside a range the log names
    lost_t = np.asarray(lost) / 40.0
    inside = np.zeros(lost_t.shape, bool)
    for a, b in log.missing_s:
        inside |= (lost_t > a) & (lost_t < b)
    assert inside.all()
    assert "writer dropped" in log.truncation_reason


def test_enospc_stops_writing_counts_and_tells_once(tmp_path: Path) -> None:
    show = make_show(3, 600.0)
    path = tmp_path / "full.mcap"
    sink = Sink(path)
    told: list[str] = []
    told_event = threading.Event()

    def on_error(msg: str) -> None:
        told.append(msg)
        told_event.set()

    w = FlightLogWriter(path, show, {"rate_hz": 40.0}, stream=sink, background=True, on_error=on_error)
    _produce(w, show, 0, 50).join(TIMEOUT_S)
    w.flush()
    assert w.drain(TIMEOUT_S)
    w.write_event(Event(t_s=1.25, kind=EventKind.INFO, message="before the disk filled"))
    assert w.drain(TIMEOUT_S)
    sink.fail(errno.ENOSPC)
    w.flush()
    assert told_event.wait(TIMEOUT_S), "on_error was not called"
    producer = _produce(w, show, 50, N_PRODUCED)
    producer.join(TIMEOUT_S)
    assert not producer.is_alive(), "write_tick blocked after the write error"
    w.write_event(Event(t_s=300.0, kind=EventKind.INFO, message="after"))
    h = w.close(timeout_s=TIMEOUT_S)
    assert len(told) == 1 and "No space left on device" in told[0] and "ends at 1.2" in told[0]
    assert not h.ok and "No space left" in (h.error or "")
    assert h.last_t_s == pytest.approx(49 / 40.0)  # the last tick flushed before the error
    assert h.dropped_records == N_PRODUCED + 2  # every later tick and both events
    assert sink.writes_after_failure <= 2  # it stopped writing (the failed flush, at most its retry)
    assert "log incomplete: ends at 1.23 s" in h.describe()
    assert h.describe(flight_end_s=300.0).startswith("log incomplete: ends at 1.23 s of 300.00 s (")
    log = read_log(path)
    assert log.n_ticks == 50 and log.truncated
    assert log.missing_s[-1] == (log.t_s[-1], math.inf)
    assert f"{log.t_s[-1]:.3f}" in log.truncation_reason


def test_inline_enospc_is_a_log_error_and_the_health_says_where_it_ends(tmp_path: Path) -> None:
    from showctl.errors import LogError

    show = make_show(2, 60.0)
    path = tmp_path / "inline.mcap"
    sink = Sink(path)
    told: list[str] = []
    w = FlightLogWriter(path, show, {}, stream=sink, on_error=told.append, flush_every_ticks=10)
    for k in range(20):
        w.write_tick(make_tick(show, k))
    sink.fail(errno.ENOSPC)
    with pytest.raises(LogError, match="No space left"):
        for k in range(20, 40):
            w.write_tick(make_tick(show, k))
    h = w.close()
    assert not h.ok and h.last_t_s == pytest.approx(19 / 40.0) and len(told) == 1
    assert h.dropped_records == 10  # the chunk the error hit


def test_a_writer_stuck_at_close_is_left_behind(tmp_path: Path) -> None:
    show = make_show(2, 60.0)
    sink = Sink(tmp_path / "stuck.mcap")
    w = FlightLogWriter(tmp_path / "stuck.mcap", show, {}, stream=sink, background=True)
    w.write_tick(make_tick(show, 0))
    sink.block()
    h = w.close(timeout_s=0.05)  # the summary cannot be written: close gives up instead of hanging
    assert not h.ok and "did not finish" in (h.error or "")
    sink.release()


def test_health_of_a_good_log(tmp_path: Path) -> None:
    show = make_show(2, 60.0)
    w = FlightLogWriter(tmp_path / "good.mcap", show, {}, background=True)
    for k in range(30):
        w.write_tick(make_tick(show, k))
    h = w.close()
    assert h == LogHealth(ok=True, error=None, dropped_records=0, last_t_s=29 / 40.0)
    assert h.describe() == "flight log complete"
    assert not read_log(tmp_path / "good.mcap").truncated
