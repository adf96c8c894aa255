"""bench lp's batches of independent LPs are the one-at-a-time LPs, row for row."""

import numpy as np
import pytest

from showctl.bench.lp import BENCH_CONFIG, batch_of, random_lp_inputs
from showctl.control.backends import get_backend
from showctl.control.build import build_batch


@pytest.mark.parametrize("prune", [False, True])
@pytest.mark.parametrize("size", [5, 300])
def test_batched_lps_equal_the_single_lps_row_for_row(prune, size):
    cfg = BENCH_CONFIG.model_copy(update={"prune_redundant": prune})
    rng = np.random.default_rng(size)
    lps = [random_lp_inputs(size, rng) for _ in range(7)]
    inputs = batch_of(lps)
    batch, finite, fresh = build_batch(inputs, cfg)
    assert finite.all() and fresh.all()
    for k, lp in enumerate(lps):
        one, _, _ = build_batch(lp, cfg)
        a, b = batch.problem(k), one.problem(0)
        np.testing.assert_array_equal(a.v_pid, b.v_pid)
        np.testing.assert_array_equal(a.lo, b.lo)
        np.testing.assert_array_equal(a.hi, b.hi)
        np.testing.assert_array_equal(a.box_rot, b.box_rot)
        np.testing.assert_array_equal(a.soft_a, b.soft_a)
        np.testing.assert_array_equal(a.soft_b, b.soft_b)
        np.testing.assert_array_equal(a.soft_kind, b.soft_kind)
        # peers keep their order; ids are renumbered per LP
        np.testing.assert_array_equal(a.soft_ref - inputs.ids[k], b.soft_ref)
        if not prune:
            assert a.n_soft == size


def test_translation_does_not_change_an_lp_without_a_fence():
    # the other honest way to batch: move an LP and its peers far away; nothing but rounding changes
    rng = np.random.default_rng(4)
    lp = random_lp_inputs(40, rng)
    shift = np.array([1000.0, -2000.0, 0.0])
    moved = random_lp_inputs(40, np.random.default_rng(4))
    object.__setattr__(moved, "pose", moved.pose + np.r_[shift, 0.0])
    object.__setattr__(moved, "desired_pose", moved.desired_pose + np.r_[shift, 0.0])
    object.__setattr__(moved.shared, "positions_m", moved.shared.positions_m + shift)
    a, _, _ = build_batch(lp, BENCH_CONFIG)
    b, _, _ = build_batch(moved, BENCH_CONFIG)
    np.testing.assert_allclose(a.soft_a, b.soft_a, atol=1e-9)
    np.testing.assert_allclose(a.soft_b, b.soft_b, atol=1e-9)
    np.testing.assert_allclose(a.v_pid, b.v_pid, atol=1e-9)


@pytest.mark.parametrize("prune", [False, True])
def test_batched_vertex_reaches_highs_on_the_bench_lps(prune):
    cfg = BENCH_CONFIG.model_copy(update={"prune_redundant": prune})
    rng = np.random.default_rng(11)
    lps = [random_lp_inputs(n, rng) for n in (5, 5, 50, 50, 500, 0, 1)]
    batch, _, _ = build_batch(batch_of(lps), cfg)
    sol = get_backend("vertex").solve_batch(batch)
    highs = get_backend("highs")
    assert sol.ok.all()
    for k in range(len(lps)):
        p = batch.problem(k)
        ref = highs.solve(p)
        assert p.hard_violation(sol.v[k]) <= 1e-6
        assert p.objective(sol.v[k]) == pytest.approx(p.objective(ref.v), abs=1e-5, rel=1e-7)
