"""Bézier ↔ power basis, cubic resampling, piece refinement and velocity jumps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showctl.formats.bezier import bezier_to_power, cubic_segments, hermite_controls, power_to_bezier
from showctl.formats.pieces import joint_velocities, refine_breaks, shift_coeffs
from showctl.trajectory import Trajectory


def test_bezier_to_power_golden():
    # cubic with evenly spaced points is the straight line B(s) = 3s: over T = 1, c = [0, 3, 0, 0]
    np.testing.assert_allclose(bezier_to_power([[0.0], [1.0], [2.0], [3.0]], 1.0)[:, 0], [0, 3, 0, 0], atol=1e-15)
    # quadratic [0, 1, 0]: B(s) = 2s(1 − s); over T = 2, s = τ/2: τ − τ²/2
    np.testing.assert_allclose(bezier_to_power([[0.0], [1.0], [0.0]], 2.0)[:, 0], [0, 1, -0.5])
    # straight segment from 1 to 4 over 3 s: 1 + τ
    np.testing.assert_allclose(bezier_to_power([[1.0], [4.0]], 3.0)[:, 0], [1, 1])


def test_hermite_controls_golden():
    # p0 = 0, v0 = 3 m/s, p1 = 1, v1 = 0, T = 1: P1 = 0 + 3/3 = 1, P2 = 1 − 0 = 1
    c = hermite_controls(np.array([0.0]), np.array([3.0]), np.array([1.0]), np.array([0.0]), np.array(1.0))
    np.testing.assert_allclose(c, [[1.0], [1.0]])


@given(st.lists(st.floats(-50, 50), min_size=12, max_size=12), st.floats(0.05, 20))
def test_power_bezier_round_trip(vals, t):
    pts = np.array(vals).reshape(4, 3)
    np.testing.assert_allclose(power_to_bezier(bezier_to_power(pts, t), t), pts, atol=1e-7)


def test_cubic_pieces_resample_exactly_in_one_segment():
    c = np.zeros((2, 4, 4))
    c[0, :, 0] = [0, 1, 0.5, -0.2]
    c[0, 0, 1] = 1.0
    c[1, :, 1] = [1, -1, 0.3, 0.1]
    c[1, 0, 0] = 2.4  # x(2) of piece 0 = 2 + 0.5·4 − 0.2·8: continuous in position
    traj = Trajectory(np.array([0.0, 2.0, 3.0]), c)
    times, knots, ctrl = cubic_segments(traj)
    np.testing.assert_array_equal(times, [0.0, 2.0, 3.0])
    for k in range(2):
        pts = np.concatenate([knots[k : k + 1], ctrl[k], knots[k + 1 : k + 2]])
        coeffs = bezier_to_power(pts, times[k + 1] - times[k])
        np.testing.assert_allclose(coeffs, c[k, :, :3], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=8, max_size=8), st.floats(0.5, 8))
def test_cubic_segments_stay_within_tolerance(c7, dur):
    c = np.zeros((1, 8, 4))
    c[0, :, 0] = c7
    c[0, :, 2] = np.array(c7)[::-1]
    traj = Trajectory(np.array([1.0, 1.0 + dur]), c)
    tol = 1e-4
    times, knots, ctrl = cubic_segments(traj, tol)
    assert times[0] == 1.0 and times[-1] == 1.0 + dur
    for k in range(len(times) - 1):
        pts = np.concatenate([knots[k : k + 1], ctrl[k], knots[k + 1 : k + 2]])
        cc = bezier_to_power(pts, times[k + 1] - times[k])
        tau = np.linspace(0, times[k + 1] - times[k], 7)
        approx = np.stack([np.polynomial.polynomial.polyval(tau, cc[:, a]) for a in range(3)], -1)
        exact = traj.evaluate(times[k] + tau)[:, :3]
        assert np.linalg.norm(approx - exact, axis=1).max() <= tol


def test_shift_coeffs_golden():
    # q(τ) = τ² shifted by 1: (τ + 1)² = 1 + 2τ + τ²
    c = np.zeros((1, 3, 1))
    c[0, 2, 0] = 1.0
    np.testing.assert_allclose(shift_coeffs(c, np.array([1.0]))[0, :, 0], [1, 2, 1])


def test_refine_breaks_keeps_the_curve():
    c = np.random.default_rng(1).normal(size=(2, 6, 4))
    traj = Trajectory(np.array([0.0, 1.0, 2.5]), c, np.array([4, 5]))
    b, cc, s = refine_breaks(traj, np.array([-1.0, 0.3, 1.0, 2.0, 9.0]))
    np.testing.assert_array_equal(b, [0.0, 0.3, 1.0, 2.0, 2.5])
    np.testing.assert_array_equal(s, [4, 4, 5, 5])
    t = np.linspace(0, 2.5, 101)
    np.testing.assert_allclose(Trajectory(b, cc).evaluate(t), traj.evaluate(t), atol=1e-12)


def test_joint_velocities_golden():
    # piece 0: x = 2τ over 1 s (ends at 2 m/s); piece 1: x = 2 + τ² (starts at 0 m/s)
    c = np.zeros((2, 3, 4))
    c[0, 1, 0] = 2.0
    c[1, 0, 0], c[1, 2, 0] = 2.0, 1.0
    start, end = joint_velocities(Trajectory(np.array([0.0, 1.0, 3.0]), c))
    np.testing.assert_allclose(start[:, 0], [2.0, 0.0])
    np.testing.assert_allclose(end[:, 0], [2.0, 4.0])  # 2τ at τ = 2
