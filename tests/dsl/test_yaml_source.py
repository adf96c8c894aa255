"""Safe YAML loading: positions, tags, structural limits."""

from __future__ import annotations

import pytest

from showctl.dsl.yaml_source import MAX_DEPTH, MAX_FILE_BYTES, load_yaml
from showctl.errors import ShowError


def test_positions_are_one_based_lines_and_columns() -> None:
    data, smap = load_yaml("a: 1\nb:\n  - x: 2\n  - [3, 4]\n", file="f.yaml")
    assert data == {"a": 1, "b": [{"x": 2}, [3, 4]]}
    assert smap.positions[("a",)] == (1, 4)
    assert smap.key_positions[("b",)] == (2, 1)
    assert smap.positions[("b", 0, "x")] == (3, 8)
    assert smap.positions[("b", 1, 1)] == (4, 9)
    # Unknown paths fall back to the nearest known ancestor.
    assert smap.locate(("b", 0, "nope")) == (3, 5)


def test_scalars_are_plain_values() -> None:
    data, _ = load_yaml("a: 1.5\nb: true\nc: null\nd: text\ne: 0x10\n")
    assert data == {"a": 1.5, "b": True, "c": None, "d": "text", "e": 16}


@pytest.mark.parametrize(
    "text",
    [
        "a: !!python/object/apply:os.system ['echo hi']\n",
        "a: !custom 3\n",
        "a: !!binary aGVsbG8=\n",
        "a: !!set {x, y}\n",
        "a: 2001-12-14\n",  # timestamps are objects too
    ],
)
def test_tags_never_construct_objects(text: str) -> None:
    with pytest.raises(ShowError) as err:
        load_yaml(text)
    assert err.value.line == 1


def test_alias_bomb_is_refused() -> None:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        prev = f"*a{i - 1}"
        lines.append(f"a{i}: &a{i} [{', '.join([prev] * 10)}]")
    with pytest.raises(ShowError, match="alias"):
        load_yaml("\n".join(lines) + "\n")


def test_deep_nesting_is_refused_before_composing() -> None:
    text = "a: " + "[" * 10_000 + "]" * 10_000 + "\n"
    with pytest.raises(ShowError, match="nesting") as err:
        load_yaml(text)
    assert err.value.line == 1 and err.value.column == MAX_DEPTH + 3


def test_non_utf8_and_huge_files() -> None:
    with pytest.raises(ShowError, match="UTF-8"):
        load_yaml(b"show: \xff\xfe\n")
    with pytest.raises(ShowError, match="larger"):
        load_yaml(b"#" * (MAX_FILE_BYTES + 1))


def test_duplicate_and_merge_keys() -> None:
    with pytest.raises(ShowError, match="duplicate") as err:
        load_yaml("a: 1\nb: 2\na: 3\n")
    assert err.value.line == 3
    with pytest.raises(ShowError, match="merge"):
        load_yaml("base: &b {x: 1}\nc:\n  <<: *b\n")


def test_syntax_error_is_located() -> None:
    with pytest.raises(ShowError, match="syntax") as err:
        load_yaml("a: [1, 2\nb: 3\n")
    assert err.value.line is not None


def test_huge_integers_become_floats() -> None:
    data, _ = load_yaml("a: 1" + "0" * 400 + "\n")
    assert data["a"] == float("inf")


def test_shared_aliases_are_fine_but_recursive_ones_are_not() -> None:
    data, _ = load_yaml("s: &s [1]\nr: [[*s], [*s], *s]\n")
    assert data["r"] == [[[1]], [[1]], [1]]
    for text in ("a: &a [*a]\n", "a: &a {b: [*a]}\n"):
        with pytest.raises(ShowError, match="recursive"):
            load_yaml(text)


def test_wide_alias_bomb_is_caught_before_expansion() -> None:
    lines = ["a0: &a0 [" + ", ".join(["x"] * 50) + "]"]
    for i in range(1, 6):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 50) + "]")
    with pytest.raises(ShowError, match="after expanding aliases") as err:
        load_yaml("\n".join(lines) + "\n")
    assert err.value.line is not None
