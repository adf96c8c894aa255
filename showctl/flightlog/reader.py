"""Load a flight log into arrays over time × drone, recovering what a killed writer or a damaged
disk left.

The file is framed record by record here (opcode, length, content) and each record parsed with
the ``mcap`` record classes; every chunk's CRC, every attachment's CRC and every metadata
record's own ``crc32`` (:func:`showctl.flightlog.schemas.metadata_checksum`) are checked. What a
damaged byte costs (Decision):

* a record with an intact frame that holds no tick (header, message and chunk indexes,
  statistics, one of the two copies of the show or of a metadata record) is skipped and reading
  goes on right behind it: nothing is lost, the show and metadata come from the copy that checks;
* a damaged chunk, or a damaged length field that loses the framing, is skipped: reading resumes
  at the next record that parses and checks — the next chunk from the summary's chunk index when
  the summary's CRC checks, else found by scanning the bytes after the damage — so one damaged
  byte loses at most one chunk (≤ 0.25 s of show);
* damage after the data-end record (the summary) loses nothing; a magic damaged in one byte is
  read on.

A log without summary (the writer was killed) or cut short loads up to its last complete chunk.
``FlightLog.truncated`` then says data is missing, ``truncation_reason`` what and ``missing_s``
the show-time ranges: a damaged stretch between two ticks read is a missing range only when their
tick numbers are not consecutive, and the writer's own ``log_gap`` notes (records it dropped when
the disk did not keep up) are missing ranges too. (``make_reader`` raises ``EndOfFile`` on such
files, and ``StreamReader`` stops at the first damage, so neither is used.)

Speed: tick arrays arrive base64-encoded (see :mod:`showctl.flightlog.schemas`); the reader keeps
the raw bytes of every tick per field and turns each field into one (T, N, ...) array with a
single ``np.frombuffer`` at the end, so the per-tick cost is one ``json.loads`` and a few base64
decodes.
"""

from __future__ import annotations

import bisect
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
from showctl.records import Event, TickRecord, unknown_vehicle_status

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
        parts: the source logs of a flight merged from several
            (:func:`showctl.flightlog.merge.merge_flight`: a conductor's and its agents'); empty
            for one log read alone.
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
    parts: list[Any] = field(default_factory=list)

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


def _open_bytes(path: Path) -> tuple[bytes, list[str]]:
    """The file's bytes and what was odd about its framing (a damaged magic).

    A magic that differs from MCAP's in one byte is read as damage when a header record follows
    it, or when the file also ends with the MCAP magic; anything else is not an MCAP file.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise LogError(f"flight log {path} does not exist",
                       hint="give the .mcap file a `showctl simulate` or `showctl fly` run wrote") from None
    except IsADirectoryError:
        raise LogError(f"{path} is a directory, not a flight log", hint="give the .mcap file itself") from None
    except OSError as exc:
        raise LogError(f"cannot read flight log {path}: {exc.strerror or exc}") from None
    except MemoryError:
        raise LogError(f"flight log {path} is too large to load into memory") from None
    if data.startswith(MCAP_MAGIC):
        return data, []
    head = data[:len(MCAP_MAGIC)]
    near = len(head) == len(MCAP_MAGIC) and sum(x != y for x, y in zip(head, MCAP_MAGIC)) == 1
    if near and (data[len(MCAP_MAGIC):len(MCAP_MAGIC) + 1] == bytes([int(Opcode.HEADER)])
                 or data.endswith(MCAP_MAGIC)):
        return data, ["the file's leading MCAP magic is damaged (one byte); read as an MCAP file"]
    raise LogError(f"{path} is not an MCAP file (no MCAP magic at its start)",
                   hint="give a .mcap flight log written by `showctl simulate` or `showctl fly`")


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
_SIDE_OPCODES = frozenset({
    int(Opcode.HEADER), int(Opcode.MESSAGE_INDEX), int(Opcode.CHUNK_INDEX), int(Opcode.ATTACHMENT_INDEX),
    int(Opcode.METADATA_INDEX), int(Opcode.STATISTICS), int(Opcode.SUMMARY_OFFSET), int(Opcode.SCHEMA),
    int(Opcode.CHANNEL), int(Opcode.ATTACHMENT), int(Opcode.METADATA),
})
"""Records whose loss costs no tick: indexes and statistics (rebuilt or not needed), the header,
the summary's repeated schemas and channels, and the show and metadata (written twice)."""
_FRAME = 9  # opcode (1 byte) + content length (uint64 LE)
_FOOTER_RECORD = _FRAME + 20  # summary start, summary offset start (uint64), summary CRC (uint32)
_DATA_END_RECORD = _FRAME + 4
_MAX_EXPANSION = 1000
"""A chunk claiming more than this many times its compressed size (and over 64 MiB) is damaged."""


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
        if rec.uncompressed_size > max(64 * 2**20, _MAX_EXPANSION * len(rec.data)):
            raise _BadRecord(f"a damaged chunk (claims {rec.uncompressed_size} bytes uncompressed)")
        try:
            return breakup_chunk(rec, validate_crc=True)
        except Exception as exc:  # CRC mismatch, decompression error, bad inner records  # noqa: BLE001
            msg = "CRC mismatch" if isinstance(exc, CRCValidationError) else type(exc).__name__
            raise _BadRecord(f"a damaged chunk ({msg})") from None
    return rec


@dataclass
class _Damage:
    """A damaged stretch of the file: bytes ``start``–``end``, what was wrong, and whether it may
    have held ticks (``maybe_ticks``: the record there was, or may have been, a chunk)."""

    start: int
    end: int
    what: str
    maybe_ticks: bool
    ticks_before: int = 0  # ticks read when it was met (set by read_log)


class _Scanner:
    """The top-level records of an MCAP file in order, reading on past damaged records.

    A record that does not parse, or whose CRC fails, is skipped. When its frame (type and
    length) is intact and it carries no tick (an index, the header, a copy of the show or of a
    metadata record), reading goes on right after it and nothing is lost. Otherwise reading
    resumes at the next chunk, metadata, attachment or data end that parses with its CRC
    checked: found from the summary's chunk index when the summary checks (its CRC), else by
    scanning the bytes after the damage. A chunk's CRC covers its messages; showctl writes every
    message in a chunk.

    Attributes after iterating: ``damage`` (:class:`_Damage` per damaged stretch), ``notes``
    (damage that lost nothing), ``spoiled`` (names of side records lost), ``complete`` (the
    footer was reached), ``end`` (why reading ended otherwise), ``data_end`` (byte offset of
    the data-end record when the tail proves it, else None), ``chunk_starts`` (offsets of every
    chunk from a summary that checks, else None).
    """

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.damage: list[_Damage] = []
        self.notes: list[str] = []
        self.spoiled: list[str] = []
        self.complete = False
        self.end = ""
        self.data_end: int | None = None
        self.chunk_starts: list[int] | None = None
        self._read_tail()

    # --- the file's tail: footer, summary, chunk index -----------------------------------------
    def _read_tail(self) -> None:
        """Find the data end and the chunk index from the footer, trusting only what checks."""
        data = self.data
        at = len(data) - len(MCAP_MAGIC) - _FOOTER_RECORD
        if at < len(MCAP_MAGIC) or data[at] != int(Opcode.FOOTER) or \
                int.from_bytes(data[at + 1: at + _FRAME], "little") != 20:
            return
        summary_start = int.from_bytes(data[at + 9: at + 17], "little")
        summary_crc = int.from_bytes(data[at + 25: at + 29], "little")
        if summary_start == 0:
            de = at - _DATA_END_RECORD
        elif len(MCAP_MAGIC) + _DATA_END_RECORD <= summary_start <= at and summary_crc != 0 and \
                zlib.crc32(data[summary_start: at + 25]) == summary_crc:
            de = summary_start - _DATA_END_RECORD
            self.chunk_starts = self._chunk_index(summary_start, at)
        else:
            return
        if de >= len(MCAP_MAGIC) and data[de] == int(Opcode.DATA_END) and \
                int.from_bytes(data[de + 1: de + _FRAME], "little") == 4:
            self.data_end = de
        else:
            self.chunk_starts = None

    def _chunk_index(self, start: int, stop: int) -> list[int] | None:
        starts: list[int] = []
        pos = start
        while pos < stop:
            frame = self._frame(pos)
            if frame is None or frame[1] > stop:
                return None
            if frame[0] == int(Opcode.CHUNK_INDEX):
                try:
                    rec = _parse(frame[0], self.data[pos + _FRAME: frame[1]])
                except _BadRecord:
                    return None
                starts.append(int(rec.chunk_start_offset))
            pos = frame[1]
        return sorted(starts)

    # --- framing ----------------------------------------------------------------------------------
    def _frame(self, pos: int) -> tuple[int, int] | None:
        """(opcode, end byte) of the record at ``pos`` if its frame fits in the file."""
        if len(self.data) - pos < _FRAME:
            return None
        opcode = self.data[pos]
        end = pos + _FRAME + int.from_bytes(self.data[pos + 1: pos + _FRAME], "little")
        return (opcode, end) if opcode in _RECORD_TYPES and end <= len(self.data) else None

    def _parse_at(self, pos: int, opcodes: frozenset[int] | None = None) -> tuple[int, Any] | None:
        """(end, record) of a record at ``pos`` that parses and checks, else None."""
        frame = self._frame(pos)
        if frame is None or frame[1] - pos <= _FRAME or (opcodes is not None and frame[0] not in opcodes):
            return None
        try:
            return frame[1], _parse(frame[0], self.data[pos + _FRAME: frame[1]])
        except _BadRecord:
            return None

    def _next_chunk(self, pos: int) -> int | None:
        if self.chunk_starts is None:
            return None
        i = bisect.bisect_right(self.chunk_starts, pos)
        return self.chunk_starts[i] if i < len(self.chunk_starts) else None

    def _resync(self, start: int) -> tuple[int, Any] | None:
        """The first record at or after ``start`` that parses and checks, and where it is.

        With a chunk index, the bytes are scanned only up to the next indexed chunk, which is
        then tried at once; without one, up to the end of the file.
        """
        data = self.data
        pos = start
        while True:
            stop = self._next_chunk(pos - 1)
            limit = len(data) if stop is None else stop
            while pos < limit:
                hits = [i for i in (data.find(bytes([op]), pos, limit) for op in _RESYNC_OPCODES) if i >= 0]
                if not hits:
                    break
                pos = min(hits)
                got = self._parse_at(pos, _RESYNC_OPCODES)
                if got is not None:
                    return pos, got[1]
                pos += 1
            if stop is None:
                return None
            got = self._parse_at(stop, frozenset({int(Opcode.CHUNK)}))
            if got is not None:
                return stop, got[1]
            pos = stop + 1

    def _side_record(self, pos: int) -> tuple[int, tuple[int, Any] | None] | None:
        """A damaged record whose frame is intact and which holds no tick: (its end, the record
        after it if that parses) — None when it is not one (or the frame cannot be trusted)."""
        frame = self._frame(pos)
        if frame is None or frame[0] not in _SIDE_OPCODES:
            return None
        end = frame[1]
        if end == len(self.data):
            return None
        if end + len(MCAP_MAGIC) == len(self.data) and self.data[end:] == MCAP_MAGIC:
            return end, None
        nxt = self._parse_at(end)
        if nxt is None:
            return None
        return end, (end, nxt[1])

    def _as_chunk(self, pos: int) -> tuple[int, Any] | None:
        """The record at ``pos`` read as a chunk whatever its type byte says (a damaged type byte
        of a chunk whose data checks)."""
        if len(self.data) - pos < _FRAME:
            return None
        end = pos + _FRAME + int.from_bytes(self.data[pos + 1: pos + _FRAME], "little")
        if end > len(self.data) or end - pos <= _FRAME:
            return None
        try:
            return end, _parse(int(Opcode.CHUNK), self.data[pos + _FRAME: end])
        except _BadRecord:
            return None

    # --- reading ----------------------------------------------------------------------------------
    def records(self) -> Iterator[tuple[int, Any]]:
        """(byte offset, record) in file order; a chunk's records come as one list."""
        data = self.data
        pos = len(MCAP_MAGIC)
        pending: tuple[int, Any] | None = None
        while True:
            framed = pending is None  # reached by the file's own framing, not by a resync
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
                    if self.data_end is not None and pos >= self.data_end:
                        self.notes.append(f"the summary section after byte {self.data_end} is damaged ({exc}); "
                                          "no flight data is lost")
                        self.complete = True
                        return
                    chunk = self._as_chunk(pos) if data[pos] != int(Opcode.CHUNK) else None
                    if chunk is not None:
                        self.notes.append(f"the type byte of the chunk at byte {pos} is damaged; its data checks "
                                          "and was read")
                        yield pos, chunk[1]
                        pos = chunk[0]
                        continue
                    side = self._side_record(pos)
                    if side is not None:
                        name = _RECORD_TYPES[data[pos]].__name__
                        self.spoiled.append(name)
                        if data[pos] not in (int(Opcode.ATTACHMENT), int(Opcode.METADATA)):
                            self.notes.append(f"a damaged {name} record at byte {pos} was skipped ({exc}); "
                                              "it holds no flight data")
                        if side[1] is None:  # the footer itself: the file ends as it should
                            self.complete = True
                            return
                        pending = side[1]
                        continue
                    found = self._resync(pos + 1)
                    cut = frame is None and len(data) - pos >= 1 and data[pos] in _RECORD_TYPES
                    maybe_ticks = data[pos] == int(Opcode.CHUNK) or data[pos] not in _RECORD_TYPES or cut
                    if found is None:
                        if cut and self.data_end is None:
                            # an incomplete last record: a killed writer or a cut file
                            self.end = f"the file ends inside a record at byte {pos} (writer killed or file cut)"
                        else:
                            self.damage.append(_Damage(pos, len(data), str(exc), maybe_ticks))
                            self.end = f"no readable record after byte {pos}"
                        return
                    self.damage.append(_Damage(pos, found[0], str(exc), maybe_ticks))
                    pending = found
                    continue
            if isinstance(rec, DataEnd) and framed and self.data_end is None:
                self.data_end = pos  # everything after it is summary: damage there loses no data
            yield pos, rec
            if isinstance(rec, Footer):
                self.complete = True
                return
            pos = pos + _FRAME + int.from_bytes(data[pos + 1: pos + _FRAME], "little")


def read_log(path: str | Path) -> FlightLog:
    """Load a flight log, complete, cut short or damaged.

    Everything intact is loaded: a cut file up to its last complete chunk, a damaged one on both
    sides of each damaged chunk (``missing_s`` names the show-time ranges lost, ``truncated`` is
    then True and ``truncation_reason`` says what is missing). The show and the metadata are
    taken from the first of their copies that checks. Ranges the writer itself dropped (its
    buffer was full: ``Event.data["log_gap"]``) are missing ranges too.

    Raises:
        LogError: the file is missing, not an MCAP file, holds no showctl ticks channel and no
            show, or its ticks are inconsistent.
    """
    path = Path(path)
    data, notes = _open_bytes(path)
    channels: dict[int, str] = {}
    schema_names: list[str] = []
    topics: dict[str, int] = {}
    show_docs: list[bytes] = []  # CRC-checked copies of the compiled show, in file order
    config: dict[str, Any] | None = None
    info: dict[str, str] | None = None
    bad_copies: dict[str, int] = {}  # metadata copies whose checksum failed, by name
    ticks: list[int] = []
    times: list[float] = []
    missed: list[bool] = []
    stacks = {name: _FieldStack(name) for name in schemas.TICK_ARRAY_FIELDS}
    optional = set(schemas.OPTIONAL_TICK_FIELDS)
    unknown_rows: dict[tuple[str, int], dict] = {}

    def unknown_row(name: str, arrays: dict) -> dict:
        # a log written before the vehicle-status fields: "unknown" rows, as many as drones
        est = arrays["est_pose"]
        n = int(est["shape"][0]) if isinstance(est, dict) else len(est)
        key = (name, n)
        if key not in unknown_rows:
            unknown_rows[key] = schemas.encode_array(unknown_vehicle_status(name, n), schemas.storage_dtype(name))
        return unknown_rows[key]
    events: list[Event] = []
    loads = json.loads
    tick_channel = -1
    event_channel = -1
    n_skipped = 0
    first_skip = ""
    lost: list[str] = []  # what of the showctl data was damaged, beyond ticks
    orphans: dict[int, list[Message]] = {}  # messages whose channel record was lost (so far)

    def on_message(record: Message) -> None:
        nonlocal n_skipped, first_skip
        cid = record.channel_id
        if cid == tick_channel:
            try:
                msg = loads(record.data)
                arrays = msg["arrays"]
                items = [(st, st.prepare(arrays[name] if name in arrays or name not in optional
                                         else unknown_row(name, arrays)))
                         for name, st in stacks.items()]
                row = (int(msg["tick"]), float(msg["t_s"]), bool(msg.get("deadline_missed", False)))
            except (LogError, ValueError, KeyError, TypeError, RecursionError) as exc:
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
            except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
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

    def intact(rec: Metadata) -> bool:
        ok = schemas.metadata_intact(rec.metadata)
        if ok is False:
            bad_copies[rec.name] = bad_copies.get(rec.name, 0) + 1
        return ok is not False

    scanner = _Scanner(data)
    n_damage_seen = 0
    for _, record in scanner.records():
        for d in scanner.damage[n_damage_seen:]:
            d.ticks_before = len(ticks)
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
                if rec.name == schemas.ATTACHMENT_SHOW and len(show_docs) < schemas.COPIES + 1:
                    show_docs.append(bytes(rec.data))
            elif isinstance(rec, Metadata):
                if rec.name == schemas.METADATA_CONFIG and config is None and intact(rec):
                    doc = json_of(rec.metadata.get("config_json", "{}"), "run configuration")
                    config = doc if isinstance(doc, dict) else None
                elif rec.name == schemas.METADATA_LOG and info is None and intact(rec):
                    info = {k: v for k, v in rec.metadata.items() if k != schemas.METADATA_CRC_KEY}
    for d in scanner.damage[n_damage_seen:]:
        d.ticks_before = len(ticks)
    if orphans and tick_channel < 0:  # the channel records are lost: recognise ticks by their shape
        _adopt_orphans(orphans, schemas.TOPIC_TICK, {"tick", "t_s", "arrays"}, on_channel)
    if orphans and event_channel < 0:  # and events likewise
        _adopt_orphans(orphans, schemas.TOPIC_EVENTS, {"t_s", "kind"}, on_channel)

    show = _first_show(show_docs, path, lost, notes)
    if show is None and not show_docs and (tick_channel >= 0 or ticks):
        lost.append("the compiled show is missing or damaged")
    for name, what in ((schemas.METADATA_CONFIG, "run configuration"), (schemas.METADATA_LOG, "log metadata")):
        found = (config if name == schemas.METADATA_CONFIG else info) is not None
        if bad_copies.get(name) and found:
            notes.append(f"a copy of the {what} is damaged (checksum); the other copy was used")
        elif bad_copies.get(name) and not found:
            lost.append(f"the {what} is damaged (checksum of every copy)")
    if "Attachment" in scanner.spoiled and show is not None:
        notes.append("a copy of the compiled show is damaged; the other copy was used")
    notes.extend(scanner.notes)
    info = info or {}
    names = _drone_names(show, info, stacks, lost, notes)
    if tick_channel < 0 and show is None:
        raise LogError(f"{path} holds no showctl flight data (no {schemas.TOPIC_TICK} channel and no show)",
                       hint="give a flight log written by `showctl simulate` or `showctl fly`")
    n_ticks = len(ticks)
    arrays = {name: st.stack(n_ticks, len(names)) for name, st in stacks.items()}
    t_s = np.asarray(times, dtype=float)
    tick = np.asarray(ticks, dtype=np.int64)
    missing, reason = _missing(scanner, tick, t_s, events, lost)
    return FlightLog(
        path=path, show=show, config=config or {}, info=info, drone_names=names,
        tick=tick, t_s=t_s,
        deadline_missed=np.asarray(missed, dtype=bool), arrays=arrays, events=events,
        schema_names=tuple(schema_names), topics=topics, truncated=bool(reason), truncation_reason=reason,
        n_skipped=n_skipped, skip_reason=first_skip, missing_s=missing, notes=notes,
    )


def _adopt_orphans(orphans: dict[int, list[Message]], topic: str, keys: set[str], on_channel: Any) -> None:
    """Give the first orphan channel whose first message has ``keys`` the ``topic``."""
    for cid, msgs in sorted(orphans.items()):
        try:
            doc = json.loads(msgs[0].data) if msgs else None
        except (ValueError, TypeError, RecursionError):
            continue
        if isinstance(doc, dict) and keys <= doc.keys():
            on_channel(Channel(id=cid, schema_id=0, topic=topic, message_encoding="json", metadata={}))
            return


def _first_show(docs: list[bytes], path: Path, lost: list[str], notes: list[str]) -> CompiledShow | None:
    """The compiled show from the first attachment copy that is a show."""
    problems: list[str] = []
    for raw in docs:
        try:
            doc = json.loads(raw)
        except (ValueError, TypeError, RecursionError):
            problems.append("the compiled show is damaged (not JSON)")
            continue
        if not isinstance(doc, dict):
            problems.append("the compiled show is damaged (not a JSON object)")
            continue
        try:
            show = CompiledShow.from_dict(doc, file=str(path))
        except Exception as exc:  # a CRC-valid attachment that is not a show (hand-made file)  # noqa: BLE001
            problems.append(f"the compiled show cannot be used ({type(exc).__name__})")
            continue
        if problems:
            notes.append(f"{problems[0]} in one copy; the other copy was used")
        return show
    lost.extend(problems[:1])
    return None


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


def _missing(scanner: _Scanner, tick: np.ndarray, t_s: np.ndarray, events: list[Event],
             lost: list[str]) -> tuple[list[tuple[float, float]], str]:
    """Show-time ranges lost, (after, before) s (``-inf`` / ``inf``: open at the start / end),
    and the sentence saying what is missing (empty when nothing is).

    A damaged stretch between two ticks read lost ticks only when their numbers are not
    consecutive (tick numbers strictly increase, so no tick fits between n and n + 1); before the
    first or after the last tick read, only when the damaged record was, or may have been, a
    chunk. The writer's own notes of records it dropped (``log_gap`` events) add their ranges.
    """
    n = t_s.shape[0]
    ranges: list[tuple[float, float]] = []
    parts: list[str] = []
    for d in scanner.damage:
        k = d.ticks_before
        where = f"bytes {d.start}-{d.end} damaged ({d.what})"
        if 0 < k < n:
            if tick[k] - tick[k - 1] <= 1:
                if d.maybe_ticks:
                    parts.append(f"{where}: no tick is lost (ticks {tick[k - 1]} and {tick[k]} were both read), "
                                 "events there may be")
                else:
                    scanner.notes.append(f"{where}; no flight data was lost")
                continue
            rng = (float(t_s[k - 1]), float(t_s[k]))
            parts.append(f"{where}: ticks between {rng[0]:.3f} s and {rng[1]:.3f} s are missing")
        elif not d.maybe_ticks:
            scanner.notes.append(f"{where}; no flight data was lost")
            continue
        elif k == 0 and n:
            rng = (-math.inf, float(t_s[0]))
            parts.append(f"{where}: ticks before {rng[1]:.3f} s may be missing")
        elif n:
            rng = (float(t_s[-1]), math.inf)
            parts.append(f"{where}: ticks after {rng[0]:.3f} s are missing")
        else:
            rng = (-math.inf, math.inf)
            parts.append(f"{where}: no tick is readable")
        ranges.append(rng)
    for ev in events:
        gap = ev.data.get(schemas.EVENT_GAP_KEY) if isinstance(ev.data, dict) else None
        if not isinstance(gap, dict):
            continue
        a, b = _num_or(gap.get("after_s"), -math.inf), _num_or(gap.get("before_s"), math.inf)
        ranges.append((a, b))
        parts.append(f"the writer dropped {gap.get('ticks', '?')} ticks and {gap.get('events', '?')} events "
                     f"between {a:.3f} s and {b:.3f} s (it fell behind the disk)")
    if not scanner.complete:
        ends = f"; the last tick read is at {t_s[-1]:.3f} s" if n else "; no tick was read"
        parts.append(scanner.end + ends)
        ranges.append((float(t_s[-1]), math.inf) if n else (-math.inf, math.inf))
    parts.extend(lost)
    return _merge(ranges), "; ".join(parts)


def _num_or(x: Any, default: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def _merge(ranges: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Ranges sorted and overlapping ones joined."""
    out: list[tuple[float, float]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out
