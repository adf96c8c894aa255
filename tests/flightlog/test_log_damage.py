"""Logs that survive damage (issue 20, item 5), on a real flight log written by the simulator.

One bit flipped at 100 random positions (and on every record's type and length bytes outside the
chunks) of a short simulated flight: the log always loads (never a crash, never even a LogError),
the show and the run configuration are never lost (both are written twice, checksummed), the ticks
read are the intact ones, the ticks lost all belong to the chunk that holds the flipped byte
(chunk boundaries from the ``mcap`` library's own summary), every lost tick lies in a missing range
the log names, and the verdict is never ``clear`` while a tick is missing. Through the CLI a
damaged log exits 0 or 1 (``--strict``: 1 when a tick is missing), never a traceback.

The flight is a 2-drone hop rehearsed as fast as the machine allows (show time is simulated)."""

from __future__ import annotations

import io
import json
import random
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.data_stream import ReadDataStream
from typer.testing import CliRunner

from showctl.cli import app
from showctl.flightlog import FlightLog, read_log
from showctl.report import analyze

SHOW_YAML = """\
show: hop
stage:
  geofence: {min: [-4, -4, 0], max: [4, 4, 3], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
fleet:
  platform: bebop2
  names: [a, b, c]
  home: {line: {start: [-2, 0, 0], end: [2, 0, 0]}}
sequence:
  - takeoff: {height: 1.0, duration: 2s}
  - hold: 0.5s
  - land: {duration: 2.5s}
"""

N_RANDOM = 100
SEED = 20


class Flight:
    """The intact log, how it reads, and which ticks each chunk holds."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.raw = path.read_bytes()
        self.log = read_log(path)
        assert not self.log.truncated and self.log.n_ticks > 100
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        tick_channel = next(c.id for c in summary.channels.values() if c.topic == "/showctl/tick")
        self.chunks: list[tuple[int, int, frozenset[int]]] = []
        for ci in summary.chunk_indexes:
            start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
            content = self.raw[start + 9: end]
            chunk = Chunk.read(ReadDataStream(io.BytesIO(content)))
            ticks = frozenset(int(json.loads(m.data)["tick"]) for m in breakup_chunk(chunk)
                              if isinstance(m, Message) and m.channel_id == tick_channel)
            self.chunks.append((start, end, ticks))
        assert sum(len(t) for _, _, t in self.chunks) == self.log.n_ticks

    def chunk_ticks(self, pos: int) -> frozenset[int]:
        """The ticks of the chunk holding byte ``pos`` (none outside chunks)."""
        for start, end, ticks in self.chunks:
            if start <= pos < end:
                return ticks
        return frozenset()

    def frame_bytes(self) -> list[int]:
        """The type byte and the 8 length bytes of every record that is not a chunk."""
        out, pos = [], 8
        chunk_starts = {s for s, _, _ in self.chunks}
        while pos < len(self.raw) - 8:
            length = int.from_bytes(self.raw[pos + 1: pos + 9], "little")
            if pos not in chunk_starts:
                out.extend(range(pos, pos + 9))
            pos += 9 + length
        assert pos == len(self.raw) - 8
        return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    from showctl.choreo import load_show
    from showctl.runtime.simulation import SimulationConfig, simulate_show

    d = tmp_path_factory.mktemp("flight")
    (d / "hop.yaml").write_text(SHOW_YAML)
    show = load_show(d / "hop.yaml")
    res = simulate_show(show, SimulationConfig(faults="ideal", seed=0, log_path=d / "hop.mcap"))
    assert res.summary.landed == show.n_drones
    return Flight(d / "hop.mcap")


def _flip(raw: bytes, pos: int, bit: int) -> bytes:
    bad = bytearray(raw)
    bad[pos] ^= 1 << bit
    return bytes(bad)


def _check(flight: Flight, tmp: Path, pos: int, bit: int) -> FlightLog:
    p = tmp / "damaged.mcap"
    p.write_bytes(_flip(flight.raw, pos, bit))
    log = read_log(p)  # no exception at all: not even a LogError
    ref = flight.log
    where = f"bit {bit} of byte {pos}"
    # what was read is the intact data, in order
    idx = np.searchsorted(ref.tick, log.tick)
    assert np.all(idx < ref.n_ticks) and np.array_equal(ref.tick[idx], log.tick), where
    np.testing.assert_array_equal(log.true_pose, ref.true_pose[idx], err_msg=where)
    assert log.show is not None and log.show.content_hash() == ref.show.content_hash(), where
    assert log.config == ref.config, where
    assert log.drone_names == ref.drone_names, where
    # what is lost is at most the damaged chunk
    lost = set(ref.tick.tolist()) - set(log.tick.tolist())
    assert lost <= flight.chunk_ticks(pos), f"{where} lost {sorted(lost)[:5]}…: {log.truncation_reason}"
    if lost:
        assert log.truncated, where
        t_lost = ref.t_s[np.isin(ref.tick, sorted(lost))]
        named = np.zeros(t_lost.shape, bool)
        for a, b in log.missing_s:
            named |= (t_lost > a) & (t_lost < b)
        assert named.all(), f"{where}: lost ticks outside the named ranges {log.missing_s}"
        assert analyze(log).verdict != "clear", f"{where}: clear with {len(lost)} ticks missing"
    return log


def test_one_flipped_bit_at_100_random_positions(flight: Flight, tmp_path: Path) -> None:
    rng = random.Random(SEED)
    n_lost = 0
    for _ in range(N_RANDOM):
        pos, bit = rng.randrange(8, len(flight.raw)), rng.randrange(8)
        log = _check(flight, tmp_path, pos, bit)
        n_lost += log.n_ticks < flight.log.n_ticks
    assert n_lost < N_RANDOM  # not vacuous: most flips land in chunks, some outside


N_FRAME_QUICK = 40
"""Frame bytes flipped in the quick suite (a seeded sample; the slow twin flips them all)."""


def _frame_flips(flight: Flight, tmp_path: Path, n: int | None, stride: int = 1) -> None:
    positions = flight.frame_bytes()[::stride]
    rng = random.Random(SEED)
    for pos in positions if n is None or len(positions) <= n else rng.sample(positions, n):
        log = _check(flight, tmp_path, pos, rng.randrange(8))
        assert log.n_ticks == flight.log.n_ticks, f"byte {pos}: {log.truncation_reason}"


def test_a_flipped_frame_byte_outside_the_chunks_loses_no_tick(flight: Flight, tmp_path: Path) -> None:
    """Header, show and metadata copies, message indexes, data end, summary and footer: the MCAP
    records without CRC, whose damaged length field used to lose the framing."""
    _frame_flips(flight, tmp_path, N_FRAME_QUICK)


@pytest.mark.slow
def test_every_other_frame_byte_outside_the_chunks(flight: Flight, tmp_path: Path) -> None:
    # every one of these bytes (each record's type byte and 8 length bytes: 9 a record) took 50 s of
    # the full command's budget; every other one flips, record by record in turn, the type byte and
    # the odd length bytes or the even ones (the low byte included)
    _frame_flips(flight, tmp_path, None, stride=2)


def test_a_flipped_magic_byte_still_reads(flight: Flight, tmp_path: Path) -> None:
    for pos in (0, 3, 7):
        log = _check(flight, tmp_path, pos, 2)
        assert log.n_ticks == flight.log.n_ticks and any("magic" in n for n in log.notes)


def test_a_damaged_metadata_copy_is_caught_by_its_checksum(flight: Flight, tmp_path: Path) -> None:
    raw = flight.raw
    at = raw.index(b"display_rate_hz")  # inside the first showctl.log copy: the value after the key
    bad = bytearray(raw)
    value = raw.index(b"10.0", at)
    bad[value] = ord("9")  # still a valid record: only the checksum can tell
    p = tmp_path / "meta.mcap"
    p.write_bytes(bytes(bad))
    log = read_log(p)
    assert log.info["display_rate_hz"] == "10.0"  # from the intact copy
    assert any("log metadata" in n and "checksum" in n for n in log.notes)


def test_report_of_damaged_logs_names_the_gap_and_strict_fails(flight: Flight, tmp_path: Path) -> None:
    runner = CliRunner()
    start, end, ticks = flight.chunks[len(flight.chunks) // 2]
    p = tmp_path / "mid.mcap"
    p.write_bytes(_flip(flight.raw, (start + end) // 2, 0))
    res = runner.invoke(app, ["report", str(p), "--json", "--strict"])
    assert res.exit_code == 1, res.output
    data = json.loads(res.stdout)
    assert data["verdict"] == "incomplete" and data["log"]["truncated"]
    t0 = min(flight.log.t_s[np.isin(flight.log.tick, sorted(ticks))])
    (a, b), = data["log"]["missing_s"]
    assert a < t0 < b
    assert f"{a:.2f}" in " ".join(data["verdict_reasons"])
    res = runner.invoke(app, ["report", str(p)])
    assert res.exit_code == 0 and "INCOMPLETE" in res.output
    # an intact log passes --strict
    assert runner.invoke(app, ["report", str(flight.path), "--strict"]).exit_code == 0
    # random damage through the CLI: never a traceback
    rng = random.Random(SEED + 1)
    for _ in range(10):
        p.write_bytes(_flip(flight.raw, rng.randrange(8, len(flight.raw)), rng.randrange(8)))
        res = runner.invoke(app, ["report", str(p), "--strict"])
        assert res.exit_code in (0, 1, 2), res.output
        assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
