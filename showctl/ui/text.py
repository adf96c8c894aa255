"""User strings made safe to show: in rich renderables, in a Table, in HTML.

The one rule: a user string (a name, a path, a preset, a message quoting them; see
:mod:`showctl.names`) never becomes markup and never carries a control character to the terminal
or the page. In rich that means a :class:`~rich.text.Text` (never parsed as markup) holding
:func:`~showctl.names.visible` text — :func:`text` makes one, :func:`cells` turns a row's values
into them, and this module's :class:`Table` does so with every str it is given (title, caption,
headers, cells); a Panel title, a rule and a progress description take a ``Text`` too. A user
string is never formatted into a markup string: :func:`rich.markup.escape` cannot be made safe for
every context (a name ending in backslashes swallows the closing tag after it or shows doubled
backslashes, depending on what follows). In HTML, :func:`html` is :func:`html.escape` (quotes
included, so it is safe in attributes) of the visible text.
"""

from __future__ import annotations

import dataclasses
import html as _html
from collections.abc import Iterable
from typing import Any

from rich import table as _rich_table
from rich.protocol import is_renderable
from rich.style import StyleType
from rich.text import Text

from showctl.names import visible

__all__ = ["Table", "cells", "html", "joined", "text", "visible"]


def text(s: object, style: StyleType = "", *, newlines: bool = False) -> Text:
    """``s`` as a rich Text shown as written: no markup, control characters written visibly.

    Args:
        s: a user string (any value is shown as ``str`` shows it; None as an empty text).
        style: the rich style of the whole text.
        newlines: keep line breaks (for multi-line messages showctl wrote).
    """
    return Text("" if s is None else visible(s, newlines=newlines), style=style)


def cells(*values: Any) -> list[Any]:
    """A Table row's cells: renderables (Text, Table) as given, anything else (a str, None, a
    number) as :func:`text`.

    ``table.add_row(*cells(name, f"{x:.2f}", Text("LOST", style="red")))`` — a str cell is
    otherwise parsed as markup by rich.
    """
    return [v if is_renderable(v) and not isinstance(v, str) else text(v) for v in values]


def joined(values: Iterable[object], sep: str = ", ") -> str:
    """User strings joined by ``sep``, each written visibly (for a message or a cell)."""
    return sep.join(visible(v) for v in values)


def html(s: object, *, newlines: bool = False) -> str:
    """``s`` for an HTML page or attribute: control characters written visibly, then ``&<>"'`` escaped."""
    return _html.escape("" if s is None else visible(s, newlines=newlines), quote=True)


class Table(_rich_table.Table):
    """A rich Table that shows every str it is given as written: title, caption, column headers
    and cells become :func:`text` (styles come from Text objects and the table's own arguments,
    never from markup in a str)."""

    def __init__(self, *headers: Any, title: Any = None, caption: Any = None, **kwargs: Any) -> None:
        # a str header comes back through add_column; a Column's own header and footer are made safe here
        super().__init__(*(dataclasses.replace(h, header=_opt(h.header), footer=_opt(h.footer))
                           if isinstance(h, _rich_table.Column) else h for h in headers),
                         title=_opt(title), caption=_opt(caption), **kwargs)

    def add_column(self, header: Any = "", footer: Any = "", **kwargs: Any) -> None:
        super().add_column(_opt(header), _opt(footer), **kwargs)

    def add_row(self, *renderables: Any, **kwargs: Any) -> None:
        super().add_row(*cells(*renderables), **kwargs)


def _opt(value: Any) -> Any:
    """A str as :func:`text`; a Text, a Column or None as given."""
    return text(value) if isinstance(value, str) else value
