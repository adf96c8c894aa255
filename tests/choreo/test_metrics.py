"""Summary figures against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.choreo import compile_show
from showctl.choreo.metrics import show_metrics
from showctl.choreo.profiles import min_jerk

SHOW = """\
show: m
stage:
  geofence: {min: [-10, -10, 0], max: [10, 10, 6]}
fleet:
  count: 1
  home: [[0, 0, 0]]
  heading: HEADING
sequence:
  - takeoff: {height: 2, duration: 5s}
  - goto: {formation: {points: [[4, 0, 2]]}, duration: 4s}
  - goto: {formation: home, duration: 4s}
  - land: {duration: 5s}
"""


def _expected_tilt(k: float) -> float:
    t = np.linspace(0, 4, 200001)
    _, ds, dds = min_jerk(t, 4.0)
    v, a = 4 * ds, 4 * dds
    return float(np.max(np.arctan(np.abs(a + k * v) / 9.81)))


def test_peaks_of_a_min_jerk_goto() -> None:
    m = show_metrics(compile_show(SHOW.replace("HEADING", "0")))
    assert m.peak_horizontal_speed_mps == pytest.approx(1.875 * 4 / 4)
    assert m.peak_horizontal_accel_mps2 == pytest.approx(5.7735 * 4 / 16, rel=2e-3)
    assert m.peak_climb_speed_mps == pytest.approx(1.875 * 2 / 5)
    assert m.peak_descent_speed_mps == pytest.approx(1.875 * 2 / 5)
    assert m.max_altitude_m == pytest.approx(2.0)
    assert m.duration_s == pytest.approx(18.0) and m.duration_bars is None
    assert m.max_velocity_jump_mps < 1e-12


def test_tilt_uses_the_body_axis_drag() -> None:
    # Flying along +x with yaw 0 is body x (k_x); with yaw 90° it is body −y (k_y).
    overrides = {"drag_per_s": (1.0, 0.1)}
    fwd = show_metrics(compile_show(SHOW.replace("HEADING", "0"), overrides=overrides))
    side = show_metrics(compile_show(SHOW.replace("HEADING", "90"), overrides=overrides))
    assert fwd.peak_tilt_rad == pytest.approx(_expected_tilt(1.0), rel=2e-3)
    assert side.peak_tilt_rad == pytest.approx(_expected_tilt(0.1), rel=2e-3)
    assert fwd.peak_tilt_rad > side.peak_tilt_rad
    assert math.degrees(fwd.peak_tilt_rad) < 20
