"""Issue 15, defects 1–7 (controller and LP): each test failed before its fix."""

import math

import numpy as np
import pytest

from showctl.control import ControlInputs, ControllerConfig, LPController, SharedStates
from showctl.control.backends.base import Backend
from showctl.control.build import build_batch
from showctl.control.config import PAPER_LP
from showctl.control.fallback import braking_command
from showctl.control.problem import BatchSolution
from showctl.platform import PlatformProfile, load_profile
from showctl.records import LPStatus
from showctl.stage import Geofence, Stage

from .conftest import single

OBJ_TOL = 1e-5
"""ω (1000) × HiGHS' feasibility tolerance, plus rounding (as in test_properties.py)."""


class _FastThenRaising(Backend):
    """First solve: the box corner farthest from 0 (feasible, faster than any first peer search);
    every later solve raises."""

    name = "fast-then-raising"
    batched = True

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, problem):  # pragma: no cover - solve_batch is overridden
        raise NotImplementedError

    def solve_batch(self, batch):
        self.calls += 1
        if self.calls > 1:
            raise RuntimeError("boom on the re-solve")
        far = np.where(np.abs(batch.hi) >= np.abs(batch.lo), batch.hi, batch.lo)
        v = np.zeros((batch.n, 4))
        v[:, :3] = np.einsum("nkj,nk->nj", batch.box_rot, far[:, :3])
        n = batch.n
        return BatchSolution(np.ones(n, bool), v, np.zeros(n), ["optimal"] * n, np.zeros(n))


def test_solver_error_on_the_re_solve_gives_fallback(config):
    # defect 1: the re-solve (optimum faster than the first peer search) was outside the try
    backend = _FastThenRaising()
    ctl = LPController(config, backend)
    r = ctl.step(single([0, 0, 2, 0], [1.0, 0, 0, 0], [1, 0, 2, 0], [0, 0, 0, 0], peers=[[3, 0, 2]]))
    assert backend.calls == 2  # the re-solve ran
    assert r.status[0] == LPStatus.FALLBACK_SOLVER_ERROR
    assert "boom" in r.reasons[0]
    assert np.isfinite(r.command).all()
    assert r.command[0, 0] < 0  # braking against +x motion


@pytest.mark.parametrize("backend", ["highs", "vertex"])
@pytest.mark.parametrize("speed", [14.0, 15.0, 40.0])
def test_fast_drone_beyond_the_gate_bound_stays_feasible(config, backend, speed):
    # defect 3: the gate clipped the tilt box to ±M = 10 m/s; from about 14 m/s its lower bound
    # passed its upper bound and the LP was infeasible ("solver: infeasible")
    r = LPController(config, backend).step(
        single([0, 0, 2, 0.4], [speed * math.cos(0.4), speed * math.sin(0.4), 0, 0], [5, 0, 2, 0], [0, 0, 0, 0]))
    assert r.status[0] == LPStatus.OPTIMAL, r.reasons[0]
    assert r.batch.problem(0).hard_violation(r.velocity[0]) <= 1e-6
    assert np.all(np.abs(r.command[0, :2]) <= config.profile.max_tilt_rad + 1e-12)
    # the physical box is the bound: the strongest braking the tilt allows, as in the stale gate
    assert np.linalg.norm(r.velocity[0, :2]) < speed


@pytest.mark.parametrize("v", [1e300, 1e308, -1.7e308, 1e200])
@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0, 1e300])
def test_braking_fallback_is_finite_at_huge_velocities(v, yaw):
    # defect 4: c·vx + s·vy overflowed to inf, inf × 0 = NaN tilt
    prof = PlatformProfile()
    u = braking_command(np.array([[0, 0, 2, yaw]]), np.array([[v, v, 0, 0]]), prof)
    assert np.isfinite(u).all()
    assert np.all(np.abs(u[0, :2]) <= prof.max_tilt_rad + 1e-15)
    assert np.abs(u[0, :2]).max() == pytest.approx(prof.max_tilt_rad)  # full braking tilt
    if math.isfinite(math.cos(yaw)) and yaw == 0.0:
        assert u[0, 0] * np.sign(v) < 0 and u[0, 1] * np.sign(v) < 0  # against the motion


def test_paper_stage_settings_give_the_paper_controller():
    # defect 5: from_stage left cap_target_speed and the feed-forward on for the paper's stage
    stage = Stage(geofence=Geofence(min_m=(-5, -3, 0), max_m=(5, 3, 3)), min_separation_m=1.5, inflation_m=0.5,
                  peer_model="static", sidestep=False, braking_lag=False, avoidance="none")
    prof = PlatformProfile()
    cfg = ControllerConfig.from_stage(stage, prof)
    paper = ControllerConfig.paper(profile=prof)
    for key in (*PAPER_LP, "feedforward", "accel_feedforward"):
        assert getattr(cfg, key) == getattr(paper, key), key
    # an explicit override still wins (simulate --feedforward)
    assert ControllerConfig.from_stage(stage, prof, feedforward=True).feedforward
    # a stage that asks for only part of the paper's LP keeps showctl's feed-forward
    part = stage.model_copy(update={"avoidance": None})
    assert ControllerConfig.from_stage(part, prof).feedforward


@pytest.mark.parametrize("prune", [True, False])
@pytest.mark.parametrize("bad", ["position", "stamp", "velocity", "intent", "margin"])
def test_non_finite_peer_is_left_out_and_reported(config, prune, bad):
    # defect 6: dropped silently with pruning, "model error" without; now one behaviour
    cfg = config.model_copy(update={"prune_redundant": prune, "peer_model": "relative"})
    pos = np.array([[1.5, 0, 2.0], [-1.6, 0, 2.0]])
    vel = np.zeros((2, 3))
    intents = np.zeros((2, 3))
    stamps = np.zeros(2)
    margin = np.zeros(2)
    {"position": pos, "velocity": vel, "intent": intents}.get(bad, np.zeros((2, 3)))[0, 0] = np.nan
    if bad == "stamp":
        stamps[0] = np.nan
    if bad == "margin":
        margin[0] = np.inf
    shared = SharedStates(np.array([1, 2]), pos, stamps, vel, margin, intents)
    inp = ControlInputs(0.0, np.array([0]), np.array([[0, 0, 2.0, 0]]), np.zeros((1, 4)), np.zeros(1),
                        np.array([[0, 0, 2.0, 0]]), np.zeros((1, 4)), shared)
    r = LPController(cfg).step(inp)
    assert r.status[0] == LPStatus.OPTIMAL, r.reasons[0]
    assert r.peer_faults.ids.tolist() == [1]
    assert "peer 1" in r.peer_faults.reasons[0] and "localization fault" in r.peer_faults.reasons[0]
    refs = r.batch.problem(0).soft_ref.tolist()
    assert 2 in refs  # the good peer is kept
    if bad in ("position", "stamp", "margin"):
        assert 1 not in refs  # nowhere to put it: left out
    assert np.isfinite(r.command).all()


def _velocity_cfg(**over):
    return ControllerConfig(profile=load_profile("generic_velocity"), d_safe_m=2.0, avoidance="none", **over)


@pytest.mark.parametrize("backend", ["highs", "vertex"])
@pytest.mark.parametrize("heading", [0.0, math.pi / 4, 2.0])
def test_velocity_platform_limits_are_on_the_norm(backend, heading):
    # defect 7: per axis, a 3.0 m/s profile flew at 4.24 m/s diagonally, and the acceleration
    # limit also capped the yaw-rate change
    cfg = _velocity_cfg()
    prof = cfg.profile
    d = np.array([math.cos(heading), math.sin(heading)])
    ctl = LPController(cfg, backend)
    for speed in (0.0, 1.0, prof.max_horizontal_speed_mps):
        v_e = np.array([*(speed * d), 0.0, 0.0])
        r = ctl.step(single([0, 0, 5, 0], v_e, [30 * d[0] + 30, 30 * d[1] - 30, 5, 1.5], [5, 5, 0, 0]))
        assert r.status[0] == LPStatus.OPTIMAL
        u = r.command[0]
        assert np.hypot(u[0], u[1]) <= prof.max_horizontal_speed_mps + 1e-9
        step = prof.velocity_mode_max_accel_mps2 * cfg.dt_s
        assert np.linalg.norm(u[:3] - v_e[:3]) <= step + 1e-9
        # the yaw rate is limited by the yaw-rate limit alone (1.5 rad × K_P = 2.25 rad/s asked)
        assert u[3] == pytest.approx(prof.max_yaw_rate_radps)


def test_velocity_platform_reaches_full_speed_along_its_path():
    # the norm limit is not a box inscribed in the disk: along its own direction a drone still
    # reaches the profile's full speed
    cfg = _velocity_cfg()
    prof = cfg.profile
    d = np.array([math.cos(0.7), math.sin(0.7)])
    v_e = np.array([*(2.99 * d), 0, 0])
    r = LPController(cfg).step(single([0, 0, 5, 0], v_e, [*(40 * d), 5, 0], [*(3.0 * d), 0, 0]))
    assert np.hypot(*r.command[0, :2]) == pytest.approx(prof.max_horizontal_speed_mps, abs=1e-9)


def _dense_inputs(seed: int, n: int = 40):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3, 3, (n, 3)) + [0, 0, 15]
    pose = np.column_stack([pos, rng.uniform(-np.pi, np.pi, n)])
    vel = np.column_stack([rng.normal(0, 3.0, (n, 3)), np.zeros(n)])
    dpose = pose.copy()
    dpose[:, :3] += rng.normal(0, 2.0, (n, 3))
    dvel = np.column_stack([rng.normal(0, 3.0, (n, 3)), np.zeros(n)])
    v = vel[:, :3]
    shared = SharedStates(np.arange(n), pos, np.zeros(n), v, None, v + rng.normal(0, 1.0, v.shape))
    return ControlInputs(0.0, np.arange(n), pose, vel, np.zeros(n), dpose, dvel, shared)


@pytest.mark.parametrize("seed", [2, 12, 40, 45])
def test_pruning_leaves_the_tracking_target_alone(seed):
    # defect 2: an avoidance row that holds over the whole hard box can still throttle the
    # right-hand rule's reference (its side rule measures against b_side, not b): pruning before
    # the sidestep moved v_pid (by 0.32 m/s for one drone of seed 12)
    cfg = ControllerConfig(d_safe_m=1.1)
    inp = _dense_inputs(seed)
    pruned, _, _ = build_batch(inp, cfg)
    full, _, _ = build_batch(inp, cfg.model_copy(update={"prune_redundant": False}))
    np.testing.assert_allclose(pruned.v_pid, full.v_pid, rtol=0, atol=1e-12)


def _scenario_inputs(sc, frac: float, rng: np.random.Generator) -> ControlInputs:
    """A perturbed state of a bench safety scenario at a share ``frac`` of its move: positions and
    velocities off the nominal ones, shared velocities and intents that differ from them."""
    show = sc.show
    t0, t1 = show.start_s, float(np.max(sc.nominal_s))
    t = t0 + frac * (t1 - t0)
    traj = show.trajectories
    dpose, dvel, dacc = traj.evaluate(t, 0), traj.evaluate(t, 1), traj.evaluate(t, 2)
    n = show.n_drones
    pose = dpose + np.column_stack([rng.normal(0, 0.4, (n, 3)), rng.normal(0, 0.2, n)])
    vel = dvel + np.column_stack([rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.1, n)])
    stale = rng.uniform(size=n) < 0.1
    stamps = np.where(stale, t - 1.0, t)
    intents = vel[:, :3] + rng.normal(0, 0.3, (n, 3))
    shared = SharedStates(np.arange(n), pose[:, :3], stamps, vel[:, :3], None, intents)
    return ControlInputs(t, np.arange(n), pose, vel, stamps, dpose, dvel, shared, dacc)


def _safety_scenarios():
    from showctl.scenarios.library import safety_scenarios

    return {sc.name: sc for sc in safety_scenarios()}


def _rows_by_key(problem):
    keys = problem.soft_kind.astype(np.int64) * 1_000_000 + problem.soft_ref.astype(np.int64)
    return {int(k): (problem.soft_a[r], problem.soft_b[r]) for r, k in enumerate(keys)}


@pytest.mark.parametrize("name", ["swap8", "swap24", pytest.param("swap100", marks=pytest.mark.slow), "lines_crossing",
                                  "line_together", "failed_in_path", "late_start", "random_goals"])
@pytest.mark.parametrize("controller", ["showctl", "paper"])
def test_pruning_is_exact_on_the_bench_safety_scenarios(name, controller):
    # defect 2: with and without pruning, the same LP (the same target and box; every row pruning
    # drops holds over the whole box), so the same optimal objective (1e-9, solved exactly by
    # vertex enumeration) and, where the optimum is unique, the same command — on perturbed states
    # of every scenario of bench safety, through the controller's peer search and re-solve
    from showctl.control.rows import min_over_box

    scenarios = _safety_scenarios()
    if name not in scenarios:
        pytest.fail(f"bench safety has no scenario {name!r}; it has {sorted(scenarios)}")
    sc = scenarios[name]
    cfg = ControllerConfig.from_stage(sc.show.stage, sc.show.profile)
    if controller == "paper":
        cfg = cfg.model_copy(update=PAPER_LP)
    pruned_ctl = LPController(cfg, "vertex")
    full_ctl = LPController(cfg.model_copy(update={"prune_redundant": False}), "vertex")
    rng = np.random.default_rng(sum(map(ord, name)))
    for frac in (0.3, 0.45):
        inp = _scenario_inputs(sc, frac, rng)
        pruned, full = pruned_ctl.step(inp), full_ctl.step(inp)
        assert np.all(pruned.status == LPStatus.OPTIMAL) and np.all(full.status == LPStatus.OPTIMAL)
        np.testing.assert_allclose(pruned.batch.v_pid, full.batch.v_pid, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(pruned.batch.lo, full.batch.lo)
        np.testing.assert_array_equal(pruned.batch.hi, full.batch.hi)
        for i in range(inp.n):
            p_pr, p_full = pruned.batch.problem(i), full.batch.problem(i)
            kept, every = _rows_by_key(p_pr), _rows_by_key(p_full)
            assert set(kept) <= set(every)
            for k, (a, b) in kept.items():
                np.testing.assert_array_equal(a, every[k][0])
                assert b == every[k][1]
            gone = [every[k] for k in set(every) - set(kept)]
            if gone:
                a = np.array([g[0] for g in gone])
                b = np.array([g[1] for g in gone])
                r = len(gone)
                m = min_over_box(a, np.full(r, p_full.box_rot[0, 0]), np.full(r, p_full.box_rot[0, 1]),
                                 np.tile(p_full.lo[:3], (r, 1)), np.tile(p_full.hi[:3], (r, 1)))
                # each holds for every v of the box (exact pruning), or for every v as fast as the
                # peer search assumed, which the optimum is not faster than (the search radius)
                s_i = pruned.batch.speed_searched[i]
                in_ball = (s_i >= 0) & (-np.linalg.norm(a, axis=1) * s_i >= b - 1e-9)
                assert np.all((m >= b) | in_ball)
                if not np.all(m >= b):
                    assert np.linalg.norm(pruned.velocity[i, :3]) <= s_i + 1e-9
            # the pruned optimum costs the same in the full LP (every dropped row holds there) ...
            assert p_full.objective(pruned.velocity[i]) == pytest.approx(pruned.objective[i], rel=1e-12, abs=1e-9)
        # ... and the two solves agree: exactly where vertex enumeration solved both, within ω × the
        # fallback's (HiGHS) feasibility tolerance where a crowded drone went to it
        np.testing.assert_allclose(pruned.objective, full.objective, rtol=1e-9, atol=OBJ_TOL)
        for i in np.flatnonzero(np.abs(pruned.command - full.command).max(axis=1) > 1e-9):
            # commands differ only where the optimum is not unique: each is optimal for the full LP
            p_full = full.batch.problem(i)
            assert p_full.objective(pruned.velocity[i]) == pytest.approx(full.objective[i], rel=1e-9, abs=OBJ_TOL)
            assert p_full.hard_violation(pruned.velocity[i]) <= 1e-9
