"""The show language's JSON Schema, generated from the models the compiler validates with.

``ShowSpec.model_json_schema()`` is the grammar: the same pydantic models load every show, so the
schema cannot drift from the compiler. What the models check in Python and JSON Schema can also
say is declared on the models themselves: the ``hold: 4 beats`` shorthand (the field's input
type), exactly one move per step and one shape per formation (``oneOf``), a goto's ``duration`` or
``speed``, a fleet's ``count`` or ``names``, the built-in names ``home`` and ``all``, the exact
pattern of a duration. What needs the whole show (a group's drones exist, timing adds up, a
formation has enough points, the geofence is not inverted, the 1 ms floor of a duration in
beats) is the compiler's, with file:line:column (docs/choreography.md, "The schema").

:data:`SHIPPED_SCHEMA` is the file for editors (``# yaml-language-server: $schema=…``); a test
keeps it equal to :func:`show_json_schema`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from showctl.dsl.spec import ShowSpec

SHIPPED_SCHEMA = Path(__file__).resolve().parents[1] / "data" / "show.schema.json"
"""``showctl/data/show.schema.json``: the schema as shipped for editors."""
DIALECT = "https://json-schema.org/draft/2020-12/schema"


def show_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a show file."""
    data = ShowSpec.model_json_schema()
    return {"$schema": DIALECT, "title": "showctl show", **{k: v for k, v in data.items() if k != "title"}}


def schema_text() -> str:
    """The schema as the shipped file holds it (2-space indented JSON, a final newline)."""
    return json.dumps(show_json_schema(), indent=2, ensure_ascii=False) + "\n"
