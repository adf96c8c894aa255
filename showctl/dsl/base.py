"""Building blocks of the show language's models: the strict base class and value types.

Every model forbids unknown keys and reports them with a "did you mean" suggestion; floats must
be finite (NaN and inf are rejected) and bounded so that no number can blow up the compiler.
"""

from __future__ import annotations

import difflib
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import PydanticCustomError

from showctl.dsl.timing import SECONDS_UNIT_PATTERN, UNIT_PATTERN, Duration, TimingError, parse_duration

MAX_COORD_M = 10_000.0
"""Largest coordinate magnitude accepted anywhere (metres)."""


def suggest(word: str, choices: list[str] | set[str] | tuple[str, ...]) -> str | None:
    """The closest of ``choices`` to ``word``, or None when nothing is close."""
    hits = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.6)
    return hits[0] if hits else None


def _integral(value: Any) -> Any:
    """An integral float (``2.0``) as the int it is: JSON Schema's ``integer`` accepts it too."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _as_tuple(value: Any) -> Any:
    """A YAML list as the tuple a fixed-length field holds (strict mode takes tuples only)."""
    return tuple(value) if isinstance(value, list) else value


class Strict(BaseModel):
    """Base of all language models: unknown keys are errors that name the closest valid key.

    Strict types (``strict=True``): a number is a number and a flag is ``true``/``false``; pydantic's
    lax conversions (``"2"`` → 2.0, ``yes`` text → True, ``true`` → 1) are refused, so that the
    models accept exactly what their JSON Schema does (``showctl schema``). Integral floats for
    integers and lists for fixed-length tuples are the two conversions kept (:data:`Int`,
    :data:`Vec3`): JSON Schema reads them the same way.
    """

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, populate_by_name=True, use_attribute_docstrings=True,
        strict=True,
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


def exactly_one_of(keys: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """JSON Schema for "exactly one of these keys, not null" (what a model's "exactly one"
    validator checks), for ``json_schema_extra``."""
    return {"oneOf": [{"required": [k], "properties": {k: {"not": {"type": "null"}}}} for k in keys]}


# --- durations ---------------------------------------------------------------------------------
_POSITIVE_NUMBER = r"\+?(?=[0.]*[1-9])(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
"""A number above zero: no minus sign, a non-zero digit in the mantissa (the lookahead)."""
_NON_NEGATIVE_NUMBER = r"\+?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"


def _duration_schema(number: str, units: str, minimum: dict[str, float], what: str) -> dict[str, Any]:
    return {"anyOf": [
        {"type": "number", **minimum, "description": "seconds"},
        {"type": "string", "pattern": rf"^[ \t]*{number}[ \t]*({units})?[ \t]*$", "description": what},
    ]}


def _positive_duration(value: Any) -> Duration:
    d = value if isinstance(value, Duration) else _parse(value)
    if not d.value > 0:
        raise PydanticCustomError("duration_positive", "a duration must be positive, got {value}",
                                  {"value": str(value)})
    return d


def _parse(value: Any) -> Duration:
    try:
        return parse_duration(value)
    except TimingError as exc:  # the form is wrong (a type error, as the schema's pattern sees it)
        raise PydanticCustomError("duration_type", str(exc)) from None


def _offset(value: Any) -> Duration:
    d = value if isinstance(value, Duration) else _parse(value)
    if d.unit != "s" or not (0 <= d.value <= MAX_OFFSET_S):
        # The type says which of these the schema says too: the unit, the sign, a number's range
        # (a string's range, "4000s", is the model's alone).
        kind = ("offset_unit" if d.unit != "s" else "offset_negative" if d.value < 0
                else "offset_range" if isinstance(value, str) else "offset_number_range")
        raise PydanticCustomError(kind, "offset must be a time in seconds between 0 and 3600, e.g. `0.5s`")
    return d


MAX_OFFSET_S = 3600.0
"""Latest first beat after the music's start (s)."""

DurationValue = Annotated[
    Duration,
    PlainValidator(_positive_duration),
    PlainSerializer(str, return_type=str),
    WithJsonSchema(_duration_schema(_POSITIVE_NUMBER, UNIT_PATTERN, {"exclusiveMinimum": 0},
                                    "a positive number with a unit: `4s`, `500ms`, `8 beats`, `2 bars`")),
]
"""A positive duration in seconds, beats or bars (see :mod:`showctl.dsl.timing`); its form and
sign are checked here and by the schema, the 1 ms floor (which depends on the tempo) by the compiler."""

OffsetValue = Annotated[
    Duration,
    PlainValidator(_offset),
    PlainSerializer(str, return_type=str),
    WithJsonSchema({"anyOf": [
        {"type": "number", "minimum": 0, "maximum": MAX_OFFSET_S, "description": "seconds"},
        {"type": "string", "pattern": rf"^[ \t]*{_NON_NEGATIVE_NUMBER}[ \t]*({SECONDS_UNIT_PATTERN})?[ \t]*$",
         "description": "seconds, between 0 and 3600: `0.5s`, `500ms`"},
    ]}),
]
"""A time in seconds from 0 to 3600 (the music's first beat); the range of a number written with
a unit (``"4000s"``) is checked by the model only."""

MAX_TIME_POINT_S = 86_400.0
"""Latest time point in seconds (a day; shows are at most 4 h)."""

TimePointValue = Annotated[
    str | Annotated[float, Field(ge=0, le=MAX_TIME_POINT_S)],
    WithJsonSchema(
        {
            "anyOf": [
                {"type": "number", "minimum": 0, "maximum": MAX_TIME_POINT_S,
                 "description": "seconds after the music starts"},
                {"type": "string", "description": "`12s`, `16 bars`, `bar 17`, `17:3` (bar:beat) or a cue name"},
            ]
        }
    ),
]
"""A time point: seconds, a duration from the first beat, ``bar N``, ``N:beat`` or a cue name."""

Int = Annotated[int, BeforeValidator(_integral)]
"""An integer; ``2.0`` is 2."""


def bounded_int(ge: int, le: int | None = None) -> Any:
    """An :data:`Int` within [ge, le], its bounds on the int itself (as ``Int | None`` with
    ``Field(ge=…)`` the schema got raw ``ge``/``le`` keys, which JSON Schema ignores)."""
    return Annotated[int, Field(ge=ge, le=le), BeforeValidator(_integral)]
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M, allow_inf_nan=False)]
Vec3 = Annotated[tuple[Coord, Coord, Coord], BeforeValidator(_as_tuple)]
PositiveM = Annotated[float, Field(gt=0, le=MAX_COORD_M, allow_inf_nan=False)]
NonNegM = Annotated[float, Field(ge=0, le=MAX_COORD_M, allow_inf_nan=False)]
Degrees = Annotated[float, Field(ge=-36_000, le=36_000, allow_inf_nan=False)]
Pair = Annotated[tuple[PositiveM, PositiveM], BeforeValidator(_as_tuple)]
"""Two positive lengths (m)."""
Triple = Annotated[tuple[PositiveM, PositiveM, PositiveM], BeforeValidator(_as_tuple)]
"""Three positive values (per axis)."""
