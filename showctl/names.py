"""Names as the show language allows them, and any user string as it is shown.

A *user string* is text showctl did not write: a drone, group, formation or cue name, a show
name, a file path, a preset, a message that quotes any of these. It is shown as written: never
interpreted (rich markup, HTML, matplotlib's mathtext — see :mod:`showctl.ui.text`), and its
control characters are written visibly instead of reaching the terminal or the page.

Control characters (:data:`CONTROL`): C0 (U+0000–U+001F, tab and newline included), DEL (U+007F),
C1 (U+0080–U+009F) and the bidirectional overrides and isolates (U+202A–U+202E, U+2066–U+2069),
which reorder what a terminal or browser shows ("Trojan source"). :func:`visible` writes each as
its Python escape (``\\x1b``, ``\\u202e``); a backslash already in the string is left as it is.

The language rule (:func:`check_name`, :func:`check_unique`): a name is a non-empty string
without control characters; drone names are unique. The annotated types (:data:`DroneNames`,
:data:`GroupName` and the like) put the rule on the show's fields so that pydantic reports the offending
item, and the show loader its file:line:column.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Annotated

from pydantic import AfterValidator

CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
"""One control character: C0, DEL, C1, bidi override or isolate."""

_KEEP_NEWLINES = re.compile("[\x00-\x09\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _escape(match: re.Match[str]) -> str:
    c = ord(match.group())
    return f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}"


def visible(s: object, *, newlines: bool = False) -> str:
    """``str(s)`` with every control character written as its escape (``\\x1b``, ``\\u202e``).

    Args:
        s: any value; ``None`` and numbers are shown as ``str`` shows them.
        newlines: keep line breaks (for multi-line messages showctl wrote); names never have any.
    """
    text = s if isinstance(s, str) else str(s)
    return (_KEEP_NEWLINES if newlines else CONTROL).sub(_escape, text)


def check_name(name: str, what: str = "name") -> str:
    """``name`` if the language allows it, else ValueError saying why and showing it visibly.

    Args:
        name: the name as written in the show.
        what: what it names, for the message (``drone name``, ``group name``).
    """
    if not name.strip():
        raise ValueError(f"a {what} must not be empty or blank")
    bad = CONTROL.search(name)
    if bad is not None:
        raise ValueError(f"{what} '{visible(name)}' holds the control character {visible(bad.group())}; "
                         "names may hold any printable text, but no control characters")
    return name


def check_unique(names: Sequence[str], what: str = "drone name") -> Sequence[str]:
    """``names`` if no name repeats, else ValueError naming the first repeat and its places."""
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen:
            raise ValueError(f"{what}s must be unique: '{visible(n)}' is item {seen[n] + 1} and item {i + 1}")
        seen[n] = i
    return names


def _named(what: str) -> object:
    return AfterValidator(lambda n: check_name(n, what))


ShowName = Annotated[str, _named("show name")]
GroupName = Annotated[str, _named("group name")]
FormationName = Annotated[str, _named("formation name")]
CueName = Annotated[str, _named("cue name")]
"""A show, group, formation or cue name: non-empty, no control characters."""

DroneName = Annotated[str, _named("drone name")]
"""One drone's name: non-empty, no control characters."""

DroneNames = Annotated[list[DroneName], AfterValidator(check_unique)]
"""A fleet's drone names: each a :data:`DroneName`, no two alike."""
