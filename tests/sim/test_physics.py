"""The physics against the analytic solution of its own model for constant commands.

Hand numbers use the bebop2 profile: k = (0.576335778073963, 0.584975281133000) 1/s, G = 9.81 m/s²,
attitude lag 0.15 s, vertical lag 0.3 s, yaw lag 0.2 s, max vertical accel 4 m/s².
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.errors import ShapeError
from showctl.platform.profile import PlatformProfile
from showctl.sim.physics import PhysicsState, QuadPhysics
from showctl.sim.truth import TruthModel

DT = 1.0 / 400.0
K_X, K_Y = 0.576335778073963, 0.584975281133000


def make(positions, profile=None, yaw=None, mode="attitude", dt=DT):
    prof = profile or PlatformProfile()
    st = PhysicsState.at_rest(np.asarray(positions, float), yaw)
    return QuadPhysics(st, TruthModel.from_profile(prof, st.n_drones), dt, mode)


def run(ph, u, seconds, ext=None):
    u = np.asarray(u, float)
    for _ in range(int(round(seconds / ph.dt_s))):
        ph.step(u, ext)


def test_tilt_lag_step_response():
    ph = make([[0, 0, 1.0]])
    run(ph, [[0.1, -0.05, 0, 0]], 0.15)  # one time constant
    e1 = 1 - math.exp(-1)  # 0.6321205588
    assert ph.state.tilt_rad[0] == pytest.approx([0.1 * e1, -0.05 * e1], abs=1e-12)
    assert ph.state.tilt_rad[0, 0] == pytest.approx(0.0632120559, abs=1e-9)


def test_tilt_is_clipped_to_the_vehicle_limit():
    ph = make([[0, 0, 1.0]])
    run(ph, [[1.0, -1.0, 0, 0]], 3.0)
    assert ph.state.tilt_rad[0] == pytest.approx([math.radians(20), -math.radians(20)], abs=1e-9)


def test_velocity_under_settled_tilt_with_drag():
    """v(t) = v_inf (1 − e^{−kt}), v_inf = G·tan(tilt)/k; x(t) = v_inf (t − (1 − e^{−kt})/k)."""
    ph = make([[0, 0, 2.0]])
    ph.state.tilt_rad[:] = [0.1, 0.0]  # tilt settled at the command
    run(ph, [[0.1, 0, 0, 0]], 2.0)
    v_inf = 9.81 * math.tan(0.1) / K_X
    assert v_inf == pytest.approx(1.70782, abs=1e-5)  # hand: 9.81·0.1003347/0.5763358
    decay = math.exp(-K_X * 2.0)
    assert ph.state.velocity_mps[0, 0] == pytest.approx(v_inf * (1 - decay), abs=1e-9)
    assert ph.state.position_m[0, 0] == pytest.approx(v_inf * (2.0 - (1 - decay) / K_X), abs=1e-9)
    assert ph.state.velocity_mps[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert ph.state.position_m[0, 2] == pytest.approx(2.0, abs=1e-12)  # altitude held


def test_acceleration_uses_tan_not_small_angle():
    ph = make([[0, 0, 2.0]], dt=0.01)  # exact for a settled tilt: the step size does not matter
    ph.state.tilt_rad[:] = [0.0, 0.3]
    run(ph, [[0.0, 0.3, 0, 0]], 40.0)  # terminal speed
    v = ph.state.velocity_mps[0, 1]
    assert v == pytest.approx(9.81 * math.tan(0.3) / K_Y, rel=1e-6)  # 5.2045 m/s
    assert abs(v - 9.81 * 0.3 / K_Y) > 0.15  # the LP's model would say 5.031 m/s


def test_tilt_directions_at_yaw_pi_over_2():
    """At ψ = π/2 body +x is world +y and body +y is world −x."""
    ph = make([[0, 0, 1.0], [0, 0, 1.0]], yaw=[math.pi / 2, math.pi / 2])
    run(ph, [[0.1, 0, 0, 0], [0, 0.1, 0, 0]], 1.0)
    v = ph.state.velocity_mps
    assert v[0, 1] > 0.3 and abs(v[0, 0]) < 1e-9  # tilt_fwd → +y (north)
    assert v[1, 0] < -0.3 and abs(v[1, 1]) < 1e-9  # tilt_left → −x (west)
    p = ph.state.position_m
    assert p[0, 1] > 0.1 and abs(p[0, 0]) < 1e-9
    assert p[1, 0] < -0.1 and abs(p[1, 1]) < 1e-9


def test_tilt_directions_at_yaw_minus_3pi_over_4():
    ph = make([[0, 0, 1.0]], yaw=[-3 * math.pi / 4])
    run(ph, [[0.1, 0, 0, 0]], 1.0)
    v = ph.state.velocity_mps[0]
    assert v[0] < 0 and v[1] < 0 and v[0] == pytest.approx(v[1], rel=1e-9)  # south-west
    p = ph.state.position_m[0]
    assert p[0] < 0 and p[1] < 0 and p[0] == pytest.approx(p[1], rel=1e-9)


def test_vertical_lag_step_response():
    """vz(t) = c (1 − e^{−t/τ}); z(t) = z0 + c (t − τ (1 − e^{−t/τ}))."""
    ph = make([[0, 0, 1.0]])
    run(ph, [[0, 0, 0.5, 0]], 0.6)
    e = math.exp(-0.6 / 0.3)
    assert ph.state.velocity_mps[0, 2] == pytest.approx(0.5 * (1 - e), abs=1e-12)
    assert ph.state.position_m[0, 2] == pytest.approx(1.0 + 0.5 * (0.6 - 0.3 * (1 - e)), abs=1e-12)


def test_vertical_speed_command_is_clipped_to_the_vehicle_limits():
    ph = make([[0, 0, 5.0]])
    run(ph, [[0, 0, -3.0, 0]], 4.0)
    assert ph.state.velocity_mps[0, 2] == pytest.approx(-0.8, abs=1e-4)


def test_thrust_saturation_bounds_climb_acceleration():
    """With a_v = 1 m/s² the lag wants (1 − 0)/0.3 = 3.3 m/s²: the climb ramps at 1 m/s² instead."""
    ph = make([[0, 0, 1.0]], profile=PlatformProfile(max_vertical_accel_mps2=1.0))
    run(ph, [[0, 0, 1.0, 0]], 0.4)  # saturated while vz < 0.7
    assert ph.state.velocity_mps[0, 2] == pytest.approx(0.4, abs=1e-12)
    assert ph.state.position_m[0, 2] == pytest.approx(1.0 + 0.5 * 0.4**2, abs=1e-12)


def test_steep_tilt_costs_altitude_when_thrust_saturates():
    """a_v = 0.5: |f| ≤ 10.31 m/s²; at 20° on both axes f_z ≤ 10.31/√(1 + 2 tan²20°) = 9.1669 < g."""
    prof = PlatformProfile(max_vertical_accel_mps2=0.5)
    t20 = math.radians(20)
    ph = make([[0, 0, 3.0]], profile=prof)
    ph.state.tilt_rad[:] = [t20, t20]
    run(ph, [[t20, t20, 0, 0]], 0.2)
    fz_max = (9.81 + 0.5) / math.sqrt(1 + 2 * math.tan(t20) ** 2)
    assert fz_max == pytest.approx(9.16689, abs=1e-4)
    assert ph.state.velocity_mps[0, 2] == pytest.approx((fz_max - 9.81) * 0.2, abs=1e-9)
    # and the horizontal push is G·tan(tilt)·f_z/g, smaller than at full thrust
    ax0 = 9.81 * math.tan(t20) * fz_max / 9.81
    assert ph.state.velocity_mps[0, 0] == pytest.approx(ax0 * (1 - math.exp(-K_X * 0.2)) / K_X, rel=1e-6)


def test_yaw_rate_lag_and_yaw():
    ph = make([[0, 0, 1.0]])
    run(ph, [[0, 0, 0, 1.0]], 0.4)
    e = math.exp(-0.4 / 0.2)
    assert ph.state.yaw_rate_radps[0] == pytest.approx(1.0 - e, abs=1e-12)
    assert ph.state.yaw_rad[0] == pytest.approx(0.4 - 0.2 * (1 - e), abs=1e-12)


def test_yaw_wraps():
    ph = make([[0, 0, 1.0]], yaw=[3.0])
    run(ph, [[0, 0, 0, 1.5]], 1.0)
    assert -math.pi < ph.state.yaw_rad[0] < 0  # passed +π


def test_drone_on_the_ground_rests_and_does_not_slide():
    ph = make([[1.0, 2.0, 0.0], [0, 0, 0.0]])
    assert ph.state.on_ground.all()
    run(ph, [[0.3, 0.3, 0.0, 1.0], [0.3, -0.2, -0.5, 0.0]], 2.0)
    assert ph.state.position_m.tolist() == [[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]]
    assert not ph.state.velocity_mps.any() and not ph.state.tilt_rad.any()
    assert ph.state.yaw_rad.tolist() == [0.0, 0.0]
    assert ph.state.on_ground.all()


def test_take_off_follows_the_vertical_lag():
    ph = make([[0, 0, 0.0]])
    run(ph, [[0, 0, 0.5, 0]], 0.6)
    e = math.exp(-2.0)
    assert not ph.state.on_ground[0]
    assert ph.state.position_m[0, 2] == pytest.approx(0.5 * (0.6 - 0.3 * (1 - e)), abs=1e-12)


def test_landing_stops_on_the_ground_without_sliding():
    ph = make([[0, 0, 0.3]])
    ph.state.velocity_mps[0] = [1.0, 0.0, 0.0]
    z_min = np.inf
    for _ in range(int(3.0 / DT)):
        ph.step(np.array([[0.05, 0.0, -0.8, 0.0]]))
        z_min = min(z_min, ph.state.position_m[0, 2])
    assert z_min == 0.0  # reached, never below
    assert ph.state.on_ground[0]
    x_landed = ph.state.position_m[0, 0]
    run(ph, [[0.2, 0.0, -0.8, 0.0]], 1.0)
    assert ph.state.position_m[0].tolist() == [x_landed, 0.0, 0.0]
    assert not ph.state.velocity_mps.any()


def test_motors_off_free_fall_then_rest():
    ph = make([[0, 0, 2.0]])
    ph.stop_motors(np.array([True]))
    run(ph, [[0, 0, 1.0, 0]], 0.5)  # commands are irrelevant without motors
    assert ph.state.position_m[0, 2] == pytest.approx(2.0 - 0.5 * 9.81 * 0.25, abs=1e-9)
    run(ph, [[0, 0, 1.0, 0]], 1.0)
    assert ph.state.position_m[0, 2] == 0.0 and ph.state.on_ground[0]
    run(ph, [[0, 0, 1.0, 0]], 1.0)
    assert ph.state.position_m[0, 2] == 0.0  # never takes off again


def test_wind_on_a_level_hovering_drone():
    """Constant wind a: x(t) = (a/k)(t − (1 − e^{−kt})/k) at ψ = 0."""
    ph = make([[0, 0, 1.0]])
    run(ph, [[0, 0, 0, 0]], 2.0, ext=np.array([[0.2, 0.0]]))
    x = 0.2 / K_X * (2.0 - (1 - math.exp(-2 * K_X)) / K_X)
    assert ph.state.position_m[0, 0] == pytest.approx(x, abs=1e-9)


def test_velocity_mode_lag_with_acceleration_limit():
    """τ = 0.3 s, limit 2.5 m/s²: ramp at 2.5 until v = 0.25 m/s (t = 0.1 s), then
    v = 1 − 0.75·e^{−(t − 0.1)/0.3}."""
    from showctl.platform.profile import PROFILES

    prof = PROFILES["generic_velocity"]
    ph = make([[0, 0, 1.0]], profile=prof, mode="velocity", yaw=[0.7])
    run(ph, [[1.0, 0.0, 0.0, 0.0]], 0.05)
    assert ph.state.velocity_mps[0, 0] == pytest.approx(0.125, abs=1e-9)
    run(ph, [[1.0, 0.0, 0.0, 0.0]], 0.55)
    assert ph.state.velocity_mps[0, 0] == pytest.approx(1 - 0.75 * math.exp(-0.5 / 0.3), abs=2e-3)
    assert ph.state.velocity_mps[0, 1] == pytest.approx(0.0, abs=1e-9)  # world frame, any yaw


def test_nan_command_is_ignored():
    ph = make([[0, 0, 1.0]])
    run(ph, [[np.nan, 0.0, np.inf, 0.0]], 0.5)
    assert np.all(np.isfinite(ph.state.position_m))
    assert ph.state.position_m[0].tolist() == [0.0, 0.0, 1.0]


def test_bad_shapes_raise():
    ph = make([[0, 0, 1.0]])
    with pytest.raises(ShapeError):
        ph.step(np.zeros((2, 4)))
    with pytest.raises(ShapeError):
        PhysicsState.at_rest(np.zeros((3, 2)))


def test_body_to_world_at_a_generic_yaw_matches_the_rotated_analytic_solution():
    """ψ = π/6, settled tilt (0.1, 0.05): body axes evolve independently, world = R(ψ)·body."""
    psi, t = math.pi / 6, 1.5
    ph = make([[0, 0, 1.0]], yaw=[psi])
    ph.state.tilt_rad[:] = [0.1, 0.05]
    run(ph, [[0.1, 0.05, 0, 0]], t)
    vb, pb = [], []
    for tilt, k in ((0.1, K_X), (0.05, K_Y)):
        v_inf = 9.81 * math.tan(tilt) / k
        vb.append(v_inf * (1 - math.exp(-k * t)))
        pb.append(v_inf * (t - (1 - math.exp(-k * t)) / k))
    rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    assert ph.state.velocity_mps[0, :2] == pytest.approx(rot @ vb, abs=1e-9)
    assert ph.state.position_m[0, :2] == pytest.approx(rot @ pb, abs=1e-9)
