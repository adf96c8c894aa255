"""What every export states: its time origin and its frame.

**Time.** showctl's show time is seconds since the music starts (``docs/choreography.md``,
"Timing"); every export's t = 0 is the music's start unless the user names another origin
(``--time-origin``): ``music`` (0 s, the default), ``start`` (the first drone's first move, e.g. the
first beat) or a show time in seconds. An origin after a drone's start is refused: the export
would cut off the start of its show.

**Frame.** Indoor exports share one rule: the stage frame, written unchanged — x to the audience's
right, y upstage, z up, metres, yaw counter-clockwise from +x in radians. That is showctl's ENU,
the Crazyswarm motion-capture frame and what Skybrush uploads unchanged for an indoor show
(``docs/frames.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from showctl.compiled import CompiledShow
from showctl.errors import ShowctlError

STAGE_FRAME: dict[str, Any] = {
    "name": "stage",
    "x": "audience's right (showctl ENU +x)",
    "y": "upstage, away from the audience (showctl ENU +y)",
    "z": "up",
    "units": "m",
    "yaw": "counter-clockwise from +x, radians",
}
"""The one frame rule of indoor exports, as written into each export's metadata."""

ORIGIN_HELP = "music (the music's start, default), start (the first move) or a show time in seconds"


class TimeOriginError(ShowctlError, ValueError):
    """A ``--time-origin`` that cannot be used (unreadable, or after a drone's start)."""


@dataclass(frozen=True)
class TimeOrigin:
    """An export's t = 0.

    Attributes:
        show_time_s: the show time (s since the music starts) that becomes the export's t = 0.
        kind: ``music``, ``start`` or ``explicit``.
    """

    show_time_s: float
    kind: str

    def describe(self) -> dict[str, Any]:
        """JSON-ready statement for an export's metadata."""
        text = {"music": "t = 0 is the music's start",
                "start": f"t = 0 is the show's first move, {self.show_time_s:g} s after the music's start",
                "explicit": f"t = 0 is {self.show_time_s:g} s after the music's start"}[self.kind]
        return {"kind": self.kind, "show_time_s": self.show_time_s, "description": text}


def resolve_time_origin(show: CompiledShow, value: str | float | None = None) -> TimeOrigin:
    """The export origin for ``--time-origin VALUE`` (None: the music's start).

    Raises:
        TimeOriginError: not a keyword or a finite number, or after the first drone's start.
    """
    if value is None or (isinstance(value, str) and value.strip().lower() == "music"):
        origin = TimeOrigin(0.0, "music")
    elif isinstance(value, str) and value.strip().lower() == "start":
        origin = TimeOrigin(float(show.start_s), "start")
    else:
        try:
            t = float(str(value).strip().removesuffix("s")) if isinstance(value, str) else float(value)
        except ValueError:
            raise TimeOriginError(f"cannot read the time origin {value!r}", hint=f"use {ORIGIN_HELP}") from None
        if not math.isfinite(t):
            raise TimeOriginError(f"the time origin {value!r} is not finite", hint=f"use {ORIGIN_HELP}")
        origin = TimeOrigin(t, "explicit")
    if origin.show_time_s > show.start_s + 1e-9:
        raise TimeOriginError(
            f"the time origin {origin.show_time_s:g} s lies after the show's start at {show.start_s:g} s",
            hint=f"an export cannot cut off the start of the show; use {ORIGIN_HELP} at or before {show.start_s:g} s")
    return origin
