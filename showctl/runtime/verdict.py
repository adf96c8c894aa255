"""Was the show flown? One verdict for ``fly`` and ``simulate``, with every reason it was not.

"flown" is said only when each of these was measured true:

- every drone left the ground (``LIFTOFF_HEIGHT_M`` above it at least once);
- no drone was lost (no link) or released from showctl (its autopilot left the guided mode);
- the hard limits held (minimum separation, outer fence);
- every drone tracked its trajectory within the stage's tracking bound (``Stage.tracking_limit_m``);
- the control loop kept time: at most the stage's share of ticks finished late
  (``Stage.max_late_tick_share``, 1 % by default);
- every drone ended on the ground, and every vehicle showctl armed ended disarmed.

Pure: the figures come in, the verdict goes out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from showctl.runtime.summary import RunSummary
from showctl.stage import DEFAULT_MAX_LATE_TICK_SHARE

LIFTOFF_HEIGHT_M = 0.3
"""A drone that never rose this far above the ground did not fly its show."""


@dataclass(frozen=True)
class FlightVerdict:
    """``flown`` or not, and why not (one sentence per reason, naming the drones)."""

    flown: bool
    reasons: tuple[str, ...] = field(default_factory=tuple)

    @property
    def text(self) -> str:
        return "FLOWN" if self.flown else "NOT FLOWN: " + "; ".join(self.reasons)

    def as_dict(self) -> dict:
        return {"flown": self.flown, "reasons": list(self.reasons)}


def _names(names: Sequence[str], limit: int = 6) -> str:
    names = list(names)
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def late_ticks_reason(n_late: int, n_ticks: int, max_share: float) -> str:
    """The reason a run fails the late-tick bound, "" when it does not.

    Args:
        n_late: control ticks that finished after their deadline.
        n_ticks: control ticks in all.
        max_share: the bound on ``n_late / n_ticks`` (``Stage.max_late_tick_share``).
    """
    if n_ticks <= 0 or n_late <= max_share * n_ticks:
        return ""
    allowed = math.floor(max_share * n_ticks + 1e-9)
    return (f"{n_late} of {n_ticks} control ticks late ({100.0 * n_late / n_ticks:.1f} %), over the bound "
            f"{100.0 * max_share:g} % ({allowed} ticks) by {n_late - allowed}")


def flight_verdict(summary: RunSummary, landed: Sequence[str] | None = None, lost: Sequence[str] = (),
                   released: Sequence[str] = (), left_armed: Sequence[str] = (),
                   stopped: Sequence[str] = (), max_late_tick_share: float | None = None) -> FlightVerdict:
    """Judge a run.

    Args:
        summary: the run's figures (its ``tracking_limit_m`` is the bound; NaN = not judged).
        landed: drones on the ground at the end (None: not judged, e.g. a rehearsal cut short).
        lost, released, left_armed, stopped: drones lost to the link, released to their autopilot,
            still armed at the end, emergency-stopped.
        max_late_tick_share: the stage's bound on ``summary.deadline_misses / summary.ticks``
            (``Stage.max_late_tick_share``; None = the summary's, which the runner and the conductor
            take from the stage, else the default 1 %).
    """
    names = list(summary.drone_names)
    reasons: list[str] = []
    heights = summary.max_height_m or [math.nan] * len(names)
    grounded = [n for n, h in zip(names, heights) if not (h >= LIFTOFF_HEIGHT_M)]
    if grounded:
        reasons.append(f"never left the ground: {_names(grounded)}")
    if lost:
        reasons.append(f"lost (no link): {_names(lost)}")
    if released:
        reasons.append(f"released to their autopilots mid-show: {_names(released)}")
    if stopped:
        reasons.append(f"emergency-stopped: {_names(stopped)}")
    if not summary.hard_separation_ok:
        pair = " and ".join(summary.min_separation_pair or ("?", "?"))
        reasons.append(f"hard minimum separation broken: {pair} {summary.min_separation_m:.3f} m apart "
                       f"(limit {summary.min_separation_limit_m:g} m)")
    if not summary.fence_ok:
        reasons.append(f"outside the geofence by {summary.fence_excursion_m:.3f} m ({summary.fence_excursion_drone})")
    limit = summary.tracking_limit_m
    if math.isfinite(limit):
        worse = [f"{n} {m:.2f} m" for n, m in zip(names, summary.tracking_max_m) if m > limit]
        if worse:
            reasons.append(f"tracked worse than the bound {limit:.2f} m: {_names(worse)}")
    if max_late_tick_share is None:  # the run's own stage, else the default
        share = getattr(summary, "max_late_tick_share", math.nan)
        max_late_tick_share = share if math.isfinite(share) else DEFAULT_MAX_LATE_TICK_SHARE
    late = late_ticks_reason(summary.deadline_misses, summary.ticks, max_late_tick_share)
    if late:
        reasons.append(late)
    if landed is not None:
        missing = [n for n in names if n not in set(landed) and n not in set(lost) | set(released)]
        if missing:
            reasons.append(f"not on the ground at the end: {_names(missing)}")
    if left_armed:
        reasons.append(f"left armed: {_names(left_armed)}")
    return FlightVerdict(not reasons, tuple(reasons))
