"""Load a flight log into arrays over time × drone, recovering what a killed writer left.

The file is read with ``mcap.stream_reader.StreamReader`` record by record, in order, and reading
stops at the first damaged or missing record: a log without summary (the writer was killed) or
cut short loads up to its last complete chunk, with ``truncated=True``. (``make_reader`` raises
``EndOfFile`` on such files, so it is not used.)

Speed: tick arrays arrive base64-encoded (see :mod:`showctl.flightlog.schemas`); the reader keeps
the raw bytes of every tick per field and turns each field into one (T, N, ...) array with a
single ``np.frombuffer`` at the end, so the per-tick cost is one ``json.loads`` and a few base64
decodes.
"""

from __future__ import annotations

import json
from binascii import a2b_base64
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Iterator
from typing import Any

import numpy as np
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from showctl.compiled import CompiledShow
from showctl.errors import LogError, ShowctlError
from showctl.flightlog import schemas
from showctl.records import Event, TickRecord

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class FlightLog:
    """One run, as arrays over T ticks × N drones.

    Attributes:
        path: the file read.
        show: the compiled show that was run (None if the attachment was lost).
        config: the run configuration (empty if lost).
        info: the ``showctl.log`` metadata (format version, show hash, time origin, ...).
        drone_names: N names (from the show, else from the log metadata, else ``d0``, ``d1``...).
        tick: (T,) tick numbers.
        t_s: (T,) show times, seconds, in log order.
        deadline_missed: (T,) bool.
        arrays: every per-drone TickRecord field stacked to (T, N, ...), e.g. ``true_pose``
            (T, N, 4), ``localized`` (T, N) bool, ``status`` (T, N) int64; also as attributes.
        events: events in log order.
        schema_names: names of all schemas registered in the file.
        topics: message count per topic.
        truncated: the file ended before its footer (killed writer or cut file).
        truncation_reason: why reading stopped early, empty when it did not.
        n_skipped: malformed tick or event messages that were skipped (0 for showctl's own logs).
        skip_reason: the first of them, for the report.
    """

    path: Path
    show: CompiledShow | None
    config: dict[str, Any]
    info: dict[str, str]
    drone_names: tuple[str, ...]
    tick: np.ndarray
    t_s: np.ndarray
    deadline_missed: np.ndarray
    arrays: dict[str, np.ndarray]
    events: list[Event] = field(default_factory=list)
    schema_names: tuple[str, ...] = ()
    topics: dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    truncation_reason: str = ""
    n_skipped: int = 0
    skip_reason: str = ""

    def __getattr__(self, name: str) -> np.ndarray:
        # Per-drone fields as attributes: log.true_pose, log.status, ...
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def n_ticks(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_drones(self) -> int:
        return len(self.drone_names)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.n_ticks else 0.0

    def tick_record(self, i: int) -> TickRecord:
        """Tick ``i`` as a :class:`TickRecord` (arrays are views)."""
        return TickRecord(tick=int(self.tick[i]), t_s=float(self.t_s[i]),
                          deadline_missed=bool(self.deadline_missed[i]),
                          **{name: self.arrays[name][i] for name in schemas.TICK_ARRAY_FIELDS})


class _FieldStack:
    """Collects one field's per-tick rows and stacks them once at the end."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.chunks: list[bytes] = []
        self.dtype: np.dtype | None = None
        self.row_shape: tuple[int, ...] | None = None
        self.plain: list[np.ndarray] | None = None  # rows given as JSON lists (rare)
        self._dtype_str: str | None = None
        self._shape_list: list[int] | None = None
        self._nbytes = -1

    def prepare(self, value: Any) -> bytes | np.ndarray:
        """Decode one tick's row without storing it (raises LogError when malformed)."""
        if isinstance(value, dict):
            try:
                dtype_str, shape_list, text = value["dtype"], value["shape"], value["data"]
                raw = a2b_base64(text)
            except (KeyError, TypeError, ValueError) as exc:
                raise LogError(f"field {self.name!r} of a tick is not a valid encoded array: {exc}") from None
            # Fast path: same dtype and shape as the first row (compared as plain Python values).
            if self.plain is None and dtype_str == self._dtype_str and shape_list == self._shape_list:
                if len(raw) != self._nbytes:
                    raise LogError(f"field {self.name!r} of a tick has {len(raw)} bytes, expected {self._nbytes}")
                return raw
            try:
                dt = np.dtype(dtype_str)
                shape = tuple(int(x) for x in shape_list)
            except (TypeError, ValueError) as exc:
                raise LogError(f"field {self.name!r} of a tick has a bad dtype or shape: {exc}") from None
            nbytes = dt.itemsize * int(np.prod(shape))
            if len(raw) != nbytes:
                raise LogError(f"field {self.name!r} of a tick has {len(raw)} bytes for shape {shape}")
            if self.dtype is None:
                self.dtype, self.row_shape = dt, shape
                self._dtype_str, self._shape_list, self._nbytes = dtype_str, list(shape_list), nbytes
                return raw
            return np.frombuffer(raw, dtype=dt).reshape(shape)
        return schemas.decode_array(value, self.name)

    def commit(self, item: bytes | np.ndarray) -> None:
        if isinstance(item, bytes) and self.plain is None:
            self.chunks.append(item)
            return
        if self.plain is None:
            self._to_plain()  # dtype or shape changed mid-log, or plain lists: per-row arrays
        assert self.plain is not None
        if isinstance(item, bytes):
            item = np.frombuffer(item, dtype=self.dtype).reshape(self.row_shape)
        self.plain.append(item)

    def _to_plain(self) -> None:
        rows = [] if self.dtype is None else [
            np.frombuffer(c, dtype=self.dtype).reshape(self.row_shape) for c in self.chunks
        ]
        self.plain = rows
        self.chunks = []

    def stack(self, n_ticks: int, n_drones: int) -> np.ndarray:
        want = schemas.memory_dtype(self.name)
        trailing = schemas.FIELD_TRAILING_SHAPE[self.name]
        if self.plain is None:
            if self.dtype is None:
                return np.zeros((0, n_drones, *trailing), dtype=want)
            # bytearray.join: one copy, and the result is writable (frombuffer of bytes is not).
            flat = np.frombuffer(bytearray().join(self.chunks), dtype=self.dtype)
            self.chunks = []
            out = flat.reshape((n_ticks, *self.row_shape))
            if out.dtype != want:
                out = out.astype(want)
        else:
            try:
                out = np.stack([np.asarray(r, dtype=want) for r in self.plain]) if self.plain else \
                    np.zeros((0, n_drones, *trailing), dtype=want)
            except ValueError as exc:
                raise LogError(f"field {self.name!r} changes shape during the log: {exc}") from None
        if out.shape[1:] != (n_drones, *trailing):
            raise LogError(f"field {self.name!r} has rows of shape {out.shape[1:]}, expected {(n_drones, *trailing)}")
        return out


def _open_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise LogError(f"flight log {path} does not exist",
                       hint="give the .mcap file a `showctl simulate` or `showctl fly` run wrote") from None
    except IsADirectoryError:
        raise LogError(f"{path} is a directory, not a flight log", hint="give the .mcap file itself") from None
    except OSError as exc:
        raise LogError(f"cannot read flight log {path}: {exc}") from None
    if not data.startswith(MCAP_MAGIC):
        raise LogError(f"{path} is not an MCAP file (no MCAP magic at its start)",
                       hint="give a .mcap flight log written by `showctl simulate` or `showctl fly`")
    return data


def _records(reader: StreamReader) -> Iterator[Any]:
    """The reader's records in order, each chunk's records in place of the chunk (CRC checked)."""
    for record in reader.records:
        if isinstance(record, Chunk):
            yield from breakup_chunk(record, validate_crc=True)
        else:
            yield record


def read_log(path: str | Path) -> FlightLog:
    """Load a flight log, complete or truncated.

    Raises:
        LogError: the file is missing, not an MCAP file, holds no showctl ticks channel and no
            show, or its ticks are inconsistent.
    """
    import io

    path = Path(path)
    data = _open_bytes(path)
    channels: dict[int, str] = {}
    schema_names: list[str] = []
    topics: dict[str, int] = {}
    show_dict: dict[str, Any] | None = None
    config: dict[str, Any] = {}
    info: dict[str, str] = {}
    ticks: list[int] = []
    times: list[float] = []
    missed: list[bool] = []
    stacks = {name: _FieldStack(name) for name in schemas.TICK_ARRAY_FIELDS}
    events: list[Event] = []
    truncated, reason = True, "the file ends before its footer (writer killed or file cut)"
    loads = json.loads
    tick_channel = -1
    event_channel = -1
    n_skipped = 0
    first_skip = ""

    # Chunks are broken up here with their CRC checked: a damaged chunk must stop the read, not
    # pass garbage on as ticks. (The reader's own validate_crcs also checksums every byte as it
    # reads, which doubles the load time.)
    reader = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True)
    try:
        for record in _records(reader):
            if isinstance(record, Message):
                cid = record.channel_id
                if cid == tick_channel:
                    try:
                        msg = loads(record.data)
                        arrays = msg["arrays"]
                        items = [(st, st.prepare(arrays[name])) for name, st in stacks.items()]
                        row = (int(msg["tick"]), float(msg["t_s"]), bool(msg.get("deadline_missed", False)))
                    except (LogError, ValueError, KeyError, TypeError) as exc:
                        # One bad message must not hide the rest of the show: skip it, say so.
                        n_skipped += 1
                        first_skip = first_skip or f"tick at log time {record.log_time} ns: {exc}"
                    else:
                        for st, item in items:
                            st.commit(item)
                        ticks.append(row[0])
                        times.append(row[1])
                        missed.append(row[2])
                elif cid == event_channel:
                    try:
                        events.append(Event.from_json_dict(loads(record.data)))
                    except (ValueError, KeyError, TypeError) as exc:
                        n_skipped += 1
                        first_skip = first_skip or f"event at log time {record.log_time} ns: {exc}"
                topic = channels.get(cid, "?")
                topics[topic] = topics.get(topic, 0) + 1
            elif isinstance(record, Channel):
                channels[record.id] = record.topic
                if record.topic == schemas.TOPIC_TICK:
                    tick_channel = record.id
                elif record.topic == schemas.TOPIC_EVENTS:
                    event_channel = record.id
            elif isinstance(record, Schema):
                if record.name not in schema_names:
                    schema_names.append(record.name)
            elif isinstance(record, Attachment):
                if record.name == schemas.ATTACHMENT_SHOW:
                    show_dict = json.loads(record.data)
            elif isinstance(record, Metadata):
                if record.name == schemas.METADATA_CONFIG:
                    config = json.loads(record.metadata.get("config_json", "{}"))
                elif record.name == schemas.METADATA_LOG:
                    info = dict(record.metadata)
            elif isinstance(record, Footer):
                truncated, reason = False, ""
    except Exception as exc:  # damaged tail: keep everything read before it  # noqa: BLE001
        truncated = True
        where = getattr(getattr(reader, "_stream", None), "count", None)
        at = f" at byte {where} of {len(data)}" if where is not None else ""
        reason = f"reading stopped{at}: {type(exc).__name__}: {exc}".rstrip(": ")

    show = None
    if show_dict is not None:
        try:
            show = CompiledShow.from_dict(show_dict, file=str(path))
        except ShowctlError:
            show = None
    if show is not None:
        names = tuple(show.drone_names)
    elif "drone_names_json" in info:
        names = tuple(json.loads(info["drone_names_json"]))
    elif ticks:
        st = stacks["est_pose"]
        n = st.row_shape[0] if st.row_shape else len(st.plain[0])  # type: ignore[index]
        names = tuple(f"d{i}" for i in range(n))
    else:
        names = ()
    if tick_channel < 0 and show is None:
        raise LogError(f"{path} holds no showctl flight data (no {schemas.TOPIC_TICK} channel and no show)",
                       hint="give a flight log written by `showctl simulate` or `showctl fly`")
    n_ticks = len(ticks)
    arrays = {name: st.stack(n_ticks, len(names)) for name, st in stacks.items()}
    return FlightLog(
        path=path, show=show, config=config, info=info, drone_names=names,
        tick=np.asarray(ticks, dtype=np.int64), t_s=np.asarray(times, dtype=float),
        deadline_missed=np.asarray(missed, dtype=bool), arrays=arrays, events=events,
        schema_names=tuple(schema_names), topics=topics, truncated=truncated, truncation_reason=reason,
        n_skipped=n_skipped, skip_reason=first_skip,
    )
