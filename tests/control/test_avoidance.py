"""ORCA half-spaces (rows.orca_planes) against hand numbers and the velocity obstacle's geometry,
and the avoidance rows the builder makes from them."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showctl.control import rows
from showctl.control.build import build_batch
from showctl.control.config import ControllerConfig
from showctl.control.inputs import ControlInputs, SharedStates
from showctl.records import Active

TAU = 2.0


def test_head_on_on_the_cut_off_sphere():
    # peer 5 m ahead on +x, closing at 2 m/s: the gap of 4 m closes in exactly τ = 2 s, so x₀ lies
    # on the cut-off sphere (centre P/τ = (2.5, 0, 0), radius R/τ = 0.5): depth 0, normal −x̂
    n, u, depth = rows.orca_planes(np.array([[5.0, 0, 0]]), np.array([[2.0, 0, 0]]), 1.0, TAU)
    np.testing.assert_allclose(depth, [0.0], atol=1e-12)
    np.testing.assert_allclose(n, [[-1.0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(u, [[0.0, 0, 0]], atol=1e-12)


def test_head_on_inside_the_cone_goes_right():
    # closing at 3 m/s: beyond the cap (w = x₀ − P/τ = (0.5, 0, 0) points away from the origin),
    # so the nearest boundary is the cone's leg; sin α = R/|P| = 0.2, on the axis the distance to
    # the leg is s·sin α = 0.6 m/s, and the side is the drone's right, P̂ × ẑ = −ŷ
    n, u, depth = rows.orca_planes(np.array([[5.0, 0, 0]]), np.array([[3.0, 0, 0]]), 1.0, TAU)
    cos_a = math.sqrt(1 - 0.04)
    np.testing.assert_allclose(depth, [0.6])
    np.testing.assert_allclose(n, [[-0.2, -cos_a, 0.0]])
    np.testing.assert_allclose(u, 0.6 * n)


def test_peer_sees_the_same_pair_change():
    # the reciprocal pair: j sees −P and −x₀; its normal and u are the negatives of i's, so with
    # half each the relative velocity changes by exactly u
    p = np.array([[4.0, 1.0, 0.3]])
    x = np.array([[1.5, 0.2, 0.0]])
    n_i, u_i, d_i = rows.orca_planes(p, x, 1.0, TAU)
    n_j, u_j, d_j = rows.orca_planes(-p, -x, 1.0, TAU)
    np.testing.assert_allclose(n_j, -n_i)
    np.testing.assert_allclose(u_j, -u_i)
    np.testing.assert_allclose(d_j, d_i)
    # and exactly head-on too (the tie broken to each one's right is the same side of the pair)
    n_i, u_i, _ = rows.orca_planes(np.array([[5.0, 0, 0]]), np.array([[3.0, 0, 0]]), 1.0, TAU)
    n_j, u_j, _ = rows.orca_planes(np.array([[-5.0, 0, 0]]), np.array([[-3.0, 0, 0]]), 1.0, TAU)
    np.testing.assert_allclose(u_j, -u_i)


def test_moving_apart_is_outside_with_margin():
    n, u, depth = rows.orca_planes(np.array([[3.0, 0, 0]]), np.array([[-1.0, 0, 0]]), 1.0, TAU)
    assert depth[0] < 0
    # nearest boundary point is on the cap: centre (1.5, 0, 0), radius 0.5 → |x₀ − c| − R/τ = 2.0
    assert depth[0] == pytest.approx(-2.0)


def _min_distance_within(p, x, tau):
    """min over t ∈ [0, τ] of |P − x t| (the closest approach with relative velocity x)."""
    xx = x @ x
    t = 0.0 if xx < 1e-15 else float(np.clip((p @ x) / xx, 0.0, tau))
    return float(np.linalg.norm(p - x * t))


vec = st.tuples(*[st.floats(-6, 6, allow_nan=False) for _ in range(3)])


@settings(max_examples=300, deadline=None)
@given(vec, vec, st.floats(0.5, 1.5), st.floats(0.5, 4.0))
def test_u_lands_on_the_boundary_of_the_velocity_obstacle(p, x, radius, tau):
    p, x = np.array(p), np.array(x)
    if np.linalg.norm(p) < radius + 0.05:
        return  # overlap: no cone (the safe-distance rows act)
    n, u, depth = rows.orca_planes(p[None], x[None], radius, tau)
    y = x + u[0]
    # x₀ + u is on ∂VO^τ: its closest approach within τ is exactly R
    assert _min_distance_within(p, y, tau) == pytest.approx(radius, abs=1e-6)
    # the sign of depth says whether x₀ itself collides within τ
    inside = _min_distance_within(p, x, tau) < radius
    if abs(depth[0]) > 1e-6:
        assert inside == (depth[0] > 0)
    # and the outward normal points out: a step along it leaves the obstacle
    assert _min_distance_within(p, y + 1e-3 * n[0], tau) >= radius - 1e-9
    assert np.linalg.norm(n[0]) == pytest.approx(1.0)


def _two_drones_head_on(config):
    # i at the origin flying +x at 1.5 m/s, j 5 m ahead flying −x at 1.5 m/s, both sharing
    pos = np.array([[0.0, 0, 2], [5.0, 0, 2]])
    vel = np.array([[1.5, 0, 0], [-1.5, 0, 0]])
    shared = SharedStates(np.array([0, 1]), pos, np.zeros(2), velocities_mps=vel, intents_mps=vel)
    pose = np.column_stack([pos, np.zeros(2)])
    v4 = np.column_stack([vel, np.zeros(2)])
    return ControlInputs(0.0, np.array([0, 1]), pose, v4, np.zeros(2), pose + np.column_stack([vel, np.zeros(2)]),
                         v4, shared)


def test_builder_makes_weighted_reciprocal_rows():
    cfg = ControllerConfig(d_safe_m=1.0, avoidance="orca", avoidance_horizon_s=TAU, avoidance_weight=5.0,
                           avoidance_margin_m=0.0, sidestep_gain=0.0, fence=None, prune_redundant=False)
    batch, _, _ = build_batch(_two_drones_head_on(cfg), cfg)
    owner = np.repeat(np.arange(2), np.diff(batch.soft_offsets))
    av = batch.soft_kind == int(Active.AVOID)
    assert av.sum() == 2
    n, u, depth = rows.orca_planes(np.array([[5.0, 0, 0]]), np.array([[3.0, 0, 0]]), 1.0, TAU)
    scale = 5.0 / cfg.omega
    a0 = batch.soft_a[av & (owner == 0)][0]
    b0 = batch.soft_b[av & (owner == 0)][0]
    np.testing.assert_allclose(a0, scale * n[0])
    # half of u each: n̂·(v_i + u/2)
    assert b0 == pytest.approx(scale * n[0] @ (np.array([1.5, 0, 0]) + 0.5 * u[0]))
    # drone 1's row is the mirror image
    a1 = batch.soft_a[av & (owner == 1)][0]
    np.testing.assert_allclose(a1, -a0)


def test_avoidance_off_adds_no_rows():
    cfg = ControllerConfig(d_safe_m=1.0, avoidance="none", fence=None, prune_redundant=False)
    batch, _, _ = build_batch(_two_drones_head_on(cfg), cfg)
    assert not np.any(batch.soft_kind == int(Active.AVOID))


def test_overlapping_pair_only_stops_closing():
    # 0.9 m apart (R 1 m) closing at 0.4 m/s: n̂ = −P̂; u cancels the closing speed and opens 0.1 m/s
    n, u, depth = rows.orca_planes(np.array([[0.9, 0, 0]]), np.array([[0.4, 0.1, 0]]), 1.0, TAU)
    np.testing.assert_allclose(n, [[-1.0, 0, 0]])
    assert depth[0] == pytest.approx(0.5)
    np.testing.assert_allclose(np.array([0.4, 0.1, 0]) + u[0], [-0.1, 0.1, 0.0])


def test_overlapping_pair_already_opening_is_left_alone():
    # 0.9 m apart (R 1 m) opening at 0.3 m/s: the boundary is opening at (R − d)/1 s = 0.1 m/s, so
    # depth −0.2 (the row holds at the present velocity). It used to ask 0.1 on top of the 0.3,
    # tick after tick, and a formation held inside R drifted apart.
    n, u, depth = rows.orca_planes(np.array([[0.9, 0, 0]]), np.array([[-0.3, 0, 0]]), 1.0, TAU)
    assert depth[0] == pytest.approx(-0.2)
    np.testing.assert_allclose(np.array([-0.3, 0, 0]) + u[0], [-0.1, 0, 0])


def test_pair_inside_the_radius_is_not_sidestepped():
    # a formation at d_safe spacing, hovering, inside the avoidance radius (d_safe + margin): the
    # rows ask it to open up to the radius, but no sidestep moves the target (it made such pairs
    # orbit each other)
    cfg = ControllerConfig(d_safe_m=1.0, avoidance="orca", fence=None, prune_redundant=False)
    pos = np.array([[0.0, 0, 2], [1.0, 0, 2]])
    shared = SharedStates(np.array([0, 1]), pos, np.zeros(2), velocities_mps=np.zeros((2, 3)),
                          intents_mps=np.zeros((2, 3)))
    pose = np.column_stack([pos, np.zeros(2)])
    inp = ControlInputs(0.0, np.array([0, 1]), pose, np.zeros((2, 4)), np.zeros(2), pose, np.zeros((2, 4)), shared)
    batch, _, _ = build_batch(inp, cfg)
    av = batch.soft_kind == int(Active.AVOID)
    assert av.sum() == 2
    owner = np.repeat(np.arange(2), np.diff(batch.soft_offsets))
    np.testing.assert_allclose(batch.soft_a[av & (owner == 0)][0] / np.linalg.norm(batch.soft_a[av & (owner == 0)][0]),
                               [-1.0, 0, 0])
    # no sideways move: the target only slides onto the rows, opening the pair along x at half of
    # (R − d)/1 s each (ρ = ½)
    plain, _, _ = build_batch(inp, cfg.model_copy(update={"avoidance": "none"}))
    np.testing.assert_allclose(batch.v_pid[:, 1:], plain.v_pid[:, 1:])
    np.testing.assert_allclose(batch.v_pid[:, 0], [-0.075, 0.075], atol=1e-9)
    # without the slide the target is what it is without avoidance (the safe-distance rows' own sidestep)
    no_slide = cfg.model_copy(update={"slide": False})
    batch, _, _ = build_batch(inp, no_slide)
    plain, _, _ = build_batch(inp, no_slide.model_copy(update={"avoidance": "none"}))
    np.testing.assert_allclose(batch.v_pid, plain.v_pid)


@pytest.mark.parametrize("n", [30, 300])  # dense distances, then the k-d tree
def test_nearest_pairs_are_the_k_nearest_others(n):
    from showctl.control.build import _nearest_pairs

    rng = np.random.default_rng(n)
    pos = rng.uniform(-10, 10, size=(n, 3))
    shared = SharedStates(np.arange(n), pos, np.zeros(n))
    own = np.array([0, 5, n - 1])
    i, j = _nearest_pairs(pos[own], own, shared, 4)
    for k, me in enumerate(own):
        d = np.linalg.norm(pos - pos[me], axis=1)
        d[me] = np.inf
        assert set(j[i == k].tolist()) == set(np.argsort(d)[:4].tolist())
