"""The clearance report: findings (errors and warnings) and the show's measured peaks.

A :class:`ClearanceReport` is what ``showctl validate`` prints and what ``--json`` writes. A show
is *clear* when no finding is an error; warnings (the safety layer would interfere, an imported
curve jumps in velocity) are for the crew to read, not to stop the show.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from showctl.compiled import CompiledShow

Severity = Literal["error", "warning"]


def visible_decimals(value: float, limit: float, min_decimals: int = 3, max_decimals: int = 9) -> int:
    """Decimals to print ``value`` with so that it visibly differs from ``limit`` printed alike.

    A distance 4.99997 m against a 5 m limit prints as ``4.99997``, not ``5.000``: a reported
    violation must look like one. Values equal to the limit (or closer than ``max_decimals``
    resolve) get ``max_decimals``; ``min_decimals`` when already distinct.
    """
    if not (np.isfinite(value) and np.isfinite(limit)) or value == limit:
        return min_decimals
    for n in range(min_decimals, max_decimals + 1):
        if f"{value:.{n}f}" != f"{limit:.{n}f}":
            return n
    return max_decimals


def shown(value: float, limit: float, min_decimals: int = 3) -> str:
    """``value`` with :func:`visible_decimals` decimals."""
    return f"{value:.{visible_decimals(value, limit, min_decimals)}f}"


class Finding(BaseModel):
    """One thing the crew must know: what, how bad, when, who, and which line of the show did it."""

    model_config = ConfigDict(extra="forbid")

    kind: str
    """What was checked, e.g. ``separation``, ``geofence``, ``horizontal_speed``, ``peer_constraint``."""
    severity: Severity
    """``error``: a hard limit is broken (not clear). ``warning``: worth reading, still clear."""
    message: str
    """One sentence for a human."""
    t_s: float | None = None
    """Show time of the worst point, seconds."""
    t_end_s: float | None = None
    """End of the time span the finding covers (warnings grouped into intervals), seconds."""
    bar_beat: str | None = None
    """``bar:beat`` of ``t_s`` when the show has music."""
    drones: list[str] = Field(default_factory=list)
    """Names of the drones involved."""
    measured: float | None = None
    """The worst value measured."""
    limit: float | None = None
    """The limit it is judged against."""
    unit: str = ""
    """Unit of ``measured`` and ``limit`` (m, m/s, m/s², rad, rad/s, s)."""
    source: str | None = None
    """``file:line (label)`` of the move that produced the worst point."""
    hint: str | None = None
    """How to fix it."""


class Peak(BaseModel):
    """A measured extreme of the whole show, shown whether or not it breaks a limit."""

    model_config = ConfigDict(extra="forbid")

    kind: str
    value: float
    limit: float | None = None
    unit: str = ""
    t_s: float | None = None
    drones: list[str] = Field(default_factory=list)
    exact: bool = True
    """True when ``value`` is the exact extreme; False when it is a proven bound
    (e.g. no pair came within the search radius, so the minimum is at least ``value``)."""
    note: str = ""


class ClearanceReport(BaseModel):
    """The result of validating one show."""

    model_config = ConfigDict(extra="forbid")

    show: str
    origin: str
    n_drones: int
    duration_s: float
    findings: list[Finding] = Field(default_factory=list)
    peaks: list[Peak] = Field(default_factory=list)
    checks: list[str] = Field(default_factory=list)
    """Names of the checks that ran."""
    not_checked: list[str] = Field(default_factory=list)
    """What was not judged and would have been with other options (e.g. a .skyc judged by its own
    thresholds leaves the platform's yaw rate, tilt and battery unjudged); a warning finding says why."""
    stats: dict[str, float] = Field(default_factory=dict)
    """Work counts of the proofs (samples, candidate pairs, intervals refined exactly)."""
    rehearsal: dict[str, Any] | None = None
    """Closed-loop rehearsal results (``--rehearse``), None when not run. Reserved for the
    rehearsal runner; the static checks never fill it."""

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == "error"]

    @property
    def warnings(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == "warning"]

    @property
    def clear(self) -> bool:
        """True when no finding is an error."""
        return not self.errors

    def to_json_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with ``clear`` included."""
        data = self.model_dump(mode="json")
        data["clear"] = self.clear
        return data


class FindingContext:
    """Turns indices and times into what a finding shows: names, bar:beat, file:line.

    Args:
        show: the show the findings are about.
    """

    def __init__(self, show: CompiledShow) -> None:
        self.show = show
        self._names = np.asarray(show.drone_names, dtype=object)

    def names(self, drones: Sequence[int] | np.ndarray) -> list[str]:
        idx = sorted({int(i) for i in np.asarray(drones).ravel()})
        return [str(self._names[i]) for i in idx]

    def bar_beat(self, t_s: float | None) -> str | None:
        if t_s is None or self.show.music is None:
            return None
        return self.show.music.format(float(t_s))

    def source(self, source_index: int | None) -> str | None:
        if source_index is None:
            return None
        ref = self.show.source(int(source_index))
        return None if ref is None else str(ref)

    def finding(
        self,
        kind: str,
        severity: Severity,
        message: str,
        *,
        t_s: float | None = None,
        t_end_s: float | None = None,
        drones: Sequence[int] | np.ndarray = (),
        measured: float | None = None,
        limit: float | None = None,
        unit: str = "",
        source_index: int | None = None,
        hint: str | None = None,
    ) -> Finding:
        return Finding(
            kind=kind,
            severity=severity,
            message=message,
            t_s=None if t_s is None else float(t_s),
            t_end_s=None if t_end_s is None else float(t_end_s),
            bar_beat=self.bar_beat(t_s),
            drones=self.names(drones),
            measured=None if measured is None else float(measured),
            limit=None if limit is None else float(limit),
            unit=unit,
            source=self.source(source_index),
            hint=hint,
        )
