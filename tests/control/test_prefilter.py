"""The peer prefilter of build_batch drops only rows exact pruning drops: the LPs are the same."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import showctl.control.build as build
from showctl.bench.lp import BENCH_CONFIG, batch_of, random_lp_inputs
from showctl.control import ControlInputs, ControllerConfig, SharedStates
from showctl.control.build import build_batch
from showctl.platform.profile import PROFILES

@pytest.fixture(autouse=True, scope="module")
def _prefilter_every_build():
    """The prefilter is skipped below PREFILTER_MIN_ROWS candidate pairs; here it runs always."""
    old = build.PREFILTER_MIN_ROWS
    build.PREFILTER_MIN_ROWS = 0
    yield
    build.PREFILTER_MIN_ROWS = old


FIELDS = ("soft_a", "soft_b", "soft_kind", "soft_ref", "soft_offsets", "n_candidates", "v_pid", "lo", "hi",
          "box_rot", "speed_cap", "speed_searched")


def _both(inputs, config, speed=None):
    try:
        build.PREFILTER = False
        ref, _, _ = build_batch(inputs, config, speed)
    finally:
        build.PREFILTER = True
    fast, _, _ = build_batch(inputs, config, speed)
    return ref, fast


def _assert_same(ref, fast):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)


def _inputs(rng, n, spread, shares, margins, stale):
    pos = rng.uniform(-spread, spread, size=(n, 3)) + np.array([0, 0, 5.0])
    pose = np.column_stack([pos, rng.uniform(-np.pi, np.pi, size=n)])
    vel = np.column_stack([rng.uniform(-4, 4, size=(n, 3)), rng.uniform(-1, 1, size=n)])
    dpose = pose + np.column_stack([rng.uniform(-2, 2, size=(n, 3)), rng.uniform(-3, 3, size=n)])
    dvel = np.column_stack([rng.uniform(-2, 2, size=(n, 3)), rng.uniform(-0.5, 0.5, size=n)])
    stamps = np.where(rng.uniform(size=n) < stale, -10.0, 0.0)
    v_sh = vel[:, :3] + rng.normal(0, 0.5, size=(n, 3)) if shares else None
    intents = (vel[:, :3] + rng.normal(0, 1.0, size=(n, 3))) if shares and rng.uniform() < 0.5 else None
    if intents is not None and n > 2:
        intents[0] = np.nan  # a non-finite intent keeps the static bound
    margin = rng.uniform(0, 0.5, size=n) if margins else None
    shared = SharedStates(np.arange(n), pos, stamps, v_sh, margin, intents)
    return ControlInputs(0.0, np.arange(n), pose, vel, np.zeros(n), dpose, dvel, shared)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 60), spread=st.floats(0.3, 30.0),
       model=st.sampled_from(["velocity", "position"]), peer_model=st.sampled_from(["static", "relative"]),
       shares=st.booleans(), margins=st.booleans(), stale=st.floats(0, 1),
       reaction=st.sampled_from([0.0, 0.3]), avoidance=st.sampled_from(["none", "orca"]),
       velocity_platform=st.booleans(), guess=st.booleans())
def test_prefilter_keeps_the_lp(seed, n, spread, model, peer_model, shares, margins, stale, reaction, avoidance,
                                velocity_platform, guess):
    rng = np.random.default_rng(seed)
    inp = _inputs(rng, n, spread, shares, margins, stale)
    update = {"safety_model": model, "peer_model": peer_model, "reaction_time_s": reaction, "avoidance": avoidance}
    if velocity_platform:
        update["profile"] = PROFILES["generic_velocity"]
    cfg = ControllerConfig(d_safe_m=1.2).model_copy(update=update)
    speed = rng.uniform(0.1, 5.0, size=n) if guess else None
    ref, fast = _both(inp, cfg, speed)
    _assert_same(ref, fast)


@pytest.mark.parametrize("size", [5, 50, 500, 5000])
def test_prefilter_keeps_the_bench_lps(size):
    rng = np.random.default_rng(size)
    inp = batch_of([random_lp_inputs(size, rng) for _ in range(4)])
    cfg = BENCH_CONFIG.model_copy(update={"prune_redundant": True})
    ref, fast = _both(inp, cfg)
    _assert_same(ref, fast)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), model=st.sampled_from(["velocity", "position"]),
       reaction=st.sampled_from([0.0, 0.5]))
def test_every_dropped_row_is_one_min_over_box_drops(seed, model, reaction):
    """Row by row: the prefilter's verdict against the exact test on the built row."""
    rng = np.random.default_rng(seed)
    inp = batch_of([random_lp_inputs(int(rng.integers(5, 400)), rng) for _ in range(3)])
    cfg = BENCH_CONFIG.model_copy(update={"prune_redundant": True, "safety_model": model, "reaction_time_s": reaction})
    try:
        build.PREFILTER = False
        cfg_all = cfg.model_copy(update={"prune_redundant": False})
        full, _, _ = build_batch(inp, cfg_all)  # every row, unpruned
    finally:
        build.PREFILTER = True
    fast, _, _ = build_batch(inp, cfg)
    owner = np.repeat(np.arange(full.n), np.diff(full.soft_offsets))
    from showctl.control import rows
    exact_keep = rows.min_over_box(full.soft_a, full.box_rot[owner, 0, 0], full.box_rot[owner, 0, 1],
                                   full.lo[owner, :3], full.hi[owner, :3]) < full.soft_b
    kept = set(zip(np.repeat(np.arange(fast.n), np.diff(fast.soft_offsets)).tolist(), fast.soft_ref.tolist()))
    exact = set(zip(owner[exact_keep].tolist(), full.soft_ref[exact_keep].tolist()))
    assert kept == exact


@pytest.mark.parametrize("peer_model", ["static", "relative"])
def test_prefilter_keeps_the_lp_with_the_kd_tree_search(peer_model):
    rng = np.random.default_rng(7)
    inp = _inputs(rng, 260, 12.0, True, True, 0.2)  # 260² pairs: above DENSE_PAIR_LIMIT
    cfg = ControllerConfig(d_safe_m=1.2, peer_model=peer_model)
    for speed in (None, rng.uniform(0.1, 5.0, size=260)):
        ref, fast = _both(inp, cfg, speed)
        _assert_same(ref, fast)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 60), spread=st.floats(0.3, 20.0),
       avoidance=st.sampled_from(["none", "orca"]), shares=st.booleans(), stale=st.floats(0, 1),
       model=st.sampled_from(["velocity", "position"]))
def test_sidestep_from_the_throttling_rows_alone_is_the_same(seed, n, spread, avoidance, shares, stale, model):
    rng = np.random.default_rng(seed)
    inp = _inputs(rng, n, spread, shares, False, stale)
    cfg = ControllerConfig(d_safe_m=1.2, avoidance=avoidance, safety_model=model)
    try:
        build.SIDESTEP_LIVE_ROWS_ONLY = False
        ref, _, _ = build_batch(inp, cfg)
    finally:
        build.SIDESTEP_LIVE_ROWS_ONLY = True
    fast, _, _ = build_batch(inp, cfg)
    _assert_same(ref, fast)
