"""The stage: geofence boxes, the two distances, the safety model, and musical time.

"Two distances, two fences" (lp-controller.md): ``min_separation_m`` and the outer fence are
the hard limits everything is judged against; the controller aims at
``d_safe = min_separation_m + inflation_m`` and works against the inner fence, the outer one
shrunk by ``fence_margin_m``.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_serializer, model_validator

Vec3 = tuple[float, float, float]

DEFAULT_MAX_LATE_TICK_SHARE = 0.01
"""The default of :attr:`Stage.max_late_tick_share`: 1 control tick in 100 may finish late."""

FENCE_PLANE_NAMES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
"""Order of the six planes returned by :meth:`Geofence.planes` (index 4 is the floor)."""


class Geofence(BaseModel):
    """An axis-aligned box in the world (ENU) frame, metres."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_m: Vec3
    """Lower corner (x, y, z)."""
    max_m: Vec3
    """Upper corner (x, y, z)."""

    @model_validator(mode="after")
    def _check(self) -> Geofence:
        for lo, hi in zip(self.min_m, self.max_m):
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError("geofence corners must be finite")
            if not lo < hi:
                raise ValueError(f"geofence min {self.min_m} must be below max {self.max_m} on every axis")
        return self

    def shrunk(self, margin_m: float) -> Geofence:
        """The box moved inwards by ``margin_m`` on all six sides."""
        lo = tuple(a + margin_m for a in self.min_m)
        hi = tuple(b - margin_m for b in self.max_m)
        return Geofence(min_m=lo, max_m=hi)  # type: ignore[arg-type]

    def planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Inward unit normals (6, 3) and offsets (6,) such that the signed distance of p inside
        is ``normals @ p - offsets`` (positive inside). Order: :data:`FENCE_PLANE_NAMES`."""
        normals = np.array(
            [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
        )
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        offsets = np.array([lo[0], -hi[0], lo[1], -hi[1], lo[2], -hi[2]])
        return normals, offsets

    def signed_distance(self, points_m: np.ndarray) -> np.ndarray:
        """Distance to the nearest face, positive inside, negative outside.

        Args:
            points_m: (..., 3) positions.
        Returns:
            (...,) metres. Outside the box this is minus the largest per-face excursion.
        """
        p = np.asarray(points_m, dtype=float)
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        per_face = np.concatenate([p - lo, hi - p], axis=-1)
        return per_face.min(axis=-1)

    @property
    def size_m(self) -> np.ndarray:
        return np.asarray(self.max_m) - np.asarray(self.min_m)


class Stage(BaseModel):
    """What the show is judged against and what the controller aims at."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    geofence: Geofence
    """The hard outer fence."""
    fence_margin_m: float = Field(default=0.5, ge=0)
    """The controller's inner fence lies this far inside the outer one."""
    min_separation_m: float = Field(default=0.8, gt=0)
    """Hard minimum distance between any two drones (judged)."""
    inflation_m: float = Field(default=0.3, ge=0)
    """Added to the minimum separation for the controller's d_safe (measured by rehearsal)."""
    safety_model: Literal["velocity", "position"] = "velocity"
    """Which safe-distance and geofence constraints the LP uses (eq. 8–9 or 10–13)."""
    a_max_mps2: Vec3 = (0.2, 0.2, 0.2)
    """a_max of eq. 10 (velocity level)."""
    peer_model: Literal["static", "relative", "reciprocal"] | None = None
    """How the LP uses the peers' shared velocities (ControllerConfig.peer_model); None = showctl's
    default. ``static`` is the paper's controller (positions only)."""
    sidestep: bool | None = None
    """The tracking target's shaping: the right-hand sidestep (ControllerConfig.sidestep_gain) and the
    slide (ControllerConfig.slide); None = showctl's default, False = off (the paper's target)."""
    braking_lag: bool | None = None
    """The closed loop's lag in the braking bound (ControllerConfig.lag_in_bound); None = showctl's
    default (on), False = the paper's bound on the command alone."""
    avoidance: Literal["none", "orca"] | None = None
    """Time-horizon avoidance rows (ControllerConfig.avoidance); None = showctl's default, ``none`` = the paper."""
    ground_z_m: float = 0.0
    """Ground level (z of the homes)."""
    floor_release_height_m: float = Field(default=1.0, ge=0)
    """Below this height above ground the fence floor is left out of the LP (take-off, landing)."""
    clearance_tolerance_m: float = Field(default=1e-3, ge=0, le=0.1)
    """Distances are compared with the limits to this tolerance: a pair 4.99997 m apart meets a
    5 m limit (rounding in exported files), one 4.998 m apart does not."""
    tracking_bound_m: float | None = Field(default=None, gt=0)
    """A flight whose worst tracking error exceeds this is not "flown" (fly, simulate, report);
    None = the inflation d_safe − min_separation, the room the controller was given."""
    max_late_tick_share: float = Field(default=DEFAULT_MAX_LATE_TICK_SHARE, ge=0, le=1)
    """A flight with more than this share of its control ticks finished after their deadline is
    not "flown" (fly, report). The controller's guarantee assumes each drone's command is replaced
    every period (the paper's LP solves in < 25 ms at 40 Hz): a late tick is a period flown on the
    previous command. Isolated ones are absorbed (the braking bound allows for the loop's lag; two
    in a row brake to a hover), so a few are tolerated; beyond 1 in 100 the loop did not keep up
    with the show (a loaded ground station, a slow link) and the run was not the one rehearsed."""
    home_tolerance_m: float = Field(default=0.5, gt=0)
    """Preflight refuses a real fleet whose drones stand farther than this from their homes."""

    @model_validator(mode="after")
    def _check(self) -> Stage:
        size = self.geofence.size_m
        if np.any(size <= 2 * self.fence_margin_m):
            raise ValueError(
                f"fence margin {self.fence_margin_m} m leaves no inner fence in a box of {tuple(size)} m"
            )
        if any(not math.isfinite(a) or a <= 0 for a in self.a_max_mps2):
            raise ValueError("a_max must be positive and finite")
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> dict[str, Any]:
        # the late-tick bound at its default is left out, so a show's content hash (and every
        # .showc and flight log written before the bound existed) stays what it was
        data = handler(self)
        if isinstance(data, dict) and data.get("max_late_tick_share") == DEFAULT_MAX_LATE_TICK_SHARE:
            del data["max_late_tick_share"]
        return data

    @property
    def d_safe_m(self) -> float:
        """The controller's safe distance, min_separation + inflation."""
        return self.min_separation_m + self.inflation_m

    @property
    def tracking_limit_m(self) -> float:
        """The tracking bound a flown show must keep: ``tracking_bound_m`` or the inflation."""
        return self.inflation_m if self.tracking_bound_m is None else self.tracking_bound_m

    @property
    def inner_fence(self) -> Geofence:
        """The fence the controller works against."""
        return self.geofence.shrunk(self.fence_margin_m)


class Music(BaseModel):
    """Musical time: tempo, metre and where the first beat falls in the music."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    bpm: float = Field(default=120.0, gt=0, le=1000)
    """Beats per minute."""
    beats_per_bar: int = Field(default=4, gt=0, le=64)
    offset_s: float = Field(default=0.0, ge=0)
    """Time of the first beat (bar 1, beat 1) after the music starts."""

    @property
    def beat_s(self) -> float:
        return 60.0 / self.bpm

    def beats_to_s(self, beats: float) -> float:
        """A duration in beats, in seconds."""
        return beats * self.beat_s

    def bars_to_s(self, bars: float) -> float:
        return bars * self.beats_per_bar * self.beat_s

    def bar_beat(self, t_s: float) -> tuple[int, float]:
        """(bar, beat) at show time ``t_s``; bar counts from 1, beat from 1.0 (fractional).

        Before the first beat the bar is 0.
        """
        beats = (t_s - self.offset_s) / self.beat_s
        if beats < 0:
            return 0, 1.0 + (beats % self.beats_per_bar)
        bar = int(beats // self.beats_per_bar)
        return bar + 1, 1.0 + beats - bar * self.beats_per_bar

    def format(self, t_s: float) -> str:
        """``bar:beat`` text, for example ``12:3.50``."""
        bar, beat = self.bar_beat(t_s)
        return f"{bar}:{beat:.2f}"
