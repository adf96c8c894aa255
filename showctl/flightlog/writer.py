"""Write one run (simulated or flown) to one MCAP file that survives the writer being killed.

Durability (Decision): the ``mcap`` Writer closes a chunk only when it is full, and a chunk that
is not closed is lost when the process dies. :class:`FlightLogWriter` therefore closes the chunk
and flushes the file (``Writer.flush``, which writes the chunk in progress) every
``flush_interval_s`` of show time (0.25 s) and at least every ``flush_every_ticks`` ticks (so a
paused show clock cannot hold data back), and sizes the chunk limit from the data rate so no
chunk ever holds more than about a second. A SIGKILL then loses at most the unflushed
half-second; the reader recovers the rest from a file without summary. ``fsync=True`` also asks
the OS to put each flush on disk (power loss), at a cost of a few ms per flush.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from showctl import __version__
from showctl.compiled import CompiledShow
from showctl.errors import LogError
from showctl.flightlog import foxglove, schemas
from showctl.records import Event, LPStatus, TickRecord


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


class FlightLogWriter:
    """Writes ticks and events of one run to an MCAP flight log.

    Args:
        path: the ``.mcap`` file to create (overwritten).
        show: the compiled show being run (stored as an attachment; gives names and stage).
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
            against flush spikes of 15–30 ms inline). Errors surface as LogError on the next call.

    Use as a context manager; :meth:`close` writes the summary. Log time is show time in ns
    from ``time_origin_s``.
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
    ) -> None:
        if float_dtype not in ("<f8", "<f4"):
            raise LogError(f"float_dtype must be '<f8' or '<f4', not {float_dtype!r}")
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
        self.n_ticks = 0
        self.n_events = 0
        try:
            config_json = json.dumps(config, default=_config_default, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise LogError(f"run configuration is not JSON-serialisable: {exc}",
                           hint="pass plain numbers, strings, lists and dicts") from None
        try:
            self._stream: IO[bytes] = open(self.path, "wb")
        except OSError as exc:
            raise LogError(f"cannot create flight log {self.path}: {exc}",
                           hint="check that the directory exists and is writable") from None

        # Chunk limit from the data rate: about one second of ticks at 40 Hz (an upper bound:
        # chunks close by time at every flush, normally after 0.5 s).
        itemsize = self._float_dtype.itemsize
        bytes_per_tick = 400 + show.n_drones * (37 * itemsize + 16 + 1) * 4 // 3
        chunk_size = int(min(max(40 * bytes_per_tick, 64 * 1024), 16 * 1024 * 1024))
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=_compression())
        self._mcap.start(profile="", library=f"showctl/{__version__}")
        ids = {name: self._mcap.register_schema(name, "jsonschema", schemas.schema_bytes(name))
               for name in schemas.SCHEMAS}
        self._ch_tick = self._mcap.register_channel(schemas.TOPIC_TICK, "json", ids[schemas.SCHEMA_TICK])
        self._ch_event = self._mcap.register_channel(schemas.TOPIC_EVENTS, "json", ids[schemas.SCHEMA_EVENT])
        self._ch_scene = self._mcap.register_channel(schemas.TOPIC_SCENE, "json", ids[schemas.SCHEMA_SCENE])
        self._ch_tf = self._mcap.register_channel(schemas.TOPIC_TF, "json", ids[schemas.SCHEMA_TF])
        # Show and configuration go out first, outside any chunk, so even a run killed before
        # its first flush leaves a file that says what was flown.
        show_json = json.dumps(show.to_dict(), separators=(",", ":")).encode()
        self._mcap.add_attachment(create_time=0, log_time=0, name=schemas.ATTACHMENT_SHOW,
                                  media_type="application/json", data=show_json)
        self._mcap.add_metadata(schemas.METADATA_CONFIG, {"config_json": config_json})
        self._mcap.add_metadata(schemas.METADATA_LOG, {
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
        self._flush()
        self._error: BaseException | None = None
        # bounded (64 operations, about half a second of ticks at 40 Hz): a writer thread that falls
        # behind blocks the producer rather than letting the crash-loss bound (1 s) slip
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=64)
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self._run_background, name=f"flightlog:{self.path.name}",
                                            daemon=True)
            self._thread.start()

    # --- context manager ------------------------------------------------------------------
    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- writing ---------------------------------------------------------------------------
    def log_time_ns(self, t_s: float) -> int:
        """Log time of a show time: ns since ``time_origin_s``, never negative."""
        if not math.isfinite(t_s):
            return 0
        return max(0, int(round((t_s - self.time_origin_s) * 1e9)))

    def write_tick(self, rec: TickRecord) -> None:
        """Log one tick for all drones (and the Foxglove display messages when they are due)."""
        self._check_open()
        if rec.n_drones != len(self._names):
            raise LogError(f"tick {rec.tick} has {rec.n_drones} drones, the show has {len(self._names)}")
        t_ns = self.log_time_ns(rec.t_s)
        # Encoded here, in the caller's thread: the message is a snapshot even if the caller
        # reuses its arrays for the next tick.
        arrays = {name: schemas.encode_array(getattr(rec, name), self._dtypes[name])
                  for name in schemas.TICK_ARRAY_FIELDS}
        msg = {
            "tick": int(rec.tick),
            "t_s": float(rec.t_s),
            "deadline_missed": bool(rec.deadline_missed),
            "n_drones": rec.n_drones,
            "summary": self._summary(rec),
            "arrays": arrays,
        }
        data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
        self._submit(("msg", self._ch_tick, t_ns, int(rec.tick), data))
        self.n_ticks += 1
        if self.display_rate_hz > 0 and rec.t_s >= self._next_display_t_s:
            pose = foxglove.display_pose(np.asarray(rec.true_pose, dtype=float), np.asarray(rec.est_pose, dtype=float))
            self._submit(("display", t_ns, pose, np.array(rec.desired_pose, dtype=float),
                          np.array(rec.status), np.array(rec.localized)))
            period = 1.0 / self.display_rate_hz
            # Next display time on the period grid, so the rate holds whatever the tick rate.
            self._next_display_t_s = (math.floor(rec.t_s / period + 1e-9) + 1) * period
        self._ticks_since_flush += 1
        if self._last_flush_t_s is None:
            self._last_flush_t_s = rec.t_s
        if (rec.t_s - self._last_flush_t_s >= self.flush_interval_s
                or self._ticks_since_flush >= self.flush_every_ticks or rec.t_s < self._last_flush_t_s):
            self._submit(("flush",))
            self._ticks_since_flush = 0
            self._last_flush_t_s = rec.t_s

    def write_event(self, ev: Event) -> None:
        """Log one event (it reaches the disk with the next flush, within 0.5 s of show time)."""
        self._check_open()
        d = ev.to_json_dict()
        d["drone_names"] = [self._names[i] if 0 <= i < len(self._names) else str(i) for i in ev.drones]
        try:
            data = json.dumps(d, default=_json_default, allow_nan=False).encode()
        except ValueError:  # NaN or inf inside ``data``: keep the event, stringify its data
            d["data"] = {k: str(v) for k, v in d["data"].items()}
            data = json.dumps(d, default=_json_default).encode()
        self._submit(("msg", self._ch_event, self.log_time_ns(ev.t_s), self.n_events, data))
        self.n_events += 1

    def flush(self) -> None:
        """Close the chunk in progress and flush the file now."""
        self._check_open()
        self._submit(("flush",))
        self._ticks_since_flush = 0

    def close(self) -> None:
        """Write the summary and close the file (idempotent). Raises LogError if writing failed."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._queue.put(("close",))
            self._thread.join()
            self._raise_background_error()
            return
        self._finish()

    # --- internals -------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"flight log {self.path} is already closed")
        self._raise_background_error()

    def _raise_background_error(self) -> None:
        if self._error is not None:
            raise LogError(f"writing flight log {self.path} failed: {self._error}",
                           hint="check free disk space and that the disk is still mounted") from None

    def _submit(self, op: tuple[Any, ...]) -> None:
        if self._thread is not None:
            self._queue.put(op)
        else:
            self._apply(op)

    def _apply(self, op: tuple[Any, ...]) -> None:
        kind = op[0]
        if kind == "msg":
            _, channel, t_ns, seq, data = op
            self._mcap.add_message(channel, log_time=t_ns, publish_time=t_ns, sequence=seq, data=data)
        elif kind == "display":
            _, t_ns, pose, desired, status, localized = op
            scene = self._scene.scene_update(t_ns, pose, desired, status, localized)
            self._mcap.add_message(self._ch_scene, log_time=t_ns, publish_time=t_ns, data=scene)
            self._mcap.add_message(self._ch_tf, log_time=t_ns, publish_time=t_ns,
                                   data=self._scene.frame_transforms(t_ns, pose))
        elif kind == "flush":
            self._flush()

    def _run_background(self) -> None:
        """Worker thread: applies queued operations in order until ``close``."""
        while True:
            op = self._queue.get()
            if op[0] == "close":
                break
            if self._error is None:
                try:
                    self._apply(op)
                except Exception as exc:  # noqa: BLE001  (reported to the caller as LogError)
                    self._error = exc
        try:
            self._finish()
        except Exception as exc:  # noqa: BLE001
            self._error = self._error or exc

    def _finish(self) -> None:
        try:
            self._mcap.finish()
            self._stream.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
        finally:
            self._stream.close()

    def _flush(self) -> None:
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())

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
