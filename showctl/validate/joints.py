"""Continuity at piece joints: position and velocity jumps.

A compiled show is continuous to acceleration (a jump is a compiler bug: error). An imported show
(``origin`` ``imported:…``) only promises position continuity; its velocity jumps are reported as
warnings — a drone cannot change velocity instantly, so the controller will lag there (the
rehearsal measures by how much). A position jump is an error for any origin.
"""

from __future__ import annotations

import numpy as np

from showctl.compiled import CompiledShow
from showctl.validate.pieces import PieceTable
from showctl.validate.report import Finding, FindingContext, Peak

POSITION_JUMP_TOL_M = 1e-3
VELOCITY_JUMP_TOL_MPS = 0.05


def check_joints(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> tuple[list[Finding], list[Peak]]:
    """Jumps between consecutive pieces of the same drone."""
    left_piece = np.flatnonzero(pieces.drone[:-1] == pieces.drone[1:])
    findings: list[Finding] = []
    peaks: list[Peak] = []
    imported = show.origin.startswith("imported")
    for order, kind, tol, unit, severity in (
        (0, "position_jump", POSITION_JUMP_TOL_M, "m", "error"),
        (1, "velocity_jump", VELOCITY_JUMP_TOL_MPS, "m/s", "warning" if imported else "error"),
    ):
        if left_piece.size == 0:
            break
        end, start = pieces.end_values(order), pieces.derivative(order)[:, 0, :3]
        jump = np.linalg.norm(start[left_piece + 1] - end[left_piece], axis=1)
        w = int(np.argmax(jump))
        t_joint = pieces.start_s[left_piece + 1]
        peaks.append(Peak(kind=kind, value=float(jump[w]), limit=tol, unit=unit, t_s=float(t_joint[w]),
                          drones=ctx.names([pieces.drone[left_piece[w]]])))
        bad = np.flatnonzero(jump > tol)
        src = pieces.source[left_piece[bad] + 1]
        for s in np.unique(src):  # one finding per source line
            sel = bad[src == s]
            k = sel[np.argmax(jump[sel])]
            findings.append(ctx.finding(
                kind, severity,  # type: ignore[arg-type]
                f"{sel.size} joint(s) jump by up to {jump[k]:.3g} {unit}",
                t_s=float(t_joint[k]), drones=pieces.drone[left_piece[sel]], measured=jump[k], limit=tol,
                unit=unit, source_index=int(s),
                hint="smooth the curve at the joint (the drone cannot follow a jump)"
                if imported else "this is a compiler bug: please report it with the show file",
            ))
    return findings, peaks
