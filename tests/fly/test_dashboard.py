"""The dashboard's renderings (pure) and the plain-line mode on a non-terminal.

The renderings read the one undisturbed hop_5 flight (``flown_hop``, flown once); the plain mode
prints while a flight runs, of the same show."""

import io

import numpy as np
from rich.console import Console

from showctl.records import Event, EventKind
from showctl.runtime.fly import LiveTelemetry
from showctl.ui.dashboard import Dashboard, active_text, render, status_line
from tests.fly.conftest import Recorder, make_session
import pytest


def test_render_shows_every_column_and_the_event_feed(hop_show, flown_hop):
    s, recs, _ = flown_hop
    mid = recs[len(recs) // 2]
    tel = LiveTelemetry(hop_show)
    events = [Event(mid.t_s, EventKind.OPERATOR, (1,), "hold ben")]
    tel.publish(mid, s.runner.last_state, events, phase="show", prompt="h hold")
    buf = io.StringIO()
    Console(file=buf, width=200, force_terminal=False).print(render(tel.view()))
    out = buf.getvalue()
    for word in ("drone", "link", "loc", "err m", "near m", "active", "slack", "command", "LP ms", "batt",
                 "ana", "eva", "bar:beat", "hold ben", "h hold"):
        assert word in out, word
    assert hop_show.music.format(mid.t_s) in out


def test_status_line_and_active_letters(hop_show, flown_hop):
    s, recs, _ = flown_hop
    tel = LiveTelemetry(hop_show)
    tel.publish(recs[-1], s.runner.last_state, phase="done")
    line = status_line(tel.view())
    assert "landed 5" in line and "links 5/5" in line and "bar:beat" in line
    assert active_text(1 | 16) == "PG" and active_text(0) == "·"


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_plain_mode_prints_status_lines_and_events_on_a_non_terminal(hop_show):
    buf = io.StringIO()
    console = Console(file=buf, width=200)
    assert not console.is_terminal
    rec = Recorder()
    s = make_session(hop_show, on_tick=rec)
    dash = Dashboard(s.telemetry, console=console, period_s=0.01)
    assert not dash.live_mode
    dash.start()
    s.run()
    dash.stop()
    out = buf.getvalue()
    assert "event" in out and "handed to the autopilot" in out
    assert out.strip().splitlines()[-1].endswith("LP max —")  # the final line: everyone down
    assert "landed 5" in out and "\x1b[" not in out
