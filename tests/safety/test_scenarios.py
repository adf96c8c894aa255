"""Closed-loop safety scenarios held as regression tests (issue 9): bounds, no timings.

Each scenario flies whole seconds of closed loop in the simulator (swap100 68 s of CPU, the paper's
frozen swap 39 s, the others 14-19 s on a lightly loaded machine); they are marked slow and run in
the full test command only. The quick command keeps closed-loop safety in
tests/runtime/test_closed_loop.py (head-on meetings)."""

import numpy as np
import pytest

from showctl.bench.safety import controllers, run_lp
from showctl.control import ControllerConfig
from showctl.scenarios.library import antipodal_swap, failed_drone_in_path, line_flying_together


def _cfg(sc, **upd):
    return ControllerConfig.from_stage(sc.show.stage, sc.show.profile).model_copy(update=upd)


@pytest.fixture(scope="module")
def swap8():
    return antipodal_swap(8, 6.0, 8.0, name="swap8")


def _paper(sc, **upd):
    """The bench's paper controller (feed-forward kept, as in `showctl bench safety`)."""
    return controllers(_cfg(sc))["paper"].model_copy(update=upd)


@pytest.mark.slow
def test_paper_controller_freezes_in_the_swap(swap8):
    # the known limit of the paper's model at its a_max 0.2: head-on drones stop (nothing pushes
    # sideways, and the rows' braking budget keeps them far apart)
    # (only the arrivals are judged on this run, at 2× nominal = 18 s: flown to 25 s, not 49 s; a
    # shorter run can only count more drones as arrived and staying, never fewer)
    short = antipodal_swap(8, 6.0, 8.0, total_factor=3.0, name="swap8")
    r = run_lp(short, _paper(short, a_max_mps2=(0.2, 0.2, 0.2)), "paper")
    assert r.arrived_share <= 0.25
    # its rows bound the *command*; the closed loop lags it and the ring closed to 0.76–0.80 m
    # (seeds 0, 1). With the lag distance in the bound the same rows hold: 0.98 m, still frozen.
    lagged = run_lp(swap8, _paper(swap8, a_max_mps2=(0.2, 0.2, 0.2), lag_in_bound=True), "paper+lag")
    assert lagged.arrived_share <= 0.25
    assert lagged.hard_violations == 0 and lagged.min_separation_m >= 0.95


@pytest.mark.slow
def test_line_flies_along_itself_at_2mps():
    sc = line_flying_together()
    paper = run_lp(sc, _paper(sc, a_max_mps2=(0.2, 0.2, 0.2)), "paper")
    ours = run_lp(sc, _cfg(sc), "showctl")
    assert paper.tracking_rms_m > 2.0  # throttled by the static-peer view
    assert ours.tracking_rms_m < 0.1
    assert ours.tracking_max_m < 0.2  # the bound, in the speed ramps too (0.15 m measured)
    assert ours.arrived_share == 1.0
    assert ours.min_separation_m >= 1.0 and ours.hard_violations == 0
    assert ours.peak_speed_mps < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("n, radius_m, move_s", [(8, 6.0, 8.0), (24, 6.0, 8.0), (100, 20.0, 16.0)],
                         ids=["swap8", "swap24", "swap100"])
def test_default_controller_meets_the_swap_targets(n, radius_m, move_s):
    # The targets: every drone arrives within 2× nominal and the closest pair keeps 0.95
    # d_safe. 24 drones on a 6 m circle all meet in the middle: the avoidance rows and the
    # right-hand rule turn the crush into a roundabout (without them 4 % arrived in time). 100 on a
    # 20 m circle (docs/safety.md: 0.98–1.05 m over seeds 0–11): before the slide target the last
    # drones waited outside the goal ring; before the lag distance the crush came to 0.85 m.
    # Flown for 1 + 3·move_s (bench safety: 1 + 6·move_s). Arrival is judged at 2× nominal,
    # 2·(1 + move_s): 7 s (swap8, swap24) and 15 s (swap100) before the end. Measured (lab, seed 0,
    # the bench's length): the last drone in for good at 9.1 / 13.2 / 26.4 s, the closest pair at
    # 5.7 / 7.6 / 6.3 s, and after 2× nominal no pair closer than 4.58 / 1.56 / 1.24 m: the bench's
    # remaining 24-48 s only hover at the goals. (The paper's frozen ring above is flown whole: its
    # closest pair with the lag distance came at 25.5 s.)
    sc = antipodal_swap(n, radius_m, move_s, total_factor=3.0, name=f"swap{n}")
    r = run_lp(sc, _cfg(sc), "showctl")
    assert r.arrived_share == 1.0
    assert r.min_separation_m >= 0.95
    assert r.hard_violations == 0


@pytest.mark.slow
def test_drones_go_round_a_failed_drone():
    # the failed drone is silent: its margin grows and no partner has to agree on the side, so each
    # drone passes it on the side its goal is (the right-hand rule alone kept one stuck behind it)
    sc = failed_drone_in_path()
    r = run_lp(sc, _cfg(sc), "showctl")
    assert r.arrived_share == 1.0
    assert r.hard_violations == 0 and r.min_separation_m >= 0.95


def test_sidestep_only_moves_the_target():
    from showctl.control import ControlInputs, LPController, SharedStates

    cfg = ControllerConfig(d_safe_m=1.0, avoidance="none")
    # head-on: peer 1.5 m ahead (+x), both flying at each other
    shared = SharedStates(np.array([1]), np.array([[1.5, 0, 2]]), np.zeros(1), np.array([[-1.0, 0, 0]]))
    inp = ControlInputs(0.0, np.array([0]), np.array([[0, 0, 2, 0.0]]), np.array([[1.0, 0, 0, 0]]), np.zeros(1),
                        np.array([[3, 0, 2, 0.0]]), np.array([[1.0, 0, 0, 0]]), shared)
    with_side = LPController(cfg).step(inp)
    without = LPController(cfg.model_copy(update={"sidestep_gain": 0.0})).step(inp)
    # same constraint rows, only the target moved: to the right of +x is −y
    np.testing.assert_allclose(with_side.batch.soft_b, without.batch.soft_b)
    assert with_side.batch.v_pid[0, 1] < without.batch.v_pid[0, 1]
    assert with_side.velocity[0, 1] < -1e-3


def test_relative_bound_hand_number():
    from showctl.control import rows

    # peer 1.5 m ahead (+x) flying away at 2 m/s, own drone at 2 m/s: n̂ = (−1, 0, 0)
    n = np.array([[-1.0, 0, 0]])
    b_static = np.array([-(np.sqrt(2 * 0.2 * 0.5) - 0.2 / 40)])
    b_rel = rows.shared_velocity_bound(b_static, n, np.array([[2.0, 0, 0]]), np.array([[2.0, 0, 0]]),
                                       np.array([True]), "relative")
    # −(v − v_j)·n̂ ≤ v_next → v_x ≤ v_next + 2
    assert -b_rel[0] == pytest.approx(-b_static[0] + 2.0)
    b_rec = rows.shared_velocity_bound(b_static, n, np.array([[2.0, 0, 0]]), np.array([[2.0, 0, 0]]),
                                       np.array([True]), "reciprocal")
    # (c_i − c_j + v_next)/2 with c_i = 2, c_j = −2
    assert -b_rec[0] == pytest.approx((2 + 2 - b_static[0]) / 2)
    stale = rows.shared_velocity_bound(b_static, n, np.array([[2.0, 0, 0]]), np.array([[2.0, 0, 0]]),
                                       np.array([False]), "relative")
    assert stale[0] == b_static[0]
