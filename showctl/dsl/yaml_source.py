"""Safe YAML loading that remembers where every node came from.

The text is parsed twice with PyYAML's ``SafeLoader`` machinery and never constructs objects
from tags: first the event stream (a non-recursive state machine) is scanned to enforce the
structural limits (nesting depth, node count, aliases) before the recursive composer runs; then
the composed node graph is walked into plain Python data (dict, list, str, int, float, bool,
None), counting nodes *after* alias expansion so an alias bomb cannot exhaust memory. Every node's
1-based line and column is kept in a :class:`SourceMap` keyed by its path from the root, e.g.
``("sequence", 3, "goto", "duration")``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from showctl.errors import ShowError

MAX_FILE_BYTES = 2 * 1024 * 1024
"""Largest show file accepted (2 MiB: a 10,000-drone point list fits easily)."""
MAX_NODES = 200_000
"""Most YAML nodes after alias expansion."""
MAX_DEPTH = 40
"""Deepest nesting of mappings and sequences."""
MAX_ALIASES = 1_000
"""Most alias references (``*name``) in one file."""

_PLAIN_TAGS = {
    "tag:yaml.org,2002:str",
    "tag:yaml.org,2002:int",
    "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool",
    "tag:yaml.org,2002:null",
}
_MAP_TAG = "tag:yaml.org,2002:map"
_SEQ_TAG = "tag:yaml.org,2002:seq"

Path_ = tuple[str | int, ...]


@dataclass
class SourceMap:
    """Where each node of a loaded document sits in its file.

    Attributes:
        file: the file name shown in errors (``"<string>"`` for text).
        positions: path from the root → (line, column), both 1-based.
        key_positions: path of a mapping value → (line, column) of its key.
        base_dir: directory relative paths in the show (CSV files) resolve against.
    """

    file: str = "<string>"
    positions: dict[Path_, tuple[int, int]] = field(default_factory=dict)
    key_positions: dict[Path_, tuple[int, int]] = field(default_factory=dict)
    base_dir: Path = field(default_factory=Path.cwd)

    def locate(self, path: Path_, key: bool = False) -> tuple[int | None, int | None]:
        """(line, column) of the node at ``path`` (of its key with ``key=True``), or of the
        nearest ancestor that is known."""
        p = tuple(path)
        while True:
            table = self.key_positions if key and p in self.key_positions else self.positions
            if p in table:
                return table[p]
            if not p:
                return None, None
            p = p[:-1]
            key = False

    def error(self, message: str, path: Path_ = (), hint: str | None = None, key: bool = False) -> ShowError:
        """A :class:`ShowError` pointing at ``path``."""
        line, col = self.locate(path, key=key)
        return ShowError(message, file=self.file, line=line, column=col, hint=hint)


def _mark(node: Node) -> tuple[int, int]:
    return node.start_mark.line + 1, node.start_mark.column + 1


def _check_events(text: str, file: str) -> None:
    """Enforce depth, node and alias limits on the event stream (no recursion, no objects)."""
    depth = nodes = aliases = 0
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                nodes += 1
                if depth > MAX_DEPTH:
                    m = event.start_mark
                    raise ShowError(
                        f"nesting deeper than {MAX_DEPTH} levels",
                        file=file, line=m.line + 1, column=m.column + 1,
                        hint="a show file needs only a few levels; check for runaway brackets",
                    )
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
            elif isinstance(event, yaml.ScalarEvent):
                nodes += 1
            elif isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > MAX_ALIASES:
                    m = event.start_mark
                    raise ShowError(
                        f"more than {MAX_ALIASES} aliases", file=file, line=m.line + 1,
                        column=m.column + 1, hint="use fewer `*alias` references",
                    )
            if nodes > MAX_NODES:
                m = event.start_mark
                raise ShowError(f"more than {MAX_NODES} YAML nodes", file=file, line=m.line + 1,
                                column=m.column + 1, hint="split the show or use formations instead of point lists")
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, file) from None


def _yaml_error(exc: yaml.YAMLError, file: str) -> ShowError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    line = mark.line + 1 if mark is not None else None
    col = mark.column + 1 if mark is not None else None
    return ShowError(f"YAML syntax error: {problem}", file=file, line=line, column=col,
                     hint="check indentation, colons and brackets near this position")


class _Walker:
    """Turns a composed node graph into plain data, counting expanded nodes."""

    def __init__(self, smap: SourceMap) -> None:
        self.smap = smap
        self.count = 0
        self.constructor = SafeConstructor()

    def walk(self, node: Node, path: Path_) -> Any:
        self.count += 1
        if self.count > MAX_NODES:
            line, col = _mark(node)
            raise ShowError(
                f"more than {MAX_NODES} YAML nodes after expanding aliases",
                file=self.smap.file, line=line, column=col,
                hint="an alias expands to too much data (an 'alias bomb'?)",
            )
        if len(path) > MAX_DEPTH + 1:
            line, col = _mark(node)
            raise ShowError(f"nesting deeper than {MAX_DEPTH} levels after expanding aliases",
                            file=self.smap.file, line=line, column=col)
        if path not in self.smap.positions:
            self.smap.positions[path] = _mark(node)
        if isinstance(node, ScalarNode):
            return self._scalar(node)
        if isinstance(node, SequenceNode):
            self._check_tag(node, _SEQ_TAG)
            return [self.walk(child, path + (i,)) for i, child in enumerate(node.value)]
        if isinstance(node, MappingNode):
            self._check_tag(node, _MAP_TAG)
            out: dict[str, Any] = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, ScalarNode):
                    line, col = _mark(key_node)
                    raise ShowError("mapping keys must be plain words", file=self.smap.file,
                                    line=line, column=col)
                key = self._scalar(key_node)
                if key_node.tag == "tag:yaml.org,2002:merge":
                    line, col = _mark(key_node)
                    raise ShowError("YAML merge keys (`<<`) are not supported", file=self.smap.file,
                                    line=line, column=col, hint="write the keys out, or reuse a whole node with an alias")
                key = str(key)
                if key in out:
                    line, col = _mark(key_node)
                    raise ShowError(f"duplicate key {key!r}", file=self.smap.file, line=line,
                                    column=col, hint="each key may appear once in a mapping")
                self.smap.key_positions[path + (key,)] = _mark(key_node)
                out[key] = self.walk(value_node, path + (key,))
            return out
        raise ShowError("unsupported YAML node", file=self.smap.file)  # pragma: no cover

    def _check_tag(self, node: Node, expected: str) -> None:
        if node.tag != expected:
            line, col = _mark(node)
            raise ShowError(f"YAML tag {node.tag!r} is not allowed", file=self.smap.file,
                            line=line, column=col, hint="show files use plain YAML without `!tags`")

    def _scalar(self, node: ScalarNode) -> Any:
        if node.tag not in _PLAIN_TAGS and node.tag != "tag:yaml.org,2002:merge":
            line, col = _mark(node)
            raise ShowError(f"YAML tag {node.tag!r} is not allowed", file=self.smap.file,
                            line=line, column=col, hint="show files use plain YAML without `!tags`")
        if node.tag == "tag:yaml.org,2002:merge":
            return "<<"
        try:
            value = self.constructor.construct_object(node, deep=True)
        except (ConstructorError, ValueError, OverflowError) as exc:
            line, col = _mark(node)
            raise ShowError(f"bad scalar {node.value!r}: {exc}", file=self.smap.file, line=line,
                            column=col) from None
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**15:
            # Huge integers become floats so that pydantic bounds reject them cleanly.
            value = float(value) if abs(value) < 1e308 else math.inf
        return value


def load_yaml(source: str | bytes, file: str = "<string>", base_dir: Path | None = None) -> tuple[Any, SourceMap]:
    """Parse YAML text safely into plain data and its source map.

    Args:
        source: the document, as text or UTF-8 bytes.
        file: name for error messages.
        base_dir: where relative paths inside the document resolve (default: the working dir).
    Raises:
        ShowError: size or structure limits exceeded, invalid UTF-8, YAML syntax, tags.
    """
    if isinstance(source, bytes):
        if len(source) > MAX_FILE_BYTES:
            raise ShowError(f"file larger than {MAX_FILE_BYTES // 1024} KiB", file=file,
                            hint="a show file is text of a few hundred lines; is this the right file?")
        try:
            text = source.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ShowError(f"file is not valid UTF-8 (byte {exc.start})", file=file,
                            hint="save the show file as UTF-8 text") from None
    else:
        text = source
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_FILE_BYTES:
        raise ShowError(f"file larger than {MAX_FILE_BYTES // 1024} KiB", file=file)
    smap = SourceMap(file=file, base_dir=base_dir or Path.cwd())
    _check_events(text, file)
    try:
        loader = yaml.SafeLoader(text)
        try:
            root = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, file) from None
    except RecursionError:  # pragma: no cover - depth is limited before composing
        raise ShowError("nesting too deep", file=file) from None
    if root is None:
        return None, smap
    _check_expanded_size(root, file)
    return _Walker(smap).walk(root, ()), smap


def _check_expanded_size(root: Node, file: str) -> None:
    """Refuse documents whose aliases expand past :data:`MAX_NODES`, in O(distinct nodes).

    Shared (aliased) nodes are sized once and their size reused, so an alias bomb is caught
    before anything is expanded.
    """
    sizes: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    visiting: set[int] = set()
    while stack:  # post-order without recursion: children are sized before their parent
        node, children_done = stack.pop()
        if id(node) in sizes:
            continue
        if isinstance(node, SequenceNode):
            kids = list(node.value)
        elif isinstance(node, MappingNode):
            kids = [n for pair in node.value for n in pair]
        else:
            kids = []
        if not children_done and any(id(c) not in sizes for c in kids):
            if id(node) in visiting:  # reached again while its children are pending: a cycle
                line, col = _mark(node)
                raise ShowError("recursive YAML alias", file=file, line=line, column=col,
                                hint="an alias may not refer to a node that contains it")
            visiting.add(id(node))
            stack.append((node, True))
            stack.extend((c, False) for c in kids if id(c) not in sizes)
            continue
        if any(id(c) not in sizes for c in kids):
            line, col = _mark(node)
            raise ShowError("recursive YAML alias", file=file, line=line, column=col,
                            hint="an alias may not refer to a node that contains it")
        size = 1 + sum(sizes[id(c)] for c in kids)
        sizes[id(node)] = min(size, MAX_NODES + 1)
        if size > MAX_NODES:
            line, col = _mark(node)
            raise ShowError(
                f"more than {MAX_NODES} YAML nodes after expanding aliases",
                file=file, line=line, column=col,
                hint="an alias expands to too much data (an 'alias bomb'?)",
            )


def read_show_file(path: str | Path) -> tuple[Any, SourceMap]:
    """Read and parse a show file from disk (size checked before reading it whole)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ShowError(f"file larger than {MAX_FILE_BYTES // 1024} KiB", file=str(p))
        raw = p.read_bytes()
    except OSError as exc:
        raise ShowError(f"cannot read show file: {exc.strerror or exc}", file=str(p),
                        hint="check the path") from None
    return load_yaml(raw, file=str(p), base_dir=p.parent)
