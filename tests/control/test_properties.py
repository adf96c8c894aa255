"""Properties of the LP over random finite inputs, and agreement of the backends."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from showctl.control import ControllerConfig, LPController
from showctl.control.backends import available_backends
from showctl.control.build import build_batch
from showctl.records import LPStatus
from showctl.stage import Geofence

from .conftest import batch_inputs

FEAS_TOL = 1e-6
# objectives may differ by ω × (the solvers' feasibility tolerance 1e-9) per row, plus rounding
OBJ_TOL = 1e-5

CONFIGS = {
    "velocity": ControllerConfig(d_safe_m=1.5, fence=Geofence(min_m=(-8, -8, 0.5), max_m=(8, 8, 9))),
    "position": ControllerConfig(d_safe_m=1.5, safety_model="position",
                                 fence=Geofence(min_m=(-8, -8, 0.5), max_m=(8, 8, 9))),
}

_controllers: dict = {}


def _ctl(model: str, backend: str, prune: bool = True) -> LPController:
    key = (model, backend, prune)
    if key not in _controllers:
        cfg = CONFIGS[model].model_copy(update={"prune_redundant": prune})
        _controllers[key] = LPController(cfg, backend)
    return _controllers[key]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 7), model=st.sampled_from(["velocity", "position"]),
       spread=st.floats(0.5, 8.0), stale=st.floats(0, 1))
def test_commands_finite_within_limits_and_hard_constraints_hold(seed, n, model, spread, stale):
    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread, stale_share=stale)
    r = _ctl(model, "highs").step(inp)
    prof = CONFIGS[model].profile
    assert np.isfinite(r.command).all()
    assert np.all(np.abs(r.command[:, :2]) <= prof.max_tilt_rad + 1e-9)
    assert np.all(r.command[:, 2] <= prof.max_climb_speed_mps + 1e-9)
    assert np.all(r.command[:, 2] >= -prof.max_descent_speed_mps - 1e-9)
    assert np.all(np.abs(r.command[:, 3]) <= prof.max_yaw_rate_radps + 1e-9)
    for i in range(n):
        assert r.status[i] == LPStatus.OPTIMAL  # the LP is always feasible for finite inputs
        p = r.batch.problem(i)
        assert p.hard_violation(r.velocity[i]) <= FEAS_TOL
        if not r.fresh[i]:
            # gate: hover, or the strongest braking the tilt limits allow
            assert abs(r.velocity[i, 2]) < 1e-9 and abs(r.velocity[i, 3]) < 1e-9
            assert np.linalg.norm(r.velocity[i, :2]) <= np.linalg.norm(inp.velocity[i, :2]) + 1e-9


def _other_backends():
    return [b for b in available_backends() if b != "highs"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5), model=st.sampled_from(["velocity", "position"]),
       spread=st.floats(0.3, 4.0))
def test_backends_agree_on_the_objective(seed, n, model, spread):
    # spread small: many peers inside d_safe, so slacks are needed (adversarial)
    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread)
    ref = _ctl(model, "highs").step(inp)
    for name in _other_backends():
        other = _ctl(model, name).step(inp)
        assert np.all(other.status == LPStatus.OPTIMAL)
        np.testing.assert_allclose(other.objective, ref.objective, atol=OBJ_TOL, rtol=1e-7)
        for i in range(n):
            assert other.batch.problem(i).hard_violation(other.velocity[i]) <= FEAS_TOL


def test_scipy_reference_is_available():
    assert "scipy" in available_backends()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 8), model=st.sampled_from(["velocity", "position"]),
       spread=st.floats(0.3, 10.0), stale=st.floats(0, 1))
def test_pruning_is_exact(seed, n, model, spread, stale):
    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread, stale_share=stale)
    full = _ctl(model, "highs", prune=False).step(inp)
    pruned = _ctl(model, "highs", prune=True).step(inp)
    np.testing.assert_allclose(pruned.objective, full.objective, atol=OBJ_TOL, rtol=1e-7)
    # the pruned solution is feasible for the full problem's soft rows at the same cost
    for i in range(n):
        p_full = full.batch.problem(i)
        assert p_full.objective(pruned.velocity[i]) == pytest.approx(full.objective[i], abs=OBJ_TOL, rel=1e-7)


def test_pruning_removes_far_peers():
    rng = np.random.default_rng(0)
    inp = batch_inputs(rng, 200, spread_m=60.0)
    batch, _, _ = build_batch(inp, CONFIGS["velocity"])
    n_peer_rows = int((batch.soft_kind == 1).sum())
    assert n_peer_rows < 0.5 * 200 * 199


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(8, 16), spread=st.floats(0.3, 2.5),
       max_rows=st.sampled_from([2, 4, 8]))
def test_vertex_cutting_planes_match_highs_in_crowds(seed, n, spread, max_rows):
    # crowded drones: many rows need slack; small max_rows forces the HiGHS fallback path too
    from showctl.control.backends.vertex import VertexBackend

    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread)
    ref = _ctl("velocity", "highs").step(inp)
    vert = LPController(CONFIGS["velocity"], VertexBackend(max_rows=max_rows)).step(inp)
    assert np.all(vert.status == LPStatus.OPTIMAL)
    np.testing.assert_allclose(vert.objective, ref.objective, atol=OBJ_TOL, rtol=1e-7)
    for i in range(n):
        assert vert.batch.problem(i).hard_violation(vert.velocity[i]) <= FEAS_TOL
