"""The show file as a whole: music, stage, fleet, groups, formations, cues and the sequence."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import ConfigDict, Field, PrivateAttr, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from showctl.dsl.base import (
    Coord,
    Int,
    NonNegM,
    OffsetValue,
    PositiveM,
    Strict,
    TimePointValue,
    Triple,
    Vec3,
    bounded_int,
    exactly_one_of,
)
from showctl.dsl.formations import FormationSpec
from showctl.dsl.moves import DroneRef, Step
from showctl.dsl.timing import TimingError
from showctl.dsl.yaml_source import SourceMap
from showctl.names import CueName, DroneNames, FormationName, GroupName, ShowName
from showctl.stage import Geofence, Music, Stage

MAX_DRONES = 2_000
"""Most drones in one show: the optimal assignment (Hungarian, O(n³)) of 2,000 drones takes a few
seconds on a small machine; 10,000 would take minutes and 800 MB."""


class MusicSpec(Strict):
    """Musical time: ``{bpm, beats_per_bar, offset}``; offset = time of the first beat."""

    bpm: float = Field(gt=0, le=1000)
    beats_per_bar: Int = Field(default=4, ge=1, le=64)
    offset: OffsetValue = Field(default_factory=lambda: _zero())
    """Time of bar 1, beat 1 after the music starts (seconds; the sequence starts there)."""

    def to_music(self) -> Music:
        return Music(bpm=self.bpm, beats_per_bar=self.beats_per_bar, offset_s=self.offset.value)


def _zero():  # type: ignore[no-untyped-def]
    from showctl.dsl.timing import Duration

    return Duration(0.0, "s")


class GeofenceSpec(Strict):
    """The hard outer fence, an axis-aligned box (ENU, m), and the controller's margin inside it."""

    min: Vec3
    max: Vec3
    margin: NonNegM = 0.5
    """The controller's inner fence lies this far inside the box."""


class StageSpec(Strict):
    """What the show is judged against and what the controller aims at."""

    geofence: GeofenceSpec
    min_separation: PositiveM = 0.8
    """Hard minimum distance between drones (m), judged by validate, simulate, fly."""
    inflation: NonNegM = 0.3
    """Added for the controller: d_safe = min_separation + inflation (m)."""
    safety_model: Literal["velocity", "position"] = "velocity"
    a_max: PositiveM | Triple = 0.2
    """a_max of the velocity-level constraint (m/s², eq. 10), one value or per axis."""
    peer_model: Literal["static", "relative", "reciprocal"] | None = None
    """How the controllers use the velocities the drones share: ``static`` = the paper (positions
    only), ``relative`` (showctl's default) or ``reciprocal`` (each takes half, as ORCA)."""
    sidestep: bool | None = None
    """The right-hand sidestep that resolves head-on meetings and the slide round a blocking peer
    (default on; off = the paper's tracking target)."""
    braking_lag: bool | None = None
    """The braking bound counts the closed loop's lag (default on; off = the paper's bound)."""
    avoidance: Literal["none", "orca"] | None = None
    """Time-horizon avoidance rows (``orca``, showctl's default) or none (the paper)."""
    ground_z: Coord = 0.0
    floor_release_height: NonNegM = 1.0
    tracking_bound: PositiveM | None = None
    """A flight that tracks worse than this (m) is not "flown"; default the inflation."""
    home_tolerance: PositiveM = 0.5
    """Preflight refuses real vehicles standing farther than this from their homes (m)."""

    @model_validator(mode="after")
    def _stage(self) -> StageSpec:
        self.to_stage()
        return self

    def to_stage(self) -> Stage:
        """The :class:`~showctl.stage.Stage`; raises ValueError (inverted fence, margin too big)."""
        a = self.a_max if isinstance(self.a_max, tuple) else (self.a_max,) * 3
        try:
            return Stage(
                geofence=Geofence(min_m=self.geofence.min, max_m=self.geofence.max),
                fence_margin_m=self.geofence.margin,
                min_separation_m=self.min_separation,
                inflation_m=self.inflation,
                safety_model=self.safety_model,
                a_max_mps2=a,
                ground_z_m=self.ground_z,
                floor_release_height_m=self.floor_release_height,
                tracking_bound_m=self.tracking_bound,
                home_tolerance_m=self.home_tolerance,
                peer_model=self.peer_model,
                sidestep=self.sidestep,
                braking_lag=self.braking_lag,
                avoidance=self.avoidance,
            )
        except ValidationError as exc:
            raise ValueError(exc.errors()[0]["msg"].removeprefix("Value error, ")) from None


class GroupRange(Strict):
    """Drones by index: ``range(start, stop, step)`` (stop exclusive, default: the fleet size)."""

    start: Int = Field(default=0, ge=0, le=MAX_DRONES)
    stop: bounded_int(0, MAX_DRONES) | None = None  # type: ignore[valid-type]
    step: Int = Field(default=1, ge=1, le=MAX_DRONES)


class FleetSpec(Strict):
    """The drones: how many or their names, the platform, and the homes."""

    model_config = ConfigDict(json_schema_extra={"anyOf": exactly_one_of(("count", "names"))["oneOf"]})

    platform: str = Field(default="bebop2", min_length=1, max_length=4096)
    """A built-in profile name or a profile YAML path."""
    overrides: dict[str, float | int | bool | str] = Field(default_factory=dict)
    """Profile fields replaced for this show, e.g. ``{max_horizontal_speed_mps: 3.0}``."""
    count: bounded_int(1, MAX_DRONES) | None = None  # type: ignore[valid-type]
    names: DroneNames | None = Field(default=None, min_length=1, max_length=MAX_DRONES)
    home: FormationSpec | list[Vec3] | None = None
    """Ground positions: a formation or a list (z must be the stage's ground). Default: a grid
    spaced 2 m (or 1.5·d_safe if larger)."""
    heading: float = Field(default=0.0, ge=-360, le=360)
    """Yaw on the ground, degrees CCW from +x."""

    @model_validator(mode="after")
    def _count(self) -> FleetSpec:
        if self.count is None and self.names is None:
            raise PydanticCustomError("count_or_names", "the fleet needs `count` or `names`")  # the schema says it (anyOf)
        if self.names is not None:
            if self.count is not None and self.count != len(self.names):
                raise ValueError(f"count {self.count} differs from the {len(self.names)} names")
        if isinstance(self.home, list) and len(self.home) != self.n_drones:
            raise ValueError(f"{len(self.home)} homes listed for {self.n_drones} drones")
        return self

    @property
    def n_drones(self) -> int:
        return len(self.names) if self.names is not None else int(self.count)  # type: ignore[arg-type]

    @property
    def drone_names(self) -> tuple[str, ...]:
        if self.names is not None:
            return tuple(self.names)
        width = max(2, len(str(self.n_drones - 1)))
        return tuple(f"d{i:0{width}d}" for i in range(self.n_drones))


class ShowSpec(Strict):
    """A whole show file.

    The sequence starts at ``start`` (default: the first beat, ``music.offset``, or 0 s).
    """

    show: ShowName = Field(min_length=1, max_length=200)
    """The show's name."""
    description: str = Field(default="", max_length=10_000)
    music: MusicSpec | None = None
    stage: StageSpec
    fleet: FleetSpec
    groups: dict[GroupName, list[DroneRef] | GroupRange] = Field(
        default_factory=dict, json_schema_extra={"propertyNames": {"not": {"const": "all"}}})
    """Named subsets of drones: a list of names or 0-based indices, or ``{start, stop, step}``
    over indices (``{start: 0, step: 2}`` = every other drone); ``all`` is predefined."""
    formations: dict[FormationName, FormationSpec] = Field(
        default_factory=dict, json_schema_extra={"propertyNames": {"not": {"const": "home"}}})
    """Named formations (``home`` is built in: the fleet's homes)."""
    cues: dict[CueName, TimePointValue] = Field(default_factory=dict)
    """Named time points that ``at:`` may refer to."""
    start: TimePointValue | None = None
    sequence: list[Step] = Field(min_length=1, max_length=10_000)

    _source: SourceMap = PrivateAttr(default_factory=SourceMap)

    @property
    def source(self) -> SourceMap:
        """Where each node of this spec came from."""
        return self._source

    @property
    def music_model(self) -> Music | None:
        return None if self.music is None else self.music.to_music()

    @model_validator(mode="after")
    def _names(self) -> ShowSpec:
        if "home" in self.formations:
            raise PydanticCustomError("reserved_name", "`home` is a built-in formation name (the fleet's homes); rename yours")
        if "all" in self.groups:
            raise PydanticCustomError("reserved_name", "`all` is a built-in group name; rename yours")
        return self

    def start_s(self) -> float:
        """Show time (s since the music starts) of the sequence's first step."""
        from showctl.dsl.timing import parse_time_point

        music = self.music_model
        if self.start is None:
            return music.offset_s if music else 0.0
        value = self.cues.get(str(self.start), self.start) if isinstance(self.start, str) else self.start
        try:
            t = parse_time_point(value, music)
        except TimingError as exc:
            raise self._source.error(str(exc), ("start",)) from None
        if not math.isfinite(t) or t < 0:
            raise self._source.error("start must be a time at or after 0 s", ("start",))
        return t
