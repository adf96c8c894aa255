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
