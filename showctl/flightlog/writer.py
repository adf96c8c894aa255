"""Write one run (simulated or flown) to one MCAP file that survives the writer being killed,
a damaged byte and a failing disk.

Durability (Decision): the ``mcap`` Writer closes a chunk only when it is full, and a chunk that
is not closed is lost when the process dies. :class:`FlightLogWriter` therefore closes the chunk
and flushes the file (``Writer.flush``, which writes the chunk in progress) every
``flush_interval_s`` of show time (0.25 s) and at least every ``flush_every_ticks`` ticks (so a
paused show clock cannot hold data back), and sizes the chunk limit from the data rate so no
chunk ever holds more than about a second. A SIGKILL then loses at most the unflushed
quarter-second (in background mode also what the buffer still holds); the reader recovers the
rest from a file without summary. ``fsync=True`` also asks the OS to put each flush on disk (power
loss), at a cost of a few ms per flush. The log is created
exclusively (``O_EXCL``, :func:`showctl.outputs.open_log_file`) at its final name and written in
place: never over another file, never to a FIFO or a device.

Damage (Decision): MCAP gives chunks and attachments a CRC but not metadata records, so the
compiled show and both metadata records are written twice, each copy checksummed
(:mod:`showctl.flightlog.schemas`); the reader takes the first copy that checks.

Never blocking the loop (Decision, ``background=True``): the producer hands encoded records to
a bounded buffer (``buffer_ops`` operations) and never waits for the disk. When the buffer is full
the record is dropped and counted, and the next record that fits is preceded by an event saying
which show-time range was dropped (``Event.data["log_gap"]``), so the reader and the report name
the hole. At the first write error (ENOSPC, EIO, ...) the writer stops writing — the file keeps
every chunk flushed before it — and goes on counting what it drops. :meth:`FlightLogWriter.health`
tells how it goes at any time and ``on_error`` is called when trouble starts.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from showctl import __version__
from showctl.compiled import CompiledShow
from showctl.errors import LogError
from showctl.flightlog import foxglove, schemas
from showctl.outputs import OutputError, open_log_file
from showctl.records import Event, EventKind, LPStatus, TickRecord


def _json_default(o: Any) -> Any:
    """JSON for the numpy values an event's ``data`` may carry."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (set, tuple)):
        return list(o)
    return str(o)


def _config_default(o: Any) -> Any:
    """JSON for configuration values: numpy, paths and pydantic models; anything else is an error."""
    if isinstance(o, (np.ndarray, np.generic, set, tuple)):
        return _json_default(o)
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _compression() -> CompressionType:
    try:
        import zstandard  # noqa: F401  (the mcap writer needs it for ZSTD)
    except ImportError:
        return CompressionType.NONE
    return CompressionType.ZSTD


@dataclass(frozen=True)
class LogHealth:
    """How the writing of a flight log goes (:meth:`FlightLogWriter.health`).

    Attributes:
        ok: every record handed to the writer so far reached the file (no write error, nothing
            dropped, the writer finished when closed).
        error: the first write error in words (e.g. ``"[Errno 28] No space left on device"``),
            None while there is none. Writing stops at the first error.
        dropped_records: ticks and events that are not in the file: dropped while the buffer was
            full, handed over after a write error, or waiting in the chunk the error hit.
        last_t_s: show time, s, of the last tick safely written (flushed to the file), None
            before the first flush.
    """

    ok: bool
    error: str | None
    dropped_records: int
    last_t_s: float | None

    def describe(self, flight_end_s: float | None = None) -> str:
        """One line for the crew, e.g. ``log incomplete: ends at 1.25 s of 60.65 s ([Errno 28] No
        space left on device; 2364 records not written)``.

        Args:
            flight_end_s: show time the flight ended, s, to say how much of it the log holds.
        """
        if self.ok:
            return "flight log complete"
        of = "" if flight_end_s is None or not math.isfinite(flight_end_s) else f" of {flight_end_s:.2f} s"
        if self.error is not None:
            ends = "before its first tick" if self.last_t_s is None else f"at {self.last_t_s:.2f} s{of}"
            return f"log incomplete: ends {ends} ({self.error}; {self.dropped_records} records not written)"
        during = "" if not of else f" during the{of[3:]} flight"
        return (f"log incomplete: {self.dropped_records} records dropped{during} (the disk did not keep up); "
                "the report names the missing time ranges")


class _Buffer:
    """A bounded FIFO of write operations between the producer and the writer thread.

    :meth:`offer` never waits for the consumer: it returns False when the buffer is full. The
    lock is held only to append or pop, never while writing.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._items: deque[tuple[Any, ...]] = deque()
        self._cond = threading.Condition(threading.Lock())
        self._closed = False
        self._busy = False  # the consumer is applying the operation it took last

    def free(self) -> int:
        """Places left."""
        return self.capacity - len(self._items)

    def offer(self, op: tuple[Any, ...], force: bool = False) -> bool:
        """Append ``op`` if there is room (or ``force``: the closing note may exceed the bound)."""
        with self._cond:
            if not force and len(self._items) >= self.capacity:
                return False
            self._items.append(op)
            self._cond.notify()
            return True

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()

    def take(self) -> tuple[Any, ...] | None:
        """The next operation (the previous one is then done); None once closed and empty."""
        with self._cond:
            self._busy = False
            self._cond.notify_all()
            while not self._items and not self._closed:
                self._cond.wait()
            if not self._items:
                return None
            self._busy = True
            return self._items.popleft()

    def wait_idle(self, timeout_s: float | None) -> bool:
        """Wait until every operation offered so far has been applied; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._items and not self._busy, timeout_s)


class FlightLogWriter:
    """Writes ticks and events of one run to an MCAP flight log.

    Args:
        path: the ``.mcap`` file to create. It must not exist (``O_EXCL``) unless ``overwrite``;
            only a regular file can be a log (a FIFO, directory or device is refused).
        show: the compiled show being run (stored twice as an attachment; gives names and stage).
        config: the run's configuration, JSON-serialisable (stored as metadata).
        display_rate_hz: rate of the Foxglove scene and transform messages (0 for none).
        flush_interval_s: show time between flushes (≤ 0.5 s keeps the 1 s loss bound).
        flush_every_ticks: flush at least this often in ticks, whatever the show clock does.
        float_dtype: storage dtype of float arrays, ``"<f8"`` (exact) or ``"<f4"`` (half size).
        time_origin_s: show time written as log time 0; default ``min(0, show.start_s)``.
            Earlier ticks are logged at time 0 (their ``t_s`` is kept in the message).
        fsync: also fsync the file at every flush.
        background: hand MCAP writing, Foxglove encoding, compression and flushing to a worker
            thread, so a real-time loop only pays for encoding the tick (about 1 ms at 500 drones,
            against flush spikes of 15–30 ms inline). The loop never waits for the disk: a full
            buffer drops and counts, a write error stops the writing (see the module docstring);
            neither raises — :meth:`health` and ``on_error`` report them.
        overwrite: replace an existing regular file at ``path``.
        stream: write to this open binary file instead of creating ``path`` (it must support
            ``write``, ``flush`` and ``tell``; ``path`` then only names the log in messages).
        on_error: called with one line of text when trouble starts: once at the first write
            error and once when records are first dropped because the buffer is full. In
            background mode never from the producer's thread (the writer thread, resp. a
            short-lived notifier thread, calls it); inline, the failing call does, just before it
            raises. An exception in it is ignored.
        buffer_ops: capacity of the background buffer in operations (a tick is one, plus one
            display message at 10 Hz and a flush every 10 ticks): 256 hold about 5 s at 40 Hz.
            A SIGKILL loses at most what is buffered and not yet flushed.
        close_timeout_s: how long :meth:`close` waits for a background writer stuck on a stalled
            disk before giving up on it (None: for ever).

    Use as a context manager; :meth:`close` writes the summary. Log time is show time in ns
    from ``time_origin_s``.

    Raises:
        LogError: the file cannot be created (exists, not a regular file, no such folder) or the
            configuration is not JSON-serialisable.
    """

    def __init__(
        self,
        path: str | Path,
        show: CompiledShow,
        config: dict[str, Any],
        display_rate_hz: float = 10.0,
        *,
        flush_interval_s: float = 0.25,
        flush_every_ticks: int = 10,
        float_dtype: str = "<f8",
        time_origin_s: float | None = None,
        fsync: bool = False,
        background: bool = False,
        overwrite: bool = False,
        stream: IO[bytes] | None = None,
        on_error: Callable[[str], None] | None = None,
        buffer_ops: int = 256,
        close_timeout_s: float | None = 30.0,
    ) -> None:
        if float_dtype not in ("<f8", "<f4"):
            raise LogError(f"float_dtype must be '<f8' or '<f4', not {float_dtype!r}")
        if buffer_ops < 4:
            raise LogError(f"buffer_ops must be at least 4, not {buffer_ops}")
        self.path = Path(path)
        self.show = show
        self.display_rate_hz = float(display_rate_hz)
        self.flush_interval_s = float(flush_interval_s)
        self.flush_every_ticks = max(1, int(flush_every_ticks))
        self.time_origin_s = float(min(0.0, show.start_s) if time_origin_s is None else time_origin_s)
        self._float_dtype = np.dtype(float_dtype)
        self._dtypes = {name: schemas.storage_dtype(name, float_dtype) for name in schemas.TICK_ARRAY_FIELDS}
        self._fsync = fsync
        self._names = tuple(show.drone_names)
        self._scene = foxglove.SceneEncoder(self._names, show.stage)
        self._closed = False
        self._last_flush_t_s: float | None = None
        self._ticks_since_flush = 0
        self._next_display_t_s = -math.inf
        self._on_error = on_error
        self._close_timeout_s = close_timeout_s
        self.n_ticks = 0
        """Ticks accepted (written, or buffered to be written); dropped ones not counted."""
        self.n_events = 0
        # -- health: the producer's counters (written by the caller's thread only) --
        self._dropped_full = 0
        self._dropped_failed = 0
        self._gap: list[Any] | None = None  # [after_s, first_s, last_s, ticks, events] of a drop run
        self._last_accepted_t_s: float | None = None
        self._overflow_told = False
        # -- health: the writer's state (written by whichever thread writes) --
        self._error: str | None = None
        self._dropped_writer = 0
        self._unflushed_records = 0
        self._unflushed_last_t_s: float | None = None
        self._safe_t_s: float | None = None
        self._unfinished = False
        try:
            config_json = json.dumps(config, default=_config_default, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise LogError(f"run configuration is not JSON-serialisable: {exc}",
                           hint="pass plain numbers, strings, lists and dicts") from None
        created = stream is None
        if stream is None:
            try:
                stream = open_log_file(self.path, overwrite=overwrite)
            except OutputError as exc:
                raise LogError(exc.message, hint=exc.hint) from None
        self._stream: IO[bytes] = stream

        # Chunk limit from the data rate: about one second of ticks at 40 Hz (an upper bound:
        # chunks close by time at every flush, normally after 0.5 s).
        itemsize = self._float_dtype.itemsize
        bytes_per_tick = 400 + show.n_drones * (37 * itemsize + 16 + 1) * 4 // 3
        chunk_size = int(min(max(40 * bytes_per_tick, 64 * 1024), 16 * 1024 * 1024))
        try:
            self._start(chunk_size, config_json, float_dtype)
        except Exception as exc:  # noqa: BLE001  (a full disk at the start: nothing to keep)
            self._close_stream()
            if created:
                try:
                    os.unlink(self.path)
                except OSError:
                    pass
            raise LogError(f"cannot write flight log {self.path}: {exc}",
                           hint="check free disk space and that the disk is still mounted") from None
        self._buf: _Buffer | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._buf = _Buffer(int(buffer_ops))
            self._thread = threading.Thread(target=self._run_background, name=f"flightlog:{self.path.name}",
                                            daemon=True)
            self._thread.start()

    def _start(self, chunk_size: int, config_json: str, float_dtype: str) -> None:
        """Header, schemas, channels, the show and the metadata (twice each), then a flush."""
        show = self.show
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=_compression())
        self._mcap.start(profile="", library=f"showctl/{__version__}")
        ids = {name: self._mcap.register_schema(name, "jsonschema", schemas.schema_bytes(name))
               for name in schemas.SCHEMAS}
        self._ch_tick = self._mcap.register_channel(schemas.TOPIC_TICK, "json", ids[schemas.SCHEMA_TICK])
        self._ch_event = self._mcap.register_channel(schemas.TOPIC_EVENTS, "json", ids[schemas.SCHEMA_EVENT])
        self._ch_scene = self._mcap.register_channel(schemas.TOPIC_SCENE, "json", ids[schemas.SCHEMA_SCENE])
        self._ch_tf = self._mcap.register_channel(schemas.TOPIC_TF, "json", ids[schemas.SCHEMA_TF])
        # Show and configuration go out first, outside any chunk, so even a run killed before
        # its first flush leaves a file that says what was flown; twice, so one damaged byte
        # cannot lose them (the attachment has MCAP's CRC, the metadata their own crc32).
        show_json = json.dumps(show.to_dict(), separators=(",", ":")).encode()
        log_info = schemas.with_checksum({
            "format": schemas.FORMAT_NAME,
            "version": str(schemas.FORMAT_VERSION),
            "showctl_version": __version__,
            "show_name": show.name,
            "show_hash": show.content_hash(),
            "n_drones": str(show.n_drones),
            "drone_names_json": json.dumps(list(self._names)),
            "time_origin_s": repr(self.time_origin_s),
            "display_rate_hz": repr(self.display_rate_hz),
            "float_dtype": float_dtype,
        })
        run_config = schemas.with_checksum({"config_json": config_json})
        for _ in range(schemas.COPIES):
            self._mcap.add_attachment(create_time=0, log_time=0, name=schemas.ATTACHMENT_SHOW,
                                      media_type="application/json", data=show_json)
        for _ in range(schemas.COPIES):
            self._mcap.add_metadata(schemas.METADATA_CONFIG, run_config)
        for _ in range(schemas.COPIES):
            self._mcap.add_metadata(schemas.METADATA_LOG, log_info)
        self._flush()

    # --- context manager ------------------------------------------------------------------
    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- health ----------------------------------------------------------------------------
    def health(self) -> LogHealth:
        """How writing goes so far (any thread may ask; the values are read without locking)."""
        dropped = self._dropped_full + self._dropped_failed + self._dropped_writer
        error = self._error
        ok = error is None and dropped == 0 and not self._unfinished
        return LogHealth(ok=ok, error=error, dropped_records=dropped, last_t_s=self._safe_t_s)

    # --- writing ---------------------------------------------------------------------------
    def log_time_ns(self, t_s: float) -> int:
        """Log time of a show time: ns since ``time_origin_s``, never negative."""
        if not math.isfinite(t_s):
            return 0
        return max(0, int(round((t_s - self.time_origin_s) * 1e9)))

    def write_tick(self, rec: TickRecord) -> None:
        """Log one tick for all drones (and the Foxglove display messages when they are due).

        Raises:
            LogError: the writer is closed, the tick has the wrong number of drones, or (inline
                only) writing failed.
        """
        self._check_open()
        if rec.n_drones != len(self._names):
            raise LogError(f"tick {rec.tick} has {rec.n_drones} drones, the show has {len(self._names)}")
        t_s = float(rec.t_s)
        if self._buf is not None:
            if self._error is not None:
                self._dropped_failed += 1  # the writer has stopped: count, do not even encode
                return
            if self._buf.free() < (2 if self._gap is not None else 1):
                self._count_drop(t_s, is_tick=True)  # no room: do not spend the loop's time encoding
                return
        t_ns = self.log_time_ns(t_s)
        # Encoded here, in the caller's thread: the message is a snapshot even if the caller
        # reuses its arrays for the next tick.
        arrays = {name: schemas.encode_array(getattr(rec, name), self._dtypes[name])
                  for name in schemas.TICK_ARRAY_FIELDS}
        msg = {
            "tick": int(rec.tick),
            "t_s": t_s,
            "deadline_missed": bool(rec.deadline_missed),
            "n_drones": rec.n_drones,
            "summary": self._summary(rec),
            "arrays": arrays,
        }
        data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
        if not self._submit_record(("tick", t_ns, int(rec.tick), data, t_s), t_s, is_tick=True):
            return
        self.n_ticks += 1
        if self.display_rate_hz > 0 and t_s >= self._next_display_t_s:
            pose = foxglove.display_pose(np.asarray(rec.true_pose, dtype=float), np.asarray(rec.est_pose, dtype=float))
            self._submit_extra(("display", t_ns, pose, np.array(rec.desired_pose, dtype=float),
                                np.array(rec.status), np.array(rec.localized)))
            period = 1.0 / self.display_rate_hz
            # Next display time on the period grid, so the rate holds whatever the tick rate.
            self._next_display_t_s = (math.floor(t_s / period + 1e-9) + 1) * period
        self._ticks_since_flush += 1
        if self._last_flush_t_s is None:
            self._last_flush_t_s = t_s
        if (t_s - self._last_flush_t_s >= self.flush_interval_s
                or self._ticks_since_flush >= self.flush_every_ticks or t_s < self._last_flush_t_s):
            self._submit_extra(("flush",))
            self._ticks_since_flush = 0
            self._last_flush_t_s = t_s

    def write_event(self, ev: Event) -> None:
        """Log one event (it reaches the disk with the next flush, within 0.5 s of show time)."""
        self._check_open()
        if self._error is not None and self._buf is not None:
            self._dropped_failed += 1
            return
        data = self._encode_event(ev)
        if self._submit_record(("event", self.log_time_ns(ev.t_s), self.n_events, data, None), float(ev.t_s),
                               is_tick=False):
            self.n_events += 1

    def flush(self) -> None:
        """Close the chunk in progress and flush the file now (background: as soon as the
        writer thread gets to it)."""
        self._check_open()
        self._submit_extra(("flush",))
        self._ticks_since_flush = 0

    def drain(self, timeout_s: float | None = None) -> bool:
        """Wait until everything handed over so far has been applied (written to the MCAP writer,
        flushed where a flush was asked); True at once inline. False when ``timeout_s`` passed
        first (the disk is stalled). Never call it from the real-time loop."""
        if self._buf is None:
            return True
        return self._buf.wait_idle(timeout_s)

    def close(self, timeout_s: float | None = None) -> LogHealth:
        """Write the summary and close the file (idempotent); returns the final :meth:`health`.

        Background: waits for the writer thread to write what is buffered, at most
        ``timeout_s`` (default: the constructor's ``close_timeout_s``); a writer stuck on a
        stalled disk is then left behind and the log reported unfinished. Never raises for a
        write error in background mode (see :meth:`health`).

        Raises:
            LogError: inline only, writing the summary failed (the first error is raised once).
        """
        if self._closed:
            return self.health()
        self._closed = True
        if self._buf is not None and self._thread is not None:
            if self._gap is not None:  # records dropped at the very end: say so in the log
                self._buf.offer(self._gap_op(None), force=True)
            self._buf.close()
            self._thread.join(self._close_timeout_s if timeout_s is None else timeout_s)
            if self._thread.is_alive():
                self._unfinished = True
                if self._error is None:
                    self._error = (f"the writer did not finish within "
                                   f"{self._close_timeout_s if timeout_s is None else timeout_s:g} s "
                                   "(the disk is stalled); the summary was not written")
            return self.health()
        if self._error is None:
            try:
                self._finish()
            except Exception as exc:  # noqa: BLE001
                self._fail(exc)
                self._close_stream()
                raise LogError(f"writing flight log {self.path} failed: {self._error}",
                               hint="check free disk space and that the disk is still mounted") from None
        else:
            self._close_stream()
        return self.health()

    # --- the producer's side -----------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"flight log {self.path} is already closed")
        if self._error is not None and self._buf is None:
            raise LogError(f"writing flight log {self.path} failed: {self._error}",
                           hint="check free disk space and that the disk is still mounted")

    def _encode_event(self, ev: Event) -> bytes:
        d = ev.to_json_dict()
        d["drone_names"] = [self._names[i] if 0 <= i < len(self._names) else str(i) for i in ev.drones]
        try:
            return json.dumps(d, default=_json_default, allow_nan=False).encode()
        except ValueError:  # NaN or inf inside ``data``: keep the event, stringify its data
            d["data"] = {k: str(v) for k, v in d["data"].items()}
            return json.dumps(d, default=_json_default).encode()

    def _gap_op(self, before_s: float | None) -> tuple[Any, ...]:
        """The event saying which records the full buffer dropped (and ends the drop run)."""
        assert self._gap is not None
        after_s, first_s, last_s, n_ticks, n_events = self._gap
        self._gap = None
        span = (f"after {after_s:.3f} s" if after_s is not None else "from the start") + \
            (f" and before {before_s:.3f} s" if before_s is not None else " to the end of the log")
        ev = Event(t_s=first_s, kind=EventKind.INFO, message=(
            f"flight log: {n_ticks} ticks and {n_events} events dropped {span} "
            "(the log writer fell behind: the disk did not keep up)"),
            data={schemas.EVENT_GAP_KEY: {"after_s": after_s, "before_s": before_s, "first_s": first_s,
                                           "last_s": last_s, "ticks": n_ticks, "events": n_events}})
        op = ("event", self.log_time_ns(first_s), self.n_events, self._encode_event(ev), None)
        self.n_events += 1
        return op

    def _submit_record(self, op: tuple[Any, ...], t_s: float, is_tick: bool) -> bool:
        """Hand a tick or event over; False when it was dropped (the buffer was full)."""
        if self._buf is None:
            self._apply_inline(op)
            if is_tick:
                self._last_accepted_t_s = t_s
            return True
        if self._gap is not None:
            # the note of the drop run goes first, and only with room for the record behind it
            # (only this thread adds to the buffer, so room seen here is still there below)
            if self._buf.free() < 2:
                self._count_drop(t_s, is_tick)
                return False
            self._buf.offer(self._gap_op(t_s if is_tick else None))
        if not self._buf.offer(op):
            self._count_drop(t_s, is_tick)
            return False
        if is_tick:
            self._last_accepted_t_s = t_s
        return True

    def _count_drop(self, t_s: float, is_tick: bool) -> None:
        self._dropped_full += 1
        if self._gap is None:
            self._gap = [self._last_accepted_t_s, t_s, t_s, 0, 0]
        g = self._gap
        g[2] = t_s
        g[3 if is_tick else 4] += 1
        if not self._overflow_told:
            self._overflow_told = True
            msg = (f"flight log {self.path}: the writer fell behind (the disk does not keep up); dropping records "
                   f"from {t_s:.2f} s on and counting them")
            self._notify(msg, own_thread=True)

    def _submit_extra(self, op: tuple[Any, ...]) -> None:
        """Display messages and flushes: dropped silently when the buffer is full."""
        if self._buf is None:
            self._apply_inline(op)
        elif self._error is None:
            self._buf.offer(op)

    def _notify(self, message: str, own_thread: bool = False) -> None:
        cb = self._on_error
        if cb is None:
            return
        if own_thread:
            threading.Thread(target=self._call_quietly, args=(cb, message), name="flightlog:notify",
                             daemon=True).start()
        else:
            self._call_quietly(cb, message)

    @staticmethod
    def _call_quietly(cb: Callable[[str], None], message: str) -> None:
        try:
            cb(message)
        except Exception:  # noqa: BLE001  (a failing callback must not stop the writer)
            pass

    # --- the writing side ----------------------------------------------------------------------
    def _apply_inline(self, op: tuple[Any, ...]) -> None:
        try:
            self._apply(op)
        except Exception as exc:  # noqa: BLE001
            self._fail(exc, op)
            raise LogError(f"writing flight log {self.path} failed: {self._error}",
                           hint="check free disk space and that the disk is still mounted") from None

    def _apply(self, op: tuple[Any, ...]) -> None:
        kind = op[0]
        if kind == "tick" or kind == "event":
            _, t_ns, seq, data, t_s = op
            channel = self._ch_tick if kind == "tick" else self._ch_event
            self._mcap.add_message(channel, log_time=t_ns, publish_time=t_ns, sequence=seq, data=data)
            self._unflushed_records += 1
            if t_s is not None:
                self._unflushed_last_t_s = t_s
        elif kind == "display":
            _, t_ns, pose, desired, status, localized = op
            scene = self._scene.scene_update(t_ns, pose, desired, status, localized)
            self._mcap.add_message(self._ch_scene, log_time=t_ns, publish_time=t_ns, data=scene)
            self._mcap.add_message(self._ch_tf, log_time=t_ns, publish_time=t_ns,
                                   data=self._scene.frame_transforms(t_ns, pose))
        elif kind == "flush":
            self._flush()

    def _fail(self, exc: BaseException, op: tuple[Any, ...] | None = None) -> None:
        """The first write error: stop writing, count what is lost, tell ``on_error`` once."""
        if self._error is not None:
            return
        text = str(exc) or type(exc).__name__
        self._error = text
        lost = self._unflushed_records + (1 if op is not None and op[0] in ("tick", "event") else 0)
        self._dropped_writer += lost
        self._unflushed_records = 0
        ends = "before its first tick" if self._safe_t_s is None else f"at {self._safe_t_s:.2f} s"
        self._notify(f"flight log {self.path}: writing failed ({text}); the log ends {ends}, "
                     "later records are counted, not written")

    def _run_background(self) -> None:
        """Worker thread: applies buffered operations in order until the buffer is closed."""
        assert self._buf is not None
        while True:
            op = self._buf.take()
            if op is None:
                break
            if self._error is not None:
                if op[0] in ("tick", "event"):
                    self._dropped_writer += 1
                continue
            try:
                self._apply(op)
            except Exception as exc:  # noqa: BLE001  (reported through health() and on_error)
                self._fail(exc, op)
        if self._error is None:
            try:
                self._finish()
                return
            except Exception as exc:  # noqa: BLE001
                self._fail(exc)
        self._close_stream()

    def _finish(self) -> None:
        self._mcap.finish()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._mark_flushed()
        self._stream.close()

    def _close_stream(self) -> None:
        try:
            self._stream.close()
        except Exception:  # noqa: BLE001  (the buffered bytes of a failed disk cannot go anywhere)
            pass

    def _flush(self) -> None:
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._mark_flushed()

    def _mark_flushed(self) -> None:
        self._unflushed_records = 0
        if self._unflushed_last_t_s is not None:
            self._safe_t_s = self._unflushed_last_t_s

    @staticmethod
    def _summary(rec: TickRecord) -> dict[str, float | None]:
        nearest = np.asarray(rec.nearest_m, dtype=float)
        solve = np.asarray(rec.solve_time_s, dtype=float)
        status = np.asarray(rec.status)
        fallback = (status != LPStatus.OPTIMAL) & (status != LPStatus.NOT_RUN)
        return {
            "min_nearest_m": _finite_or_none(float(np.nanmin(nearest))) if np.isfinite(nearest).any() else None,
            "n_localized": int(np.count_nonzero(rec.localized)),
            "n_fallback": int(np.count_nonzero(fallback)),
            "max_solve_time_s": _finite_or_none(float(np.nanmax(solve))) if np.isfinite(solve).any() else None,
        }
