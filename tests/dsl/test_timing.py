"""Seconds, beats and bars."""

from __future__ import annotations

import pytest

from showctl.dsl.timing import Duration, TimingError, parse_duration, parse_time_point
from showctl.stage import Music


@pytest.mark.parametrize(
    "text,value,unit",
    [(4, 4.0, "s"), ("4s", 4.0, "s"), ("4 s", 4.0, "s"), ("500ms", 0.5, "s"), ("2.5 seconds", 2.5, "s"),
     ("8 beats", 8.0, "beat"), ("1 beat", 1.0, "beat"), ("2 bars", 2.0, "bar"), ("1.5bar", 1.5, "bar")],
)
def test_parse_duration(text, value, unit) -> None:  # type: ignore[no-untyped-def]
    assert parse_duration(text) == Duration(value, unit)


@pytest.mark.parametrize("bad", ["four", "4 parsecs", "", None, True, "nan s", [1]])
def test_bad_durations(bad) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(TimingError):
        parse_duration(bad)


def test_beats_and_bars_to_seconds() -> None:
    # 120 BPM: a beat is 0.5 s; 4/4: a bar is 2 s. 90 BPM in 3/4: beat 2/3 s, bar 2 s.
    m = Music(bpm=120, beats_per_bar=4, offset_s=0.5)
    assert parse_duration("8 beats").seconds(m) == pytest.approx(4.0)
    assert parse_duration("2 bars").seconds(m) == pytest.approx(4.0)
    waltz = Music(bpm=90, beats_per_bar=3)
    assert parse_duration("1 beat").seconds(waltz) == pytest.approx(2 / 3)
    assert parse_duration("3 bars").seconds(waltz) == pytest.approx(6.0)
    with pytest.raises(TimingError, match="music"):
        parse_duration("1 bar").seconds(None)


def test_time_points() -> None:
    m = Music(bpm=120, beats_per_bar=4, offset_s=0.5)
    assert parse_time_point("bar 1", m) == pytest.approx(0.5)
    assert parse_time_point("bar 17", m) == pytest.approx(0.5 + 16 * 2.0)
    assert parse_time_point("17:3", m) == pytest.approx(0.5 + 16 * 2.0 + 2 * 0.5)
    assert parse_time_point("12s", m) == pytest.approx(12.0)
    assert parse_time_point("16 bars", m) == pytest.approx(0.5 + 32.0)
    with pytest.raises(TimingError):
        parse_time_point("3:5", m)  # only 4 beats in a bar
    with pytest.raises(TimingError):
        parse_time_point("bar 0", m)
