"""Moves: the steps of a show's ``sequence``.

Each step is a mapping with exactly one move key (``takeoff``, ``goto``, ``hold``, ``orbit`` or
``rotate``, ``wave``, ``path``, ``land``, ``parallel``, ``repeat``) and optionally ``at:``, a time
point the step starts at (the drones hold until then; a step that would have to start earlier is
an error, timing is never stretched). Every move starts and ends at rest, so moves join with
continuous position, velocity and acceleration.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, ConfigDict, Field, model_validator
from pydantic_core import PydanticCustomError

from showctl.dsl.base import Degrees, DurationValue, PositiveM, Strict, TimePointValue, Vec3, bounded_int, exactly_one_of
from showctl.dsl.formations import FormationSpec

MOVES = ("takeoff", "goto", "hold", "orbit", "rotate", "wave", "path", "land", "parallel", "repeat")

DroneRef = str | bounded_int(0)
"""A drone by name or by 0-based index in the fleet."""
GroupRef = str | list[DroneRef]
"""A group by name (from ``groups:``, or ``all``), or an explicit list of drones."""


class YawDetail(Strict):
    """Yaw mode in full."""

    mode: Literal["keep", "fixed", "face_center", "face_travel"]
    heading: Degrees | None = None
    """For ``fixed``: heading in degrees CCW from +x (east). Omitted: keep the current one."""
    center: Vec3 | None = None
    """For ``face_center``: the point to face (default: the move's centre)."""
    min_speed: float = Field(default=0.2, gt=0, le=100)
    """For ``face_travel``: below this horizontal speed (m/s) the last heading is held."""


YawSpec = Literal["keep", "fixed", "face_center", "face_travel"] | Degrees | YawDetail
"""``keep``/``fixed`` (current heading), a heading in degrees, ``face_center``, ``face_travel``."""


class MoveBase(Strict):
    """Fields every move takes."""

    group: GroupRef | None = None
    """Only these drones move; the others hold for the same time."""
    yaw: YawSpec | None = None
    """Heading during the move (default: keep the current heading)."""


class Takeoff(MoveBase):
    """Climb vertically from the home to ``height`` above ground (min-jerk, rest to rest)."""

    height: PositiveM
    duration: DurationValue


class Goto(MoveBase):
    model_config = ConfigDict(json_schema_extra=exactly_one_of(("duration", "speed")))

    """Fly in a straight line to a formation, all drones on one common time profile.

    Timed either by ``duration`` (minimum-jerk profile: peak speed 1.875·D/T, peak acceleration
    5.7735·D/T²) or by ``speed`` (the farthest drone cruises at ``speed``; ramps with a smooth
    acceleration of at most ``accel``: ramp_s = 1.5·speed/accel, duration = D/speed + ramp_s;
    a distance too short to reach the speed is flown as ramp up, ramp down: T = √(6·D/accel)).
    Drones are assigned to points by minimum total squared distance unless ``keep_order``.
    """

    formation: str | FormationSpec
    """A name from ``formations:``, ``home`` (the homes lifted by ``height``), or a formation."""
    duration: DurationValue | None = None
    speed: float | None = Field(default=None, gt=0, le=100)
    """Cruise speed (m/s) of the farthest drone, instead of a duration."""
    accel: float | None = Field(default=None, gt=0, le=100)
    """Ramp acceleration for ``speed`` (default: the platform's max horizontal acceleration)."""
    keep_order: bool | None = None
    """Drone i goes to point i (default: false; true for ``home``)."""
    height: float | None = Field(default=None, ge=-1e4, le=1e4)
    """For ``formation: home``: height above ground (default: the current height of each drone)."""
    offset: Vec3 = (0.0, 0.0, 0.0)
    """Shift added to every point of the formation (m)."""

    @model_validator(mode="after")
    def _timing(self) -> Goto:
        if (self.duration is None) == (self.speed is None):
            raise PydanticCustomError("exactly_one", "goto needs exactly one of `duration` or `speed`")
        return self


class Hold(MoveBase):
    """Stay in place (``hold: 4 beats`` is short for ``hold: {duration: 4 beats}``)."""

    duration: DurationValue


def _hold_short(value: Any) -> Any:
    """``hold: 4 beats`` → ``{duration: 4 beats}``; the field's schema says both forms."""
    return value if value is None or isinstance(value, (dict, Hold)) else {"duration": value}


class Orbit(MoveBase):
    """Rotate the drones' current positions about an axis through a centre.

    The angle follows a ramped profile: the rate rises smoothly from 0 over ``ramp``, stays
    constant, and falls back to 0 over ``ramp`` (total angle = 360°·turns).
    """

    turns: float = Field(ge=-1000, le=1000)
    duration: DurationValue
    center: Vec3 | None = None
    """Axis point (default: the centroid of the formation named, else of the drones)."""
    formation: str | None = None
    """Take the centre from this formation's centroid."""
    axis: Vec3 = (0.0, 0.0, 1.0)
    """Rotation axis (right-hand rule; +z is counter-clockwise seen from above)."""
    ramp: DurationValue | None = None
    """Time to reach full rate (default: a quarter of the duration)."""


class Wave(MoveBase):
    """Each drone oscillates about its place: d_i(t) = A·e(t)·sin(2π t/period − φ_i)·direction.

    φ_i = rank_i · ``phase_step`` (rank by drone index or by position, see ``phase_by``);
    the envelope e(t) rises smoothly over ``ramp`` and falls back before the end, so each drone
    ends where it started.
    """

    amplitude: PositiveM
    period: DurationValue
    duration: DurationValue
    direction: Vec3 = (0.0, 0.0, 1.0)
    phase_step: Degrees | None = None
    """Phase offset between consecutive drones (default: 360° / number of drones)."""
    phase_by: Literal["index", "x", "y", "angle"] = "index"
    """Order the phases by drone index, by x, by y or by angle around the drones' centroid."""
    ramp: DurationValue | None = None
    """Envelope rise time (default: one period, at most a quarter of the duration)."""


class PathMove(MoveBase):
    """Per-drone waypoint paths: a C2 cubic spline from the current position through the points.

    ``waypoints`` is one list for every drone (then ``relative`` is usually true: offsets from
    each drone's position) or a mapping from drone name to its own list. The spline parameter
    advances on the ramped profile of :class:`Orbit`, one unit per waypoint.
    """

    waypoints: list[Vec3] | dict[str, list[Vec3]]
    duration: DurationValue
    relative: bool = False
    ramp: DurationValue | None = None


class Land(MoveBase):
    """Descend vertically onto the home (each drone must be above its own home)."""

    duration: DurationValue


class Branch(Strict):
    """One group's part of a ``parallel`` step."""

    group: GroupRef
    do: list[Step] = Field(min_length=1, max_length=10_000)


class Repeat(Strict):
    """Repeat a section."""

    times: bounded_int(1, 1000)  # type: ignore[valid-type]
    do: list[Step] = Field(min_length=1, max_length=10_000)


class Step(Strict):
    """One entry of a sequence: exactly one move key, optionally ``at``."""

    model_config = ConfigDict(json_schema_extra=exactly_one_of(MOVES))

    at: TimePointValue | None = None
    """Start this step at a time point (``bar 17``, ``17:3``, ``32s``, or a cue name)."""
    takeoff: Takeoff | None = None
    goto: Goto | None = None
    hold: Annotated[Hold | None, BeforeValidator(_hold_short, json_schema_input_type=Hold | DurationValue | None)] = None
    """A hold, or its duration alone (``hold: 4 beats``)."""
    orbit: Orbit | None = None
    rotate: Orbit | None = None
    wave: Wave | None = None
    path: PathMove | None = None
    land: Land | None = None
    parallel: list[Branch] | None = Field(default=None, min_length=1, max_length=1000)
    """Groups doing different things at the same time; a branch that ends early holds."""
    repeat: Repeat | None = None

    @model_validator(mode="after")
    def _one_move(self) -> Step:
        given = [m for m in MOVES if getattr(self, m) is not None]
        if len(given) != 1:
            raise PydanticCustomError(  # "exactly_one": the schema says it too (oneOf)
                "exactly_one",
                "a step needs exactly one move of " + ", ".join(MOVES) + "; got "
                + (", ".join(given) if given else "none")
            )
        return self

    @property
    def kind(self) -> str:
        return next(m for m in MOVES if getattr(self, m) is not None)

    @property
    def move(self) -> Any:
        return getattr(self, self.kind)


Branch.model_rebuild()
Repeat.model_rebuild()
Step.model_rebuild()
