"""Frame conversions: golden vectors (worked by hand in the comments), handedness, round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from showctl import frames as F
from showctl.errors import ShapeError

S = math.sqrt(0.5)  # cos 45° = sin 45°
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


def rot_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body → world) of a unit quaternion (w, x, y, z), written out by hand."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# --- wrap ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "angle, wrapped",
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
     (0.5 + 2 * math.pi, 0.5), (-1.5 * math.pi, 0.5 * math.pi), (1.5 * math.pi, -0.5 * math.pi)],
)
def test_wrap_angle_golden(angle, wrapped):
    assert F.wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = F.wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


# --- ENU ↔ NED --------------------------------------------------------------------------------
def test_enu_to_ned_golden():
    # x east 1, y north 2, z up 3 → north 2, east 1, down −3
    np.testing.assert_array_equal(F.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(F.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    # a velocity: climbing at 0.5 m/s while flying east at 1 m/s
    np.testing.assert_array_equal(F.enu_to_ned([1.0, 0.0, 0.5]), [0.0, 1.0, -0.5])


@pytest.mark.parametrize(
    "yaw_enu, yaw_ned",
    [(0.0, math.pi / 2),            # facing east: heading 90°
     (math.pi / 2, 0.0),            # facing north: heading 0°
     (math.pi, -math.pi / 2),       # facing west: heading −90° (270°)
     (-math.pi / 2, math.pi),       # facing south: heading 180°
     (math.pi / 4, math.pi / 4)],   # north-east: 45° in both
)
def test_yaw_enu_ned_golden(yaw_enu, yaw_ned):
    assert F.yaw_enu_to_ned(yaw_enu) == pytest.approx(yaw_ned, abs=1e-12)
    assert F.wrap_angle(F.yaw_ned_to_enu(yaw_ned) - yaw_enu) == pytest.approx(0.0, abs=1e-12)


def test_yaw_rate_negated():
    # turning left (CCW seen from above) is a positive ENU rate and a negative NED rate
    assert F.yaw_rate_enu_to_ned(0.3) == -0.3
    assert F.yaw_rate_ned_to_enu(-0.3) == 0.3


# --- ENU ↔ NWU (Skybrush) ---------------------------------------------------------------------
def test_enu_to_nwu_golden():
    # east 1, north 2, up 3 → north 2, west −1, up 3
    np.testing.assert_array_equal(F.enu_to_nwu([1.0, 2.0, 3.0]), [2.0, -1.0, 3.0])
    np.testing.assert_array_equal(F.nwu_to_enu([2.0, -1.0, 3.0]), [1.0, 2.0, 3.0])
    # the Skybrush fixture's home (17.5 N, 10 W, 0) is 10 m west = x −10, 17.5 m north
    np.testing.assert_array_equal(F.nwu_to_enu([17.5, 10.0, 0.0]), [-10.0, 17.5, 0.0])


@pytest.mark.parametrize(
    "yaw_enu, yaw_nwu",
    [(0.0, -math.pi / 2), (math.pi / 2, 0.0), (math.pi, math.pi / 2), (-math.pi / 2, math.pi)],
)
def test_yaw_enu_nwu_golden(yaw_enu, yaw_nwu):
    assert F.yaw_enu_to_nwu(yaw_enu) == pytest.approx(yaw_nwu, abs=1e-12)
    assert F.wrap_angle(F.yaw_nwu_to_enu(yaw_nwu) - yaw_enu) == pytest.approx(0.0, abs=1e-12)


def test_nwu_yaw_agrees_with_position_map():
    # a heading ψ points along (cos ψ, sin ψ); the mapped heading must point along the mapped vector
    for psi in np.linspace(-3, 3, 13):
        d = F.enu_to_nwu([math.cos(psi), math.sin(psi), 0.0])
        q = F.yaw_enu_to_nwu(psi)
        np.testing.assert_allclose(d[:2], [math.cos(q), math.sin(q)], atol=1e-12)


# --- body frames and tilt ----------------------------------------------------------------------
def test_flu_frd_golden():
    np.testing.assert_array_equal(F.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(F.frd_to_flu([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])
    # body rates (p, q, r): roll rate the same, pitch and yaw rates negated
    np.testing.assert_array_equal(F.flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])


def test_tilt_roll_pitch_golden():
    assert F.tilt_to_roll_pitch(0.1, 0.2) == (-0.2, -0.1)
    assert F.roll_pitch_to_tilt(-0.2, -0.1) == (0.1, 0.2)


def test_tilt_fwd_pushes_forward_in_ned():
    # facing north (ENU yaw π/2 → NED yaw 0), tilt_fwd 0.1: pitch −0.1 (nose down).
    # Thrust is −z_FRD; Ry(−0.1) @ (0, 0, −1) = (sin 0.1, 0, −cos 0.1): north, i.e. forward.
    q = F.mavlink_attitude_quat(0.1, 0.0, math.pi / 2)
    thrust = rot_wxyz(q) @ [0.0, 0.0, -1.0]
    np.testing.assert_allclose(thrust, [math.sin(0.1), 0.0, -math.cos(0.1)], atol=1e-12)


def test_tilt_left_pushes_left_in_ned():
    # facing north, tilt_left 0.1: roll −0.1 (left side down); Rx(−0.1) @ (0, 0, −1)
    # = (0, −sin 0.1, −cos 0.1): the east component is negative, i.e. west = the drone's left.
    q = F.mavlink_attitude_quat(0.0, 0.1, math.pi / 2)
    thrust = rot_wxyz(q) @ [0.0, 0.0, -1.0]
    np.testing.assert_allclose(thrust, [0.0, -math.sin(0.1), -math.cos(0.1)], atol=1e-12)


# --- quaternions --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "rpy, wxyz",
    [((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
     ((0.0, 0.0, math.pi / 2), (S, 0.0, 0.0, S)),    # cos 45°, sin 45° about z
     ((math.pi / 2, 0.0, 0.0), (S, S, 0.0, 0.0)),
     ((0.0, math.pi / 2, 0.0), (S, 0.0, S, 0.0)),
     ((0.0, 0.0, math.pi), (0.0, 0.0, 0.0, 1.0))],
)
def test_quaternion_golden(rpy, wxyz):
    np.testing.assert_allclose(F.quat_wxyz_from_euler(*rpy), wxyz, atol=1e-12)
    w, x, y, z = wxyz
    np.testing.assert_allclose(F.quat_xyzw_from_euler(*rpy), (x, y, z, w), atol=1e-12)


def test_mavlink_quat_facing_east():
    # ENU yaw 0 = east = NED heading 90°: q = (cos 45°, 0, 0, sin 45°) and the nose points east
    q = F.mavlink_attitude_quat(0.0, 0.0, 0.0)
    np.testing.assert_allclose(q, [S, 0, 0, S], atol=1e-12)
    np.testing.assert_allclose(rot_wxyz(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_foxglove_yaw_quat_golden():
    np.testing.assert_allclose(F.foxglove_yaw_quat(math.pi / 2), [0, 0, S, S], atol=1e-12)
    np.testing.assert_allclose(F.foxglove_yaw_quat(0.0), [0, 0, 0, 1], atol=1e-12)
    # ENU yaw π/2 turns the FLU nose (+x) to north (+y)
    np.testing.assert_allclose(
        rot_wxyz(F.xyzw_to_wxyz(F.foxglove_yaw_quat(math.pi / 2))) @ [1, 0, 0], [0, 1, 0], atol=1e-12
    )


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_quaternion_round_trip(r, p, y):
    q = F.quat_wxyz_from_euler(r, p, y)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(F.euler_from_quat_wxyz(q), [r, p, y], atol=1e-9)
    np.testing.assert_allclose(F.xyzw_to_wxyz(F.wxyz_to_xyzw(q)), q)


# --- handedness ----------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [F.ENU_TO_NED, F.ENU_TO_NWU, F.NWU_TO_ENU, F.FLU_TO_FRD])
def test_every_position_map_is_a_rotation(m):
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-15)


def test_matrices_match_functions():
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(F.enu_to_ned(v), v @ F.ENU_TO_NED.T)
    np.testing.assert_allclose(F.enu_to_nwu(v), v @ F.ENU_TO_NWU.T)
    np.testing.assert_allclose(F.nwu_to_enu(v), v @ F.NWU_TO_ENU.T)
    np.testing.assert_allclose(F.flu_to_frd(v), v @ F.FLU_TO_FRD.T)


def test_negating_only_z_would_mirror_the_show():
    naive = np.diag([1.0, 1.0, -1.0])  # "ENU → z down" done wrong
    assert np.linalg.det(naive) == pytest.approx(-1.0)
    # Three drones counter-clockwise seen from above (east, north, west of the origin):
    a, b, c = np.array([1.0, 0, 1]), np.array([0, 1.0, 1]), np.array([-1.0, 0, 1])
    up_enu = np.array([0, 0, 1.0])

    def turn_seen_from_up(m):  # > 0: counter-clockwise seen from "up" of the target frame
        pa, pb, pc = m @ a, m @ b, m @ c
        return np.dot(np.cross(pb - pa, pc - pa), m @ up_enu)

    assert turn_seen_from_up(np.eye(3)) > 0
    assert turn_seen_from_up(F.ENU_TO_NED) > 0  # still counter-clockwise: the same show
    assert turn_seen_from_up(F.ENU_TO_NWU) > 0
    assert turn_seen_from_up(naive) < 0  # mirrored: the show flies the other way round


# --- shapes and round trips -----------------------------------------------------------------------
def test_vectorized_over_leading_axes():
    v = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    out = F.enu_to_ned(v)
    assert out.shape == (2, 4, 3)
    np.testing.assert_array_equal(out[1, 2], F.enu_to_ned(v[1, 2]))
    assert F.quat_wxyz_from_euler(np.zeros(7), 0.0, np.ones(7)).shape == (7, 4)
    assert F.foxglove_yaw_quat(np.zeros((2, 3))).shape == (2, 3, 4)
    assert np.shape(F.yaw_enu_to_ned(np.zeros(5))) == (5,)


def test_input_not_modified_and_bad_shape():
    v = np.array([1.0, 2.0, 3.0])
    F.enu_to_ned(v)
    np.testing.assert_array_equal(v, [1.0, 2.0, 3.0])
    with pytest.raises(ShapeError):
        F.enu_to_ned(np.zeros((4, 2)))
    with pytest.raises(ShapeError):
        F.euler_from_quat_wxyz(np.zeros(3))


@given(vec3)
def test_round_trips(v):
    np.testing.assert_allclose(F.ned_to_enu(F.enu_to_ned(v)), v)
    np.testing.assert_allclose(F.nwu_to_enu(F.enu_to_nwu(v)), v)
    np.testing.assert_allclose(F.frd_to_flu(F.flu_to_frd(v)), v)
    assert np.linalg.norm(F.enu_to_nwu(v)) == pytest.approx(np.linalg.norm(v))
