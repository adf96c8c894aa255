"""Golden vectors of the MAVLink encode/decode path (pure; no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from showctl import frames
from showctl.fleet import mavlink_codec as codec
from showctl.fleet.sim import SimFleet
from showctl.platform.profile import load_profile
from showctl.virtual.autopilot import VirtualAutopilot


def _rotate_wxyz(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vector v into the world by unit quaternion q = (w, x, y, z) (independent of
    showctl.frames: the Hamilton product written out)."""
    w, x, y, z = q
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return r @ v


YAW_ENU = math.pi / 3  # 60° CCW from east: the nose points east-north-east


def test_tilt_fwd_golden_vector_roll_pitch_quaternion() -> None:
    tgt = codec.encode_attitude_command([0.1, 0.0, 0.0, 0.0], YAW_ENU, 1.0, 0.8)
    # The frames module's prediction: roll = −tilt_left = 0, pitch = −tilt_fwd, yaw_NED = π/2 − ψ.
    np.testing.assert_allclose(tgt.q_wxyz, frames.mavlink_attitude_quat(0.1, 0.0, YAW_ENU), atol=1e-15)
    rpy = frames.euler_from_quat_wxyz(tgt.q_wxyz)
    np.testing.assert_allclose(rpy, [0.0, -0.1, math.pi / 6], atol=1e-12)
    # Written-out golden numbers: q = q_z(π/6) ⊗ q_y(−0.1).
    c_y, s_y, c_p, s_p = math.cos(math.pi / 12), math.sin(math.pi / 12), math.cos(-0.05), math.sin(-0.05)
    np.testing.assert_allclose(tgt.q_wxyz, [c_y * c_p, -s_y * s_p, c_y * s_p, s_y * c_p], atol=1e-12)
    assert tgt.type_mask == 7 and tgt.thrust == 0.5


@pytest.mark.parametrize("tilt, body_dir", [((0.1, 0.0), (1.0, 0.0)), ((0.0, 0.1), (0.0, 1.0)),
                                            ((-0.1, 0.0), (-1.0, 0.0)), ((0.0, -0.1), (0.0, -1.0))])
def test_thrust_vector_points_along_the_commanded_body_axis(tilt, body_dir) -> None:
    """Physically: the thrust (−z_FRD) of the commanded attitude leans toward the commanded
    FLU body direction, at a yaw other than 0."""
    tgt = codec.encode_attitude_command([tilt[0], tilt[1], 0.0, 0.0], YAW_ENU, 1.0, 0.8)
    thrust_ned = _rotate_wxyz(tgt.q_wxyz, np.array([0.0, 0.0, -1.0]))
    thrust_enu = frames.ned_to_enu(thrust_ned)
    c, s = math.cos(YAW_ENU), math.sin(YAW_ENU)
    want = np.array([c * body_dir[0] - s * body_dir[1], s * body_dir[0] + c * body_dir[1]])
    horiz = thrust_enu[:2] / np.linalg.norm(thrust_enu[:2])
    np.testing.assert_allclose(horiz, want, atol=1e-12)
    assert thrust_enu[2] > 0.99


def test_attitude_mask_is_seven_the_firmware_refuses_three() -> None:
    """ArduCopter takes all three body rates or none: mask 3 (a yaw rate alone) is refused, 7 taken."""
    assert codec.ATTITUDE_TYPE_MASK == 7
    tgt = codec.encode_attitude_command([0.0, 0.1, 0.5, 0.3], YAW_ENU, 1.0, 0.8)
    assert tgt.type_mask == 7
    np.testing.assert_array_equal(tgt.body_rates_frd_radps, [0.0, 0.0, 0.0])
    # golden: the second row of docs/mavlink.md's table (yaw target π/3; the yaw rate moves the target)
    np.testing.assert_allclose(tgt.q_wxyz, [0.964719, -0.048276, -0.012936, 0.258496], atol=5e-7)
    assert tgt.thrust == pytest.approx(0.75)
    assert codec.attitude_target_acceptable(tgt.q_wxyz, 7) is None
    assert codec.attitude_target_acceptable(tgt.q_wxyz, 3) == "body rates partly ignored (type_mask 3)"
    assert codec.attitude_target_acceptable(tgt.q_wxyz, 0) is None
    assert codec.attitude_target_acceptable(tgt.q_wxyz * 1.01, 7) == "quaternion not unit length"
    assert codec.attitude_target_acceptable(tgt.q_wxyz, 7 | 64) == "thrust ignored"


def test_yaw_target_integrates_the_yaw_rate_within_a_lead_bound() -> None:
    # hand numbers: 0.3 rad/s for 0.025 s from a target equal to the yaw → +0.0075 rad
    t = codec.advance_yaw_target(np.array([1.0]), np.array([1.0]), np.array([0.3]), 0.025)
    assert t[0] == pytest.approx(1.0075, abs=1e-15)
    # a NaN target starts at the present yaw; the lead is clipped to 30° (a vehicle that lags)
    t = codec.advance_yaw_target(np.array([np.nan, 1.0]), np.array([0.5, 0.0]), np.array([0.0, 0.0]), 0.025)
    np.testing.assert_allclose(t, [0.5, math.radians(30.0)], atol=1e-15)
    # across ±π: wraps, stays the short way round
    t = codec.advance_yaw_target(np.array([3.1]), np.array([3.1]), np.array([2.0]), 0.05)
    assert t[0] == pytest.approx(3.2 - 2 * math.pi, abs=1e-12)
    # the quaternion carries the target: yaw_NED = π/2 − ψ
    tgt = codec.encode_attitude_command([0.0, 0.0, 0.0, 0.0], 0.2, 1.0, 0.8)
    assert frames.euler_from_quat_wxyz(tgt.q_wxyz)[2] == pytest.approx(math.pi / 2 - 0.2, abs=1e-12)


@pytest.mark.parametrize("vz, thrust", [(0.0, 0.5), (1.2, 1.0), (0.6, 0.75), (2.0, 1.0),
                                        (-0.6, 0.0), (-0.3, 0.25), (-5.0, 0.0)])
def test_thrust_is_climb_rate_scaled_by_the_vehicle_speeds(vz, thrust) -> None:
    # climb 1.2 m/s (WPNAV_SPEED_UP 120), descent 0.6 m/s (WPNAV_SPEED_DN 60): they differ.
    assert codec.thrust_from_climb_rate(vz, 1.2, 0.6) == pytest.approx(thrust, abs=1e-12)
    if 0.0 < thrust < 1.0 or vz == 0.0:
        assert codec.climb_rate_from_thrust(thrust, 1.2, 0.6) == pytest.approx(vz, abs=1e-12)


def test_decoded_tilt_fwd_accelerates_the_sim_along_plus_x_body() -> None:
    """Encode tilt_fwd > 0 at yaw ψ, decode as the virtual drone does, fly the simulator."""
    prof = load_profile("bebop2")
    tgt = codec.encode_attitude_command([0.15, 0.0, 0.0, 0.0], YAW_ENU, 1.0, 0.8)
    ap = VirtualAutopilot(command_mode="attitude", custom_mode=codec.ARDUCOPTER_MODE_GUIDED_NOGPS)
    ap.armed, ap.phase = True, "flying"
    assert ap.attitude_target(0.0, tgt.q_wxyz, float(tgt.body_rates_frd_radps[2]), tgt.thrust,
                              tgt.type_mask, YAW_ENU)
    u = ap.sim_command(0.0, 2.0, np.zeros(3), YAW_ENU, False)
    np.testing.assert_allclose(u, [0.15, 0.0, 0.0, 0.0], atol=1e-12)
    sim = SimFleet(np.array([[0.0, 0.0, 2.0]]), prof, "ideal", initial_yaw_rad=np.array([YAW_ENU]))
    sim.send(0.0, u[None, :])
    sim.advance_to(0.5)
    v = sim.state.velocity_mps[0]
    body_x = np.array([math.cos(YAW_ENU), math.sin(YAW_ENU)])
    body_y = np.array([-math.sin(YAW_ENU), math.cos(YAW_ENU)])
    assert v[:2] @ body_x > 0.3
    assert abs(v[:2] @ body_y) < 1e-6
    assert abs(v[2]) < 0.05


def test_velocity_command_golden_vector() -> None:
    assert codec.VELOCITY_TYPE_MASK == 0b101_1100_0111 == 1479
    vx, vy, vz, r = codec.encode_velocity_command([1.0, 2.0, 3.0, 0.5])
    assert (vx, vy, vz, r) == (2.0, 1.0, -3.0, -0.5)
    np.testing.assert_array_equal(
        codec.decode_velocity_target(vx, vy, vz, r, codec.VELOCITY_TYPE_MASK), [1.0, 2.0, 3.0, 0.5])
    assert codec.velocity_type_mask_is_usable(codec.VELOCITY_TYPE_MASK)
    assert not codec.velocity_type_mask_is_usable(0)  # a position setpoint


def test_telemetry_golden_vector_decodes_back_exactly() -> None:
    p, v = np.array([1.0, 2.0, 3.0]), np.array([0.1, -0.2, 0.3])
    lpn = codec.encode_local_position(p, v)
    assert lpn == (2.0, 1.0, -3.0, -0.2, 0.1, -0.3)
    p2, v2 = codec.decode_local_position(*lpn)
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_array_equal(v2, v)
    att = codec.encode_attitude(0.0, 0.0, YAW_ENU, 0.2)
    np.testing.assert_allclose(att, (0.0, -0.0, math.pi / 6, 0.0, 0.0, -0.2), atol=1e-15)
    tf, tl, yaw, rate = codec.decode_attitude(*att)
    assert (tf, tl) == (0.0, 0.0)
    assert yaw == pytest.approx(YAW_ENU, abs=1e-15) and rate == pytest.approx(0.2, abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-math.pi, math.pi), st.floats(-2, 2))
def test_attitude_round_trip(tilt_fwd, tilt_left, yaw, rate) -> None:
    tf, tl, y, r = codec.decode_attitude(*codec.encode_attitude(tilt_fwd, tilt_left, yaw, rate))
    assert tf == pytest.approx(tilt_fwd, abs=1e-12) and tl == pytest.approx(tilt_left, abs=1e-12)
    assert abs(frames.wrap_angle(y - yaw)) < 1e-12
    assert r == pytest.approx(rate, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-0.79, 0.99), st.floats(-1.5, 1.5),
       st.floats(-math.pi, math.pi))
def test_attitude_command_round_trip(tilt_fwd, tilt_left, vz, rate, yaw) -> None:
    target = float(codec.advance_yaw_target(np.array([yaw]), np.array([yaw]), np.array([rate]), 0.1)[0])
    tgt = codec.encode_attitude_command([tilt_fwd, tilt_left, vz, rate], target, 1.0, 0.8)
    u = codec.decode_attitude_target(tgt.q_wxyz, tgt.body_rates_frd_radps[2], tgt.thrust,
                                     tgt.type_mask, 1.0, 0.8, yaw, yaw_gain_per_s=10.0)
    # tilt and climb exactly; the yaw rate as the vehicle tracks the target 0.1 s ahead (gain 10/s)
    np.testing.assert_allclose(u[:3], [tilt_fwd, tilt_left, vz], atol=1e-9)
    assert u[3] == pytest.approx(rate, abs=1e-9)


def test_vision_position_golden_vector() -> None:
    x, y, z, roll, pitch, yaw = codec.encode_vision_position([1.0, 2.0, 3.0, 0.0])
    assert (x, y, z, roll, pitch) == (2.0, 1.0, -3.0, 0.0, 0.0)
    assert yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(codec.decode_vision_position(x, y, z, yaw), [1.0, 2.0, 3.0, 0.0],
                               atol=1e-15)


def test_ekf_health_rule() -> None:
    assert codec.ekf_position_healthy(codec.EKF_HEALTHY_FLAGS, 0.1, 0.1)
    assert not codec.ekf_position_healthy(codec.EKF_DEAD_RECKONING_FLAGS, 0.1, 0.1)
    assert not codec.ekf_position_healthy(codec.EKF_HEALTHY_FLAGS, 1.5, 0.1)  # innovations failing
    assert not codec.ekf_position_healthy(codec.EKF_HEALTHY_FLAGS | codec.EKF_CONST_POS_MODE, 0.1, 0.1)
    assert not codec.ekf_position_healthy(codec.EKF_HEALTHY_FLAGS | codec.EKF_UNINITIALIZED, 0.1, 0.1)
    assert codec.estimator_position_healthy(8 | 32, 0.2, 0.2)
    assert not codec.estimator_position_healthy(8 | 32 | 128, 0.2, 0.2)
    assert not codec.estimator_position_healthy(32, 0.2, 0.2)


def test_battery_fraction() -> None:
    assert codec.battery_fraction(73) == 0.73
    assert math.isnan(codec.battery_fraction(-1))
