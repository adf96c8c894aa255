"""Property tests of the flight-log reader: any bytes give a FlightLog or a LogError (never another
exception); a damaged log loads everything outside the damaged chunk and says what is missing; a
cut log loads its intact prefix and says where it ends; the CLI turns every unreadable file into
exit 2 and a message, never a traceback."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from flightlog_synth import make_show, make_tick
from showctl.cli import app
from showctl.errors import LogError
from showctl.flightlog import FlightLog, FlightLogWriter, read_log
from showctl.records import Event, EventKind

N_TICKS = 240
FLUSH_TICKS = 10  # the writer closes a chunk at least every 10 ticks (0.25 s of show at 40 Hz)
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _reference(tmp: str) -> tuple[bytes, FlightLog]:
    """A complete 6 s, 4-drone log (bytes) and how it reads."""
    path = Path(tmp) / "ref.mcap"
    show = make_show(4, 8.0)
    rng = np.random.default_rng(0)
    with FlightLogWriter(path, show, {"rate_hz": 40.0}, flush_every_ticks=FLUSH_TICKS) as w:
        for k in range(N_TICKS):
            w.write_tick(make_tick(show, k, rng))
            if k % 40 == 0:
                w.write_event(Event(t_s=k / 40, kind=EventKind.INFO, message=f"tick {k}"))
    ref = read_log(path)
    assert not ref.truncated and ref.n_ticks == N_TICKS
    return path.read_bytes(), ref


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, FlightLog]:
    return _reference(str(tmp_path_factory.mktemp("ref")))


def _read(tmp_path: Path, data: bytes, name: str = "x.mcap") -> FlightLog | LogError:
    p = tmp_path / name
    p.write_bytes(data)
    try:
        return read_log(p)
    except LogError as exc:  # the only exception allowed
        assert exc.message
        return exc


def _same_ticks(log: FlightLog, ref: FlightLog) -> np.ndarray:
    """The reference rows of the ticks read; asserts they are unchanged and in order."""
    idx = np.searchsorted(ref.tick, log.tick)
    assert np.all(idx < ref.n_ticks) and np.array_equal(ref.tick[idx], log.tick)
    assert np.all(np.diff(log.tick) > 0)
    np.testing.assert_array_equal(log.t_s, ref.t_s[idx])
    np.testing.assert_array_equal(log.est_pose, ref.est_pose[idx])
    np.testing.assert_array_equal(log.status, ref.status[idx])
    return idx


# --- any bytes -----------------------------------------------------------------------------
@SETTINGS
@given(st.binary(max_size=2048), st.booleans())
@example(b"", False)
@example(b"\x89MCAP0\r\n", False)
@example(b"\x06" + b"\xff" * 8, True)
def test_random_bytes_give_a_log_or_a_log_error(tmp_path: Path, data: bytes, magic: bool) -> None:
    out = _read(tmp_path, (b"\x89MCAP0\r\n" if magic else b"") + data)
    if isinstance(out, FlightLog):
        assert out.truncated  # nothing random ends in a valid footer


@SETTINGS
@given(st.data())
def test_records_spliced_from_the_log_never_crash(tmp_path: Path, reference, data: st.DataObject) -> None:
    """Pieces of a real log glued together: framing that parses but lies."""
    raw, _ = reference
    cuts = sorted(data.draw(st.lists(st.integers(8, len(raw)), min_size=2, max_size=6)))
    pieces = [raw[a:b] for a, b in zip(cuts[::2], cuts[1::2])]
    _read(tmp_path, raw[:8] + b"".join(pieces))


def test_files_of_another_kind_are_log_errors(tmp_path: Path, circle_skyc: Path) -> None:
    others = {
        "show.yaml": b"show: x\nsequence: []\n",
        "fig8.csv": b"duration,x^0\n1,2\n",
        "show.skyc": circle_skyc.read_bytes(),
        "empty.mcap": b"",
        "zip.mcap": _tiny_zip(),
    }
    for name, data in others.items():
        out = _read(tmp_path, data, name)
        assert isinstance(out, LogError), name
        assert "MCAP" in out.message


def _tiny_zip() -> bytes:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("a.txt", "a")
    return buf.getvalue()


@pytest.fixture
def circle_skyc(tmp_path: Path) -> Path:
    from showctl.formats.skyc import write_skyc

    return write_skyc(make_show(3, 4.0), tmp_path / "c.skyc")


# --- damage --------------------------------------------------------------------------------
@SETTINGS
@given(st.data())
def test_one_flipped_byte_loses_at_most_the_damaged_chunk(tmp_path: Path, reference, data: st.DataObject) -> None:
    raw, ref = reference
    pos = data.draw(st.integers(8, len(raw) - 1), label="pos")
    bit = data.draw(st.integers(0, 7), label="bit")
    bad = bytearray(raw)
    bad[pos] ^= 1 << bit
    out = _read(tmp_path, bytes(bad))
    assert isinstance(out, FlightLog), f"flip at {pos}: {out}"
    _same_ticks(out, ref)
    lost = ref.n_ticks - out.n_ticks
    # one chunk holds at most FLUSH_TICKS ticks (plus display messages)
    assert lost <= FLUSH_TICKS, f"flip at byte {pos} lost {lost} ticks: {out.truncation_reason}"
    if lost:
        assert out.truncated and out.missing_s, "ticks are missing but the log does not say so"
        assert "damaged" in out.truncation_reason
    if out.show is None:
        assert out.truncated and "show" in out.truncation_reason
    if out.truncated:
        assert out.truncation_reason


def test_a_damaged_chunk_mid_file_is_skipped_and_named(tmp_path: Path, reference) -> None:
    raw, ref = reference
    bad = bytearray(raw)
    mid = len(bad) // 2
    bad[mid: mid + 64] = b"\xff" * 64
    log = _read(tmp_path, bytes(bad))
    assert isinstance(log, FlightLog)
    idx = _same_ticks(log, ref)
    assert log.truncated and log.n_ticks < N_TICKS
    assert log.tick[-1] == ref.tick[-1], "the ticks after the damage are read too"
    gaps = np.flatnonzero(np.diff(idx) > 1)
    assert gaps.size == 1  # one hole, and it is the one named
    (t0, t1), = log.missing_s
    assert t0 == log.t_s[gaps[0]] and t1 == log.t_s[gaps[0] + 1]
    assert f"{t0:.3f}" in log.truncation_reason and f"{t1:.3f}" in log.truncation_reason


def test_a_damaged_show_attachment_is_said(tmp_path: Path, reference) -> None:
    """Issue 20 item 5: one flipped byte in the show attachment made a flight unreadable. The show
    is written twice: one damaged copy costs nothing, both damaged leave the names to the metadata."""
    raw, ref = reference
    first = raw.index(b'"drone_names"')
    second = raw.index(b'"drone_names"', first + 1)
    bad = bytearray(raw)
    bad[first + 3] ^= 0x20
    log = _read(tmp_path, bytes(bad))
    assert isinstance(log, FlightLog)
    assert log.show is not None and log.n_ticks == N_TICKS and not log.truncated
    assert any("copy of the compiled show" in n for n in log.notes)
    bad[second + 3] ^= 0x20
    log = _read(tmp_path, bytes(bad))
    assert isinstance(log, FlightLog)
    assert log.show is None and log.n_ticks == N_TICKS
    assert log.drone_names == ref.drone_names  # from the log's metadata
    assert log.truncated and "compiled show" in log.truncation_reason


# --- cut -----------------------------------------------------------------------------------
@SETTINGS
@given(st.floats(0.0, 1.0))
def test_a_cut_log_loads_its_intact_prefix_and_says_where_it_ends(tmp_path: Path, reference, keep: float) -> None:
    raw, ref = reference
    n = 8 + int((len(raw) - 9) * keep)
    out = _read(tmp_path, raw[:n])
    if isinstance(out, LogError):
        assert out.message
        return
    idx = _same_ticks(out, ref)
    np.testing.assert_array_equal(idx, np.arange(out.n_ticks))  # a prefix
    if not out.truncated:  # only the summary (or the trailing magic) was cut: no flight data is lost
        assert out.n_ticks == ref.n_ticks and len(out.events) == len(ref.events)
        assert n >= raw.rindex(b"\x0f\x04" + b"\x00" * 7)  # the cut is after the data-end record
        return
    assert out.truncation_reason
    if out.n_ticks:
        assert f"{out.t_s[-1]:.3f}" in out.truncation_reason  # where it ends
        assert out.missing_s and out.missing_s[-1][0] == out.t_s[-1]


# --- the command line ----------------------------------------------------------------------
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=512), st.sampled_from([b"", b"\x89MCAP0\r\n"]))
def test_report_of_unreadable_bytes_exits_2_with_a_message(tmp_path: Path, data: bytes, prefix: bytes) -> None:
    p = tmp_path / "junk.mcap"
    p.write_bytes(prefix + data)
    r = CliRunner().invoke(app, ["report", str(p)])
    if r.exit_code == 0:  # a readable (empty-looking) log is fine; a crash is not
        return
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.output and "error" in r.output.lower()


# --- names ---------------------------------------------------------------------------------
@pytest.mark.parametrize("names", [(1, 2.5, "c"), (None, "b", ""), ("a", "a", "a"), (["x"], {"y": 1}, True)])
def test_names_that_are_not_distinct_strings_are_coerced_and_said(tmp_path: Path, names) -> None:
    """Issue 20 item 8: logs whose drone names were numbers or null crashed `report`."""
    import dataclasses

    show = dataclasses.replace(make_show(3, 2.0), drone_names=names)
    path = tmp_path / "names.mcap"
    rng = np.random.default_rng(0)
    with FlightLogWriter(path, show, {"rate_hz": 40.0}) as w:
        for k in range(40):
            w.write_tick(make_tick(show, k, rng))
    log = read_log(path)
    assert len(set(log.drone_names)) == 3 and all(isinstance(n, str) and n for n in log.drone_names)
    assert log.notes and "drone names" in log.notes[0]
    r = CliRunner().invoke(app, ["report", str(path)])
    assert r.exit_code in (0, 1), r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)


# --- archive and decompression errors (issue 20, item 7) -------------------------------------
def _chunk_offsets(raw: bytes) -> list[int]:
    """Byte offsets of the chunk records, by walking the intact file's framing."""
    out, pos = [], 8
    while pos < len(raw) - 8:
        if raw[pos] == 0x06:
            out.append(pos)
        pos += 9 + int.from_bytes(raw[pos + 1: pos + 9], "little")
    return out


@pytest.mark.parametrize("field, value", [("uncompressed_size", 2**40), ("uncompressed_size", 3),
                                          ("compression", b"lz9\x00"), ("zstd_frame", b"\xff\xff\xff\xff")])
def test_a_chunk_that_cannot_be_decompressed_is_damage_not_a_crash(tmp_path: Path, reference, field, value) -> None:
    """A chunk whose sizes, compression name or compressed bytes are damaged loses that chunk only
    (a claimed 1 TiB is never allocated)."""
    raw, ref = reference
    at = _chunk_offsets(raw)[3]
    bad = bytearray(raw)
    body = at + 9  # message_start_time, message_end_time, uncompressed_size, crc, compression, records
    if field == "uncompressed_size":
        bad[body + 16: body + 24] = int(value).to_bytes(8, "little")
    elif field == "compression":
        assert raw[body + 28: body + 32] == (4).to_bytes(4, "little")
        bad[body + 32: body + 36] = value
    else:
        records = body + 36 + 8
        bad[records + 4: records + 8] = value  # inside the zstd frame header
    log = _read(tmp_path, bytes(bad))
    assert isinstance(log, FlightLog), log
    _same_ticks(log, ref)
    lost = ref.n_ticks - log.n_ticks
    assert lost <= FLUSH_TICKS
    if (field, value) == ("uncompressed_size", 3):  # zstd goes by its frame's own size: nothing lost
        return
    assert lost > 0 and log.truncated and "damaged chunk" in log.truncation_reason and log.missing_s


def test_unreadable_files_name_the_file_and_the_reason(tmp_path: Path) -> None:
    p = tmp_path / "notes.mcap"
    p.write_bytes(_tiny_zip())
    r = CliRunner().invoke(app, ["report", str(p)])
    assert r.exit_code == 2
    text = " ".join(r.output.split())
    assert str(p) in text and "not an MCAP file" in text and "hint:" in text
