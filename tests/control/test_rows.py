"""Each constraint family against hand-computed numbers."""

import math

import numpy as np
import pytest

from showctl.control import rows

DT = 1 / 40


def test_peer_off_the_axes_velocity_level():
    # own drone at the origin, peer at (−0.6·3, −0.8·3, 0): n̂ = (0.6, 0.8, 0), d = 3 m
    normals, d = rows.peer_geometry(np.zeros(3), np.array([[-1.8, -2.4, 0.0]]))
    np.testing.assert_allclose(normals, [[0.6, 0.8, 0.0]])
    np.testing.assert_allclose(d, [3.0])
    a_de = rows.deceleration_along(normals, np.array([0.2, 0.2, 0.2]))
    np.testing.assert_allclose(a_de, [0.28])  # 0.2·0.6 + 0.2·0.8
    v_next = rows.velocity_level_bound(d, 2.0, a_de, kp_push_per_s=1.0, dt_s=DT)
    v_max = math.sqrt(2 * 0.28 * 1.0)
    assert v_max == pytest.approx(0.748, abs=5e-4)
    np.testing.assert_allclose(v_next, [v_max - 0.28 / 40])
    assert v_next[0] == pytest.approx(0.741, abs=5e-4)
    a, b = rows.safe_distance_velocity_rows(normals, d, 2.0, np.array([0.2] * 3), 1.0, DT)
    np.testing.assert_allclose(a, [[0.6, 0.8, 0.0]])
    np.testing.assert_allclose(b, -v_next)
    # moving straight at the peer at 0.741 m/s is exactly on the bound: −v·n̂ = 0.741
    v_toward = -0.741 * np.array([0.6, 0.8, 0.0]) * (v_next[0] / 0.741)
    assert a[0] @ v_toward == pytest.approx(b[0])


def test_peer_closer_than_d_safe_pushes_away():
    normals, d = rows.peer_geometry(np.zeros(3), np.array([[1.5, 0.0, 0.0]]))
    a_de = rows.deceleration_along(normals, np.array([0.2, 0.2, 0.2]))
    v_next = rows.velocity_level_bound(d, 2.0, a_de, kp_push_per_s=1.0, dt_s=DT)
    # k_p (d − d_safe) − a_de Δt = 1.0·(−0.5) − 0.2/40
    np.testing.assert_allclose(v_next, [-0.5 - 0.005])
    assert v_next[0] < 0  # the closing speed must be negative: move away


def test_position_level_rows():
    normals, d = rows.peer_geometry(np.zeros(3), np.array([[-1.8, -2.4, 0.0]]))
    a, b = rows.safe_distance_position_rows(normals, d, 2.0, DT)
    np.testing.assert_allclose(a, [[0.6 * DT, 0.8 * DT, 0.0]])
    np.testing.assert_allclose(b, [2.0 - 3.0])
    # (p' − p_i)·n̂ with p' = Δt v: at v = −40·n̂ the drone would move 1 m towards: exactly d_safe
    v = -40.0 * normals[0]
    assert a[0] @ v == pytest.approx(b[0])


def test_coincident_peer_gets_a_defined_normal():
    normals, d = rows.peer_geometry(np.ones(3), np.ones((1, 3)))
    np.testing.assert_allclose(normals, [[0, 0, 1]])
    assert d[0] == 0


def test_geofence_geometry_and_rows():
    from showctl.stage import Geofence

    fence = Geofence(min_m=(-5, -5, 0), max_m=(5, 5, 3))
    pn, po = fence.planes()
    normals, d = rows.geofence_geometry(np.array([4.0, 0.0, 1.0]), pn, po)
    np.testing.assert_allclose(d, [9.0, 1.0, 5.0, 5.0, 1.0, 2.0])
    a, b = rows.safe_distance_velocity_rows(normals, d, 0.0, np.array([0.2] * 3), 1.0, DT)
    # x_max plane: n̂ = (−1, 0, 0), d = 1: v_max = sqrt(2·0.2·1) = 0.63246, v_next = v_max − 0.005
    assert b[1] == pytest.approx(-(math.sqrt(0.4) - 0.005))
    np.testing.assert_allclose(a[1], [-1, 0, 0])
    # outside the fence (d < 0) the bound pushes back in
    _, d_out = rows.geofence_geometry(np.array([5.5, 0.0, 1.0]), pn, po)
    v_next = rows.velocity_level_bound(d_out[1:2], 0.0, np.array([0.2]), 1.0, DT)
    assert v_next[0] == pytest.approx(-0.5 - 0.005)


def test_pid_velocity_wraps_yaw_and_adds_feedforward():
    pose = np.array([0.0, 0.0, 1.0, 3.0])
    desired = np.array([1.0, -2.0, 1.5, -3.0])
    vel = np.array([0.5, 0.0, 0.0, 0.0])
    dvel = np.array([1.0, 0.0, 0.0, 0.2])
    v = rows.pid_velocity(pose, vel, desired, dvel, kp_per_s=1.5, kd=0.2, feedforward=False)
    yaw_err = -6.0 + 2 * math.pi  # −3 − 3 wrapped: +0.2832
    np.testing.assert_allclose(v, [1.5 * 1 + 0.2 * 0.5, 1.5 * -2, 1.5 * 0.5, 1.5 * yaw_err + 0.2 * 0.2])
    v_ff = rows.pid_velocity(pose, vel, desired, dvel, kp_per_s=1.5, kd=0.2, feedforward=True)
    np.testing.assert_allclose(v_ff - v, dvel)


def test_wrap_angle_range():
    a = rows.wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi, 0.1, -0.1 - 2 * math.pi]))
    np.testing.assert_allclose(a, [math.pi, math.pi, math.pi, 0.1, -0.1])


def test_tilt_bounds_are_box_in_body_frame():
    # w_e = (2, −1) m/s body; T = 0.35 rad; K_a = 3; k = (0.5, 0.6); G = 9.81
    lo, hi = rows.tilt_velocity_box(np.array([2.0, -1.0]), 0.35, 3.0, np.array([0.5, 0.6]), np.array([9.81, 9.81]))
    np.testing.assert_allclose(lo, [2 + (-0.35 * 9.81 - 1.0) / 3, -1 + (-0.35 * 9.81 + 0.6) / 3])
    np.testing.assert_allclose(hi, [2 + (0.35 * 9.81 - 1.0) / 3, -1 + (0.35 * 9.81 + 0.6) / 3])
    # at each bound the tilt that (17)–(20) need is exactly ±T
    tilt_lo = rows.tilt_from_velocity(lo, np.array([2.0, -1.0]), 3.0, np.array([0.5, 0.6]), np.array([9.81, 9.81]))
    tilt_hi = rows.tilt_from_velocity(hi, np.array([2.0, -1.0]), 3.0, np.array([0.5, 0.6]), np.array([9.81, 9.81]))
    np.testing.assert_allclose(tilt_lo, [-0.35, -0.35])
    np.testing.assert_allclose(tilt_hi, [0.35, 0.35])


def test_body_rotation_rows():
    r = rows.body_rotation_rows(math.pi / 2)
    # world +y is body forward at ψ = π/2; world −x is body left
    np.testing.assert_allclose(r @ np.array([0, 1, 0, 0]), [1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ np.array([-1, 0, 0, 0]), [0, 1], atol=1e-12)


def _box_corners(rot, lo, hi):
    """(N, 4, 2) the horizontal corners of velocity_command_box's boxes, world frame."""
    corners = []
    for cx, cy in ((lo[:, 0], lo[:, 1]), (lo[:, 0], hi[:, 1]), (hi[:, 0], lo[:, 1]), (hi[:, 0], hi[:, 1])):
        u = np.stack([cx, cy, np.zeros_like(cx)], axis=1)
        corners.append(np.einsum("nkj,nk->nj", rot, u)[:, :2])
    return np.stack(corners, axis=1)


def test_velocity_command_box_lies_in_both_discs_and_holds_the_present_velocity():
    # ‖v_h‖ ≤ V and ‖v_h − c_h‖ ≤ aΔt at every corner; c (v_e brought into the limits) inside
    rng = np.random.default_rng(3)
    n = 400
    v_e = np.column_stack([rng.normal(0, 3, (n, 3)), rng.normal(0, 1, n)])
    v_e[:5, :2] = [[1.0, 5.0], [3.0, 0.0], [0.0, 0.0], [-2.1213, 2.1213], [40.0, -40.0]]
    target = np.column_stack([rng.normal(0, 4, (n, 3)), rng.normal(0, 1, n)])
    target[2] = 0.0
    rot, lo, hi, accel = rows.velocity_command_box(v_e, target, 3.0, 1.5, 1.0, 1.6, 2.5, 0.025)
    r = 2.5 * 0.025
    assert np.all(lo <= hi)
    sp = np.hypot(v_e[:, 0], v_e[:, 1])
    c = v_e[:, :2] * np.minimum(1.0, 3.0 / sp)[:, None]
    corners = _box_corners(rot, lo, hi)
    assert np.all(np.linalg.norm(corners, axis=2) <= 3.0 + 1e-12)
    assert np.all(np.linalg.norm(corners - c[:, None, :], axis=2) <= r + 1e-12)
    bc = np.einsum("nkj,nj->nk", rot[:, :2, :2], c)
    assert np.all((bc >= lo[:, :2] - 1e-12) & (bc <= hi[:, :2] + 1e-12))
    # vertical: its own speed limits and step; yaw rate: its own limit, no acceleration bound
    cz = np.clip(v_e[:, 2], -1.0, 1.5)
    np.testing.assert_allclose(lo[:, 2], np.maximum(-1.0, cz - r))
    np.testing.assert_allclose(hi[:, 2], np.minimum(1.5, cz + r))
    np.testing.assert_allclose(lo[:, 3], -1.6)
    np.testing.assert_allclose(hi[:, 3], 1.6)
    assert not accel[:, 3].any()
    # from rest towards +x: the box's corner is the full acceleration along +x
    rot1, lo1, hi1, _ = rows.velocity_command_box(np.zeros((1, 4)), np.array([[5.0, 0, 0, 0]]), 3.0, 1.5, 1.0,
                                                  1.6, 2.5, 0.025)
    far = _box_corners(rot1, lo1, hi1)[0]
    np.testing.assert_allclose(far[np.argmax(far[:, 0])], [r, 0.0], atol=1e-15)


def test_localization_gate():
    lo, hi = np.array([0.5, -2.0, -0.8, -1.0]), np.array([1.5, 2.0, 1.0, 1.0])
    flo, fhi = rows.localization_gate(True, np.full(4, 10.0), lo, hi)
    np.testing.assert_allclose(flo, lo)
    np.testing.assert_allclose(fhi, hi)
    slo, shi = rows.localization_gate(False, np.full(4, 10.0), lo, hi)
    # c = 0: pinned to the feasible point nearest zero (0.5 on axis 0: brake as hard as allowed)
    np.testing.assert_allclose(slo, [0.5, 0, 0, 0])
    np.testing.assert_allclose(shi, [0.5, 0, 0, 0])


def test_closing_speed_bound_matches_brute_force():
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(20, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    psi = 0.7
    b = np.array([[math.cos(psi), math.sin(psi), 0], [-math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    lo, hi = np.array([-1.0, -0.5, -0.8]), np.array([2.0, 0.7, 1.0])
    bound = rows.closing_speed_bound(normals, psi, lo, hi)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    v = corners @ b  # box coordinates back to world: v = Bᵀ w
    brute = (-(normals @ v.T)).max(axis=1)
    np.testing.assert_allclose(bound, brute)


def test_velocity_level_bound_with_reaction_time_hand_number():
    # gap 1 m, a_de 1 m/s², τ 0.4 s: v τ + v²/2a ≤ 1 → v = −0.4 + sqrt(0.16 + 2) = 1.0697 m/s
    # (sqrt(2) = 1.414 without the reaction time); the next step's bound is a_de Δt lower
    v = rows.velocity_level_bound(np.array([2.0]), 1.0, np.array([1.0]), 1.0, DT, reaction_s=0.4)
    v_max = -0.4 + math.sqrt(0.16 + 2.0)
    assert v_max == pytest.approx(1.0697, abs=5e-5)
    np.testing.assert_allclose(v, [v_max - 1.0 / 40])
    # flying v_max, the drone covers exactly the gap: τ v + v²/(2a) = 1
    assert 0.4 * v_max + v_max**2 / 2 == pytest.approx(1.0)
    # τ = 0 is the paper's bound, and inside d_safe the push-away is unchanged
    np.testing.assert_allclose(rows.velocity_level_bound(np.array([2.0, 0.5]), 1.0, np.array([1.0, 1.0]), 1.0, DT, 0.0),
                               rows.velocity_level_bound(np.array([2.0, 0.5]), 1.0, np.array([1.0, 1.0]), 1.0, DT))
    np.testing.assert_allclose(rows.velocity_level_bound(np.array([0.5]), 1.0, np.array([1.0]), 1.0, DT, 0.4),
                               [1.0 * -0.5 - 1.0 / 40])
