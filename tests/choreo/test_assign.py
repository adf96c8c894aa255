"""Formation assignment (CAPT)."""

from __future__ import annotations

import numpy as np

from showctl.choreo.assign import assignment, total_squared_distance


def test_crossing_case_is_uncrossed() -> None:
    # Two drones at x = 0 and x = 4 with targets listed in crossing order.
    start = np.array([[0.0, 0, 1], [4.0, 0, 1]])
    points = np.array([[4.0, 2, 1], [0.0, 2, 1]])
    cols = assignment(start, points)
    assert cols.tolist() == [1, 0]
    identity = total_squared_distance(start, points)  # 2·(16 + 4) = 40
    best = total_squared_distance(start, points[cols])  # 2·4 = 8
    assert identity == 40 and best == 8


def test_larger_crossing_case_lowers_cost() -> None:
    rng = np.random.default_rng(0)
    start = rng.uniform(-10, 10, (40, 3))
    points = rng.permutation(start + np.array([0.5, 0, 0]))
    cols = assignment(start, points)
    assert np.unique(cols).size == 40
    assert total_squared_distance(start, points[cols]) < total_squared_distance(start, points)
    np.testing.assert_allclose(points[cols], start + [0.5, 0, 0])


def test_more_points_than_drones_and_tie_break() -> None:
    start = np.array([[0.0, 0, 0]])
    points = np.array([[5.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0]])
    assert assignment(start, points).tolist() == [1]
    # Points 1 and 2 tie; the preferred one wins.
    assert assignment(start, points, prefer=np.array([2])).tolist() == [2]
