"""Golden vectors of the show frame (showctl.fleet.origin): geodetic ↔ show ENU, the heading of +y."""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.fleet.origin import ShowOrigin, VehicleFrame, geo_from_show, show_from_geo

CMAC = dict(latitude_deg=-35.363261, longitude_deg=149.165230, altitude_m=584.0)


@pytest.mark.parametrize("heading, enu, show", [
    (0.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),      # +y north: the show frame is geographic ENU
    (90.0, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),     # +y east: east is upstage
    (90.0, (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),    # ... and north is show −x
    (30.0, (0.0, 1.0, 2.0), (-0.5, math.sqrt(3) / 2, 2.0)),  # +y 30° east of north
])
def test_heading_of_plus_y_rotates_east_north_into_the_show(heading, enu, show) -> None:
    h = math.radians(heading)
    np.testing.assert_allclose(show_from_geo(np.array(enu), h), show, atol=1e-15)
    np.testing.assert_allclose(geo_from_show(np.array(show), h), enu, atol=1e-15)


def test_show_point_to_geodetic_and_back() -> None:
    o = ShowOrigin(**CMAC, heading_deg=90.0)
    lat, lon, alt = o.geodetic(np.array([0.0, 10.0, 0.0]))  # 10 m upstage = 10 m east
    assert lat == pytest.approx(CMAC["latitude_deg"], abs=1e-9)
    # one degree of longitude at 35.36° S is 111,320 m·cos(lat)·(WGS-84 correction) ≈ 90,950 m
    assert (lon - CMAC["longitude_deg"]) * 90_950 == pytest.approx(10.0, rel=2e-3)
    assert alt == pytest.approx(584.0, abs=1e-5)
    np.testing.assert_allclose(o.enu_offset_m(lat, lon, alt), [10.0, 0.0, 0.0], atol=1e-6)


def test_gps_vehicle_frame_maps_its_local_pose_into_the_show() -> None:
    o = ShowOrigin(**CMAC, heading_deg=90.0)
    lat, lon, alt = o.geodetic(np.array([3.0, 4.0, 0.0]))  # the vehicle's EKF origin at show (3, 4)
    f = VehicleFrame.from_ekf_origin(o, lat, lon, alt)
    np.testing.assert_allclose(f.offset_m, [3.0, 4.0, 0.0], atol=1e-6)
    assert f.yaw_rad == pytest.approx(math.pi / 2)
    # the vehicle 1 m north (local ENU y), 2 m up, facing east (ψ = 0): in the show frame north is
    # −x, so it is at (2, 4, 2), facing +y (ψ = π/2)
    p = f.pose_to_show(np.array([0.0, 1.0, 2.0, 0.0]))
    np.testing.assert_allclose(p, [2.0, 4.0, 2.0, math.pi / 2], atol=1e-6)
    np.testing.assert_allclose(f.pose_to_local(p), [0.0, 1.0, 2.0, 0.0], atol=1e-9)
    # a velocity command +y in the show is east in the vehicle's frame
    np.testing.assert_allclose(f.velocity_to_local(np.array([0.0, 1.0, 0.0, 0.3])), [1.0, 0.0, 0.0, 0.3], atol=1e-15)
    np.testing.assert_allclose(f.velocity_to_show(np.array([1.0, 0.0, 0.0, 0.3])), [0.0, 1.0, 0.0, 0.3], atol=1e-15)


def test_identity_frame_changes_nothing() -> None:
    f = VehicleFrame.identity()
    p = np.array([1.0, 2.0, 3.0, 0.4])
    np.testing.assert_array_equal(f.pose_to_show(p), p)
    np.testing.assert_array_equal(f.velocity_to_local(p), p)
