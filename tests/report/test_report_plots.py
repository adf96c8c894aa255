"""Issue 17 item 6: the report's figures have a legend for the paths, and no two of their labels
overlap — judged on the window extents of every text matplotlib draws (titles, axis and tick
labels, notes, legend entries)."""

from __future__ import annotations

import dataclasses
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text

from report_fixtures import write_known_log
from showctl.flightlog import read_log
from showctl.names import visible
from showctl.report import analyze, plots
from showctl.report.analysis import TrackingResult


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return analyze(read_log(write_known_log(tmp_path_factory.mktemp("plots") / "known.mcap")))


def drawn_texts(fig) -> list[tuple[str, object]]:
    """(text, window extent) of every non-empty text the figure draws, as saved."""
    drawn: list[Text] = []
    original = Text.draw

    def record(self, renderer):
        if self.get_visible() and self.get_text().strip():
            drawn.append(self)
        return original(self, renderer)

    FigureCanvasAgg(fig)
    Text.draw = record
    try:
        fig.canvas.draw()
    finally:
        Text.draw = original
    renderer = fig.canvas.get_renderer()
    # Text's own box: an Annotation's would take in its connecting line too
    return [(t.get_text(), Text.get_window_extent(t, renderer)) for t in drawn]


def overlaps(fig) -> list[tuple[str, str]]:
    """The pairs of drawn texts whose boxes overlap (by more than half a pixel)."""
    boxes = drawn_texts(fig)
    out = []
    for i, (ta, a) in enumerate(boxes):
        for tb, b in boxes[i + 1:]:
            if min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5:
                out.append((ta, tb))
    return out


def test_the_paths_have_a_legend(run) -> None:
    """Before: no legend (solid and dashed, the fences' colours and the drones' colours unexplained)."""
    fig = plots.paths(run)
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:5] == ["flown", "desired", "outer fence", "inner fence (controller's)",
                          "closest pair alpha–bravo (1.234 m)"]
    assert labels[5:] == ["alpha", "bravo", "charlie"]
    assert not any(t.get_parse_math() for t in legend.get_texts())
    assert overlaps(fig) == []


def test_compare_mode_labels_never_overlap_even_when_the_runs_agree(run) -> None:
    """Before: A's and B's notes sat at the same offset from the same point, one over the other."""
    for fig in (plots.min_distance([run, run], ["A", "B"]), plots.fence_distance([run, run], ["A", "B"]),
                plots.solve_time_histogram([run, run], ["A", "B"])):
        assert overlaps(fig) == [], fig.axes[0].get_title()
    notes = [t.get_text() for t in plots.min_distance([run, run], ["A", "B"]).axes[0].texts]
    assert notes == ["A: closest 1.234 m, alpha–bravo at 1.43 s", "B: closest 1.234 m, alpha–bravo at 1.43 s"]


def _with_tracking(run, names: list[str]):
    n = len(names)
    rms = np.linspace(0.5, 0.05, n)
    return dataclasses.replace(run, drone_names=tuple(names),
                               tracking=TrackingResult(rms, rms * 3, np.zeros(n)))


def test_per_drone_labels_turn_upright_rather_than_overlap(run) -> None:
    """Before: 12 long names side by side overlapped."""
    names = [f"drone-number-{k:02d}-of-the-fleet" for k in range(12)]
    fig = plots.tracking(_with_tracking(run, names))
    assert overlaps(fig) == []
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == names


def test_many_drones_name_the_worst_without_overlap(run) -> None:
    """Before: the five worst names were stacked 8 points apart from points that fall, and met."""
    names = [f"d{k:03d}" for k in range(60)]
    fig = plots.tracking(_with_tracking(run, names))
    assert overlaps(fig) == []
    assert [t.get_text() for t in fig.axes[0].texts][:2] == ["1. d000 0.500", "2. d001 0.492"]


@pytest.mark.slow
@settings(max_examples=10, deadline=None)
@given(st.lists(st.text(min_size=1, max_size=24), min_size=2, max_size=2),
       st.sampled_from([3, 12, 45]))
def test_labels_never_overlap_whatever_the_names(run, two, n) -> None:
    """Any names (drawn as written), any count: the notes, legends and ticks stay apart (~4 s an example)."""
    names = [visible(two[k % 2]) + f" {k}" for k in range(n)]
    r = dataclasses.replace(run, drone_names=tuple(names[:3]))
    for fig in (plots.min_distance([r, run], ["A", "B"]), plots.fence_distance([run, r], ["A", "B"]),
                plots.paths(r), plots.tracking(_with_tracking(run, names))):
        assert overlaps(fig) == []
