"""The vertex backend's fast paths against general LP solvers (exactness, not speed)."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from showctl.control import ControllerConfig, LPController
from showctl.control.backends.vertex import VertexBackend, solve_ragged, triple_table
from showctl.control.build import build_batch
from showctl.records import LPStatus
from showctl.stage import Geofence

from .conftest import batch_inputs

FEAS_TOL = 1e-6
OBJ_TOL = 1e-5
CFG = ControllerConfig(d_safe_m=1.5, fence=Geofence(min_m=(-8, -8, 0.5), max_m=(8, 8, 9)))
_highs = LPController(CFG, "highs")


def _reference_lp(p, rot, lo, hi, a, b, omega):
    """min Σ|v − p| + ω Σ max(0, b − a·v) s.t. lo ≤ rot v ≤ hi, for any rotation (scipy HiGHS)."""
    m = b.size
    # x = [v (3), t (3), eps (m)]
    c = np.concatenate([np.zeros(3), np.ones(3), np.full(m, omega)])
    rows, rhs = [], []
    eye = np.eye(3)
    for k in range(3):
        rows.append(np.concatenate([eye[k], -eye[k], np.zeros(m)]))  # v - t <= p
        rhs.append(p[k])
        rows.append(np.concatenate([-eye[k], -eye[k], np.zeros(m)]))  # -v - t <= -p
        rhs.append(-p[k])
        rows.append(np.concatenate([rot[k], np.zeros(3 + m)]))  # rot v <= hi
        rhs.append(hi[k])
        rows.append(np.concatenate([-rot[k], np.zeros(3 + m)]))  # -rot v <= -lo
        rhs.append(-lo[k])
    for j in range(m):
        e = np.zeros(m)
        e[j] = -1.0
        rows.append(np.concatenate([-a[j], np.zeros(3), e]))  # -(a v + eps) <= -b
        rhs.append(-b[j])
    bounds = [(None, None)] * 3 + [(0, None)] * (3 + m)
    res = linprog(c, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds, method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    assert res.status == 0
    return res.fun


def _objective(v, p, a, b, omega):
    return np.abs(v - p).sum() + omega * np.maximum(0.0, b - a @ v).sum()


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), g=st.integers(1, 6), yaw_only=st.booleans(), no_rows=st.booleans(),
       split=st.booleans())
def test_ragged_enumeration_matches_a_general_lp_for_any_rotation(seed, g, yaw_only, no_rows, split):
    import showctl.control.backends.vertex as vx

    saved = vx.SPLIT_MIN_CANDIDATES
    vx.SPLIT_MIN_CANDIDATES = 0 if split else 10**12  # both ways of enumerating yaw-only boxes
    try:
        _ragged_case(seed, g, yaw_only, no_rows)
    finally:
        vx.SPLIT_MIN_CANDIDATES = saved


def _ragged_case(seed, g, yaw_only, no_rows):
    # drones with different numbers of rows in one call; general rotations use the full triple set;
    # drones without rows and a yaw-only box take the planar path; some boxes are pinned (gate)
    rng = np.random.default_rng(seed)
    counts = np.zeros(g, dtype=np.int64) if no_rows else rng.integers(0, 7, size=g)
    p = rng.uniform(-3, 3, size=(g, 3))
    if yaw_only:
        yaw = rng.uniform(-np.pi, np.pi, size=g)
        rot = np.zeros((g, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
        rot[:, 2, 2] = 1.0
    else:
        rot = np.stack([_random_rotation(rng) for _ in range(g)])
    lo = -rng.uniform(0.2, 3, size=(g, 3))
    hi = rng.uniform(0.2, 3, size=(g, 3))
    pinned = rng.uniform(size=g) < 0.2
    lo[pinned] = hi[pinned] = rng.uniform(-1, 1, size=(int(pinned.sum()), 3))
    a = rng.normal(size=(int(counts.sum()), 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.uniform(-2, 2, size=a.shape[0])  # some rows cannot be met inside the box: slack needed
    v, ok = solve_ragged(p, rot, lo, hi, a, b, counts, 1000.0)
    assert ok.all()
    start = np.concatenate([[0], np.cumsum(counts)])
    for i in range(g):
        ai, bi = a[start[i]:start[i + 1]], b[start[i]:start[i + 1]]
        bv = rot[i] @ v[i]
        assert np.all(bv >= lo[i] - 1e-9) and np.all(bv <= hi[i] + 1e-9)
        ref = _reference_lp(p[i], rot[i], lo[i], hi[i], ai, bi, 1000.0)
        assert abs(_objective(v[i], p[i], ai, bi, 1000.0) - ref) <= OBJ_TOL + 1e-7 * abs(ref)


def test_triple_tables_leave_out_only_dependent_triples():
    rng = np.random.default_rng(1)
    yaw = 0.7
    rot = np.array([[np.cos(yaw), np.sin(yaw), 0], [-np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
    m = 4
    normals = np.concatenate([np.eye(3), rot, rot, rng.normal(size=(m, 3))])
    from itertools import combinations

    kept = {tuple(t) for t in triple_table(m, True).T}
    for t in combinations(range(9 + m), 3):
        if t not in kept:
            assert abs(np.linalg.det(normals[list(t)])) < 1e-12
    assert len(kept) < len(list(combinations(range(9 + m), 3)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(6, 16), spread=st.floats(0.3, 3.0),
       rows=st.sampled_from([(0, 0), (1, 1), (2, 2), (3, 1)]), max_rows=st.sampled_from([3, 8, 32]))
def test_working_set_schedules_and_warm_hints_keep_the_optimum(seed, n, spread, rows, max_rows):
    # crowds need slack; any start/add schedule and any warm hint must reach HiGHS's objective
    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread)
    ref = _highs.step(inp)
    batch, _, _ = build_batch(inp, CFG)
    from dataclasses import replace

    batch = replace(batch, warm=rng.uniform(size=batch.soft_b.size) < 0.3)
    be = VertexBackend(max_rows=max_rows, start_rows=rows[0], add_rows=rows[1])
    sol = be.solve_batch(batch)
    assert sol.ok.all()
    for i in range(n):
        p = batch.problem(i)
        assert p.hard_violation(sol.v[i]) <= FEAS_TOL
        assert abs(p.objective(sol.v[i]) - ref.objective[i]) <= OBJ_TOL + 1e-7 * abs(ref.objective[i])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(4, 12), spread=st.floats(0.5, 4.0))
def test_warm_started_controller_matches_highs_over_steps(seed, n, spread):
    # the controller's warm hints come from the previous step; three steps of moving drones
    rng = np.random.default_rng(seed)
    ctl = LPController(CFG, "vertex")
    inp = batch_inputs(rng, n, spread_m=spread)
    for _ in range(3):
        ref = _highs.step(inp)
        got = ctl.step(inp)
        assert np.all(got.status == LPStatus.OPTIMAL)
        np.testing.assert_allclose(got.objective, ref.objective, atol=OBJ_TOL, rtol=1e-7)
        inp.pose[:, :3] += 0.05 * rng.normal(size=(n, 3))
        inp.shared.positions_m[:] = inp.pose[:, :3]
        inp.velocity[:, :3] += 0.1 * rng.normal(size=(n, 3))


def test_subset_keeps_each_drones_rows():
    rng = np.random.default_rng(3)
    batch, _, _ = build_batch(batch_inputs(rng, 12, spread_m=2.0), CFG)
    idx = np.array([7, 0, 3, 11])
    sub = batch.subset(idx)
    for k, i in enumerate(idx):
        a, b = sub.problem(k), batch.problem(int(i))
        np.testing.assert_array_equal(a.soft_a, b.soft_a)
        np.testing.assert_array_equal(a.soft_ref, b.soft_ref)
        np.testing.assert_array_equal(a.v_pid, b.v_pid)
    assert batch.subset(np.zeros(0, np.int64)).n == 0


def test_redo_rebuilds_only_the_fast_drones_and_stays_exact():
    # crowded, fast drones: some optima are faster than the first peer search assumed; those
    # drones alone are rebuilt with the full search, and every objective is the full LP's
    full = LPController(CFG.model_copy(update={"prune_redundant": False}), "highs")
    ctl = LPController(CFG, "vertex")
    for seed in range(40):
        rng = np.random.default_rng(seed)
        inp = batch_inputs(rng, 10, spread_m=1.2)
        inp.velocity[:, :3] *= 0.05  # slow now, pushed hard by close peers: faster than guessed
        inp.desired_velocity[:, :3] *= 0.05
        inp.desired_pose[:, :3] = inp.pose[:, :3]
        ref = full.step(inp)
        got = ctl.step(inp)
        assert np.all(got.status == LPStatus.OPTIMAL)
        np.testing.assert_allclose(got.objective, ref.objective, atol=OBJ_TOL, rtol=1e-7)
        for i in range(inp.n):
            p = got.batch.problem(i)
            assert p.hard_violation(got.velocity[i]) <= FEAS_TOL
            # the returned batch holds each drone's solved LP: its objective there is the optimum
            assert abs(p.objective(got.velocity[i]) - ref.objective[i]) <= OBJ_TOL + 1e-7 * abs(ref.objective[i])
    assert ctl.redo_count > 0


def test_with_drones_replaces_rows_and_per_drone_fields():
    rng = np.random.default_rng(5)
    inp = batch_inputs(rng, 8, spread_m=2.0)
    a, _, _ = build_batch(inp, CFG)
    b, _, _ = build_batch(inp, CFG.model_copy(update={"d_safe_m": 2.5}))
    idx = np.array([1, 6])
    m = a.with_drones(idx, b.subset(idx))
    for i in range(8):
        want = b.problem(i) if i in idx else a.problem(i)
        got = m.problem(i)
        np.testing.assert_array_equal(got.soft_a, want.soft_a)
        np.testing.assert_array_equal(got.soft_b, want.soft_b)
        np.testing.assert_array_equal(got.soft_ref, want.soft_ref)
        np.testing.assert_array_equal(got.lo, want.lo)
