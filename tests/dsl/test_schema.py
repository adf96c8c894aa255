"""One truth for the grammar: the JSON Schema and the compiler's models agree.

Over a corpus (the sample shows, docs/choreography.md's examples, hand-written broken files,
hypothesis-generated shows and single structural mutations of them):

- every file the models accept (a superset of what the compiler compiles), the schema accepts;
- every file the models reject for a structural reason only (unknown key, wrong type, bad enum,
  out of range: :data:`STRUCTURAL`), the schema rejects.

The schema is the one shipped for editors (showctl/data/show.schema.json), kept equal to the
generated one, and every sample show names it on its first line.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from typer.testing import CliRunner

from showctl.cli import app
from showctl.dsl import ShowSpec, load_spec, load_yaml
from showctl.dsl.schema import SHIPPED_SCHEMA, schema_text, show_json_schema
from showctl.errors import ShowError

from .test_properties import shows

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = sorted((ROOT / "shows").glob("*.yaml"))
MODELINE = "# yaml-language-server: $schema=../showctl/data/show.schema.json"

STRUCTURAL = {
    "unknown_key", "extra_forbidden", "missing", "literal_error", "enum", "greater_than", "greater_than_equal",
    "less_than", "less_than_equal", "too_short", "too_long", "string_too_short", "string_too_long",
    "finite_number", "int_from_float", "union_tag_invalid", "none_required",
    # showctl's own (showctl/dsl): what the models check in Python and the schema says as well
    "duration_positive", "exactly_one", "count_or_names", "reserved_name", "offset_unit", "offset_negative",
    "offset_number_range",
}
"""pydantic error types that are structural (plus every ``*_type``): a JSON Schema can say them.
The rest (``value_error``: a model's own check, such as an inverted geofence or a count that
differs from the names) needs the show's meaning and is the compiler's."""

VALIDATOR = jsonschema.Draft202012Validator(json.loads(SHIPPED_SCHEMA.read_text(encoding="utf-8")))


def _structural(err: dict[str, Any]) -> bool:
    return err["type"] in STRUCTURAL or err["type"].endswith("_type")


def judge(doc: Any) -> tuple[str, bool]:
    """(the models' verdict: ``accept``, ``structural`` or ``semantic``; whether the schema accepts)."""
    try:
        ShowSpec.model_validate(doc)
        verdict = "accept"
    except ValidationError as exc:
        verdict = "structural" if all(_structural(e) for e in exc.errors()) else "semantic"
    return verdict, VALIDATOR.is_valid(doc)


def assert_agree(doc: Any) -> str:
    verdict, schema_ok = judge(doc)
    if verdict == "accept":
        errs = [f"{'/'.join(map(str, e.absolute_path))}: {e.message[:200]}" for e in VALIDATOR.iter_errors(doc)][:3]
        assert schema_ok, f"the models accept what the schema rejects: {errs}\n{yaml.safe_dump(doc)[:2000]}"
    elif verdict == "structural":
        try:
            ShowSpec.model_validate(doc)
        except ValidationError as exc:
            why = [(e["type"], e["loc"]) for e in exc.errors()][:3]
        assert not schema_ok, f"the schema accepts what the models reject structurally {why}\n{yaml.safe_dump(doc)[:2000]}"
    return verdict


def _data(path: Path) -> Any:
    data, _ = load_yaml(path.read_bytes(), file=str(path))  # what the compiler sees
    return data


# --- the shipped schema --------------------------------------------------------------------
def test_the_shipped_schema_is_the_generated_one() -> None:
    assert SHIPPED_SCHEMA.read_text(encoding="utf-8") == schema_text(), \
        "regenerate it: showctl schema -o showctl/data/show.schema.json --overwrite"
    r = CliRunner().invoke(app, ["schema"])
    assert r.exit_code == 0 and r.output == schema_text()


@pytest.mark.slow
def test_the_schema_is_a_valid_draft_2020_12_schema() -> None:
    jsonschema.Draft202012Validator.check_schema(show_json_schema())  # the meta-schema check takes seconds


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_shows_name_the_shipped_schema_and_pass_it(path: Path) -> None:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first == MODELINE
    assert (path.parent / first.split("$schema=")[1]).resolve() == SHIPPED_SCHEMA
    load_spec(path)
    assert VALIDATOR.is_valid(_data(path))
    assert assert_agree(_data(path)) == "accept"


def _doc_examples() -> list[str]:
    text = (ROOT / "docs" / "choreography.md").read_text(encoding="utf-8")
    return re.findall(r"```yaml\n(.*?)```", text, flags=re.S)


@pytest.mark.parametrize("i", range(len(_doc_examples())))
def test_the_docs_examples_compile_and_pass_the_schema(i: int) -> None:
    from showctl.choreo.compiler import compile_spec

    text = _doc_examples()[i]
    data, _ = load_yaml(text)
    assert VALIDATOR.is_valid(data), [e.message for e in VALIDATOR.iter_errors(data)][:3]
    if isinstance(data, dict) and "sequence" in data:  # a whole show
        compile_spec(load_spec(text))


# --- broken files: both refuse ---------------------------------------------------------------
_BASE = {
    "show": "t", "music": {"bpm": 120},
    "stage": {"geofence": {"min": [-5, -5, 0], "max": [5, 5, 4]}},
    "fleet": {"count": 2, "home": [[-1, 0, 0], [1, 0, 0]]},
    "sequence": [{"takeoff": {"height": 1, "duration": "3s"}}, {"hold": "4 beats"}, {"land": {"duration": 3}}],
}


def _with(path: tuple, value: Any, base: dict = _BASE) -> dict:
    doc = copy.deepcopy(base)
    node = doc
    for p in path[:-1]:
        node = node[p]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_DELETE = object()
BROKEN = {
    "unknown top-level key": _with(("sequense",), []),
    "unknown move key": _with(("sequence", 0, "takeoff", "duraton"), "3s"),
    "move without its key": _with(("sequence", 0, "takeoff", "duration"), _DELETE),
    "hold of a negative duration": _with(("sequence", 1, "hold"), -2),
    "hold of zero seconds": _with(("sequence", 1, "hold"), "0s"),
    "duration without a number": _with(("sequence", 1, "hold"), "beats"),
    "duration with a unit it lacks": _with(("sequence", 1, "hold"), "4 minutes"),
    "duration of a bool": _with(("sequence", 0, "takeoff", "duration"), True),
    "a number in quotes": _with(("sequence", 0, "takeoff", "height"), "1"),
    "a mapping for a group": _with(("sequence", 0, "takeoff", "group"), {"x": 1}),
    "a bool for a number": _with(("fleet", "count"), True),
    "a fractional count": _with(("fleet", "count"), 2.5),
    "count out of range": _with(("fleet", "count"), 0),
    "bad enum": _with(("stage", "safety_model"), "speed"),
    "bad yaw word": _with(("sequence", 0, "takeoff", "yaw"), "face_audience"),
    "negative height": _with(("sequence", 0, "takeoff", "height"), -1),
    "coordinate out of range": _with(("stage", "geofence", "min"), [-5, -5, -1e9]),
    "two coordinates for three": _with(("stage", "geofence", "min"), [-5, -5]),
    "two moves in one step": _with(("sequence", 1), {"hold": "1s", "land": {"duration": 3}}),
    "no move in a step": _with(("sequence", 1), {"at": "bar 2"}),
    "goto with duration and speed": _with(("sequence", 1), {"goto": {"formation": "home", "duration": 2, "speed": 1}}),
    "goto with neither": _with(("sequence", 1), {"goto": {"formation": "home"}}),
    "formation of two shapes": _with(("formations",), {"f": {"circle": {"radius": 2}, "line": {"start": [0, 0, 1],
                                                                                             "end": [1, 0, 1]}}}),
    "formation named home": _with(("formations",), {"home": {"circle": {"radius": 2}}}),
    "group named all": _with(("groups",), {"all": [0]}),
    "fleet without count or names": _with(("fleet", "count"), _DELETE),
    "music offset in beats": _with(("music",), {"bpm": 120, "offset": "2 beats"}),
    "music offset out of range": _with(("music",), {"bpm": 120, "offset": 4000}),
    "a negative time point": _with(("sequence", 1), {"at": -3, "hold": "1s"}),
    "a sequence that is a mapping": _with(("sequence",), {"takeoff": {"height": 1, "duration": 3}}),
    "empty sequence": _with(("sequence",), []),
}


def test_the_base_of_the_broken_files_is_a_show() -> None:
    assert judge(_BASE) == ("accept", True)


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_files_are_refused_by_both(name: str) -> None:
    verdict, schema_ok = judge(BROKEN[name])
    assert verdict == "structural" and not schema_ok, (verdict, schema_ok)


def test_the_hold_shorthand_in_the_schema_and_the_models() -> None:
    for value in ("4 beats", 2, "500ms", "1.5 bars", {"duration": "4 beats", "group": "all"}):
        assert judge(_with(("sequence", 1, "hold"), value)) == ("accept", True)


def test_a_broken_show_file_is_a_located_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(BROKEN["a number in quotes"], sort_keys=False))
    with pytest.raises(ShowError) as err:
        load_spec(p)
    assert err.value.file == str(p) and err.value.line is not None and err.value.column is not None


# --- generated shows and their mutations -------------------------------------------------------
def _paths(node: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, path + (i,))
    return out


WRONG = [{"x": 1}, [1, 2], "text", True, 3.5, -7]


@st.composite
def mutated(draw: st.DrawFn) -> dict[str, Any]:
    """A generated show or a sample show, with one structural mutation somewhere."""
    doc = copy.deepcopy(draw(st.one_of(shows(), st.sampled_from(SAMPLE_DATA))))
    path = draw(st.sampled_from(_paths(doc)[1:]))
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    node = parent[path[-1]]
    kind = draw(st.sampled_from(["unknown_key", "wrong_type", "bad_enum", "out_of_range"]))
    if kind == "unknown_key" and isinstance(node, dict):
        node[draw(st.sampled_from(["zzz", "duraton", "colour"]))] = 1
    elif kind == "bad_enum" and isinstance(node, str):
        parent[path[-1]] = "no_such_value"
    elif kind == "out_of_range" and isinstance(node, (int, float)) and not isinstance(node, bool):
        parent[path[-1]] = draw(st.sampled_from([1e9, -1e9, 0, -1, 1e5]))
    else:
        parent[path[-1]] = draw(st.sampled_from(WRONG))
    return doc


SAMPLE_DATA = [_data(p) for p in SAMPLES]


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shows())
def test_generated_shows_the_models_accept_the_schema_accepts(doc: dict[str, Any]) -> None:
    assert_agree(doc)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated())
def test_mutated_shows_agree(doc: dict[str, Any]) -> None:
    assert_agree(doc)


@pytest.mark.slow
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.one_of(shows(), mutated()))
def test_many_generated_and_mutated_shows_agree(doc: dict[str, Any]) -> None:
    assert_agree(doc)
