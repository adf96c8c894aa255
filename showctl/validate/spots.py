"""Take-off and landing spots: spacing, and whether each drone leaves and returns home.

Spots are where trajectories start and end. Two spots closer than the minimum separation put two
drones too close on the ground (the separation proof sees it too, at the show's ends; this check
names it for the crew setting up). A trajectory that does not start at its home is an error; one
that lands elsewhere is a warning (legitimate, but the crew must know where to look).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from showctl.compiled import CompiledShow
from showctl.validate.pieces import PieceTable
from showctl.validate.report import Finding, FindingContext, Peak, shown

HOME_TOL_M = 0.05
"""A trajectory end within this of its home counts as at home."""


def _close_pairs(points_m: np.ndarray, below_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs strictly closer than ``below_m`` (n, 2) and their distances (n,)."""
    pairs = cKDTree(points_m).query_pairs(max(below_m, 0.0), output_type="ndarray").reshape(-1, 2)
    d = np.linalg.norm(points_m[pairs[:, 0]] - points_m[pairs[:, 1]], axis=1) if pairs.size else np.zeros(0)
    keep = d < below_m
    return pairs[keep], d[keep]


def check_spots(
    show: CompiledShow, ctx: FindingContext, pieces: PieceTable | None = None
) -> tuple[list[Finding], list[Peak]]:
    """Spacing of homes, take-off and landing spots (≥ min separation, to the stage's clearance
    tolerance); starts at home, ends at home."""
    pt = pieces if pieces is not None else PieceTable.from_set(show.trajectories)
    last = pt.first + pt.count - 1
    starts = pt.coeffs[pt.first, 0, :3]
    ends = pt.end_values(0)[last]
    t_start, t_end = pt.drone_start_s, pt.drone_end_s
    homes = np.asarray(show.homes_m, dtype=float)
    lim = show.stage.min_separation_m
    tol = show.stage.clearance_tolerance_m
    findings: list[Finding] = []
    peaks: list[Peak] = []
    for kind, pts, times, what in (
        ("home_spacing", homes, t_start, "homes"),
        ("takeoff_spacing", starts, t_start, "take-off spots"),
        ("landing_spacing", ends, t_end, "landing spots"),
    ):
        if show.n_drones < 2:
            break
        pairs, d = _close_pairs(pts, lim - tol)
        nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
        peaks.append(Peak(kind=kind, value=float(nn.min()), limit=lim, unit="m",
                          drones=ctx.names(np.flatnonzero(nn == nn.min())[:2]), note=f"closest {what}"))
        if pairs.size:
            w = int(np.argmin(d))
            findings.append(ctx.finding(
                kind, "error",
                f"{len(pairs)} pair(s) of {what} closer than {lim:g} m (closest {shown(d[w], lim)} m, "
                f"tolerance {tol:g} m)",
                t_s=float(times[pairs[w, 0]]), drones=pairs[w], measured=d[w], limit=lim, unit="m",
                hint=f"space the {what} at least {lim:g} m apart",
            ))
    off_start = np.linalg.norm(starts - homes, axis=1)
    off_end = np.linalg.norm(ends - homes, axis=1)
    compiled = not show.origin.startswith("imported")
    for kind, off, times, severity, what in (
        ("start_not_home", off_start, t_start, "error" if compiled else "warning", "does not start at its home"),
        ("end_not_home", off_end, t_end, "warning", "does not land at its home"),
    ):
        bad = np.flatnonzero(off > HOME_TOL_M)
        if bad.size:
            w = bad[np.argmax(off[bad])]
            findings.append(ctx.finding(
                kind, severity,  # type: ignore[arg-type]
                f"{bad.size} drone(s) {what} (worst {off[w]:.2f} m away)",
                t_s=float(times[w]), drones=bad, measured=off[w], limit=HOME_TOL_M, unit="m",
                source_index=int(pt.source[pt.first[w] if kind == "start_not_home" else last[w]]),
            ))
    return findings, peaks
