"""Separation proven between samples: the closest approach between two samples is found exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showctl.trajectory import TrajectorySet
from showctl.validate import check_separation, validate_show
from showctl.validate.pieces import PieceTable
from showctl.validate.separation import sample_times, speed_bounds

from .shows import line, make_show, only, poly


def crossing(offset_y: float = 0.6):
    """A flies +x at 3 m/s on y = 0, B flies −x at 3 m/s on y = offset; they pass at t = 2.1 s.

    |d(t)|² = (6 (t − 2.1))² + offset², so the exact minimum is ``offset`` at t = 2.1 s.
    """
    a = line([-6.3, 0.0, 2.0], [3.0, 0.0, 0.0], 0.0, 4.2)
    b = line([6.3, offset_y, 2.0], [-3.0, 0.0, 0.0], 0.0, 4.2)
    return TrajectorySet([a, b])


def test_closest_approach_between_samples_is_missed_by_sampling_and_caught_by_the_proof():
    ts = crossing(0.6)
    # slack 1 m at 3 m/s allows steps up to 1/3 s: the windows of 0.84 s get 3 steps of 0.28 s.
    pt = PieceTable.from_set(ts)
    times = sample_times(pt, speed_bounds(pt), ts.start_s, ts.end_s, 0.3, 1.0)
    assert np.allclose(np.diff(times), 0.28)
    assert not np.any(np.isclose(times, 2.1))
    pos = ts.evaluate(times)[..., :3]
    sampled = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1)
    # nearest samples 1.96 s and 2.24 s: sqrt(0.84² + 0.6²) = 1.0323 m, above the 0.8 m limit
    assert sampled.min() == pytest.approx(np.hypot(0.84, 0.6), abs=1e-9)
    assert sampled.min() > 0.8

    res = check_separation(ts, 0.8, dt_s=0.3, slack_m=1.0)
    assert res.exact
    assert res.min_distance_m == pytest.approx(0.6, abs=1e-9)
    assert res.t_s == pytest.approx(2.1, abs=1e-6)
    assert res.pair == (0, 1)
    (ev,) = res.events
    assert ev.d_min_m == pytest.approx(0.6, abs=1e-9)
    assert ev.t_min_s == pytest.approx(2.1, abs=1e-6)


def test_exact_minimum_of_a_curved_pass_across_a_piece_break():
    # A: straight along x; B: y = 1 + (t − 1.3)² above it, cut into two pieces at t = 1.2 (the
    # second piece re-expanded in its own local time τ = t − 1.2: y = 1 + (τ − 0.1)²).
    a = line([0.0, 0.0, 2.0], [1.0, 0.0, 0.0], 0.0, 3.0)
    b = poly(
        [0.0, 1.2, 3.0],
        [[0.0, 1 + 1.69, 2.0, 0.0], [1.0, -2.6, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]],
        [[1.2, 1 + 0.01, 2.0, 0.0], [1.0, -0.2, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]],
    )
    res = check_separation(TrajectorySet([a, b]), 1.05)
    assert res.min_distance_m == pytest.approx(1.0, abs=1e-9)
    assert res.t_s == pytest.approx(1.3, abs=1e-5)
    assert len(res.events) == 1
    ev = res.events[0]
    # |d| < 1.05 ⇔ (t − 1.3)² < 0.05 ⇔ |t − 1.3| < 0.2236: the event spans that stretch
    assert ev.t_first_s <= 1.3 - 0.2236 and ev.t_last_s >= 1.3 + 0.2236


def test_separated_pair_is_proven_clear_with_its_exact_minimum():
    res = check_separation(crossing(1.0), 0.8, floor_m=1.1)
    assert res.events == []
    assert res.exact and res.min_distance_m == pytest.approx(1.0, abs=1e-9)


def test_far_apart_pair_gives_a_lower_bound_not_a_minimum():
    res = check_separation(crossing(5.0), 0.8, floor_m=1.1)
    assert res.events == [] and not res.exact
    assert res.min_distance_m == pytest.approx(1.1)


def test_show_with_a_crossing_is_not_clear_and_names_pair_time_and_line():
    show = make_show([line([-6.3, 0, 2], [3, 0, 0], 0, 4.2, source=3), line([6.3, 0.6, 2], [-3, 0, 0], 0, 4.2)])
    report = validate_show(show)
    assert not report.clear
    f = only(report, "separation")
    assert f.severity == "error"
    assert f.drones == ["d0", "d1"]
    assert f.measured == pytest.approx(0.6, abs=1e-9)
    assert f.limit == 0.8
    assert f.t_s == pytest.approx(2.1, abs=1e-6)
    assert f.source == "show.yaml:13:5 (move 3)"


def test_pass_between_min_separation_and_d_safe_is_a_warning_only():
    show = make_show([line([-6.3, 0, 2], [3, 0, 0], 0, 4.2), line([6.3, 0.95, 2], [-3, 0, 0], 0, 4.2)])
    report = validate_show(show, )
    assert "separation" not in {f.kind for f in report.errors}
    f = only(report, "closer_than_d_safe")
    assert f.severity == "warning"
    assert f.measured == pytest.approx(0.95, abs=1e-9) and f.limit == pytest.approx(1.1)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.floats(0.0, 1.5),
)
def test_proof_matches_the_closed_form_minimum_of_linear_motion(p, v, miss):
    # B is A shifted by d(t) = d0 + w t; the minimum over [0, 4] has a closed form.
    d0 = np.array(p, dtype=float)
    w = np.array(v, dtype=float)
    d0[2] = miss + 0.0  # keep some runs below the limit and some above
    a = line([0.0, 0.0, 2.0], [0.5, 0.0, 0.0], 0.0, 4.0)
    b = line(list(np.array([0.0, 0.0, 2.0]) + d0), list(np.array([0.5, 0.0, 0.0]) + w), 0.0, 4.0)
    ww = float(w @ w)
    t_star = 0.0 if ww == 0 else float(np.clip(-(d0 @ w) / ww, 0.0, 4.0))
    exact = float(np.linalg.norm(d0 + w * t_star))
    res = check_separation(TrajectorySet([a, b]), 0.8, floor_m=1.1)
    if exact < 1.1 - 1e-6:
        assert res.exact
        assert res.min_distance_m == pytest.approx(exact, abs=1e-6)
        if abs(exact - 0.8) > 1e-9:  # (exactly at the limit, rounding decides either way)
            assert bool(res.events) == (exact < 0.8)
    else:
        assert res.min_distance_m <= exact + 1e-9
        assert not res.events
