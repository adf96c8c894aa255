"""Load a flight log into arrays over time × drone, recovering what a killed writer or a damaged
disk left.

The file is framed record by record here (opcode, length, content) and each record parsed with
the ``mcap`` record classes; every chunk's CRC and the show attachment's CRC are checked. A record
that does not parse or check is skipped and reading resumes at the next chunk, metadata or
attachment that does (found by scanning the bytes after the damage), so one damaged byte loses
at most one chunk (≤ 0.25 s of show). A log without summary (the writer was killed) or cut short
loads up to its last complete chunk. ``FlightLog.truncated`` then says data is missing,
``truncation_reason`` what and ``missing_s`` the show-time ranges. (``make_reader`` raises
``EndOfFile`` on such files, and ``StreamReader`` stops at the first damage, so neither is used.)

Speed: tick arrays arrive base64-encoded (see :mod:`showctl.flightlog.schemas`); the reader keeps
the raw bytes of every tick per field and turns each field into one (T, N, ...) array with a
single ``np.frombuffer`` at the end, so the per-tick cost is one ``json.loads`` and a few base64
decodes.
"""

from __future__ import annotations

import io
import json
import math
import zlib
from binascii import a2b_base64
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Iterator
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message,
                          MessageIndex, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.stream_reader import CRCValidationError, breakup_chunk

from showctl.compiled import CompiledShow
from showctl.errors import LogError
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
        truncated: data is missing: the file ended before its footer (killed writer or cut file),
            or damaged records were skipped, or the show or run configuration was damaged.
        truncation_reason: what is missing and why, empty when nothing is.
        missing_s: show-time ranges (after_s, before_s) whose ticks are lost, in log order;
            ``-inf`` / ``inf`` for a range open at the start / to the end of the run.
        notes: what the reader changed to make the log usable (e.g. drone names that were not
            distinct strings), not data lost.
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
    missing_s: list[tuple[float, float]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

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


_RECORD_TYPES: dict[int, Any] = {
    int(Opcode.HEADER): Header, int(Opcode.FOOTER): Footer, int(Opcode.SCHEMA): Schema,
    int(Opcode.CHANNEL): Channel, int(Opcode.MESSAGE): Message, int(Opcode.CHUNK): Chunk,
    int(Opcode.MESSAGE_INDEX): MessageIndex, int(Opcode.CHUNK_INDEX): ChunkIndex,
    int(Opcode.ATTACHMENT): Attachment, int(Opcode.ATTACHMENT_INDEX): AttachmentIndex,
    int(Opcode.STATISTICS): Statistics, int(Opcode.METADATA): Metadata,
    int(Opcode.METADATA_INDEX): MetadataIndex, int(Opcode.SUMMARY_OFFSET): SummaryOffset,
    int(Opcode.DATA_END): DataEnd,
}
_RESYNC_OPCODES = frozenset({int(Opcode.CHUNK), int(Opcode.METADATA), int(Opcode.ATTACHMENT), int(Opcode.DATA_END)})
_FRAME = 9  # opcode (1 byte) + content length (uint64 LE)


class _BadRecord(ValueError):
    """A record whose bytes do not parse or whose CRC does not match."""


def _parse(opcode: int, content: bytes) -> Any:
    """One top-level record from its content bytes; a chunk becomes the list of its records.

    Raises:
        _BadRecord: the content does not parse exactly, or a CRC (chunk, attachment) fails.
    """
    kind = _RECORD_TYPES[opcode]
    stream = ReadDataStream(io.BytesIO(content))
    try:
        rec = kind.read(stream, len(content)) if kind is Message else kind.read(stream)
    except Exception as exc:  # the mcap parser's own errors (struct, EndOfFile, UTF-8, ...)  # noqa: BLE001
        raise _BadRecord(f"unreadable {kind.__name__} record ({type(exc).__name__})") from None
    if stream.count != len(content):  # a damaged length: showctl's records have no trailing fields
        raise _BadRecord(f"unreadable {kind.__name__} record (its length does not match its fields)")
    if kind is Attachment and zlib.crc32(content[:-4]) != int.from_bytes(content[-4:], "little"):
        raise _BadRecord(f"the {rec.name!r} attachment is damaged (CRC mismatch)")
    if kind is Chunk:
        if rec.uncompressed_crc == 0:
            raise _BadRecord("a chunk without CRC")  # showctl's writer always sets it
        try:
            return breakup_chunk(rec, validate_crc=True)
        except Exception as exc:  # CRC mismatch, decompression error, bad inner records  # noqa: BLE001
            msg = "CRC mismatch" if isinstance(exc, CRCValidationError) else type(exc).__name__
            raise _BadRecord(f"a damaged chunk ({msg})") from None
    return rec


class _Scanner:
    """The top-level records of an MCAP file in order, reading on past damaged records.

    A record that does not parse, or whose CRC fails, is skipped: reading resumes at the next
    chunk, metadata or attachment that parses with its CRC checked (a chunk's CRC covers its
    messages; showctl writes every message in a chunk), found by scanning the bytes after the
    damage. Attributes after iterating: ``damage`` = (start byte, end byte, what) per damaged
    stretch, ``complete`` = the footer was reached, ``end`` = why reading ended otherwise.
    """

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.damage: list[tuple[int, int, str]] = []
        self.complete = False
        self.end = ""

    def _frame(self, pos: int) -> tuple[int, int] | None:
        """(opcode, end byte) of the record at ``pos`` if its frame fits in the file."""
        if len(self.data) - pos < _FRAME:
            return None
        opcode = self.data[pos]
        end = pos + _FRAME + int.from_bytes(self.data[pos + 1: pos + _FRAME], "little")
        return (opcode, end) if opcode in _RECORD_TYPES and end <= len(self.data) else None

    def _resync(self, start: int) -> tuple[int, Any] | None:
        """The first record at or after ``start`` that parses and checks, and where it is."""
        data = self.data
        pos = start
        while True:
            hits = [i for i in (data.find(bytes([op]), pos) for op in _RESYNC_OPCODES) if i >= 0]
            if not hits:
                return None
            pos = min(hits)
            frame = self._frame(pos)
            if frame is not None and frame[1] - pos > _FRAME:
                try:
                    return pos, _parse(frame[0], data[pos + _FRAME: frame[1]])
                except _BadRecord:
                    pass
            pos += 1

    def records(self) -> Iterator[tuple[int, Any]]:
        """(byte offset, record) in file order; a chunk's records come as one list."""
        data = self.data
        pos = len(MCAP_MAGIC)
        pending: tuple[int, Any] | None = None
        while True:
            if pending is not None:
                (pos, rec), pending = pending, None
            else:
                if pos >= len(data):
                    self.end = "the file ends before its footer (writer killed or file cut)"
                    return
                frame = self._frame(pos)
                try:
                    if frame is None:
                        raise _BadRecord("a record that runs past the end of the file" if len(data) - pos >= _FRAME
                                         and data[pos] in _RECORD_TYPES else
                                         f"unreadable bytes (record type 0x{data[pos]:02x})")
                    rec = _parse(frame[0], data[pos + _FRAME: frame[1]])
                except _BadRecord as exc:
                    found = self._resync(pos + 1)
                    cut = frame is None and len(data) - pos >= 1 and data[pos] in _RECORD_TYPES
                    if found is None:
                        if cut:  # an incomplete last record: a killed writer or a cut file
                            self.end = f"the file ends inside a record at byte {pos} (writer killed or file cut)"
                        else:
                            self.damage.append((pos, len(data), str(exc)))
                            self.end = f"no readable record after byte {pos}"
                        return
                    self.damage.append((pos, found[0], str(exc)))
                    pending = found
                    continue
            yield pos, rec
            if isinstance(rec, Footer):
                self.complete = True
                return
            pos = pos + _FRAME + int.from_bytes(data[pos + 1: pos + _FRAME], "little")


def read_log(path: str | Path) -> FlightLog:
    """Load a flight log, complete, cut short or damaged.

    Everything intact is loaded: a cut file up to its last complete chunk, a damaged one on both
    sides of each damaged chunk (``missing_s`` names the show-time ranges lost, ``truncated`` is
    then True and ``truncation_reason`` says what is missing).

    Raises:
        LogError: the file is missing, not an MCAP file, holds no showctl ticks channel and no
            show, or its ticks are inconsistent.
    """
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
    loads = json.loads
    tick_channel = -1
    event_channel = -1
    n_skipped = 0
    first_skip = ""
    lost: list[str] = []  # what of the showctl data was damaged, beyond ticks
    orphans: dict[int, list[Message]] = {}  # messages whose channel record was lost (so far)
    holes: list[int] = []  # tick count when each damaged stretch was met

    def on_message(record: Message) -> None:
        nonlocal n_skipped, first_skip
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
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                n_skipped += 1
                first_skip = first_skip or f"event at log time {record.log_time} ns: {exc}"
        topic = channels.get(cid)
        if topic is None:
            orphans.setdefault(cid, []).append(record)
            return
        topics[topic] = topics.get(topic, 0) + 1

    def on_channel(record: Channel) -> None:
        nonlocal tick_channel, event_channel
        if record.id in channels:
            return
        channels[record.id] = record.topic
        if record.topic == schemas.TOPIC_TICK and tick_channel < 0:
            tick_channel = record.id
        elif record.topic == schemas.TOPIC_EVENTS and event_channel < 0:
            event_channel = record.id
        for m in orphans.pop(record.id, []):  # the summary repeats the channels a damage hid
            on_message(m)

    def json_of(text: str | bytes, what: str) -> Any:
        try:
            return loads(text)
        except (ValueError, TypeError, RecursionError):
            lost.append(f"the {what} is damaged (not JSON)")
            return None

    scanner = _Scanner(data)
    n_damage_seen = 0
    for _, record in scanner.records():
        if len(scanner.damage) != n_damage_seen:
            holes.extend([len(ticks)] * (len(scanner.damage) - n_damage_seen))
            n_damage_seen = len(scanner.damage)
        for rec in record if isinstance(record, list) else (record,):
            if isinstance(rec, Message):
                on_message(rec)
            elif isinstance(rec, Channel):
                on_channel(rec)
            elif isinstance(rec, Schema):
                if rec.name not in schema_names:
                    schema_names.append(rec.name)
            elif isinstance(rec, Attachment):
                if rec.name == schemas.ATTACHMENT_SHOW and show_dict is None:
                    doc = json_of(rec.data, "compiled show")
                    show_dict = doc if isinstance(doc, dict) else show_dict
            elif isinstance(rec, Metadata):
                if rec.name == schemas.METADATA_CONFIG:
                    doc = json_of(rec.metadata.get("config_json", "{}"), "run configuration")
                    config = doc if isinstance(doc, dict) else config
                elif rec.name == schemas.METADATA_LOG:
                    info = dict(rec.metadata)
    holes.extend([len(ticks)] * (len(scanner.damage) - n_damage_seen))
    if orphans and tick_channel < 0:  # the channel records are lost: recognise ticks by their shape
        for cid, msgs in sorted(orphans.items()):
            doc = json_of(msgs[0].data, "message") if msgs else None
            if isinstance(doc, dict) and {"tick", "t_s", "arrays"} <= doc.keys():
                on_channel(Channel(id=cid, schema_id=0, topic=schemas.TOPIC_TICK, message_encoding="json", metadata={}))
                break

    show = None
    if show_dict is not None:
        try:
            show = CompiledShow.from_dict(show_dict, file=str(path))
        except Exception as exc:  # a CRC-valid attachment that is not a show (hand-made file)  # noqa: BLE001
            lost.append(f"the compiled show cannot be used ({type(exc).__name__})")
            show = None
    elif tick_channel >= 0 or ticks:
        lost.append("the compiled show is missing or damaged")
    notes: list[str] = []
    names = _drone_names(show, info, stacks, lost, notes)
    if tick_channel < 0 and show is None:
        raise LogError(f"{path} holds no showctl flight data (no {schemas.TOPIC_TICK} channel and no show)",
                       hint="give a flight log written by `showctl simulate` or `showctl fly`")
    n_ticks = len(ticks)
    arrays = {name: st.stack(n_ticks, len(names)) for name, st in stacks.items()}
    t_s = np.asarray(times, dtype=float)
    missing, reason = _missing(scanner, holes, t_s, lost)
    return FlightLog(
        path=path, show=show, config=config, info=info, drone_names=names,
        tick=np.asarray(ticks, dtype=np.int64), t_s=t_s,
        deadline_missed=np.asarray(missed, dtype=bool), arrays=arrays, events=events,
        schema_names=tuple(schema_names), topics=topics, truncated=bool(reason), truncation_reason=reason,
        n_skipped=n_skipped, skip_reason=first_skip, missing_s=missing, notes=notes,
    )


def _drone_names(show: CompiledShow | None, info: dict[str, str], stacks: dict[str, _FieldStack],
                 lost: list[str], notes: list[str]) -> tuple[str, ...]:
    """The drone names: the show's, else the log metadata's, else ``d0``, ``d1``, …

    Names are always distinct non-empty strings: a number becomes its text, anything else (null,
    a list, an empty string) ``d<i>``, a repeated name gets ``#2``, ``#3``…, and ``notes`` says so.
    """
    raw: list[Any] | None = None
    if show is not None:
        raw = list(show.drone_names)
    elif "drone_names_json" in info:
        try:
            doc = json.loads(info["drone_names_json"])
        except (ValueError, TypeError, RecursionError):
            doc = None
        if isinstance(doc, list):
            raw = doc
        else:
            lost.append("the drone names in the log metadata are damaged")
    if raw is None:
        st = stacks["est_pose"]
        shape = st.row_shape if st.row_shape is not None else (np.shape(st.plain[0]) if st.plain else ())
        return tuple(f"d{i}" for i in range(int(shape[0]) if shape else 0))
    names: list[str] = []
    seen: set[str] = set()
    changed = False
    for i, n in enumerate(raw):
        if isinstance(n, str) and n.strip():
            name = n
        elif isinstance(n, (int, float)) and not isinstance(n, bool):
            name, changed = str(n), True
        else:
            name, changed = f"d{i}", True
        base, k = name, 2
        while name in seen:
            name, k, changed = f"{base}#{k}", k + 1, True
        seen.add(name)
        names.append(name)
    if changed:
        notes.append("the log's drone names were not distinct non-empty strings; shown as "
                     + ", ".join(names[:5]) + ("…" if len(names) > 5 else ""))
    return tuple(names)


def _missing(scanner: _Scanner, holes: list[int], t_s: np.ndarray,
             lost: list[str]) -> tuple[list[tuple[float, float]], str]:
    """Show-time ranges lost, (after, before) s (``inf``: to the end), and the sentence saying so."""
    n = t_s.shape[0]
    missing: list[tuple[float, float]] = []
    parts: list[str] = []
    for (start, end, what), k in zip(scanner.damage, holes):
        if 0 < k < n and t_s[k - 1] < t_s[k]:
            rng = (float(t_s[k - 1]), float(t_s[k]))
            where = f"ticks between {rng[0]:.3f} s and {rng[1]:.3f} s are missing"
        elif k == 0 and n:
            rng = (-math.inf, float(t_s[0]))
            where = f"ticks before {rng[1]:.3f} s may be missing"
        elif n:
            rng = (float(t_s[-1]), math.inf)
            where = f"ticks after {rng[0]:.3f} s are missing"
        else:
            rng = (-math.inf, math.inf)
            where = "no tick is readable"
        if not missing or missing[-1] != rng:
            missing.append(rng)
        parts.append(f"bytes {start}-{end} damaged ({what}): {where}")
    if not scanner.complete:
        ends = f"; the last tick read is at {t_s[-1]:.3f} s" if n else "; no tick was read"
        parts.append(scanner.end + ends)
        if n and (not missing or missing[-1][1] != math.inf):
            missing.append((float(t_s[-1]), math.inf))
        elif not n and not missing:
            missing.append((-math.inf, math.inf))
    parts.extend(lost)
    return missing, "; ".join(parts)
