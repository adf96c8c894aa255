"""One frame for the whole fleet: the show origin and each vehicle's place in it.

A real fleet's vehicles each measure LOCAL_POSITION_NED from their *own* EKF origin (a GPS vehicle
takes it from its first fix, so several vehicles booted at several homes have several frames).
showctl flies in one show frame, ENU: x right, y upstage, z up, metres, with (0, 0, 0) at the show
origin. FLEET.yaml states the origin geodetically (:class:`ShowOrigin`): latitude, longitude,
altitude and the compass heading of the show's +y axis. Each vehicle's EKF origin (its
GPS_GLOBAL_ORIGIN) is placed in that frame once (:class:`VehicleFrame`), so that

    p_show = R(h) · (o_i + ned_to_enu(p_local)),     ψ_show = ψ_enu + h,

where o_i is the vehicle origin's geodetic ENU offset from the show origin (pymap3d, WGS-84) and
R(h) turns geographic east/north into show x/y (h = heading of +y, clockwise from north).

Altitude datum: GPS_GLOBAL_ORIGIN.altitude and GLOBAL_POSITION_INT.alt are above mean sea level;
pymap3d works on ellipsoid heights. Both the show origin and every vehicle origin are given in the
same AMSL datum and passed to pymap3d as if they were ellipsoidal: the geoid undulation (tens of
metres) is common to every point of a show site, so it cancels in the differences; what remains is
its slope, well under a millimetre over a kilometre. docs/mavlink.md states the choice.

Pure: no I/O; golden vectors in tests/mavlink/test_origin.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from showctl import frames


class ShowOrigin(BaseModel):
    """Where the show frame's (0, 0, 0) is on Earth and which way its +y axis points."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    latitude_deg: float = Field(ge=-90, le=90)
    longitude_deg: float = Field(ge=-180, le=180)
    altitude_m: float = Field(ge=-1000, le=10000)
    """Above mean sea level (the datum of GPS_GLOBAL_ORIGIN and GLOBAL_POSITION_INT)."""
    heading_deg: float = Field(default=0.0, ge=-360, le=360)
    """Compass heading of the show's +y axis (upstage), degrees clockwise from north."""

    @property
    def heading_rad(self) -> float:
        return math.radians(self.heading_deg)

    def enu_offset_m(self, latitude_deg: float, longitude_deg: float, altitude_m: float) -> np.ndarray:
        """(3,) geographic ENU (east, north, up) of a geodetic point from this origin, metres."""
        import pymap3d

        e, n, u = pymap3d.geodetic2enu(latitude_deg, longitude_deg, altitude_m,
                                       self.latitude_deg, self.longitude_deg, self.altitude_m)
        return np.array([float(e), float(n), float(u)])

    def geodetic(self, point_show_m: np.ndarray) -> tuple[float, float, float]:
        """(latitude_deg, longitude_deg, altitude_m AMSL) of a point given in the show frame."""
        import pymap3d

        enu = geo_from_show(np.asarray(point_show_m, dtype=float), self.heading_rad)
        lat, lon, alt = pymap3d.enu2geodetic(enu[0], enu[1], enu[2],
                                             self.latitude_deg, self.longitude_deg, self.altitude_m)
        return float(lat), float(lon), float(alt)


def show_from_geo(v_enu: np.ndarray, heading_rad: float) -> np.ndarray:
    """Geographic ENU vectors (..., 3) → show frame (..., 3): rotate about z by the heading.

    The show's +y is the compass heading h, so +y = (sin h, cos h) and +x = (cos h, −sin h) in
    (east, north): x = e cos h − n sin h, y = e sin h + n cos h, z = u.
    """
    v = np.asarray(v_enu, dtype=float)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    out = np.empty_like(v)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out


def geo_from_show(v_show: np.ndarray, heading_rad: float) -> np.ndarray:
    """Inverse of :func:`show_from_geo`."""
    return show_from_geo(v_show, -heading_rad)


@dataclass(frozen=True)
class VehicleFrame:
    """How one vehicle's local frame sits in the show frame.

    Attributes:
        offset_m: (3,) the vehicle's local origin in the show frame, metres.
        yaw_rad: heading of the vehicle's local east axis in the show frame, i.e. ψ_show = ψ_local
            + yaw_rad (for a GPS vehicle its north-aligned frame: yaw_rad = heading of +y).
    """

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0

    @staticmethod
    def identity() -> VehicleFrame:
        return VehicleFrame()

    @staticmethod
    def from_ekf_origin(origin: ShowOrigin, latitude_deg: float, longitude_deg: float,
                        altitude_m: float) -> VehicleFrame:
        """A GPS vehicle whose EKF origin (GPS_GLOBAL_ORIGIN, AMSL) is at this point."""
        o = show_from_geo(origin.enu_offset_m(latitude_deg, longitude_deg, altitude_m), origin.heading_rad)
        return VehicleFrame((float(o[0]), float(o[1]), float(o[2])), origin.heading_rad)

    @property
    def is_identity(self) -> bool:
        return self.yaw_rad == 0.0 and self.offset_m == (0.0, 0.0, 0.0)

    # --- local → show ----------------------------------------------------------------------
    def pose_to_show(self, pose_local: np.ndarray) -> np.ndarray:
        """(4,) or (N, 4) [x, y, z, ψ] in the vehicle's local ENU → show frame."""
        p = np.asarray(pose_local, dtype=float)
        if self.is_identity:
            return p.copy()
        out = np.empty_like(p)
        out[..., :3] = show_from_geo(p[..., :3], self.yaw_rad) + np.asarray(self.offset_m)
        out[..., 3] = frames.wrap_angle(p[..., 3] + self.yaw_rad)
        return out

    def velocity_to_show(self, vel_local: np.ndarray) -> np.ndarray:
        """(4,) [ẋ, ẏ, ż, ψ̇] local ENU → show frame (rotation only; ψ̇ unchanged)."""
        v = np.asarray(vel_local, dtype=float)
        if self.yaw_rad == 0.0:
            return v.copy()
        out = v.copy()
        out[..., :3] = show_from_geo(v[..., :3], self.yaw_rad)
        return out

    # --- show → local ----------------------------------------------------------------------
    def pose_to_local(self, pose_show: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`pose_to_show` (external poses, take-off targets)."""
        p = np.asarray(pose_show, dtype=float)
        if self.is_identity:
            return p.copy()
        out = np.empty_like(p)
        out[..., :3] = geo_from_show(p[..., :3] - np.asarray(self.offset_m), self.yaw_rad)
        out[..., 3] = frames.wrap_angle(p[..., 3] - self.yaw_rad)
        return out

    def velocity_to_local(self, vel_show: np.ndarray) -> np.ndarray:
        """Show-frame velocity commands [ẋ, ẏ, ż, ψ̇] → the vehicle's local ENU."""
        v = np.asarray(vel_show, dtype=float)
        if self.yaw_rad == 0.0:
            return v.copy()
        out = v.copy()
        out[..., :3] = geo_from_show(v[..., :3], self.yaw_rad)
        return out

    def yaw_to_local(self, yaw_show_rad: float | np.ndarray) -> float | np.ndarray:
        """A show-frame yaw → the vehicle's local ENU yaw."""
        return frames.wrap_angle(np.asarray(yaw_show_rad, dtype=float) - self.yaw_rad)
