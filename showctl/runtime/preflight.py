"""Preflight: what must hold before a show may start.

1. the show passes the static clearance (:func:`showctl.validate.validate_show`) unless forced;
2. every drone is connected and reports a fresh pose;
3. each is within ``home_tolerance_m`` of its home (horizontally, and on the ground or at its
   home height);
4. the battery, where reported, is at least ``min_battery_frac``;
5. the fleet's own checks, when it has ``preflight_checks()`` (MAVLink: the link-loss failsafe
   must be hover or land in place, never return-to-launch through the swarm).

Pure: returns a :class:`PreflightReport`; the CLI presents it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from showctl.compiled import CompiledShow
from showctl.fleet.base import Fleet


@dataclass(frozen=True)
class PreflightFinding:
    """One result of a check.

    Attributes:
        check: clearance, link, pose, home, battery, fleet.
        severity: error (blocks the start) or warning (shown only).
        message: one line for the crew.
        drone: the drone's name, or None for the whole show.
    """

    check: str
    severity: Literal["error", "warning"]
    message: str
    drone: str | None = None


@dataclass
class PreflightReport:
    findings: list[PreflightFinding] = field(default_factory=list)
    checks: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[PreflightFinding]:
        return [f for f in self.findings if f.severity == "error"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def summary_line(self) -> str:
        if self.ok:
            return f"preflight passed ({', '.join(self.checks)})" + (
                f", {len(self.findings)} warning(s)" if self.findings else "")
        return f"preflight FAILED: {len(self.errors)} error(s)"


def _normalize(item: Any) -> PreflightFinding:
    """A fleet's finding: a PreflightFinding, an object with severity/message(/drone), or a string."""
    if isinstance(item, PreflightFinding):
        return item
    if isinstance(item, str):
        return PreflightFinding("fleet", "error", item)
    sev = str(getattr(item, "severity", "error")).lower()
    sev = "warning" if sev.startswith("warn") else "error"
    if getattr(item, "ok", None) is True:
        sev = "warning"
    msg = getattr(item, "message", None) or str(item)
    drone = getattr(item, "drone", None)
    return PreflightFinding("fleet", sev, str(msg), None if drone is None else str(drone))  # type: ignore[arg-type]


def run_preflight(show: CompiledShow, fleet: Fleet, t_s: float = 0.0, force: bool = False,
                  home_tolerance_m: float | None = None, pose_max_age_s: float = 0.5,
                  min_battery_frac: float = 0.3, clearance=None) -> PreflightReport:
    """Run every preflight check.

    Args:
        show: the compiled show.
        fleet: the connected fleet, in show order.
        t_s: show time to read the fleet state at (the clock has not started: 0).
        force: skip the static clearance (a warning says so).
        home_tolerance_m: largest distance from the home (m).
        pose_max_age_s: the pose must be younger than this (s).
        min_battery_frac: lowest battery fraction, where reported.
        clearance: a ClearanceReport already computed (else validate_show runs).
    """
    rep = PreflightReport()
    names = show.drone_names
    if home_tolerance_m is None:
        home_tolerance_m = show.stage.home_tolerance_m
    rep.checks.append("clearance")
    if force:
        rep.findings.append(PreflightFinding("clearance", "warning", "static clearance skipped (--force)"))
    else:
        from showctl.validate import validate_show

        report = clearance if clearance is not None else validate_show(show)
        if not report.clear:
            for f in report.errors[:10]:
                rep.findings.append(PreflightFinding("clearance", "error", f"{getattr(f, 'message', f)}"))
    if tuple(fleet.drone_names) != tuple(names):
        rep.findings.append(PreflightFinding("link", "error", f"the fleet's drones {list(fleet.drone_names)} are not "
                                             f"the show's {list(names)} (same names, same order)"))
        return rep
    state = fleet.read_state(t_s)
    rep.checks += ["link", "pose", "home", "battery"]
    age = state.t_s - state.pose_stamp_s
    home = np.asarray(show.homes_m, float)
    ground = show.stage.ground_z_m
    for i, name in enumerate(names):
        if not state.link_ok[i]:
            rep.findings.append(PreflightFinding("link", "error", f"{name}: not connected", name))
            continue
        if not (np.isfinite(state.pose[i]).all() and age[i] <= pose_max_age_s):
            rep.findings.append(PreflightFinding("pose", "error", f"{name}: no fresh pose (age {age[i]:.2f} s)", name))
            continue
        d_xy = float(np.linalg.norm(state.pose[i, :2] - home[i, :2]))
        dz = float(state.pose[i, 2] - (ground if home[i, 2] <= ground else home[i, 2]))
        if d_xy > home_tolerance_m or abs(dz) > home_tolerance_m:
            rep.findings.append(PreflightFinding("home", "error", f"{name}: {d_xy:.2f} m from its home horizontally, "
                                                 f"{dz:+.2f} m vertically (tolerance {home_tolerance_m:.2f} m)", name))
        b = float(state.battery_frac[i])
        if np.isfinite(b) and b < min_battery_frac:
            rep.findings.append(PreflightFinding("battery", "error", f"{name}: battery {b:.0%} < {min_battery_frac:.0%}", name))
    checks = getattr(fleet, "preflight_checks", None)
    if callable(checks):
        rep.checks.append("fleet")
        for item in checks() or []:
            rep.findings.append(_normalize(item))
    return rep
