"""The HTML report parses, states the known figures and references nothing outside itself."""

from __future__ import annotations

import base64
from html.parser import HTMLParser
from pathlib import Path

from report_fixtures import write_known_log
from showctl.flightlog import read_log
from showctl.report import analyze, compare
from showctl.report.html import render_html
import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
URL_ATTRS = {"src", "href", "srcset", "action", "data", "poster", "background", "xlink:href", "formaction"}


class _Collector(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.stack: list[str] = []
        self.text: list[str] = []
        self.void = {"img", "meta", "br", "link", "input", "hr"}

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in URL_ATTRS or k == "style":
                self.refs.append((tag, k, v or ""))
        if tag not in self.void:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"unbalanced </{tag}> after {self.stack[-3:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def _check_self_contained(page: str) -> _Collector:
    assert "http://" not in page and "https://" not in page
    p = _Collector()
    p.feed(page)
    p.close()
    assert p.stack == [], f"unclosed tags {p.stack}"
    assert "script" not in p.tags and "link" not in p.tags and "iframe" not in p.tags
    for tag, attr, value in p.refs:
        if attr == "style":
            assert "url(" not in value
            continue
        assert value.startswith("data:image/png;base64,"), (tag, attr, value[:60])
        assert base64.b64decode(value.split(",", 1)[1])[:8] == PNG_MAGIC
    assert "url(" not in page and "@import" not in page
    return p


def test_html_is_self_contained_and_states_the_run(known_log: Path) -> None:
    a = analyze(read_log(known_log))
    page = render_html([a])
    p = _check_self_contained(page)
    imgs = [r for r in p.refs if r[0] == "img"]
    assert len(imgs) == 7  # min distance, fence, paths, tracking, solve time, localization, activity
    text = " ".join(p.text)
    assert "CLEAR" in text and "1.234" in text
    assert "alpha" in text and "bravo" in text
    # log text is escaped, never markup
    assert "<script>alert(1)</script>" not in page and "&lt;script&gt;" in page
    assert "LOCALIZATION_LOST" in text and "FALLBACK" in text


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_html_comparison(tmp_path: Path, known_log: Path) -> None:
    a = analyze(read_log(known_log))
    b = analyze(read_log(write_known_log(tmp_path / "b.mcap", fence_excursion=True)))
    page = render_html([a, b], compare(a, b))
    p = _check_self_contained(page)
    text = " ".join(p.text)
    assert "Comparison" in text and "VIOLATED" in text and "CLEAR" in text
    assert len([r for r in p.refs if r[0] == "img"]) == 3 + 2 * 7
