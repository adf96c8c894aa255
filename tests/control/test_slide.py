"""The slide target (rows.slide_target) and the lag distance in the braking bound
(rows.lag_distance), against hand numbers, a brute-force projection and the stalled drone they fix."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from showctl.control import LPController, rows
from showctl.control.build import build_batch
from showctl.control.config import ControllerConfig
from showctl.control.inputs import ControlInputs, SharedStates
from showctl.records import Active

BIG = 100.0


def _box(n):
    return np.tile(np.eye(3), (n, 1, 1)), np.full((n, 3), -BIG), np.full((n, 3), BIG)


def _slide(x0, a, b, owner=None):
    x0 = np.atleast_2d(np.asarray(x0, float))
    a = np.atleast_2d(np.asarray(a, float))
    owner = np.zeros(a.shape[0], np.int64) if owner is None else np.asarray(owner)
    return rows.slide_target(x0, owner, a, np.asarray(b, float), *_box(x0.shape[0]))


def test_slides_onto_one_plane():
    # v_y ≤ 0 ahead: (0, 2, 0) → (0, 0, 0); a tilted plane 0.6 v_x + 0.8 v_y ≤ 0: residual 1.6,
    # x = x0 − 1.6 (0.6, 0.8, 0) = (−0.96, 0.72, 0)
    x, moved = _slide([0, 2, 0], [[0, -1, 0]], [0.0])
    np.testing.assert_allclose(x, [[0, 0, 0]], atol=1e-9)
    assert moved[0]
    x, _ = _slide([0, 2, 0], [[-0.6, -0.8, 0]], [0.0])
    np.testing.assert_allclose(x, [[-0.96, 0.72, 0]], atol=1e-9)
    # the row's scale does not matter (avoidance rows carry their weight w/ω)
    x, _ = _slide([0, 2, 0], [[-0.06, -0.08, 0]], [0.0])
    np.testing.assert_allclose(x, [[-0.96, 0.72, 0]], atol=1e-9)


def test_corner_of_two_planes_and_untouched_when_satisfied():
    x, _ = _slide([1, 1, 0.5], [[-1, 0, 0], [0, -1, 0]], [0.0, 0.0])
    np.testing.assert_allclose(x, [[0, 0, 0.5]], atol=1e-9)
    x, moved = _slide([-1, -1, 0], [[-1, 0, 0], [0, -1, 0]], [0.0, 0.0])
    np.testing.assert_allclose(x, [[-1, -1, 0]])
    assert not moved[0]


def test_target_stays_in_the_box():
    x0 = np.array([[0.0, 1.0, 0.0]])
    lo, hi = np.array([[-0.5, -0.5, -0.5]]), np.array([[0.5, 1.0, 0.5]])
    x, _ = rows.slide_target(x0, np.array([0]), np.array([[-0.6, -0.8, 0]]), np.array([0.0]), np.eye(3)[None], lo, hi)
    # the projection (−0.48, 0.36, 0) is inside; the plane further out would be clipped
    np.testing.assert_allclose(x, [[-0.48, 0.36, 0]], atol=1e-9)
    x, _ = rows.slide_target(x0 * 5, np.array([0]), np.array([[-0.8, -0.6, 0]]), np.array([0.0]), np.eye(3)[None],
                             lo * 1, hi * 5)
    assert np.all(x >= lo - 1e-12) and np.all(x <= hi * 5 + 1e-12)


def _brute_force(x0, a, b):
    """Nearest point of {a_k·v ≥ b_k} by trying every active subset (≤ 3 rows)."""
    best, best_d = None, np.inf
    a_u = a / np.linalg.norm(a, axis=1)[:, None]
    b_u = b / np.linalg.norm(a, axis=1)
    for k in range(0, min(3, len(b)) + 1):
        for act in itertools.combinations(range(len(b)), k):
            if k == 0:
                x = x0
            else:
                A = a_u[list(act)]
                lam = np.linalg.solve(A @ A.T, b_u[list(act)] - A @ x0)
                x = x0 + A.T @ lam
            if np.all(a_u @ x >= b_u - 1e-9):
                d = np.linalg.norm(x - x0)
                if d < best_d:
                    best, best_d = x, d
    return best


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=6, max_size=6), st.lists(st.floats(-2, 2), min_size=2, max_size=2))
def test_two_rows_give_the_euclidean_projection(x0, a, b):
    x0 = np.array(x0)
    a = np.array(a).reshape(2, 3)
    assume(np.all(np.linalg.norm(a, axis=1) > 0.2))
    a_u = a / np.linalg.norm(a, axis=1)[:, None]
    assume(np.linalg.norm(np.cross(a_u[0], a_u[1])) > 0.1)  # not (nearly) parallel
    b = np.array(b)
    x, _ = _slide(x0, a, b)
    np.testing.assert_allclose(x[0], _brute_force(x0, a, b), atol=1e-6)


def test_many_drones_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(3)
    n = 40
    counts = rng.integers(0, 6, n)
    owner = np.repeat(np.arange(n), counts)
    a = rng.normal(size=(owner.size, 3))
    b = rng.normal(size=owner.size)
    x0 = rng.normal(size=(n, 3)) * 2
    x, moved = rows.slide_target(x0, owner, a, b, *_box(n))
    for k in range(n):
        sel = owner == k
        if not sel.any():
            np.testing.assert_array_equal(x[k], x0[k])
            continue
        xk, mk = rows.slide_target(x0[k:k + 1], np.zeros(sel.sum(), np.int64), a[sel], b[sel], *_box(1))
        np.testing.assert_allclose(x[k], xk[0], atol=1e-12)
        assert moved[k] == mk[0]


def test_a_drone_blocked_almost_straight_ahead_slides_round_the_peer():
    # A settled peer 1.16 m ahead, 10° to the right of the goal: its rows leave only velocities
    # along its tangent, (−0.985, 0.17) per m/s. L1 tracking pays the sideways 0.985 in full for the
    # forward 0.17 and stands still; the slide's target is ORCA's choice. (The right-hand rule off,
    # to see the slide alone.)
    pos = np.array([[0.0, 0.0, 2.0], [0.2, 1.15, 2.0]])
    goal = pos.copy()
    goal[0, :2] = (0.0, 2.5)
    zeros = np.zeros((2, 3))
    shared = SharedStates(np.arange(2), pos, np.zeros(2), velocities_mps=zeros, intents_mps=zeros)
    pose = np.column_stack([pos, np.zeros(2)])
    inp = ControlInputs(0.0, np.arange(2), pose, np.zeros((2, 4)), np.zeros(2), np.column_stack([goal, np.zeros(2)]),
                        np.zeros((2, 4)), shared)
    cfg = ControllerConfig(d_safe_m=1.0, a_max_mps2=(1.0, 1.0, 1.0), fence=None,
                           sidestep_gain=0.0, avoidance_sidestep_gain=0.0)
    stuck = LPController(cfg.model_copy(update={"slide": False}), "highs").step(inp).velocity[0, :2]
    r = LPController(cfg, "highs").step(inp)
    free = r.velocity[0, :2]
    assert np.linalg.norm(stuck) < 0.01
    assert free[1] > 0.02 and free[0] < -0.1  # along the tangent, on the side away from the peer
    # only the target moved: the slid velocity keeps to the avoidance rows
    b = r.batch
    s0, s1 = b.soft_offsets[0], b.soft_offsets[1]
    av = b.soft_kind[s0:s1] == int(Active.AVOID)
    assert av.any()
    assert np.all(b.soft_a[s0:s1][av] @ r.velocity[0, :3] >= b.soft_b[s0:s1][av] - 1e-9)


def test_lag_distance_hand_numbers():
    # drone flying at 2 m/s towards a peer that comes at 0.5 m/s: closing 2.5 m/s, T 0.48 s → 1.2 m
    n = np.array([[1.0, 0, 0], [1.0, 0, 0]])  # peer → drone
    own = np.array([[-2.0, 0, 0], [1.0, 0, 0]])
    peer = np.array([[0.5, 0, 0], [0.0, 0, 0]])
    np.testing.assert_allclose(rows.lag_distance(n, own, peer, np.array([0.48, 0.48])), [1.2, 0.0])
    # the lag along a normal (0.6, 0, 0.8): 0.48·0.36 + 0.3·0.64
    assert rows.response_lag(np.array([[0.6, 0, 0.8]]), 0.48, 0.3)[0] == pytest.approx(0.3648)


@pytest.mark.parametrize("lag", [False, True])
def test_braking_bound_counts_the_lag(lag):
    # drone at the origin flying +x at 2 m/s, peer hovering 3 m ahead, d_safe 1, a_max 1:
    # v_next = sqrt(2 (3 − 1 − T·2)) − 1·Δt with T = 1/K_a + attitude lag, or the paper's sqrt(2·2)
    cfg = ControllerConfig(d_safe_m=1.0, a_max_mps2=(1.0, 1.0, 1.0), fence=None, avoidance="none",
                           lag_in_bound=lag, prune_redundant=False, sidestep_gain=0.0)
    pos = np.array([[0.0, 0, 2], [3.0, 0, 2]])
    vel = np.array([[2.0, 0, 0, 0], [0, 0, 0, 0]])
    shared = SharedStates(np.arange(2), pos, np.zeros(2), velocities_mps=vel[:, :3], intents_mps=vel[:, :3])
    pose = np.column_stack([pos, np.zeros(2)])
    inp = ControlInputs(0.0, np.arange(2), pose, vel, np.zeros(2), pose, vel, shared)
    batch, _, _ = build_batch(inp, cfg)
    s0, s1 = batch.soft_offsets[0], batch.soft_offsets[1]
    peer = batch.soft_kind[s0:s1] == int(Active.PEER)
    T = 1.0 / cfg.profile.ka_accel_per_s + cfg.profile.attitude_lag_s
    gap = 2.0 - (T * 2.0 if lag else 0.0)
    v_next = math.sqrt(2.0 * gap) - cfg.dt_s
    # relative model: −(v − v_j)·n̂ ≤ v_next with the hovering peer's v_j = 0, n̂ = −x̂
    np.testing.assert_allclose(batch.soft_a[s0:s1][peer], [[-1.0, 0, 0]])
    assert batch.soft_b[s0:s1][peer][0] == pytest.approx(-v_next)


@pytest.mark.parametrize("lag", [False, True])
def test_fence_braking_bound_counts_the_lag(lag):
    # flying −x at 2 m/s, 3 m inside the fence's x_min plane: v_next = sqrt(2 (3 − T·2)) − Δt
    from showctl.stage import Geofence

    cfg = ControllerConfig(d_safe_m=1.0, a_max_mps2=(1.0, 1.0, 1.0), avoidance="none", lag_in_bound=lag,
                           prune_redundant=False, sidestep_gain=0.0,
                           fence=Geofence(min_m=(-3.0, -10.0, 0.0), max_m=(10.0, 10.0, 10.0)))
    pose = np.array([[0.0, 0, 5, 0]])
    vel = np.array([[-2.0, 0, 0, 0]])
    shared = SharedStates(np.array([0]), pose[:, :3], np.zeros(1))
    inp = ControlInputs(0.0, np.array([0]), pose, vel, np.zeros(1), pose, vel, shared)
    batch, _, _ = build_batch(inp, cfg)
    fence = (batch.soft_kind == int(Active.FENCE)) & np.isclose(batch.soft_a[:, 0], 1.0)
    T = 1.0 / cfg.profile.ka_accel_per_s + cfg.profile.attitude_lag_s
    v_next = math.sqrt(2.0 * (3.0 - (T * 2.0 if lag else 0.0))) - cfg.dt_s
    assert fence.sum() == 1
    assert batch.soft_b[fence][0] == pytest.approx(-v_next)


def test_safe_distance_sidestep_passes_a_settled_peer_on_the_side_the_target_leans_to():
    # 100-drone swap, seed 2, t = 30 s: a drone outside the goal ring must pass a settled peer that
    # stands 1.15 m ahead and to its right (its goal lies beyond, leaning left); another settled
    # peer stands on its right. "Always right" on the safe-distance rows pushed it into that one.
    pos = np.array([[0.0, 0, 2], [-0.59, -0.98, 2], [-1.13, 0.24, 2]])
    n = pos.shape[0]
    goal = pos.copy()
    goal[0, :2] = (-0.08, -2.08)
    zeros = np.zeros((n, 3))
    shared = SharedStates(np.arange(n), pos, np.zeros(n), velocities_mps=zeros, intents_mps=zeros)
    pose = np.column_stack([pos, np.zeros(n)])
    inp = ControlInputs(0.0, np.arange(n), pose, np.zeros((n, 4)), np.zeros(n), np.column_stack([goal, np.zeros(n)]),
                        np.zeros((n, 4)), shared)
    cfg = ControllerConfig(d_safe_m=1.0, a_max_mps2=(1.0, 1.0, 1.0), fence=None, avoidance="none", slide=False)
    side, _, _ = build_batch(inp, cfg)
    plain, _, _ = build_batch(inp, cfg.model_copy(update={"sidestep_gain": 0.0}))
    # facing the peer at (−0.51, −0.86), its left is (0.86, −0.51): +x, away from the other peer
    assert side.v_pid[0, 0] > plain.v_pid[0, 0] + 0.1
    r = LPController(cfg.model_copy(update={"slide": True}), "highs").step(inp)
    assert r.velocity[0, 0] > 0.1 and r.velocity[0, 1] < -0.05  # round the peer towards the goal
