"""Building blocks of the show language's models: the strict base class and value types.

Every model forbids unknown keys and reports them with a "did you mean" suggestion; floats must
be finite (NaN and inf are rejected) and bounded so that no number can blow up the compiler.
"""

from __future__ import annotations

import difflib
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, WithJsonSchema, model_validator
from pydantic_core import PydanticCustomError

from showctl.dsl.timing import Duration, parse_duration

MAX_COORD_M = 10_000.0
"""Largest coordinate magnitude accepted anywhere (metres)."""


def suggest(word: str, choices: list[str] | set[str] | tuple[str, ...]) -> str | None:
    """The closest of ``choices`` to ``word``, or None when nothing is close."""
    hits = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.6)
    return hits[0] if hits else None


class Strict(BaseModel):
    """Base of all language models: unknown keys are errors that name the closest valid key."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, populate_by_name=True, use_attribute_docstrings=True
    )

    @model_validator(mode="before")
    @classmethod
    def _unknown_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            allowed = set(cls.model_fields)
            allowed |= {f.alias for f in cls.model_fields.values() if f.alias}
            for key in data:
                if key not in allowed:
                    guess = suggest(str(key), allowed)
                    raise PydanticCustomError(
                        "unknown_key",
                        "unknown key '{key}'" + (", did you mean '{guess}'?" if guess else ""),
                        {"key": str(key), "guess": guess or "", "allowed": ", ".join(sorted(allowed))},
                    )
        return data


def _duration(value: Any) -> Duration:
    if isinstance(value, Duration):
        return value
    return parse_duration(value)


_DURATION_SCHEMA = {
    "anyOf": [
        {"type": "number", "description": "seconds"},
        {
            "type": "string",
            "pattern": r"^\s*[0-9.eE+-]+\s*(s|sec|secs|second|seconds|ms|beat|beats|bar|bars)?\s*$",
            "description": "a number with a unit: `4s`, `500ms`, `8 beats`, `2 bars`",
        },
    ]
}

DurationValue = Annotated[
    Duration,
    PlainValidator(_duration),
    PlainSerializer(str, return_type=str),
    WithJsonSchema(_DURATION_SCHEMA),
]
"""A duration in seconds, beats or bars (see :mod:`showctl.dsl.timing`)."""

TimePointValue = Annotated[
    str | float,
    WithJsonSchema(
        {
            "anyOf": [
                {"type": "number", "description": "seconds after the music starts"},
                {"type": "string", "description": "`12s`, `16 bars`, `bar 17`, `17:3` (bar:beat) or a cue name"},
            ]
        }
    ),
]
"""A time point: seconds, a duration from the first beat, ``bar N``, ``N:beat`` or a cue name."""

Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M, allow_inf_nan=False)]
Vec3 = tuple[Coord, Coord, Coord]
PositiveM = Annotated[float, Field(gt=0, le=MAX_COORD_M, allow_inf_nan=False)]
NonNegM = Annotated[float, Field(ge=0, le=MAX_COORD_M, allow_inf_nan=False)]
Degrees = Annotated[float, Field(ge=-36_000, le=36_000, allow_inf_nan=False)]
