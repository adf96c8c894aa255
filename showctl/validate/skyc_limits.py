"""An imported ``.skyc`` show checked against the thresholds in its own ``settings.validation``.

Skybrush writes limits with each show (``minDistance``, ``maxAltitude``, ``maxVelocityXY``,
``maxVelocityZ``, optionally ``maxVelocityZUp``, ``maxAccelerationXY``). The importer keeps them in
``CompiledShow.metadata["skyc_validation"]``; a show that breaks its own author's limits is not
clear. ``minDistance`` is judged by the separation proof (see :mod:`showctl.validate.static`);
altitude is height above ``stage.ground_z_m``; ``maxVelocityZ`` bounds descent, and climb too
unless ``maxVelocityZUp`` is given.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from showctl.compiled import CompiledShow
from showctl.validate.extremes import axis, horizontal_norm_sq, piece_maxima
from showctl.validate.limits import Output, grouped_piece_findings
from showctl.validate.pieces import PieceTable
from showctl.validate.report import FindingContext

SKYC_KEYS = ("minDistance", "maxAltitude", "maxVelocityXY", "maxVelocityZ", "maxVelocityZUp", "maxAccelerationXY")


def skyc_thresholds(show: CompiledShow) -> dict[str, float]:
    """The numeric thresholds present in the show's ``skyc_validation`` metadata (others ignored)."""
    raw: Any = show.metadata.get("skyc_validation") or {}
    out: dict[str, float] = {}
    if isinstance(raw, dict):
        for key in SKYC_KEYS:
            v = raw.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0:
                out[key] = float(v)
    return out


def check_skyc_limits(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> Output:
    """Altitude, speeds and horizontal acceleration against the show's own thresholds (exact)."""
    th = skyc_thresholds(show)
    findings = []
    hint = "the show breaks the limits its author set in Skybrush: fix it there and export again"
    sqrt = lambda x: np.sqrt(np.maximum(x, 0.0))  # noqa: E731
    if "maxAltitude" in th:
        c = axis(pieces, 0, 2).copy()
        c[:, 0] -= show.stage.ground_z_m
        m = piece_maxima(pieces, c, th["maxAltitude"])
        findings += grouped_piece_findings(ctx, pieces, m, th["maxAltitude"], kind="skyc:maxAltitude",
                                           what="altitude", unit="m", hint=hint)
    if "maxVelocityXY" in th:
        m = piece_maxima(pieces, horizontal_norm_sq(pieces, 1), th["maxVelocityXY"] ** 2)
        findings += grouped_piece_findings(ctx, pieces, m, th["maxVelocityXY"] ** 2, kind="skyc:maxVelocityXY",
                                           what="horizontal speed", unit="m/s", transform=sqrt, hint=hint)
    up = th.get("maxVelocityZUp", th.get("maxVelocityZ"))
    if up is not None:
        m = piece_maxima(pieces, axis(pieces, 1, 2), up)
        key = "skyc:maxVelocityZUp" if "maxVelocityZUp" in th else "skyc:maxVelocityZ"
        findings += grouped_piece_findings(ctx, pieces, m, up, kind=key, what="climb speed", unit="m/s", hint=hint)
    if "maxVelocityZ" in th:
        m = piece_maxima(pieces, -axis(pieces, 1, 2), th["maxVelocityZ"])
        findings += grouped_piece_findings(ctx, pieces, m, th["maxVelocityZ"], kind="skyc:maxVelocityZ",
                                           what="descent speed", unit="m/s", hint=hint)
    if "maxAccelerationXY" in th:
        lim = th["maxAccelerationXY"] ** 2
        m = piece_maxima(pieces, horizontal_norm_sq(pieces, 2), lim)
        findings += grouped_piece_findings(ctx, pieces, m, lim, kind="skyc:maxAccelerationXY",
                                           what="horizontal acceleration", unit="m/s²", transform=sqrt, hint=hint)
    return findings, []
