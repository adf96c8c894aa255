"""Will the safety layer interfere? The LP's constraints evaluated along the nominal trajectories.

For every sample (outside the take-off and landing band, ``z − ground_z < floor_release_height_m``,
where the controller is handing over to the ground), each drone i flying its nominal velocity
v_i is checked against the constraints its LP would hold (lp-controller.md), with the
controller's d_safe, inner fence, a_max and Δt:

* velocity level, eqs. (10)–(13): for a peer j, n̂ = (p_i − p_j)/d, d = |p_i − p_j|,
  a_de = a_max · |n̂|, v_max = sqrt(2 a_de (d − d_safe)) if d ≥ d_safe else k_p (d − d_safe),
  and the constraint −v_i · n̂ ≤ v_max − a_de Δt;
* position level, eqs. (7)–(9): (p_i + Δt v_i − p_j) · n̂ ≥ d_safe;
* the inner fence's six planes the same way with d_safe = 0, d the signed distance to the plane
  and n̂ its inward normal.

The bounds are the controller's own (``showctl.control.rows.velocity_level_bound`` and
``deceleration_along``). A constraint the nominal v_i violates is *active*: the controller would deviate from the show
there. Each drone treats its peers as static (the paper's view), so a drone flying behind another
at spacing s is capped at sqrt(2 a_de (s − d_safe)) towards it even when both fly the same
velocity. These are warnings: the show is still clear, but it will not be flown as written.

Neighbours: the velocity-level constraint can only be active within
d_cut,i = d_safe + |v_i|²/(2 a_min) + |v_i| Δt + a_sum Δt²/2 of drone i (a_min ≤ a_de ≤ a_sum, and
the closing speed is at most |v_i|); position level within d_safe + Δt |v_i|. Drones are binned
by d_cut and each bin is searched with a cKDTree (``sparse_distance_matrix``), so the work is the
number of pairs that can matter, with no Python loop over drones or pairs. The radius is capped
at ``cutoff_m`` (6 m by default): below the speed sqrt(2 a_min (cutoff − d_safe)) (about 1.4 m/s
with a_max 0.2 and d_safe 1.1) the check is complete; a faster drone is only checked against the
peers within the cut-off (the nearest peers ahead bind first, so this misses only a far peer
binding while no near one does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from showctl.compiled import CompiledShow
from showctl.control.rows import deceleration_along, velocity_level_bound
from showctl.stage import FENCE_PLANE_NAMES
from showctl.validate.pieces import PieceTable
from showctl.validate.report import Finding, FindingContext, Peak

CONTROL_DT_S = 1.0 / 40.0
"""Δt of the LP (the paper's 40 Hz)."""
_BIN_GROWTH = 1.5
_CHUNK_POINTS = 200_000


@dataclass(frozen=True)
class ActiveSamples:
    """Active constraints at sampled times, one row each.

    Attributes:
        kind: (R,) 0 peer, 1 fence.
        k: (R,) sample index; drone: (R,) the constrained drone; other: (R,) peer index or plane.
        margin: (R,) allowed − asked (m/s at velocity level, m at position level; < 0 active).
        asked, allowed: (R,) closing speed and v_next (velocity level) or the predicted distance
            and d_safe (position level).
    """

    kind: np.ndarray
    k: np.ndarray
    drone: np.ndarray
    other: np.ndarray
    margin: np.ndarray
    asked: np.ndarray
    allowed: np.ndarray


def active_constraints(
    show: CompiledShow,
    pieces: PieceTable,
    times_s: np.ndarray,
    control_dt_s: float = CONTROL_DT_S,
    cutoff_m: float = np.inf,
) -> tuple[ActiveSamples, int]:
    """All active peer and fence constraints at ``times_s`` (peers within ``cutoff_m``), and the
    number of pairs evaluated."""
    st, prof = show.stage, show.profile
    a_max = np.asarray(st.a_max_mps2, dtype=float)
    d_safe = st.d_safe_m
    velocity = st.safety_model == "velocity"
    normals, offsets = st.inner_fence.planes()
    n = show.n_drones
    rows: list[tuple[np.ndarray, ...]] = []
    evaluated = 0
    chunk = max(1, _CHUNK_POINTS // n)
    for k0 in range(0, times_s.size, chunk):
        t = times_s[k0 : k0 + chunk]
        pos = pieces.sample(t, 0)
        vel = pieces.sample(t, 1)
        flying = pos[..., 2] - st.ground_z_m >= st.floor_release_height_m  # (T, N)
        # --- fence planes, all samples and drones at once -----------------------------------
        d_f = pos @ normals.T - offsets  # (T, N, 6)
        a_f = deceleration_along(normals, a_max)  # (6,)
        closing = -(vel @ normals.T)
        # Only entries moving towards a plane, or outside it, can be active (v_next ≥ −a Δt).
        ti, di, pi = np.nonzero(((closing > -a_f * control_dt_s) | (d_f < 0)) & flying[..., None])
        d_c, c_c = d_f[ti, di, pi], closing[ti, di, pi]
        if velocity:
            allowed = velocity_level_bound(d_c, 0.0, a_f[pi], prof.kp_push_per_s, control_dt_s)
            asked = c_c
            margin = allowed - asked
        else:  # the predicted distance to the plane must stay ≥ 0
            asked = d_c - control_dt_s * c_c
            allowed = np.zeros_like(d_c)
            margin = asked
        act = margin < 0
        rows.append((np.ones(int(act.sum()), int), ti[act] + k0, di[act], pi[act], margin[act], asked[act], allowed[act]))
        # --- peers: per sample, drones binned by their cut-off radius -----------------------
        speed = np.linalg.norm(vel, axis=-1)
        if velocity:
            cut = d_safe + speed**2 / (2 * a_max.min()) + speed * control_dt_s + a_max.sum() * control_dt_s**2 / 2
        else:
            cut = d_safe + speed * control_dt_s
        cut = np.minimum(cut, max(cutoff_m, d_safe))
        pk, pi_, pj = [], [], []
        for kk in range(t.size if n >= 2 else 0):  # a loop over samples, vectorized over drones
            own = np.flatnonzero(flying[kk])
            if own.size:
                i, j = _neighbour_pairs(pos[kk], own, cut[kk, own], d_safe)
                pk.append(np.full(i.size, kk)), pi_.append(i), pj.append(j)
        if not pk:
            continue
        kk, i, j = np.concatenate(pk), np.concatenate(pi_), np.concatenate(pj)
        evaluated += i.size
        nvec = pos[kk, i] - pos[kk, j]
        d = np.linalg.norm(nvec, axis=1)
        nhat = nvec / np.where(d > 1e-9, d, 1.0)[:, None]
        nhat[d <= 1e-9] = (0.0, 0.0, 1.0)  # coincident: +z, as control.rows.peer_geometry
        c = -np.einsum("md,md->m", vel[kk, i], nhat)
        if velocity:
            a_de = deceleration_along(nhat, a_max)
            allow = velocity_level_bound(d, d_safe, a_de, prof.kp_push_per_s, control_dt_s)
            ask = c
            marg = allow - ask
        else:
            ask = d - control_dt_s * c  # predicted distance along n̂
            allow = np.full(d.shape, d_safe)
            marg = ask - allow
        act = marg < 0
        m = int(act.sum())
        rows.append((np.zeros(m, int), kk[act] + k0, i[act], j[act], marg[act], ask[act], allow[act]))
    cols = [np.concatenate([r[c] for r in rows]) if rows else np.zeros(0) for c in range(7)]
    return ActiveSamples(*(cols[c].astype(int) if c < 4 else cols[c].astype(float) for c in range(7))), evaluated


def _neighbour_pairs(
    pos_m: np.ndarray, own: np.ndarray, cut_m: np.ndarray, d_safe_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i constrained, j peer), i ∈ own, with |p_i − p_j| ≤ cut_i.

    One ``query_pairs`` at the radius that covers most drones (symmetric, both orders kept), then
    the faster drones by geometric bins of their cut-off with ``sparse_distance_matrix``.

    Args:
        pos_m: (N, 3) positions at one sample; own: (M,) drones to constrain; cut_m: (M,) radii.
    """
    tree = cKDTree(pos_m, balanced_tree=False, compact_nodes=False)
    # bin b searches d_safe·1.5^b ≥ cut (ceil rounds up: a bin never searches less than asked)
    bins = np.ceil(np.log(np.maximum(cut_m, d_safe_m) / d_safe_m) / np.log(_BIN_GROWTH)).astype(int)
    base = int(np.quantile(bins, 0.9))
    pairs = tree.query_pairs(d_safe_m * _BIN_GROWTH**base, output_type="ndarray")
    is_own = np.zeros(pos_m.shape[0], dtype=bool)
    is_own[own[bins <= base]] = True
    ii = np.concatenate([pairs[:, 0], pairs[:, 1]])
    jj = np.concatenate([pairs[:, 1], pairs[:, 0]])
    keep = is_own[ii]
    out_i, out_j = [ii[keep]], [jj[keep]]
    for b in np.unique(bins[bins > base]):  # a few bins of fast drones
        members = own[bins == b]
        sub = cKDTree(pos_m[members], balanced_tree=False, compact_nodes=False)
        sdm = sub.sparse_distance_matrix(tree, d_safe_m * _BIN_GROWTH**b, output_type="ndarray")
        i, j = members[sdm["i"]], sdm["j"]
        out_i.append(i[i != j]), out_j.append(j[i != j])
    i = np.concatenate(out_i).astype(np.int64)
    j = np.concatenate(out_j).astype(np.int64)
    radius = np.zeros(pos_m.shape[0])
    radius[own] = cut_m
    near = np.einsum("md,md->m", pos_m[i] - pos_m[j], pos_m[i] - pos_m[j]) <= radius[i] ** 2
    return i[near], j[near]


def check_interference(
    show: CompiledShow,
    pieces: PieceTable,
    ctx: FindingContext,
    dt_s: float = 0.5,
    control_dt_s: float = CONTROL_DT_S,
    cutoff_m: float = 6.0,
) -> tuple[list[Finding], list[Peak], dict[str, float]]:
    """Warnings where the LP's safe-distance or inner-fence constraints would be active.

    Grouped by (constraint family, the move drone i flies) and by contiguous sample runs: one
    warning per run with the drones involved, the time span, the worst margin and the YAML line.
    """
    ts = show.trajectories
    n_int = max(1, int(np.ceil(show.duration_s / dt_s)))
    times = np.linspace(ts.start_s, ts.end_s, n_int + 1)
    act, evaluated = active_constraints(show, pieces, times, control_dt_s, cutoff_m)
    a_max = np.asarray(show.stage.a_max_mps2)
    # Below this speed every peer that could bind lies within the cut-off (velocity level).
    covered = float(np.sqrt(2 * a_max.min() * max(cutoff_m - show.stage.d_safe_m, 0.0)))
    stats = {"interference_samples": float(times.size), "interference_pairs": float(evaluated),
             "interference_active": float(act.k.size), "interference_cutoff_m": cutoff_m,
             "interference_covered_speed_mps": covered}
    velocity = show.stage.safety_model == "velocity"
    unit = "m/s" if velocity else "m"
    if act.k.size == 0:
        return [], [], stats
    src = pieces.source[pieces.locate(act.drone, times[act.k])]
    order = np.lexsort((act.k, src, act.kind))
    kind, k, drone, other, margin, asked, allowed, src = (
        x[order] for x in (act.kind, act.k, act.drone, act.other, act.margin, act.asked, act.allowed, src)
    )
    new = np.ones(k.size, dtype=bool)
    new[1:] = (kind[1:] != kind[:-1]) | (src[1:] != src[:-1]) | (k[1:] > k[:-1] + 1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], k.size)
    findings: list[Finding] = []
    for s0, s1 in zip(starts, ends):  # one iteration per warning
        w = s0 + int(np.argmin(margin[s0:s1]))
        peer = kind[s0] == 0
        involved = np.concatenate([drone[s0:s1], other[s0:s1]]) if peer else drone[s0:s1]
        n_pairs = np.unique(drone[s0:s1] * (show.n_drones + 6) + other[s0:s1]).size
        if peer:
            what = (f"peer safe-distance constraint active for {n_pairs} drone/peer pair(s): closing at "
                    f"{asked[w]:.2f} m/s where the LP allows {allowed[w]:.2f} m/s" if velocity else
                    f"peer safe-distance constraint active for {n_pairs} drone/peer pair(s): predicted "
                    f"distance {asked[w]:.2f} m below d_safe {allowed[w]:.2f} m")
            hint = ("the controller treats peers as static: widen the spacing, slow the move, or raise "
                    "a_max (a drone behind another at spacing s is capped at sqrt(2 a_max (s − d_safe)))")
        else:
            plane = FENCE_PLANE_NAMES[int(other[w])]
            what = (f"inner-fence constraint ({plane}) active for {np.unique(drone[s0:s1]).size} drone(s): "
                    + (f"{asked[w]:.2f} m/s towards the plane where the LP allows {allowed[w]:.2f} m/s"
                       if velocity else f"predicted distance {asked[w]:.2f} m to the plane"))
            hint = "keep the move further from the fence (the inner fence lies fence_margin inside the outer one)"
        findings.append(ctx.finding(
            "peer_constraint" if peer else "fence_constraint", "warning", what,
            t_s=times[k[w]], t_end_s=times[k[s1 - 1]], drones=involved,
            measured=asked[w], limit=allowed[w], unit=unit,
            source_index=int(src[w]), hint=hint,
        ))
    w = int(np.argmin(margin))
    peak = Peak(kind="lp_constraint_margin", value=float(margin[w]), limit=0.0, unit=unit,
                t_s=float(times[k[w]]), drones=ctx.names([drone[w]]), exact=False,
                note=f"most negative allowed − asked, sampled every {times[1] - times[0]:.3g} s")
    return findings, [peak], stats
