"""Musical time: durations and time points in seconds, beats or bars.

A *duration* is a number (seconds) or text with a unit: ``"4s"``, ``"4 s"``, ``"500ms"``,
``"8 beats"``, ``"1 beat"``, ``"2 bars"``, ``"1.5 bar"``. A *time point* (``at:`` of a step, a cue)
is a duration counted from the music's start (``"12s"``), ``"bar 17"`` (the first beat of bar 17)
or ``"17:3"`` (bar 17, beat 3). With tempo ``bpm`` and ``beats_per_bar`` B:

    beat_s = 60 / bpm,   bar_s = B · beat_s,
    t(bar b, beat k) = offset_s + ((b − 1) · B + (k − 1)) · beat_s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from showctl.stage import Music

NUMBER_PATTERN = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
"""A decimal number as a duration writes it (ASCII digits only, as JSON Schema's ECMA regex reads them)."""
UNIT_PATTERN = r"s|sec|secs|seconds?|ms|beats?|bars?"
"""The units a duration may name."""
SECONDS_UNIT_PATTERN = r"s|sec|secs|seconds?|ms"
_DURATION_RE = re.compile(rf"^[ \t]*({NUMBER_PATTERN})[ \t]*({UNIT_PATTERN})?[ \t]*$")
_BAR_RE = re.compile(r"^\s*bar\s+(\d+(?:\.\d*)?)\s*$")
_BAR_BEAT_RE = re.compile(r"^\s*(\d+)\s*:\s*(\d+(?:\.\d*)?)\s*$")

UNITS_HELP = "write seconds (`4`, `4s`, `500ms`), beats (`8 beats`) or bars (`2 bars`)"


class TimingError(ValueError):
    """A duration or time point that cannot be read (turned into a ShowError with a location)."""


@dataclass(frozen=True)
class Duration:
    """A length of time in one unit.

    Attributes:
        value: the number as written.
        unit: ``s``, ``beat`` or ``bar``.
    """

    value: float
    unit: str = "s"

    def seconds(self, music: Music | None) -> float:
        """The duration in seconds; beats and bars need ``music``."""
        if self.unit == "s":
            return self.value
        if music is None:
            raise TimingError(f"{self.value:g} {self.unit}s needs a `music:` section with the tempo")
        return music.beats_to_s(self.value) if self.unit == "beat" else music.bars_to_s(self.value)

    def __str__(self) -> str:
        return f"{self.value:g}s" if self.unit == "s" else f"{self.value:g} {self.unit}s"


def parse_duration(value: object) -> Duration:
    """Read a duration from a YAML scalar (number = seconds, or text with a unit)."""
    if isinstance(value, bool) or value is None:
        raise TimingError(f"{value!r} is not a duration; {UNITS_HELP}")
    if isinstance(value, (int, float)):
        number, unit = float(value), "s"
    elif isinstance(value, str):
        m = _DURATION_RE.fullmatch(value)  # fullmatch: `$` alone would allow a trailing newline
        if not m:
            raise TimingError(f"{value!r} is not a duration; {UNITS_HELP}")
        number = float(m.group(1))
        word = (m.group(2) or "s").lower()
        if word == "ms":
            number, unit = number / 1000.0, "s"
        elif word.startswith("beat"):
            unit = "beat"
        elif word.startswith("bar"):
            unit = "bar"
        else:
            unit = "s"
    else:
        raise TimingError(f"{value!r} is not a duration; {UNITS_HELP}")
    if not math.isfinite(number):
        raise TimingError(f"duration {value!r} must be finite")
    return Duration(number, unit)


def parse_time_point(value: object, music: Music | None) -> float:
    """A time point in seconds since the music starts: a duration, ``bar N`` or ``N:beat``."""
    if isinstance(value, str):
        m = _BAR_RE.match(value)
        if m:
            return _bar_beat_s(float(m.group(1)), 1.0, music, value)
        m = _BAR_BEAT_RE.match(value)
        if m:
            return _bar_beat_s(float(m.group(1)), float(m.group(2)), music, value)
    d = parse_duration(value)
    if d.unit == "s":
        return d.value
    # "16 bars" as a point: that many bars after the first beat.
    return (music.offset_s if music else 0.0) + d.seconds(music)


def _bar_beat_s(bar: float, beat: float, music: Music | None, text: str) -> float:
    if music is None:
        raise TimingError(f"{text!r} needs a `music:` section with the tempo")
    if bar < 1 or beat < 1 or beat >= music.beats_per_bar + 1:
        raise TimingError(
            f"{text!r}: bars count from 1 and beats from 1 to {music.beats_per_bar}"
        )
    return music.offset_s + ((bar - 1) * music.beats_per_bar + (beat - 1)) * music.beat_s
