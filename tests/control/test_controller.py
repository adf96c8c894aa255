"""The controller's behaviour: tracking, safety, the localization gate, fallbacks, signs."""

import math

import numpy as np
import pytest

from showctl.control import ControlInputs, ControllerConfig, LPController, SharedStates
from showctl.control.backends.base import Backend
from showctl.control.problem import LPSolution
from showctl.errors import ShapeError
from showctl.records import Active, LPStatus
from showctl.stage import Geofence

from .conftest import single


def test_feasible_v_pid_is_the_optimum(config):
    ctl = LPController(config)
    inp = single([0, 0, 2, 0.3], [0.1, 0, 0, 0], [0.2, 0.1, 2.1, 0.35], [0.1, 0, 0, 0], peers=[[10, 10, 2]])
    r = ctl.step(inp)
    assert r.status[0] == LPStatus.OPTIMAL
    p = r.batch.problem(0)
    np.testing.assert_allclose(r.velocity[0], p.v_pid, atol=1e-9)
    assert r.objective[0] == pytest.approx(0.0, abs=1e-9)
    assert r.active[0] == Active.NONE


def test_stale_pose_at_full_speed_brakes_within_tilt_limits(config):
    ctl = LPController(config)
    v_e = np.array([3.5, 0.0, 0.0, 0.0])
    inp = single([0, 0, 2, 0], v_e, [5, 0, 2, 0], [3.5, 0, 0, 0], age_s=0.5)  # pose 500 ms old
    r = ctl.step(inp)
    assert r.status[0] == LPStatus.OPTIMAL  # the LP stays feasible (Decision in lp-controller.md)
    assert not r.fresh[0]
    assert r.active[0] & Active.GATE
    assert r.active[0] & Active.TILT
    speed = np.linalg.norm(r.velocity[0, :2])
    assert speed < np.linalg.norm(v_e[:2])
    # the commanded tilt is the full braking tilt backwards
    assert r.command[0, 0] == pytest.approx(-config.profile.max_tilt_rad)
    assert r.command[0, 2] == 0 and r.command[0, 3] == 0


def test_stale_pose_at_rest_hovers(config):
    r = LPController(config).step(single([0, 0, 2, 0], [0, 0, 0, 0], [5, 0, 2, 0], [1, 0, 0, 0], age_s=0.25))
    np.testing.assert_allclose(r.velocity[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.command[0], 0.0, atol=1e-12)


def test_fresh_pose_just_inside_timeout(config):
    r = LPController(config).step(single([0, 0, 2, 0], [0, 0, 0, 0], [1, 0, 2, 0], [0, 0, 0, 0], age_s=0.19))
    assert r.fresh[0] and r.velocity[0, 0] > 0


def test_peer_inside_d_safe_pushes_away(config):
    ctl = LPController(config)
    # peer 1.5 m ahead along +x, d_safe 2: bound −v·n̂ ≤ −0.505, i.e. v_x ≤ −0.505
    r = ctl.step(single([0, 0, 2, 0], [0, 0, 0, 0], [0, 0, 2, 0], [0, 0, 0, 0], peers=[[1.5, 0, 2]]))
    p = r.batch.problem(0)
    assert p.n_soft == 1
    assert -p.soft_b[0] < 0  # v_next negative
    assert r.velocity[0, 0] == pytest.approx(-0.505, abs=1e-9)
    assert r.active[0] & Active.PEER


def test_velocity_level_limits_closing_speed_hand_number(config):
    # peer off the axes at d = 3 (n̂ = (0.6, 0.8, 0)): closing speed capped at 0.741 m/s
    ctl = LPController(config)
    toward = -np.array([0.6, 0.8, 0.0])
    dpose = np.concatenate([toward * 3, [0]])
    dvel = np.concatenate([toward * 2.0, [0]])
    r = ctl.step(single([0, 0, 0, 0], [0, 0, 0, 0], dpose, dvel, peers=[[-1.8, -2.4, 0.0]]))
    v = r.velocity[0, :3]
    closing = -(v @ np.array([0.6, 0.8, 0.0]))
    assert closing == pytest.approx(math.sqrt(0.56) - 0.28 / 40, abs=1e-7)


def test_position_level_model(config):
    cfg = config.model_copy(update={"safety_model": "position"})
    r = LPController(cfg).step(single([0, 0, 2, 0], [0, 0, 0, 0], [3, 0, 2, 0], [2, 0, 0, 0], peers=[[2.02, 0, 2]]))
    # (Δt v_x) ≤ d − d_safe = 0.02 → v_x ≤ 0.8 m/s
    assert r.velocity[0, 0] == pytest.approx(0.8, abs=1e-9)


def test_geofence_and_floor_release(config):
    fence = Geofence(min_m=(-5, -5, 0.5), max_m=(5, 5, 4))
    cfg = config.model_copy(update={"fence": fence, "floor_release_height_m": 1.0})
    ctl = LPController(cfg)
    # Flying at the x_max plane from 1 m away: capped at sqrt(2·0.2·1) − 0.005
    r = ctl.step(single([4, 0, 2, 0], [0, 0, 0, 0], [7, 0, 2, 0], [3, 0, 0, 0]))
    assert r.velocity[0, 0] == pytest.approx(math.sqrt(0.4) - 0.005, abs=1e-9)
    assert r.active[0] & Active.FENCE
    # Landing: below the release height the floor plane is left out, so descending is allowed
    r = ctl.step(single([0, 0, 0.3, 0], [0, 0, 0, 0], [0, 0, 0.0, 0], [0, 0, -0.3, 0]))
    assert r.velocity[0, 2] < 0
    refs = r.batch.problem(0).soft_ref
    assert 4 not in set(refs.tolist())
    # Pushed low while its setpoint is high (a crowd pushing down): the floor stays, and the
    # drone is sent back up (inside the inner floor the row asks for a climb)
    r = ctl.step(single([0, 0, 0.4, 0], [0, 0, -0.5, 0], [0, 0, 2.0, 0], [0, 0, 0, 0]))
    assert 4 in set(r.batch.problem(0).soft_ref.tolist())
    assert r.velocity[0, 2] > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_gives_braking_fallback(config, bad):
    inp = single([0, 0, 2, 0], [2.0, bad, 0, 0], [1, 0, 2, 0], [0, 0, 0, 0])
    r = LPController(config).step(inp)
    assert r.status[0] == LPStatus.FALLBACK_NONFINITE_INPUT
    assert "non-finite" in r.reasons[0]
    assert np.isfinite(r.command).all()
    np.testing.assert_allclose(r.command[0], 0.0)  # v_e not finite: level


def test_nan_setpoint_brakes_against_velocity(config):
    inp = single([0, 0, 2, 0], [2.0, 0, 0, 0], [np.nan, 0, 2, 0], [0, 0, 0, 0])
    r = LPController(config).step(inp)
    assert r.status[0] == LPStatus.FALLBACK_NONFINITE_INPUT
    assert r.command[0, 0] < 0 and abs(r.command[0, 0]) <= config.profile.max_tilt_rad + 1e-12
    assert r.command[0, 2] == 0 and r.command[0, 3] == 0


class _Raising(Backend):
    name = "raising"

    def solve(self, problem):
        raise RuntimeError("boom")


class _Infeasible(Backend):
    name = "infeasible"

    def solve(self, problem):
        return LPSolution(False, np.full(4, np.nan), np.nan, "Infeasible")


class _Outside(Backend):
    name = "outside"

    def solve(self, problem):
        return LPSolution(True, np.array([99.0, 0, 0, 0]), 0.0, "optimal")


@pytest.mark.parametrize(
    "backend, status",
    [(_Raising(), LPStatus.FALLBACK_SOLVER_ERROR), (_Infeasible(), LPStatus.FALLBACK_NOT_OPTIMAL),
     (_Outside(), LPStatus.FALLBACK_NOT_OPTIMAL)],
)
def test_solver_failures_give_fallback(config, backend, status):
    r = LPController(config, backend).step(single([0, 0, 2, 0], [1.0, 0, 0, 0], [1, 0, 2, 0], [0, 0, 0, 0]))
    assert r.status[0] == status
    assert r.reasons[0]
    assert np.isfinite(r.command).all()
    assert r.command[0, 0] < 0  # braking against +x motion


def test_velocity_mode_fallback_is_zero_velocity():
    from showctl.platform import load_profile

    cfg = ControllerConfig(profile=load_profile("generic_velocity"), d_safe_m=2.0)
    r = LPController(cfg, _Raising()).step(single([0, 0, 2, 0], [1.0, 0, 0, 0], [1, 0, 2, 0], [0, 0, 0, 0]))
    np.testing.assert_allclose(r.command[0], 0.0)


def test_velocity_mode_command_is_v_and_respects_accel(config):
    from showctl.platform import load_profile

    prof = load_profile("generic_velocity")
    cfg = ControllerConfig(profile=prof, d_safe_m=2.0)
    r = LPController(cfg).step(single([0, 0, 2, 0], [0, 0, 0, 0], [5, 0, 2, 0], [2, 0, 0, 0]))
    np.testing.assert_allclose(r.command[0], r.velocity[0])
    assert r.velocity[0, 0] == pytest.approx(prof.velocity_mode_max_accel_mps2 * cfg.dt_s)


def test_wrong_shapes_raise_typed_error():
    with pytest.raises(ShapeError):
        ControlInputs(0.0, np.arange(2), np.zeros((3, 4)), np.zeros((2, 4)), np.zeros(2),
                      np.zeros((2, 4)), np.zeros((2, 4)), SharedStates.empty())
    with pytest.raises(ShapeError):
        SharedStates(np.arange(2), np.zeros((2, 2)), np.zeros(2))
    assert issubclass(ShapeError, ValueError)


# --- signs at a yaw other than 0 ----------------------------------------------------------

@pytest.mark.parametrize("yaw", [math.pi / 2, -2.0, 2.5])
def test_positive_tilt_fwd_accelerates_along_body_x(config, yaw):
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-math.sin(yaw), math.cos(yaw)])
    ctl = LPController(config)
    for axis, k in ((fwd, 0), (left, 1)):
        dvel = np.concatenate([axis * 0.5, [0, 0]])
        r = ctl.step(single([0, 0, 2, yaw], [0, 0, 0, 0], [0, 0, 2, yaw], dvel))
        assert r.command[0, k] > 0, f"axis {k} at yaw {yaw}"
        assert abs(r.command[0, 1 - k]) < 1e-9


def test_yaw_error_wraps_across_pi(config):
    r = LPController(config).step(single([0, 0, 2, 3.0], [0, 0, 0, 0], [0, 0, 2, -3.0], [0, 0, 0, 0]))
    # shortest way from +3.0 to −3.0 is +0.283 rad (CCW), not −6 rad
    assert r.velocity[0, 3] == pytest.approx(1.5 * (2 * math.pi - 6.0), abs=1e-9)


def test_drone_excludes_itself_and_is_decentralized(config):
    from .conftest import batch_inputs

    rng = np.random.default_rng(7)
    inp = batch_inputs(rng, 6)
    ctl = LPController(config)
    full = ctl.step(inp)
    for i in range(6):
        assert i not in set(full.batch.problem(i).soft_ref[full.batch.problem(i).soft_kind == Active.PEER].tolist())
        alone = ControlInputs(0.0, inp.ids[i:i + 1], inp.pose[i:i + 1], inp.velocity[i:i + 1],
                              inp.pose_stamp_s[i:i + 1], inp.desired_pose[i:i + 1],
                              inp.desired_velocity[i:i + 1], inp.shared)
        one = ctl.step(alone)
        assert one.objective[0] == pytest.approx(full.objective[i], abs=1e-7)


@pytest.mark.parametrize("peer_model", ["relative", "reciprocal"])
@pytest.mark.parametrize("d", [8.0, 20.0, 40.0])
def test_pruning_keeps_a_fast_peer_far_away(peer_model, d):
    # a peer approaching at 6 m/s from far away binds under the shared-velocity models: the peer
    # search must reach it (found by review: the radius once counted only the drone's own speed)
    from showctl.control import ControlInputs, SharedStates

    base = ControllerConfig(d_safe_m=1.0, a_max_mps2=(0.2, 0.2, 0.2), avoidance="none", fence=None,
                            peer_model=peer_model, sidestep_gain=0.0)
    v_peer = np.array([[-6.0, 0, 0]])
    shared = SharedStates(np.array([1]), np.array([[d, 0, 5.0]]), np.zeros(1), v_peer, intents_mps=v_peer)
    inp = ControlInputs(0.0, np.array([0]), np.array([[0, 0, 5.0, 0]]), np.zeros((1, 4)), np.zeros(1),
                        np.array([[0, 0, 5.0, 0]]), np.zeros((1, 4)), shared)
    pruned = LPController(base, "highs").step(inp)
    full = LPController(base.model_copy(update={"prune_redundant": False}), "highs").step(inp)
    assert pruned.objective[0] == pytest.approx(full.objective[0], rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(pruned.velocity, full.velocity, atol=1e-9)
