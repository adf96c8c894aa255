"""Load a show file into a validated :class:`ShowSpec`, or raise a located ShowError."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from showctl.dsl.spec import ShowSpec
from showctl.dsl.yaml_source import SourceMap, load_yaml, read_show_file
from showctl.errors import ShowError

_TOP_KEYS = ", ".join(ShowSpec.model_fields)


def _real_path(loc: tuple[Any, ...], smap: SourceMap) -> tuple[Any, ...]:
    """The part of a pydantic error location that names real nodes (union tags dropped)."""
    path: tuple[Any, ...] = ()
    for part in loc:
        if path + (part,) in smap.positions:
            path = path + (part,)
    return path


def validation_to_show_error(exc: ValidationError, smap: SourceMap) -> ShowError:
    """The most specific error of a pydantic ValidationError, as a located ShowError."""
    best: tuple[int, int, dict[str, Any], tuple[Any, ...]] | None = None
    for order, err in enumerate(exc.errors(include_url=False)):
        path = _real_path(tuple(err["loc"]), smap)
        rank = (len(path) + (2 if err["type"] == "unknown_key" else 0), -order)
        if best is None or rank > best[:2]:
            best = (rank[0], rank[1], err, path)
    assert best is not None
    err, path = best[2], best[3]
    where = ".".join(str(p) for p in path) or "show"
    msg = str(err["msg"]).removeprefix("Value error, ")
    hint = None
    key = False
    if err["type"] == "unknown_key":
        ctx = err.get("ctx", {})
        path = path + (ctx.get("key", ""),)
        key = True
        hint = (f"did you mean {ctx['guess']!r}?" if ctx.get("guess") else None) or f"allowed keys: {ctx.get('allowed', '')}"
    elif err["type"] == "missing":
        hint = "add the missing key"
        missing = err["loc"][-1] if err["loc"] else ""
        msg = f"missing key {missing!r}"
    elif err["type"] in ("finite_number",):
        hint = "NaN and infinity are not allowed; write a finite number"
    return smap.error(f"{where}: {msg}", path, hint=hint, key=key)


def spec_from_data(data: Any, smap: SourceMap) -> ShowSpec:
    """Validate parsed YAML data into a ShowSpec carrying its source map."""
    if not isinstance(data, dict):
        raise smap.error(
            "a show file must be a mapping with keys such as show, stage, fleet, sequence",
            (), hint=f"top-level keys: {_TOP_KEYS}",
        )
    try:
        spec = ShowSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_to_show_error(exc, smap) from None
    except RecursionError:
        raise smap.error("show nests too deeply") from None
    spec._source = smap
    return spec


def load_spec(path_or_text: str | Path | bytes) -> ShowSpec:
    """Read a show from a file path or from YAML text.

    A :class:`~pathlib.Path`, or a one-line string ending in ``.yaml``/``.yml``, is a file;
    any other string or bytes is the YAML text itself.

    Raises:
        ShowError: unreadable file, YAML syntax, structural limits, or invalid content.
    """
    if isinstance(path_or_text, Path) or (
        isinstance(path_or_text, str)
        and "\n" not in path_or_text
        and path_or_text.strip().lower().endswith((".yaml", ".yml"))
    ):
        data, smap = read_show_file(path_or_text)
    else:
        data, smap = load_yaml(path_or_text)
    return spec_from_data(data, smap)
