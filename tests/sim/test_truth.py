"""The truth model: the profile itself at zero mismatch, exactly ±relative with the sign draw."""

from __future__ import annotations

import numpy as np
import pytest

from showctl.errors import ShapeError
from showctl.platform.profile import PlatformProfile
from showctl.sim.truth import ModelMismatch, TruthModel, draw_truth

P = PlatformProfile()


def test_zero_mismatch_is_the_profile():
    t = TruthModel.from_profile(P, 3)
    assert t.drag_per_s.tolist() == [list(P.drag_per_s)] * 3
    assert t.tilt_gain_mps2.tolist() == [[9.81, 9.81]] * 3
    assert t.attitude_lag_s.tolist() == [0.15] * 3
    assert t.max_vertical_accel_mps2.tolist() == [4.0] * 3


def test_sign_draw_is_exactly_ten_percent_off():
    t = draw_truth(P, 200, ModelMismatch(relative=0.1), np.random.default_rng(3))
    ratio = t.drag_per_s / np.asarray(P.drag_per_s)
    assert np.allclose(np.abs(ratio - 1.0), 0.1, atol=1e-12)
    assert 0.3 < np.mean(ratio > 1) < 0.7  # both signs occur
    assert np.allclose(np.abs(t.attitude_lag_s / 0.15 - 1), 0.1)
    assert np.allclose(np.abs(t.tilt_gain_mps2 / 9.81 - 1), 0.1)
    assert np.allclose(np.abs(t.max_vertical_accel_mps2 / 4.0 - 1), 0.1)
    assert np.all(t.max_tilt_rad == P.max_tilt_rad)  # the vehicle's setting is not perturbed


def test_uniform_draw_and_per_group_amounts():
    m = ModelMismatch(relative=0.2, drag=0.05, draw="uniform")
    t = draw_truth(P, 500, m, np.random.default_rng(4))
    r_drag = t.drag_per_s / np.asarray(P.drag_per_s) - 1
    r_lag = t.vertical_lag_s / 0.3 - 1
    assert np.abs(r_drag).max() <= 0.05 and np.abs(r_drag).max() > 0.04
    assert np.abs(r_lag).max() <= 0.2 and np.abs(r_lag).max() > 0.18
    assert np.abs(r_lag).min() < 0.02  # uniform, not ±


def test_draw_is_deterministic_for_a_seed():
    m = ModelMismatch(relative=0.1, draw="uniform")
    a = draw_truth(P, 10, m, np.random.default_rng(7))
    b = draw_truth(P, 10, m, np.random.default_rng(7))
    c = draw_truth(P, 10, m, np.random.default_rng(8))
    assert np.array_equal(a.drag_per_s, b.drag_per_s)
    assert not np.array_equal(a.drag_per_s, c.drag_per_s)


def test_needs_a_drone():
    with pytest.raises(ShapeError):
        draw_truth(P, 0, ModelMismatch(), np.random.default_rng(0))
