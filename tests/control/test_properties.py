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


# --- any input: commands finite and within the hard limits; decentralized (issue 15) ----------

from hypothesis import assume  # noqa: E402
from pydantic import ValidationError  # noqa: E402

from showctl.control import ControlInputs, SharedStates  # noqa: E402
from showctl.platform import PlatformProfile  # noqa: E402

WILD = st.one_of(
    st.floats(-20, 20, allow_nan=False),
    st.sampled_from([0.0, np.nan, np.inf, -np.inf, 1e300, -1e300, 1e308, -1e308, 1e-300, 14.0, -40.0]),
)
"""A coordinate: ordinary, or NaN, ±inf, ±1e300, denormal-ish."""
LIMIT = st.one_of(st.floats(1e-3, 50.0), st.sampled_from([1e-9, 1e300, np.inf]))


def _wild(draw, shape):
    return np.array(draw(st.lists(WILD, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))).reshape(shape)


@st.composite
def _profile(draw):
    mode = draw(st.sampled_from(["attitude", "velocity"]))
    fields = dict(
        command_mode=mode, max_tilt_rad=draw(st.floats(1e-3, 1.5)), max_horizontal_speed_mps=draw(LIMIT),
        max_climb_speed_mps=draw(LIMIT), max_descent_speed_mps=draw(LIMIT), max_yaw_rate_radps=draw(LIMIT),
        ka_accel_per_s=draw(st.floats(0.1, 20.0)), kp_position_per_s=draw(st.floats(0.1, 5.0)),
        kd_velocity=draw(st.floats(0.0, 1.0)), velocity_mode_max_accel_mps2=draw(LIMIT),
        drag_per_s=(draw(st.floats(0.01, 3.0)), draw(st.floats(0.01, 3.0))),
        gate_bound_M=tuple(draw(st.sampled_from([10.0, 1.0, 1e300])) for _ in range(4)),
    )
    try:
        return PlatformProfile(**fields)
    except ValidationError:
        assume(False)


@st.composite
def _wild_step(draw):
    """Inputs for n drones and m shared rows, any values (the drones share too, ids 0..n-1)."""
    n = draw(st.integers(1, 4))
    extra = draw(st.integers(0, 3))
    m = n + extra
    t = 10.0
    pose = _wild(draw, (n, 4))
    vel = _wild(draw, (n, 4))
    dpose = _wild(draw, (n, 4))
    dvel = _wild(draw, (n, 4))
    stamps = t - np.abs(_wild(draw, (n,))) * draw(st.sampled_from([0.0, 0.01, 1.0]))
    pos = np.vstack([pose[:, :3], _wild(draw, (extra, 3))])
    sv = _wild(draw, (m, 3))
    intents = _wild(draw, (m, 3)) if draw(st.booleans()) else None
    margin = np.abs(_wild(draw, (m,))) * 0.1 if draw(st.booleans()) else None
    sstamps = np.full(m, t) - np.abs(_wild(draw, (m,))) * 0.01
    shared = SharedStates(np.arange(m), pos, sstamps, sv if draw(st.booleans()) else None, margin, intents)
    acc = _wild(draw, (n, 4)) if draw(st.booleans()) else None
    return ControlInputs(t, np.arange(n), pose, vel, stamps, dpose, dvel, shared, acc)


def _assert_within_limits(command: np.ndarray, prof: PlatformProfile) -> None:
    assert np.isfinite(command).all()
    if prof.command_mode == "attitude":
        assert np.all(np.abs(command[:, :2]) <= prof.max_tilt_rad * (1 + 1e-12))
    else:
        assert np.all(np.hypot(command[:, 0], command[:, 1]) <= prof.max_horizontal_speed_mps * (1 + 1e-9) + 1e-9)
    assert np.all(command[:, 2] <= prof.max_climb_speed_mps * (1 + 1e-12) + 1e-12)
    assert np.all(command[:, 2] >= -prof.max_descent_speed_mps * (1 + 1e-12) - 1e-12)
    assert np.all(np.abs(command[:, 3]) <= prof.max_yaw_rate_radps * (1 + 1e-12) + 1e-12)


_ANY_INPUT = dict(inp=_wild_step(), prof=_profile(), backend=st.sampled_from(["highs", "vertex"]),
                  model=st.sampled_from(["velocity", "position"]),
                  peer_model=st.sampled_from(["static", "relative", "reciprocal"]),
                  avoidance=st.sampled_from(["none", "orca"]), prune=st.booleans(), fence=st.booleans())
_ANY_INPUT_HEALTH = [HealthCheck.too_slow, HealthCheck.filter_too_much]


@settings(max_examples=40, deadline=None, suppress_health_check=_ANY_INPUT_HEALTH)
@given(**_ANY_INPUT)
def test_any_input_gives_finite_commands_within_the_hard_limits(inp, prof, backend, model, peer_model, avoidance,
                                                                prune, fence):
    # NaN, inf and 1e300 in states, setpoints, peers and limits: never a non-finite command, never
    # one outside the profile's limits, never an exception (issue 15, defect 4). 40 examples here
    # (about 65 ms each), 400 in the slow twin below.
    _check_any_input(inp, prof, backend, model, peer_model, avoidance, prune, fence)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=_ANY_INPUT_HEALTH)
@given(**_ANY_INPUT)
def test_many_inputs_give_finite_commands_within_the_hard_limits(inp, prof, backend, model, peer_model, avoidance,
                                                                 prune, fence):
    _check_any_input(inp, prof, backend, model, peer_model, avoidance, prune, fence)


def _check_any_input(inp, prof, backend, model, peer_model, avoidance, prune, fence):
    cfg = ControllerConfig(profile=prof, safety_model=model, peer_model=peer_model, avoidance=avoidance,
                           prune_redundant=prune, d_safe_m=1.5,
                           fence=Geofence(min_m=(-8, -8, 0.5), max_m=(8, 8, 9)) if fence else None)
    r = LPController(cfg, backend).step(inp)
    assert r.command.shape == (inp.n, 4)
    _assert_within_limits(r.command, prof)
    assert all(r.status[i] == LPStatus.OPTIMAL or r.reasons[i] for i in range(inp.n))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 7), spread=st.floats(0.5, 8.0),
       model=st.sampled_from(["velocity", "position"]), peer_model=st.sampled_from(["static", "relative", "reciprocal"]),
       avoidance=st.sampled_from(["none", "orca"]), backend=st.sampled_from(["highs", "vertex"]),
       mode=st.sampled_from(["attitude", "velocity"]))
def test_each_drone_is_decentralized(seed, n, spread, model, peer_model, avoidance, backend, mode):
    # a drone's LP and result depend on its own inputs and what the others shared, not on which
    # other drones are stepped with it (for any model, backend and platform)
    from showctl.platform import load_profile

    rng = np.random.default_rng(seed)
    inp = batch_inputs(rng, n, spread_m=spread, stale_share=0.2)
    v = inp.velocity[:, :3]
    shared = SharedStates(inp.shared.ids, inp.shared.positions_m, inp.shared.stamps_s, v, None,
                          v + rng.normal(0, 0.3, v.shape))
    inp = ControlInputs(0.0, inp.ids, inp.pose, inp.velocity, inp.pose_stamp_s, inp.desired_pose,
                        inp.desired_velocity, shared)
    prof = load_profile("bebop2" if mode == "attitude" else "generic_velocity")
    cfg = ControllerConfig(profile=prof, safety_model=model, peer_model=peer_model, avoidance=avoidance, d_safe_m=1.5,
                           fence=Geofence(min_m=(-8, -8, 0.5), max_m=(8, 8, 9)))
    full = LPController(cfg, backend, warm_start=False).step(inp)
    _assert_within_limits(full.command, prof)
    pick = rng.permutation(n)[: rng.integers(1, n)]
    part = LPController(cfg, backend, warm_start=False).step(
        ControlInputs(0.0, inp.ids[pick], inp.pose[pick], inp.velocity[pick], inp.pose_stamp_s[pick],
                      inp.desired_pose[pick], inp.desired_velocity[pick], shared))
    for k, i in enumerate(pick):
        assert part.status[k] == full.status[i]
        np.testing.assert_allclose(part.batch.v_pid[k], full.batch.v_pid[i], rtol=0, atol=1e-12)
        assert part.objective[k] == pytest.approx(full.objective[i], rel=1e-9, abs=OBJ_TOL)
        p_full, p_part = full.batch.problem(i), part.batch.problem(k)
        assert p_full.objective(part.velocity[k]) == pytest.approx(full.objective[i], rel=1e-9, abs=OBJ_TOL)
        np.testing.assert_array_equal(p_part.lo, p_full.lo)
