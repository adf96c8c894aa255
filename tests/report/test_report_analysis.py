"""The analysis of constructed runs states their known figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist, squareform

from report_fixtures import KNOWN_MIN_M, KNOWN_TICK, N_TICKS, RATE_HZ, known_distance_m, write_known_log
from showctl.flightlog import read_log
from showctl.report import analyze, compare
from showctl.report.analysis import min_pairwise_distance, runs


def test_known_minimum_separation(known_log: Path) -> None:
    a = analyze(read_log(known_log))
    s = a.separation
    assert s.min_m == pytest.approx(KNOWN_MIN_M, abs=1e-9)
    assert s.tick_index == KNOWN_TICK and s.t_s == pytest.approx(KNOWN_TICK / RATE_HZ)
    assert [a.name(i) for i in s.drones] == ["alpha", "bravo"]
    assert a.verdict == "clear" and a.is_clear
    assert a.position_source == "true"
    assert s.closest_pairs[0][:2] == (0, 1) and s.closest_pairs[0][2] == pytest.approx(KNOWN_MIN_M)
    j = a.to_json_dict()
    assert j["separation"]["min_m"] == pytest.approx(KNOWN_MIN_M)
    assert j["separation"]["drones"] == ["alpha", "bravo"]
    assert j["verdict"] == "clear"


def test_violation_against_a_larger_minimum_separation(tmp_path: Path) -> None:
    a = analyze(read_log(write_known_log(tmp_path / "v.mcap", min_separation_m=1.3)))
    assert a.verdict == "violated"
    assert "1.234 m < 1.300 m" in a.verdict_reasons[0] and "alpha" in a.verdict_reasons[0]
    below = a.separation.below_min_separation
    assert len(below) == 1
    ks = np.flatnonzero(known_distance_m(np.arange(N_TICKS)) < 1.3)
    assert below[0].start_s == pytest.approx(ks[0] / RATE_HZ)
    assert below[0].end_s == pytest.approx(ks[-1] / RATE_HZ)
    assert below[0].worst == pytest.approx(KNOWN_MIN_M)


def test_fence_excursion_is_a_violation(tmp_path: Path) -> None:
    a = analyze(read_log(write_known_log(tmp_path / "f.mcap", fence_excursion=True)))
    assert a.fence.min_m == pytest.approx(-0.25)
    assert a.name(a.fence.drone) == "charlie" and a.fence.t_s == pytest.approx(120 / RATE_HZ)
    assert a.verdict == "violated" and "outside the outer fence" in a.verdict_reasons[0]
    assert len(a.fence.outside) == 1


def test_estimated_positions_when_no_truth(tmp_path: Path) -> None:
    a = analyze(read_log(write_known_log(tmp_path / "e.mcap", truth=False)))
    assert a.position_source == "estimated"
    assert a.separation.min_m == pytest.approx(KNOWN_MIN_M)
    assert any("estimated" in n for n in a.notes)


def test_tracking_solve_localization_activity_fallbacks(known_log: Path) -> None:
    a = analyze(read_log(known_log))
    assert a.tracking.rms_m[0] == pytest.approx(0.1) and a.tracking.max_m[0] == pytest.approx(0.1)
    assert a.tracking.rms_m[2] == pytest.approx(0.0)
    sol = a.solve
    assert sol.deadline_s == pytest.approx(0.025)
    assert sol.max_s == pytest.approx(0.030) and sol.p50_s == pytest.approx(0.002)
    assert sol.n_over_deadline == 1 and sol.n_tick_deadline_misses == 1
    assert sol.samples_s.size == 3 * N_TICKS
    loc = a.localization
    assert loc.share_localized[1] == pytest.approx(1 - 25 / N_TICKS) and loc.share_localized[0] == 1.0
    assert [(iv.drones, iv.start_s, iv.end_s) for iv in loc.losses] == [
        ((1,), 100 / RATE_HZ, 119 / RATE_HZ), ((1,), 150 / RATE_HZ, 154 / RATE_HZ)]
    assert loc.losses[0].worst == pytest.approx(0.3)
    flags = list(a.activity.flags)
    assert a.activity.share[0, flags.index("PEER")] == pytest.approx(50 / N_TICKS)
    assert a.activity.share[1, flags.index("GATE")] == pytest.approx(0.25)
    assert a.activity.share[2].sum() == 0.0
    assert a.status_counts["FALLBACK_SOLVER_ERROR"] == 1 and a.status_counts["OPTIMAL"] == 3 * N_TICKS - 1
    assert list(a.fallbacks_per_drone) == [0, 0, 1]
    assert [e.kind.name for e in a.safety_events] == ["FALLBACK", "LOCALIZATION_LOST"]


def test_comparison_deltas(tmp_path: Path, known_log: Path) -> None:
    a = analyze(read_log(known_log))
    b = analyze(read_log(write_known_log(tmp_path / "b.mcap", fence_excursion=True)))
    c = compare(a, b)
    rows = {r.label: r for r in c.rows}
    fence_row = rows["minimum distance to outer fence"]
    assert fence_row.b == pytest.approx(-0.25) and fence_row.worse_in_b
    assert rows["minimum separation"].delta == pytest.approx(0.0)
    assert c.to_json_dict()["verdicts"] == {"a": "clear", "b": "violated"}


@pytest.mark.parametrize("n", [7, 90])  # vectorized all-pairs and k-d tree paths
def test_min_pairwise_distance_matches_pdist(n: int) -> None:
    rng = np.random.default_rng(n)
    p = rng.uniform(0, 20, (25, n, 3))
    p[3, 2] = np.nan  # a drone without position at one tick
    d, pair = min_pairwise_distance(p)
    for t in range(p.shape[0]):
        ok = np.all(np.isfinite(p[t]), axis=1)
        idx = np.flatnonzero(ok)
        dm = squareform(pdist(p[t, idx]))
        np.fill_diagonal(dm, np.inf)
        assert d[t] == pytest.approx(dm.min())
        i, j = pair[t]
        assert np.linalg.norm(p[t, i] - p[t, j]) == pytest.approx(d[t])


def test_min_pairwise_distance_degenerate() -> None:
    d, pair = min_pairwise_distance(np.zeros((4, 1, 3)))
    assert np.isnan(d).all() and (pair == -1).all()
    p = np.full((2, 3, 3), np.nan)
    p[0, :2] = [[0, 0, 0], [0, 3, 4]]
    d, _ = min_pairwise_distance(p)
    assert d[0] == pytest.approx(5.0) and np.isnan(d[1])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), max_size=60))
def test_runs_rebuild_the_mask(mask: list[bool]) -> None:
    rebuilt = np.zeros(len(mask), dtype=bool)
    for a, b in runs(np.array(mask, dtype=bool)):
        assert a <= b and all(mask[a:b + 1])
        rebuilt[a:b + 1] = True
    assert rebuilt.tolist() == mask
