"""Issue 17 item 6: the report's HTML page in a real headless Chromium: it loads from a file://
URL with no console error and no network request (its plots are data: URLs), and every image
decodes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "report"))

from report_fixtures import write_known_log  # noqa: E402

from showctl.flightlog import read_log  # noqa: E402
from showctl.report import analyze, compare  # noqa: E402
from showctl.report.html import render_html  # noqa: E402

pytestmark = pytest.mark.browser

IMAGES = "[...document.images].map(i => [i.complete, i.naturalWidth, i.src.slice(0, 22)])"


@pytest.mark.parametrize("runs", [1, 2], ids=["one run", "compared"])
def test_the_report_page_loads_with_no_console_error_and_no_request(chromium, tmp_path: Path, runs: int) -> None:
    a = analyze(read_log(write_known_log(tmp_path / "a.mcap", tracking_off_m=4.1, late_ticks=60)))
    if runs == 1:
        page_html, n_images = render_html([a]), 7
    else:
        b = analyze(read_log(write_known_log(tmp_path / "b.mcap", fence_excursion=True)))
        page_html, n_images = render_html([a, b], compare(a, b)), 3 + 2 * 7
    page = tmp_path / "report page.html"  # a space: the URL is quoted as a browser does
    page.write_text(page_html, encoding="utf-8")
    url = page.as_uri()

    session, record = chromium.open(url)
    images = chromium.evaluate(session, IMAGES)
    title = chromium.evaluate(session, "document.title")
    verdict = chromium.evaluate(session, "document.querySelector('.verdict').innerText")
    chromium.drain(session, record)

    assert record.console_errors == []
    assert record.failed == []
    assert record.requests[0] == url
    leaving = [u for u in record.requests if not (u == url or u.startswith("data:"))]
    assert leaving == [], leaving  # nothing but the page itself and its data: images
    assert len(images) == n_images and all(ok and width > 0 and src == "data:image/png;base64,"
                                           for ok, width, src in images), images
    assert title.startswith("showctl flight report — known")
    assert "VIOLATED" in verdict and "by 3.80 m" in verdict and "60 of 200 control ticks late" in verdict
