"""What the show asks of each drone against what the platform can fly, and against the fence.

Exact per piece (:mod:`showctl.validate.extremes`): outer geofence, ground, horizontal speed,
climb and descent speed, horizontal acceleration, yaw rate. The tilt the dynamic model implies
depends on yaw through the body frame (not a polynomial): an exact yaw-free bound clears most
pieces, the others are sampled densely. Also the battery budget.

Tilt (lp-controller.md eq. 20, physical sign): in the body frame rotated by yaw ψ,
``b_a = R(−ψ) a``, ``b_v = R(−ψ) v``; the tilt a drone needs per body axis is
``tilt_k = atan(|b_a_k + k_k b_v_k| / G_k)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from showctl.compiled import CompiledShow
from showctl.stage import FENCE_PLANE_NAMES
from showctl.validate.extremes import PieceMaxima, axis, horizontal_norm_sq, piece_maxima
from showctl.validate.polynomials import poly_mul
from showctl.validate.pieces import PieceTable
from showctl.validate.report import Finding, FindingContext, Peak, shown

Output = tuple[list[Finding], list[Peak]]

FENCE_TOL_M = 1e-6
"""Excursions below a micrometre are rounding (a landing exactly on a fence floor at z = 0)."""


def grouped_piece_findings(
    ctx: FindingContext,
    pieces: PieceTable,
    maxima: PieceMaxima,
    limit: float,
    *,
    kind: str,
    what: str,
    unit: str,
    transform: Callable[[np.ndarray], np.ndarray] = lambda x: x,
    severity: str = "error",
    hint: str | None = None,
    atol: float = 1e-9,
) -> list[Finding]:
    """One finding per source line whose pieces exceed ``limit`` (drones listed, worst kept).

    ``transform`` maps the maximised quantity to the reported one (e.g. sqrt of a squared speed).
    """
    bad = maxima.above(limit, atol=atol)
    if bad.size == 0:
        return []
    out = []
    src = pieces.source[bad]
    for s in np.unique(src):  # one iteration per offending source line
        sel = bad[src == s]
        w = sel[np.argmax(maxima.value[sel])]
        measured = float(transform(np.array(maxima.value[w])))
        lim = float(transform(np.array(limit)))
        names = ctx.names(pieces.drone[sel])
        out.append(
            ctx.finding(
                kind,
                severity,  # type: ignore[arg-type]
                f"{what} {_visible_g(measured, lim)} {unit} (limit {lim:.3g} {unit}; "
                f"{len(names)} drone{'s' if len(names) != 1 else ''})",
                t_s=maxima.t_s[w],
                drones=pieces.drone[sel],
                measured=measured,
                limit=lim,
                unit=unit,
                source_index=int(s),
                hint=hint,
            )
        )
    return out


def _visible_g(value: float, limit: float) -> str:
    """Three significant digits, more when they would print ``value`` as its ``limit``."""
    text = f"{value:.3g}"
    return shown(value, limit) if text == f"{limit:.3g}" and value != limit else text


def piece_peak(ctx: FindingContext, pieces: PieceTable, m: PieceMaxima, kind: str, limit: float | None,
               unit: str, transform: Callable[[float], float] = lambda x: x) -> Peak:
    """The largest of the per-piece maxima (exact: pieces that could hold it are solved) as a Peak."""
    value, k = m.overall()
    return Peak(kind=kind, value=transform(value), limit=None if limit is None else transform(limit),
                unit=unit, t_s=float(m.t_s[k]), drones=ctx.names([pieces.drone[k]]))


def _sqrt(x):  # noqa: ANN001, ANN202 - scalar or array
    return np.sqrt(np.maximum(x, 0.0))


def check_geofence(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> Output:
    """Outer (hard) geofence, exact: max over pieces of each plane's outward distance ≤ 0."""
    normals, offsets = show.stage.geofence.planes()
    findings: list[Finding] = []
    worst: Peak | None = None
    for p, name in enumerate(FENCE_PLANE_NAMES):
        ax = int(np.argmax(np.abs(normals[p])))
        sign = normals[p, ax]
        out_coeffs = -sign * axis(pieces, 0, ax)  # offset − n·p, positive outside
        out_coeffs[:, 0] += offsets[p]
        m = piece_maxima(pieces, out_coeffs, 0.0)
        findings += grouped_piece_findings(
            ctx, pieces, m, 0.0, kind="geofence", what=f"outside the geofence ({name}) by", unit="m",
            hint="move the formation inside the stage's geofence or enlarge the fence",
            atol=FENCE_TOL_M,
        )
        pk = piece_peak(ctx, pieces, m, "fence_clearance", 0.0, "m", lambda x: 0.0 - x)
        if worst is None or pk.value < worst.value:
            worst = pk.model_copy(update={"note": f"closest approach to the outer fence ({name}); negative = outside"})
    return findings, [worst] if worst is not None else []


def check_ground(show: CompiledShow, pieces: PieceTable, ctx: FindingContext, tol_m: float = 1e-3) -> Output:
    """No drone below the ground: max over pieces of ground_z − z ≤ tol."""
    c = -axis(pieces, 0, 2)
    c[:, 0] += show.stage.ground_z_m
    m = piece_maxima(pieces, c, tol_m)
    f = grouped_piece_findings(ctx, pieces, m, tol_m, kind="ground", what="below the ground by", unit="m",
                               hint="raise the move's points or the home positions to ground level")
    pk = piece_peak(ctx, pieces, m, "height_above_ground", 0.0, "m", lambda x: 0.0 - x)
    return f, [pk.model_copy(update={"note": "lowest point of any drone"})]


def check_kinematics(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> Output:
    """Horizontal speed, climb, descent, horizontal acceleration and yaw rate (exact)."""
    prof = show.profile
    findings: list[Finding] = []
    peaks: list[Peak] = []
    slow_hint = "give the move more time (beats) or shorten its path"
    specs = [
        ("horizontal_speed", "horizontal speed", "m/s", horizontal_norm_sq(pieces, 1),
         prof.max_horizontal_speed_mps ** 2, _sqrt),
        ("climb_speed", "climb speed", "m/s", axis(pieces, 1, 2), prof.max_climb_speed_mps, None),
        ("descent_speed", "descent speed", "m/s", -axis(pieces, 1, 2), prof.max_descent_speed_mps, None),
        ("horizontal_accel", "horizontal acceleration", "m/s²", horizontal_norm_sq(pieces, 2),
         prof.max_horizontal_accel_mps2 ** 2, _sqrt),
    ]
    yaw = axis(pieces, 1, 3)
    specs.append(("yaw_rate", "yaw rate", "rad/s", yaw, prof.max_yaw_rate_radps, None))
    specs.append(("yaw_rate", "yaw rate", "rad/s", -yaw, prof.max_yaw_rate_radps, None))
    yaw_peak: Peak | None = None
    for kind, what, unit, coeffs, limit, tr in specs:
        m = piece_maxima(pieces, coeffs, limit)
        transform = tr or (lambda x: x)
        findings += grouped_piece_findings(ctx, pieces, m, limit, kind=kind, what=what, unit=unit,
                                           transform=transform, hint=slow_hint)
        pk = piece_peak(ctx, pieces, m, kind, limit, unit, lambda x: float(transform(np.array(x))))
        if kind == "yaw_rate":
            yaw_peak = pk if yaw_peak is None or pk.value > yaw_peak.value else yaw_peak
        else:
            peaks.append(pk)
    if yaw_peak is not None:
        peaks.append(yaw_peak)
    return findings, peaks


def _tilt(show: CompiledShow, yaw: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Tilt needed per body axis (rad), (..., 2) [fwd, left], from yaw (...), world v and a (..., 2).

    tilt_k = atan(|b_a_k + k_k b_v_k| / G_k) with b_· = R(−ψ) (·)_world (eq. 20, physical sign).
    """
    k = np.asarray(show.profile.drag_per_s)
    g = np.asarray(show.profile.tilt_gain_mps2)
    c, s = np.cos(yaw), np.sin(yaw)
    fwd = c * (acc[..., 0] + k[0] * vel[..., 0]) + s * (acc[..., 1] + k[0] * vel[..., 1])
    left = -s * (acc[..., 0] + k[1] * vel[..., 0]) + c * (acc[..., 1] + k[1] * vel[..., 1])
    return np.arctan(np.stack([np.abs(fwd) / g[0], np.abs(left) / g[1]], axis=-1))


TILT_SAMPLES_PER_PIECE = 200
"""Where the yaw-free bound does not clear a piece, it is sampled this densely."""


def check_tilt(show: CompiledShow, pieces: PieceTable, ctx: FindingContext) -> Output:
    """The tilt the dynamic model implies: an exact yaw-free bound, then dense samples where needed.

    Per body axis b, |b_a_b + k_b b_v_b| = |e_b(ψ) · (a_h + k_b v_h)| ≤ |a_h + k_b v_h|, and
    |a_h + k_b v_h|² is a polynomial on each piece: its exact maximum proves most pieces clear
    without looking at yaw. Pieces whose bound exceeds G_b tan(max_tilt) are sampled
    :data:`TILT_SAMPLES_PER_PIECE` times with the yaw they fly.
    """
    prof = show.profile
    limit = prof.max_tilt_rad
    k, g = prof.drag_per_s, prof.tilt_gain_mps2
    vel, acc = pieces.derivative(1), pieces.derivative(2)
    bound = np.zeros(pieces.n_pieces)
    bound_t = pieces.start_s.copy()
    flagged = np.zeros(pieces.n_pieces, dtype=bool)
    for b in range(2):
        f = acc[:, :, :2] + k[b] * vel[:, :, :2]
        sq = poly_mul(f[:, :, 0], f[:, :, 0]) + poly_mul(f[:, :, 1], f[:, :, 1])
        thr = (g[b] * np.tan(limit)) ** 2
        m = piece_maxima(pieces, sq, thr)
        tilt_b = np.arctan(np.sqrt(np.maximum(m.value, 0.0)) / g[b])
        better = tilt_b > bound
        bound[better], bound_t[better] = tilt_b[better], m.t_s[better]
        flagged |= m.exact & (m.value > thr)
    value, value_t = bound.copy(), bound_t.copy()
    findings: list[Finding] = []
    idx = np.flatnonzero(flagged)
    if idx.size:
        u = np.linspace(0.0, 1.0, TILT_SAMPLES_PER_PIECE + 1)
        tau = pieces.length_s[idx, None] * u[None, :]
        k_f = np.broadcast_to(idx[:, None], tau.shape)
        yaw = pieces.at(k_f, tau, 0, (3,))[..., 0]
        tilt = _tilt(show, yaw, pieces.at(k_f, tau, 1, (0, 1)), pieces.at(k_f, tau, 2, (0, 1))).max(axis=-1)
        w = np.argmax(tilt, axis=1)
        value[idx] = tilt[np.arange(idx.size), w]
        value_t[idx] = pieces.start_s[idx] + tau[np.arange(idx.size), w]
        sampled = PieceMaxima(value, value_t, np.ones(pieces.n_pieces, dtype=bool))
        findings = grouped_piece_findings(
            ctx, pieces, sampled, limit, kind="tilt", what="the move needs a tilt of", unit="rad",
            hint="give the move more time or lower its speed (drag at speed eats tilt authority)",
        )
    w = int(np.argmax(value))
    note = "exact yaw-free bound" if not flagged[w] else f"sampled {TILT_SAMPLES_PER_PIECE} times on its piece"
    peak = Peak(kind="tilt", value=float(value[w]), limit=limit, unit="rad", t_s=float(value_t[w]),
                drones=ctx.names([pieces.drone[w]]), exact=False, note=f"upper bound ({note})")
    return findings, [peak]


def check_battery(show: CompiledShow, ctx: FindingContext) -> Output:
    """Flight time: duration + reserve ≤ battery_flight_time_s."""
    prof = show.profile
    need = show.duration_s + prof.battery_reserve_s
    peak = Peak(kind="flight_time", value=need, limit=prof.battery_flight_time_s, unit="s",
                note=f"duration {show.duration_s:.1f} s + reserve {prof.battery_reserve_s:.0f} s")
    if need <= prof.battery_flight_time_s:
        return [], [peak]
    f = ctx.finding(
        "battery", "error",
        f"show duration {show.duration_s:.0f} s plus reserve {prof.battery_reserve_s:.0f} s exceeds "
        f"the battery's {prof.battery_flight_time_s:.0f} s",
        t_s=show.end_s, drones=range(show.n_drones), measured=need, limit=prof.battery_flight_time_s, unit="s",
        hint="shorten the show or split it into flights with a battery change",
    )
    return [f], [peak]
