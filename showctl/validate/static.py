"""The static clearance: every check of a compiled show against its stage and platform.

:func:`validate_show` runs the checks below on a :class:`~showctl.compiled.CompiledShow` and
returns a :class:`~showctl.validate.report.ClearanceReport`. It never prints and never reads the
clock. The closed-loop rehearsal (``--rehearse``) is a separate layer that fills
``ClearanceReport.rehearsal``.

| check | module | how | severity |
|---|---|---|---|
| separation ≥ stage.min_separation_m | separation | proven between samples, exact minimum | error |
| outer geofence, ground | limits | exact extremes per piece | error |
| speeds, acceleration, yaw rate | limits | exact extremes per piece | error |
| tilt the dynamic model implies | limits | exact yaw-free bound, dense samples where it does not clear | error |
| homes, take-off / landing spots | spots | exact (end points) | error / warning |
| battery | limits | duration + reserve | error |
| joints (position, velocity jumps) | joints | exact | error / warning (imported) |
| the .skyc's own thresholds | skyc_limits, separation | exact | error |
| what a .skyc judged by its own block leaves unjudged (no --profile) | skyc_limits | listed | warning |
| closer than d_safe | separation | proven, exact | warning |
| LP constraints active | interference | sampled | warning |
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from showctl.compiled import CompiledShow
from showctl.validate.interference import CONTROL_DT_S, check_interference
from showctl.validate.joints import check_joints
from showctl.validate.limits import check_battery, check_geofence, check_ground, check_kinematics, check_tilt
from showctl.validate.pieces import PieceTable
from showctl.validate.report import ClearanceReport, Finding, FindingContext, Peak, shown
from showctl.validate.separation import SeparationResult, check_separation
from showctl.validate.skyc_limits import check_skyc_limits, not_checked_by_block, skyc_thresholds
from showctl.validate.spots import check_spots


class ValidateOptions(BaseModel):
    """How thoroughly to look (none of these changes what is judged)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    separation_max_step_s: float = Field(default=0.5, gt=0)
    """Largest sample step of the separation proof."""
    separation_slack_m: float = Field(default=0.4, gt=0)
    """Search radius above the floor; the step adapts so that speed × step stays within it
    (smaller: fewer candidate pairs, more samples)."""
    interference: bool = True
    """Evaluate the LP's constraints along the nominal trajectories (warnings)."""
    interference_dt_s: float = Field(default=0.5, gt=0)
    """Sample step of the interference check (sustained throttling; brief close passes below
    d_safe are found, proven, by the separation check)."""
    interference_cutoff_m: float = Field(default=6.0, gt=0)
    """Peers farther than this are not examined (see docs/validate.md: the static-peer view can
    in principle throttle a fast drone from farther away; the report says above which speed)."""
    control_dt_s: float = Field(default=CONTROL_DT_S, gt=0)
    """The controller's Δt."""
    platform_limits: bool = True
    """Judge the show against its platform profile (speeds, acceleration, yaw rate, tilt,
    battery). False judges a .skyc by its own ``settings.validation`` block only (``showctl
    validate`` without ``--profile``, see :func:`~showctl.validate.skyc_limits.judged_by_own_block`);
    the report then lists what no threshold judged, in ``not_checked`` and a warning."""


def validate_show(show: CompiledShow, options: ValidateOptions | None = None) -> ClearanceReport:
    """All static checks of ``show``; the report is clear when no finding is an error."""
    opt = options or ValidateOptions()
    ctx = FindingContext(show)
    pieces = PieceTable.from_set(show.trajectories)
    findings: list[Finding] = []
    peaks: list[Peak] = []
    stats: dict[str, float] = {}
    checks: list[str] = []

    def run(name: str, out: tuple[list[Finding], list[Peak]]) -> None:
        checks.append(name)
        findings.extend(out[0])
        peaks.extend(out[1])

    sep_findings, sep_peaks, sep_stats = separation_findings(show, pieces, ctx, opt.separation_max_step_s, opt.separation_slack_m)
    run("separation", (sep_findings, sep_peaks))
    stats.update(sep_stats)
    run("geofence", check_geofence(show, pieces, ctx))
    run("ground", check_ground(show, pieces, ctx))
    not_checked: list[str] = []
    if opt.platform_limits or not skyc_thresholds(show):
        run("kinematics", check_kinematics(show, pieces, ctx))
        run("tilt", check_tilt(show, pieces, ctx))
        run("battery", check_battery(show, ctx))
    else:
        not_checked = not_checked_by_block(show)
        findings.append(ctx.finding(
            "platform_not_checked", "warning",
            f"judged by the show's own settings.validation block only, not by the {show.profile.name} "
            f"profile: {', '.join(not_checked)} not checked; pass --profile NAME to judge it against an airframe",
            hint="showctl validate SHOW --profile NAME checks the airframe's speeds, acceleration, yaw rate, "
                 "tilt and battery as well",
        ))
    run("spots", check_spots(show, ctx, pieces))
    run("joints", check_joints(show, pieces, ctx))
    if skyc_thresholds(show):
        run("skyc_validation", check_skyc_limits(show, pieces, ctx))
    if opt.interference:
        f, p, s = check_interference(show, pieces, ctx, opt.interference_dt_s, opt.control_dt_s,
                                     opt.interference_cutoff_m)
        run("interference", (f, p))
        stats.update(s)
    order = {"error": 0, "warning": 1}
    findings.sort(key=lambda f: (order[f.severity], f.t_s if f.t_s is not None else -1.0))
    return ClearanceReport(
        show=show.name, origin=show.origin, n_drones=show.n_drones, duration_s=show.duration_s,
        findings=findings, peaks=peaks, checks=checks, not_checked=not_checked, stats=stats,
    )


def separation_findings(
    show: CompiledShow, pieces: PieceTable, ctx: FindingContext, dt_s: float = 0.5, slack_m: float = 0.4
) -> tuple[list[Finding], list[Peak], dict[str, float]]:
    """Separation against the stage's hard minimum (and a .skyc's own ``minDistance``).

    Distances are judged to ``stage.clearance_tolerance_m``: a pair breaks a limit L when it
    comes closer than L − tolerance (an exported 4.99997 m meets a 5 m ``minDistance``); the
    closer-than-d_safe warnings use the same tolerance.
    """
    min_sep = show.stage.min_separation_m
    tol = show.stage.clearance_tolerance_m
    skyc_min = skyc_thresholds(show).get("minDistance")
    limit = max(min_sep, skyc_min or 0.0)
    res: SeparationResult = check_separation(
        show.trajectories, max(limit - tol, 0.0), floor_m=max(limit, show.stage.d_safe_m), dt_s=dt_s,
        slack_m=slack_m, pieces=pieces,
    )
    findings = []
    for ev in res.events:
        hard = ev.d_min_m < min_sep - tol
        kind, lim = ("separation", min_sep) if hard else ("skyc:minDistance", float(skyc_min or limit))
        src = int(pieces.source[pieces.locate(np.array([ev.i]), np.array([ev.t_min_s]))[0]])
        findings.append(ctx.finding(
            kind, "error",
            f"drones {show.drone_names[ev.i]} and {show.drone_names[ev.j]} come {shown(ev.d_min_m, lim)} m apart "
            f"(limit {lim:g} m, tolerance {tol:g} m) between {ev.t_first_s:.2f} s and {ev.t_last_s:.2f} s",
            t_s=ev.t_min_s, t_end_s=ev.t_last_s, drones=[ev.i, ev.j], measured=ev.d_min_m, limit=lim, unit="m",
            source_index=src, hint="change the formation or the transition so that paths keep apart",
        ))
    d_safe = show.stage.d_safe_m
    by_pair: dict[int, list] = {}
    for ev in (e for e in res.near_events if e.d_min_m < d_safe - tol):  # grouped by the move drone i flies
        src = int(pieces.source[pieces.locate(np.array([ev.i]), np.array([ev.t_min_s]))[0]])
        by_pair.setdefault(src, []).append(ev)
    for src, evs in by_pair.items():
        w = min(evs, key=lambda e: e.d_min_m)
        drones = sorted({d for e in evs for d in (e.i, e.j)})
        findings.append(ctx.finding(
            "closer_than_d_safe", "warning",
            f"{len(evs)} pair(s) come closer than the controller's d_safe {d_safe:g} m "
            f"(closest {shown(w.d_min_m, d_safe)} m, "
            f"{show.drone_names[w.i]}–{show.drone_names[w.j]}): the safety layer will push them apart",
            t_s=w.t_min_s, t_end_s=max(e.t_last_s for e in evs), drones=drones, measured=w.d_min_m,
            limit=d_safe, unit="m", source_index=src,
            hint="widen the formation or the transition paths to at least d_safe",
        ))
    stats = {f"separation_{k}": v for k, v in res.stats.items()}
    if show.n_drones < 2:
        return findings, [], stats
    if res.exact and res.pair is not None:
        peak = Peak(kind="separation", value=res.min_distance_m, limit=min_sep, unit="m", t_s=res.t_s,
                    drones=ctx.names(res.pair), note=f"exact minimum over the whole show (tolerance {tol:g} m)")
    else:
        peak = Peak(kind="separation", value=res.min_distance_m, limit=min_sep, unit="m", exact=False,
                    note=f"proven lower bound (d_safe); closest pair seen at a sample {res.closest_sampled_m:.2f} m"
                    if res.closest_sampled_m is not None else
                    f"proven lower bound: no pair came within {res.stats['radius_m']:.2f} m at any sample")
    return findings, [peak], stats
