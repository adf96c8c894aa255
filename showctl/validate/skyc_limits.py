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
from showctl.validate.limits import Output, grouped_piece_findings, piece_peak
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


SKYC_JUDGES = {
    "maxVelocityXY": "horizontal speed",
    "maxVelocityZ": "climb and descent speed",
    "maxAccelerationXY": "horizontal acceleration",
    "maxAltitude": "altitude",
}
"""What each Skybrush threshold judges (``maxVelocityZUp``, when given, takes the climb). Without
``minDistance`` separation is still judged, against the stage's default minimum."""

PLATFORM_ONLY = ("yaw rate", "tilt", "battery")
"""What a platform profile judges and no Skybrush threshold does."""


def judged_by_own_block(show: CompiledShow, profile_given: bool) -> bool:
    """Whether ``show`` is judged by its own ``settings.validation`` block only.

    True for a show carrying Skybrush thresholds when no platform profile was asked for: the show
    was made for its author's limits, not for showctl's default airframe (issue 15, item 10).
    """
    return not profile_given and bool(skyc_thresholds(show))


def not_checked_by_block(show: CompiledShow) -> list[str]:
    """The quantities a show judged by its own block leaves unjudged: the platform-only ones and
    those whose threshold the block does not set."""
    th = skyc_thresholds(show)
    missing = [what for key, what in SKYC_JUDGES.items() if key not in th]
    if "maxVelocityZ" not in th and "maxVelocityZUp" in th:
        missing[missing.index("climb and descent speed")] = "descent speed"
    return missing + list(PLATFORM_ONLY)


def check_skyc_limits(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> Output:
    """Altitude, speeds and horizontal acceleration against the show's own thresholds (exact).

    Returns the findings and one peak per threshold (the measured extreme, the threshold)."""
    th = skyc_thresholds(show)
    findings = []
    peaks = []
    hint = "the show breaks the limits its author set in Skybrush: fix it there and export again"
    sqrt = lambda x: np.sqrt(np.maximum(x, 0.0))  # noqa: E731
    sqrt_f = lambda x: float(sqrt(np.array(x)))  # noqa: E731
    if "maxAltitude" in th:
        c = axis(pieces, 0, 2).copy()
        c[:, 0] -= show.stage.ground_z_m
        m = piece_maxima(pieces, c, th["maxAltitude"])
        findings += grouped_piece_findings(ctx, pieces, m, th["maxAltitude"], kind="skyc:maxAltitude",
                                           what="altitude", unit="m", hint=hint)
        peaks.append(piece_peak(ctx, pieces, m, "skyc:maxAltitude", th["maxAltitude"], "m"))
    if "maxVelocityXY" in th:
        m = piece_maxima(pieces, horizontal_norm_sq(pieces, 1), th["maxVelocityXY"] ** 2)
        findings += grouped_piece_findings(ctx, pieces, m, th["maxVelocityXY"] ** 2, kind="skyc:maxVelocityXY",
                                           what="horizontal speed", unit="m/s", transform=sqrt, hint=hint)
        peaks.append(piece_peak(ctx, pieces, m, "skyc:maxVelocityXY", th["maxVelocityXY"] ** 2, "m/s", sqrt_f))
    up = th.get("maxVelocityZUp", th.get("maxVelocityZ"))
    if up is not None:
        m = piece_maxima(pieces, axis(pieces, 1, 2), up)
        key = "skyc:maxVelocityZUp" if "maxVelocityZUp" in th else "skyc:maxVelocityZ"
        findings += grouped_piece_findings(ctx, pieces, m, up, kind=key, what="climb speed", unit="m/s", hint=hint)
        peaks.append(piece_peak(ctx, pieces, m, key, up, "m/s").model_copy(update={"note": "climb"}))
    if "maxVelocityZ" in th:
        m = piece_maxima(pieces, -axis(pieces, 1, 2), th["maxVelocityZ"])
        findings += grouped_piece_findings(ctx, pieces, m, th["maxVelocityZ"], kind="skyc:maxVelocityZ",
                                           what="descent speed", unit="m/s", hint=hint)
        peaks.append(piece_peak(ctx, pieces, m, "skyc:maxVelocityZ", th["maxVelocityZ"], "m/s")
                     .model_copy(update={"note": "descent"}))
    if "maxAccelerationXY" in th:
        lim = th["maxAccelerationXY"] ** 2
        m = piece_maxima(pieces, horizontal_norm_sq(pieces, 2), lim)
        findings += grouped_piece_findings(ctx, pieces, m, lim, kind="skyc:maxAccelerationXY",
                                           what="horizontal acceleration", unit="m/s²", transform=sqrt, hint=hint)
        peaks.append(piece_peak(ctx, pieces, m, "skyc:maxAccelerationXY", lim, "m/s²", sqrt_f))
    return findings, peaks
