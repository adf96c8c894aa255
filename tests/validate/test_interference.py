"""Would the LP's safety constraints act on the nominal trajectories? (warnings, not errors)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.stage import Geofence, Stage
from showctl.validate import validate_show
from showctl.validate.interference import velocity_level_bound

from .shows import hover, kinds, line, make_show, only


def follow(spacing_m: float, speed_mps: float = 1.0, stage: Stage | None = None, z: float = 2.0):
    """d0 flies behind d1 along +x, both at the same speed, ``spacing_m`` apart."""
    return make_show(
        [line([-8, 0, z], [speed_mps, 0, 0], 0, 8, source=5), line([-8 + spacing_m, 0, z], [speed_mps, 0, 0], 0, 8)],
        stage=stage or Stage(geofence=Geofence(min_m=(-10, -10, 0), max_m=(10, 10, 6))),
    )


def test_drone_behind_another_is_throttled_by_the_static_peer_view():
    # d_safe = 0.8 + 0.3 = 1.1 m, a_de = 0.2 along x, Δt = 1/40:
    # v_max = sqrt(2 · 0.2 · (1.6 − 1.1)) = sqrt(0.2) = 0.44721, v_next = v_max − 0.2/40 = 0.44221 m/s
    report = validate_show(follow(1.6))
    assert report.clear  # a warning, not a failure
    f = only(report, "peer_constraint")
    assert f.severity == "warning"
    assert f.measured == pytest.approx(1.0, abs=1e-12)  # closing speed towards the peer ahead
    assert f.limit == pytest.approx(math.sqrt(0.2) - 0.2 / 40, abs=1e-12)
    assert f.drones == ["d0", "d1"]
    assert f.source == "show.yaml:15:5 (move 5)"  # the move d0 (the follower) flies
    assert f.t_s == pytest.approx(0.0) and f.t_end_s == pytest.approx(8.0)


def test_the_bound_is_the_controllers():
    assert velocity_level_bound(np.array([1.6]), 1.1, np.array([0.2]), 1.0, 1 / 40)[0] == pytest.approx(
        math.sqrt(0.2) - 0.005
    )
    # inside d_safe the bound is the push-away k_p (d − d_safe) − a_de Δt
    assert velocity_level_bound(np.array([1.0]), 1.1, np.array([0.2]), 1.0, 1 / 40)[0] == pytest.approx(-0.105)


def test_wide_spacing_is_not_throttled():
    # free up to v_next ≥ 1 m/s: s ≥ 1.1 + (1 + 0.005)² / 0.4 = 3.625 m
    assert "peer_constraint" not in kinds(validate_show(follow(3.7)))
    assert "peer_constraint" in kinds(validate_show(follow(3.55)))


def test_position_level_model_allows_close_following():
    # position level: (p + Δt v − p_peer)·n̂ = 1.6 − 0.025 ≥ 1.1: inactive
    stage = Stage(geofence=Geofence(min_m=(-10, -10, 0), max_m=(10, 10, 6)), safety_model="position")
    assert "peer_constraint" not in kinds(validate_show(follow(1.6, stage=stage)))
    # but at 1.12 m: 1.12 − 0.025 = 1.095 < 1.1
    f = only(validate_show(follow(1.12, stage=stage)), "peer_constraint")
    assert f.measured == pytest.approx(1.095, abs=1e-12) and f.limit == pytest.approx(1.1)


def test_take_off_band_is_left_out():
    # the same formation flown at 0.5 m, below floor_release_height_m = 1 m
    assert not kinds(validate_show(follow(1.6, z=0.5))) & {"peer_constraint", "fence_constraint"}


def test_flying_at_the_inner_fence():
    # inner fence x_max = 10 − 0.5 = 9.5; from x = 7.5 at 1 m/s towards it: at t, d = 2 − t,
    # active once sqrt(0.4 d) − 0.005 < 1, i.e. d < 2.525 — from the start
    show = make_show([line([7.5, 0, 2], [1, 0, 0], 0, 1.5, source=1), hover([-5, 0, 2], 0, 1.5)])
    f = only(validate_show(show), "fence_constraint")
    assert f.severity == "warning" and "x_max" in f.message
    assert f.measured == pytest.approx(1.0)
    # worst at the last sample, t = 1.5: d = 0.5, allowed sqrt(0.2) − 0.005
    assert f.t_s == pytest.approx(1.5)
    assert f.limit == pytest.approx(math.sqrt(0.2) - 0.005, abs=1e-12)


def test_hover_far_from_everything_is_quiet():
    report = validate_show(make_show([hover([0, 0, 2], 0, 5), hover([3, 0, 2], 0, 5)]))
    assert not kinds(report) & {"peer_constraint", "fence_constraint", "closer_than_d_safe"}
