"""Property test: generated and mutated show files give a CompiledShow or a ShowError, nothing else."""

from __future__ import annotations

import copy
import math
from typing import Any

import yaml
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from showctl.choreo import compile_show
from showctl.compiled import CompiledShow
from showctl.errors import ShowError

BASE: dict[str, Any] = {
    "show": "fuzz",
    "music": {"bpm": 120, "beats_per_bar": 4, "offset": "0.5s"},
    "stage": {
        "geofence": {"min": [-6, -6, 0], "max": [6, 6, 4], "margin": 0.5},
        "min_separation": 0.8,
        "inflation": 0.3,
        "safety_model": "velocity",
        "a_max": 0.2,
    },
    "fleet": {"platform": "bebop2", "count": 3, "home": {"line": {"start": [-2, -3, 0], "end": [2, -3, 0]}}},
    "groups": {"left": [0], "rest": {"start": 1}},
    "formations": {
        "ring": {"circle": {"center": [0, 0, 1.5], "radius": 2}},
        "pts": {"points": [[-2, 1, 2], [0, 1, 2], [2, 1, 2]]},
    },
    "sequence": [
        {"takeoff": {"height": 1.0, "duration": "2 bars"}},
        {"goto": {"formation": "ring", "duration": "4 bars", "yaw": "face_center"}},
        {"orbit": {"formation": "ring", "turns": 0.5, "duration": "8 bars"}},
        {"parallel": [
            {"group": "left", "do": [{"wave": {"amplitude": 0.2, "period": "2 bars", "duration": "2 bars"}}]},
            {"group": "rest", "do": [{"path": {"waypoints": [[0, 0, 0.5], [0, 0, 0]], "relative": True, "duration": "2 bars"}}]},
        ]},
        {"goto": {"formation": "pts", "speed": 1.0}},
        {"repeat": {"times": 2, "do": [{"hold": "1 beat"}]}},
        {"goto": {"formation": "home", "duration": "4 bars"}},
        {"land": {"duration": "3 bars"}},
    ],
}

WEIRD = st.one_of(
    st.sampled_from([None, True, False, 0, -1, -0.5, 1e300, -1e300, 10**30, math.nan, math.inf, -math.inf,
                     "", "x", "4 parsecs", "-3s", "0 beats", "nan", [], {}, [1], [1, 2], {"a": 1},
                     [math.nan, 0, 0], [1e9, 1e9, 1e9], "bar 999", "1:9"]),
    st.integers(min_value=-10**6, max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


ALL_PATHS = [p for p in _paths(BASE) if p]


def _set(doc: Any, path: tuple, value: Any) -> None:
    for p in path[:-1]:
        doc = doc[p]
    doc[path[-1]] = value


def _delete(doc: Any, path: tuple) -> None:
    for p in path[:-1]:
        doc = doc[p]
    del doc[path[-1]]


@st.composite
def mutated_docs(draw: st.DrawFn) -> Any:
    doc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "replace", "perturb", "perturb", "perturb", "delete",
                                       "unknown_key", "empty_fleet", "few_points", "invert"]))
        try:
            if action == "replace":
                _set(doc, path, copy.deepcopy(draw(WEIRD)))  # never share the constants
            elif action == "perturb":  # a plausible value: numbers scaled, so many variants compile
                node = doc
                for p in path[:-1]:
                    node = node[p]
                old = node[path[-1]]
                if isinstance(old, (int, float)) and not isinstance(old, bool):
                    node[path[-1]] = type(old)(old * draw(st.sampled_from([0.5, 0.9, 1.1, 2, 3])))
            elif action == "delete":
                _delete(doc, path)
            elif action == "unknown_key":
                node = doc
                for p in path[:-1]:
                    node = node[p]
                if isinstance(node, dict):
                    node[draw(st.sampled_from(["duraton", "hieght", "formaton", "zzz"]))] = 1
            elif action == "empty_fleet":
                doc["fleet"]["count"] = 0
            elif action == "few_points":
                doc["formations"]["pts"] = {"points": [[0, 0, 1]]}
            elif action == "invert":
                doc["stage"]["geofence"]["min"], doc["stage"]["geofence"]["max"] = [6, 6, 4], [-6, -6, 0]
        except (KeyError, IndexError, TypeError):
            pass  # the path vanished with an earlier mutation
    return doc


def _check(source: str | bytes) -> None:
    try:
        result = compile_show(source)
    except ShowError as exc:
        assert exc.message and exc.file is not None
        return
    assert isinstance(result, CompiledShow)


def test_base_document_compiles() -> None:
    assert isinstance(compile_show(yaml.safe_dump(BASE, sort_keys=False)), CompiledShow)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_docs())
def test_mutated_documents(doc: Any) -> None:
    _check(yaml.safe_dump(doc, sort_keys=False))


@pytest.mark.slow
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_docs())
def test_many_mutated_documents(doc: Any) -> None:
    _check(yaml.safe_dump(doc, sort_keys=False))


TEXT = yaml.safe_dump(BASE, sort_keys=False).encode()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(0, len(TEXT)),
    st.integers(0, 40),
    st.binary(max_size=16),
)
def test_mutated_bytes(pos: int, cut: int, junk: bytes) -> None:
    _check(TEXT[:pos] + junk + TEXT[pos + cut :])


def _bombs_and_nesting(depth: int, fan: int) -> None:
    lines = ["a0: &a0 [" + ", ".join(["x"] * fan) + "]"]
    for i in range(1, depth // 4 + 2):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * fan) + "]")
    _check("\n".join(lines) + "\n" + TEXT.decode())
    _check("show: " + "[" * depth * 20 + "]" * depth * 20 + "\n")
    _check(b"\xff\xfe" + TEXT)


@settings(max_examples=5, deadline=None)
@given(st.integers(2, 60), st.integers(2, 12))
def test_bombs_and_nesting(depth: int, fan: int) -> None:
    _bombs_and_nesting(depth, fan)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(st.integers(2, 60), st.integers(2, 12))
def test_many_bombs_and_nesting(depth: int, fan: int) -> None:
    _bombs_and_nesting(depth, fan)


@settings(max_examples=30, deadline=None)
@given(st.recursive(st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text(max_size=5)),
                    lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=8), c, max_size=4)),
                    max_leaves=25))
def test_arbitrary_documents(doc: Any) -> None:
    _check(yaml.safe_dump(doc))
