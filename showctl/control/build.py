"""Build the LPs of a batch of drones, vectorized over drones and constraints.

Each drone's LP depends only on its own row of :class:`ControlInputs` and on what the others
shared — decentralized, even when the batch is built in one call.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from showctl.control import rows
from showctl.control.config import ControllerConfig
from showctl.control.inputs import ControlInputs, own_rows
from showctl.control.problem import LPBatch
from showctl.records import Active

DENSE_PAIR_LIMIT = 40_000
"""Up to this many (drone, peer) pairs, candidates are found densely; above it with a k-d tree."""


def _hard_box(inputs: ControlInputs, config: ControllerConfig, pose, vel, v_pid):
    """Hard bounds (N, 4) in box coordinates, the box rotations (N, 3, 3) and kinds (N, 4);
    ``v_pid`` (N, 4) orients a velocity platform's box (rows.velocity_command_box)."""
    p = config.profile
    n = inputs.n
    box_rot = np.zeros((n, 3, 3))
    box_rot[:, 2, 2] = 1.0
    lo = np.empty((n, 4))
    hi = np.empty((n, 4))
    kind = np.empty((n, 4), dtype=np.int64)
    if p.command_mode == "attitude":
        c, s = np.cos(pose[:, 3]), np.sin(pose[:, 3])
        box_rot[:, 0, 0], box_rot[:, 0, 1] = c, s
        box_rot[:, 1, 0], box_rot[:, 1, 1] = -s, c
        w_e = np.einsum("nij,nj->ni", box_rot[:, :2, :2], vel[:, :2])
        tlo, thi = rows.tilt_velocity_box(
            w_e, p.max_tilt_rad, p.ka_accel_per_s,
            np.asarray(p.drag_per_s), np.asarray(p.tilt_gain_mps2),
        )
        lo[:, :2], hi[:, :2] = tlo, thi
        lo[:, 2], hi[:, 2] = -p.max_descent_speed_mps, p.max_climb_speed_mps
        lo[:, 3], hi[:, 3] = -p.max_yaw_rate_radps, p.max_yaw_rate_radps
        kind[:] = (int(Active.TILT), int(Active.TILT), int(Active.LIMIT), int(Active.LIMIT))
    else:
        box_rot, lo, hi, accel = rows.velocity_command_box(
            vel, v_pid, p.max_horizontal_speed_mps, p.max_climb_speed_mps, p.max_descent_speed_mps,
            p.max_yaw_rate_radps, p.velocity_mode_max_accel_mps2, config.dt_s)
        kind[:] = np.where(accel, int(Active.TILT), int(Active.LIMIT))
    return box_rot, lo, hi, kind


def _candidate_pairs(own_pos, own_ids, shared, radius, prefilter=None):
    """(i, j, n_candidates, geometry): index pairs of own drones and shared rows within each drone's
    radius, self excluded, (N,) how many each drone has, and (p_e − p_j (R, 3), d (R,)) of the pairs
    where the prefilter computed them (else None).

    ``prefilter() -> None or f``, ``f(i, j, all_rows, radius) -> (i, j, counts, geometry)``
    (optional, made only for PREFILTER_MIN_ROWS pairs or more; :func:`_peer_prefilter`) drops pairs whose row exact pruning would drop anyway; with explicit
    peer lists it runs instead of the radius test (it does the same test and counts the pairs within
    the radius), otherwise after the spatial search."""
    n, m = own_pos.shape[0], shared.n
    if n == 0 or m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(n, np.int64), None
    owner = getattr(shared, "owner", None)
    if owner is not None:
        # explicit peer lists (bench lp batches independent LPs): row j is a peer of drone owner[j] only
        i = np.asarray(owner, dtype=np.int64)
        j = np.arange(m, dtype=np.int64)
        if prefilter is not None and m >= PREFILTER_MIN_ROWS:
            prefilter = prefilter()
        else:
            prefilter = None
        if prefilter is not None:
            not_self = np.take(own_ids, i) != shared.ids
            all_rows = bool(not_self.all())
            if not all_rows:
                i, j = i[not_self], j[not_self]
            return prefilter(i, j, all_rows, radius)
        if np.isfinite(radius).any():
            keep = np.linalg.norm(own_pos[i] - shared.positions_m[j], axis=1) <= radius[i]
            i, j = i[keep], j[keep]
    elif n * m <= DENSE_PAIR_LIMIT:
        d = np.linalg.norm(own_pos[:, None, :] - shared.positions_m[None, :, :], axis=2)
        mask = d <= radius[:, None]
        i, j = np.nonzero(mask)
    else:
        own_tree = cKDTree(own_pos)
        peer_tree = cKDTree(shared.positions_m)
        sdm = own_tree.sparse_distance_matrix(peer_tree, float(radius.max()), output_type="ndarray")
        i, j = sdm["i"].astype(np.int64), sdm["j"].astype(np.int64)
        keep = sdm["v"] <= radius[i]
        i, j = i[keep], j[keep]
    keep = own_ids[i] != shared.ids[j]
    i, j = i[keep], j[keep]
    counts = np.bincount(i, minlength=n)
    if prefilter is not None and i.size >= PREFILTER_MIN_ROWS:
        prefilter = prefilter()
    else:
        prefilter = None
    if prefilter is not None:
        i, j, _, geom = prefilter(i, j, False, None)
        return i, j, counts, geom
    return i, j, counts, None


def _nearest_pairs(own_pos, own_ids, shared, k: int):
    """(i, j): each own drone's k nearest shared rows, self excluded (ORCA's neighbour set).

    With explicit peer lists (``shared.owner``) the lists are taken as they are."""
    n, m = own_pos.shape[0], shared.n
    owner = getattr(shared, "owner", None)
    if owner is not None:
        return np.asarray(owner, dtype=np.int64), np.arange(m, dtype=np.int64)
    if n * m <= DENSE_PAIR_LIMIT:
        d = np.linalg.norm(own_pos[:, None, :] - shared.positions_m[None, :, :], axis=2)
        d[own_ids[:, None] == shared.ids[None, :]] = np.inf
        kk = min(k, m)
        j = np.argpartition(d, kk - 1, axis=1)[:, :kk] if kk < m else np.tile(np.arange(m), (n, 1))
        i = np.repeat(np.arange(n), j.shape[1])
        j = j.ravel()
        keep = np.isfinite(d[i, j])
    else:
        kk = min(k + 1, m)
        dist, j = cKDTree(shared.positions_m).query(own_pos, k=kk)
        dist, j = dist.reshape(n, -1), j.reshape(n, -1)
        i = np.repeat(np.arange(n), j.shape[1])
        j = j.ravel()
        keep = np.isfinite(dist.ravel()) & (j < m)
        j = np.where(keep, j, 0)
        keep &= own_ids[i] != shared.ids[j]
    i, j = i[keep], j[keep]
    if i.size > n * k:  # self was not among a drone's k + 1: drop its farthest
        d_ij = np.linalg.norm(own_pos[i] - shared.positions_m[j], axis=1)
        order = np.lexsort((d_ij, i))
        i, j = i[order], j[order]
        rank = np.arange(i.size) - np.searchsorted(i, i)
        keep = rank < k
        i, j = i[keep], j[keep]
    return i, j


def _cap_horizontal(v: np.ndarray, vmax_mps: float) -> np.ndarray:
    """v (N, 4) with its horizontal part scaled down to at most ``vmax_mps`` (idempotent: a part
    already scaled, within rounding of the cap, is left alone)."""
    h = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)
    over = h > vmax_mps * (1.0 + 1e-12)
    if not over.any():
        return v
    out = v.copy()
    out[over, :2] *= (vmax_mps / h[over])[:, None]
    return out


STILL_MPS = 0.1
"""A peer sharing a speed below this stands still (for the choice of the side to pass it on)."""
STILL_LEAN = 0.2
"""Against a peer that stands still the drone passes on the left when its target leans left by
more than this share of its speed (a symmetric ring of stopped drones leans neither way)."""

AVOIDANCE_REACH_MPS = 1.0
"""Avoidance rows are made for peers whose velocity obstacle lies within |v_e − v_j| + this."""


def _peer_velocities(inputs: ControlInputs, config: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) each peer's velocity as shared (its intent where given) and (M,) whether it is fresh;
    a peer that shares none, or is stale, counts as standing still."""
    shared = inputs.shared
    if shared.velocities_mps is None:
        return np.zeros((shared.n, 3)), np.zeros(shared.n, dtype=bool)
    v = shared.velocities_mps if shared.intents_mps is None else shared.intents_mps
    fresh = ((inputs.t_s - shared.stamps_s) <= config.localization_timeout_s) & np.isfinite(v).all(axis=1)
    return np.where(fresh[:, None], v, 0.0), fresh


def _response_lags(config: ControllerConfig) -> tuple[float, float]:
    """(horizontal, vertical) lag of the closed loop behind a velocity command (s): for tilt-commanded
    platforms the tilt loop's ramp lag 1/K_a plus the attitude lag, which stands in for the command
    and estimate latencies the profile does not know (the measured lag in the 100-drone swap's crush
    was about 0.35 s at 1/K_a = 0.33 s)."""
    p = config.profile
    if p.command_mode == "velocity":
        return p.vertical_lag_s, p.vertical_lag_s
    return 1.0 / p.ka_accel_per_s + p.attitude_lag_s, p.vertical_lag_s


def _peer_estimates(inputs: ControlInputs, config: ControllerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The peers' shared velocity *estimates* (not their intents), for the lag distance: how fast
    a pair closes now. Returns (M, 3) the estimates as shared, (M,) bool fresh and finite, (M,)
    their speeds (0 where not fresh); a peer that shares none counts as standing still."""
    shared = inputs.shared
    if shared.velocities_mps is None:
        return np.zeros((shared.n, 3)), np.zeros(shared.n, dtype=bool), np.zeros(shared.n)
    v = shared.velocities_mps
    with np.errstate(invalid="ignore"):
        speed = np.sqrt(np.einsum("mj,mj->m", v, v))
        ok = ((inputs.t_s - shared.stamps_s) <= config.localization_timeout_s) & np.isfinite(speed)
    return v, ok, np.where(ok, speed, 0.0)


def _own_shared_velocity(inputs: ControlInputs, config: ControllerConfig, vel: np.ndarray,
                         peer_velocities=None) -> np.ndarray:
    """(N, 3) each drone's velocity as its peers see it: its own fresh shared intent, else v_e
    (so that both drones of a pair compute the same relative velocity and their halves add up).
    ``peer_velocities``: :func:`_peer_velocities`' result, when already at hand."""
    shared = inputs.shared
    v_peer, fresh = _peer_velocities(inputs, config) if peer_velocities is None else peer_velocities
    own_v = vel[:, :3].copy()
    if not shared.n or shared.intents_mps is None:
        return own_v
    row = own_rows(shared, inputs.ids)
    mine = row >= 0
    mine[mine] = fresh[row[mine]]
    own_v[mine] = v_peer[row[mine]]
    return own_v


def _avoidance_rows(inputs: ControlInputs, config: ControllerConfig, i: np.ndarray, j: np.ndarray,
                    vel: np.ndarray, radius_m: np.ndarray, peer_velocities=None):
    """ORCA rows (config.avoidance) for candidate pairs (i, j), scaled to their weight.

    A row n̂·v ≥ n̂·(v_e + ρu) with slack costs ω per unit; scaled by w/ω it costs w per m/s
    (the LP is the same as one with a per-row weight). Returns owner, a, b, peer id.
    ``peer_velocities``: :func:`_peer_velocities`' result, when already at hand.
    """
    shared = inputs.shared
    v_peer, fresh = _peer_velocities(inputs, config) if peer_velocities is None else peer_velocities
    radius_m = np.broadcast_to(np.asarray(radius_m, float), i.shape)
    own_v = _own_shared_velocity(inputs, config, vel, (v_peer, fresh))
    # (gathers with np.take, each once: the same values as fancy indexing, faster)
    rel_pos = np.take(shared.positions_m, j, axis=0) - np.take(inputs.pose[:, :3], i, axis=0)
    rel_vel = np.take(own_v, i, axis=0) - np.take(v_peer, j, axis=0)
    tau = config.avoidance_horizon_s
    dist = np.sqrt(np.einsum("mj,mj->m", rel_pos, rel_pos))
    near = dist <= radius_m + tau * (np.sqrt(np.einsum("mj,mj->m", rel_vel, rel_vel)) + AVOIDANCE_REACH_MPS)
    near = np.flatnonzero(near)
    dist = np.take(dist, near)
    i, j, rel_pos, rel_vel, r = (np.take(x, near, axis=0) for x in (i, j, rel_pos, rel_vel, radius_m))
    normals, u, _depth = rows.orca_planes(rel_pos, rel_vel, r, tau)
    fresh_j = np.take(fresh, j)
    vj = np.take(v_peer, j, axis=0)
    share = np.where(fresh_j, 0.5, 1.0)
    b = np.einsum("mj,mj->m", normals, np.take(own_v, i, axis=0) + share[:, None] * u)
    scale = config.avoidance_weight / config.omega
    direction = -rel_pos / np.maximum(dist, 1e-9)[:, None]  # peer → drone
    # The right-hand rule answers a throttle beyond a dead band only, and inside the radius only
    # the approach the target asks for ((v − v_j)·P̂ > 0), not the opening-up: drones whose
    # setpoints stand near d_safe apart otherwise orbited each other (tracking pulls them in, the
    # row throttles a little, the sidestep turns them, the turn adds tracking error).
    inside = dist <= r
    b_side = np.where(inside, np.einsum("mj,mj->m", normals, vj), b) - config.avoidance_sidestep_deadband_mps
    return i, normals * scale, b * scale, np.take(shared.ids, j), direction, _pass_side(vj, fresh_j), b_side * scale


def _pass_side(v_peer: np.ndarray, fresh: np.ndarray) -> np.ndarray:
    """rows.add_sidestep's ``free_side`` per row from the peer's shared velocity (m, 3) and whether it
    is fresh (m,): 0 against a silent peer (no partner needs to agree), STILL_LEAN against one that
    stands still (a settled drone: pass it on the side the target leans to), inf (the right) against
    one on the move."""
    still = np.einsum("mj,mj->m", v_peer, v_peer) < STILL_MPS**2
    return np.where(fresh, np.where(still, STILL_LEAN, np.inf), 0.0)


def _unit_normals(x: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """rows.peer_geometry from p_e − p_j and its norm already computed (the same arithmetic)."""
    coincident = d < 1e-9
    normals = x / np.where(coincident, 1.0, d)[:, None]
    if np.any(coincident):
        normals[coincident] = (0.0, 0.0, 1.0)
    return normals, d


PREFILTER = True
"""Drop candidate peers whose safe-distance row exact pruning would drop before the rows are built
(:func:`_peer_prefilter`); False builds every candidate's row first (the reference path, for tests)."""
SIDESTEP_LIVE_ROWS_ONLY = True
"""Hand add_sidestep only the rows that throttle v_ref (the others add exactly 0 to its push);
False hands it every peer and avoidance row (the reference path, for tests)."""
PREFILTER_MIN_ROWS = 512
"""Fewer candidate pairs than this are built without the prefilter (its set-up, about 0.1 ms, costs
more than it saves; measured on single bench LPs)."""
PREFILTER_CHUNK = 8192
"""Rows per prefilter pass (its columns stay in the cache)."""
PREFILTER_TOL_MPS = 1e-6
"""The prefilter drops a row only when it holds over the whole hard box by at least this much (m/s;
position level: this × Δt): far above the rounding of either computation, so every row it drops is
one ``min_over_box(a) < b`` drops too. Rows within the tolerance go on to the exact test."""


def _peer_prefilter(config: ControllerConfig, shared, own_pos, box_rot, lo, hi, a_max, rotated: bool,
                    lag_own=None, lag_peer=None):
    """A function ``(i, j, all_rows) -> (i, j)`` that drops candidate pairs whose safe-distance row is
    satisfied by every v of the drone's hard box, computed before normals and rows are built.

    Same test as exact pruning, ``min_over_box(n̂) ≥ b``, in a cheaper form: per coordinate column
    (no (R, 3) reductions), with min_over_box(n̂) = min_over_box(p_e − p_j)/d (it is positively
    homogeneous) written as x·C − Σ|B x|_k h_k (C the box centre in the world frame, h its half
    widths), and b bounded from above where the shared velocities enter it: b = −v_next + v_j·n̂ ≤
    −v_next + |v_j| (relative model). A pair is dropped only when the test holds by
    PREFILTER_TOL_MPS; the kept pairs get their rows and the exact test as before, so the LP is the
    same. None (no prefilter) for the reciprocal model, whose b also depends on the own velocity.
    ``lag_own`` (N,), ``lag_peer`` (M,): with config.lag_in_bound, T_max‖v_e‖ and T_max‖v_j‖, an
    upper bound of the lag distance taken off each gap (a smaller gap only keeps more rows).
    """
    velocity_model = config.safety_model == "velocity"
    shares = velocity_model and config.peer_model != "static" and shared.velocities_mps is not None
    if not (PREFILTER and config.prune_redundant) or (shares and config.peer_model != "relative"):
        return None
    p = config.profile
    n = own_pos.shape[0]
    centre = 0.5 * (lo[:, :3] + hi[:, :3])
    half = 0.5 * (hi[:, :3] - lo[:, :3])
    if not (np.isfinite(centre).all() and np.isfinite(half).all() and (half >= 0).all()):
        return None
    world_c = np.einsum("nkj,nk->nj", box_rot, centre)  # Bᵀ centre
    # |B x|_k h_k = |(h_k B_k)·x| (h ≥ 0): the half widths folded into the rotation's rows
    cols = [own_pos, world_c]
    if rotated:
        cols += [box_rot[:, 0, :2] * half[:, :1], box_rot[:, 1, :2] * half[:, 1:2]]
    else:
        cols += [half[:, :2]]
    h2 = float(half[0, 2]) if (half[:, 2] == half[0, 2]).all() else None  # the vertical box is usually the profile's
    if h2 is None:
        cols += [half[:, 2:]]
    k_lag = None
    if lag_own is not None and velocity_model:
        k_lag = sum(c.shape[1] for c in cols)
        cols += [lag_own[:, None]]
    per_drone = np.ascontiguousarray(np.column_stack(cols).T)
    pos_t = [shared.positions_m[:, k] for k in range(3)]  # strided views: read once per row
    d_safe = config.d_safe_m if shared.margin_m is None else config.d_safe_m + shared.margin_m
    scalar_d_safe = np.ndim(d_safe) == 0
    min_d_safe = float(d_safe) if scalar_d_safe else float(np.min(d_safe))
    extra = None
    if shares:
        u = shared.velocities_mps if shared.intents_mps is None else shared.intents_mps
        norm_u = np.sqrt(np.einsum("mj,mj->m", u, u))
        extra = np.where(np.isfinite(norm_u), norm_u, 0.0)  # a non-finite c_j leaves the static b
    a0, a1, a2 = (float(x) for x in a_max)
    dt, tau, kp = config.dt_s, config.reaction_time_s, p.kp_push_per_s
    tol = PREFILTER_TOL_MPS

    def prefilter(i, j, all_rows=False, radius=None):
        if i.size == 0:
            return i, j, np.zeros(n, np.int64), (np.zeros((0, 3)), np.zeros(0))
        in_order = not np.any(i[1:] < i[:-1])  # sorted by drone (explicit peer lists): repeat, no gather
        starts = np.searchsorted(i, np.arange(n + 1)) if in_order else None  # each drone's first row
        counted = None
        if radius is not None:  # all rows, less those found outside the radius below
            counted = np.diff(starts) if in_order else np.bincount(i, minlength=n)
        kept, xs, ds_ = [], [], []
        with np.errstate(divide="ignore", invalid="ignore"):
            return _run(i, j, all_rows, radius, starts, kept, xs, ds_, counted)

    def _run(i, j, all_rows, radius, starts, kept, xs, ds_, counted):
        for start in range(0, i.size, PREFILTER_CHUNK):  # chunks stay in cache (measured 1.7× faster)
            stop = min(start + PREFILTER_CHUNK, i.size)
            ic = i[start:stop]
            # per-drone columns one at a time (each below malloc's mmap threshold: no page faults)
            if starts is not None:
                first, last = int(ic[0]), int(ic[-1])
                seg = per_drone[:, first:last + 1]
                cnt = np.diff(np.minimum(np.maximum(starts[first:last + 2], start), stop))
                own = lambda k: np.repeat(seg[k], cnt)  # noqa: E731
            else:
                own = lambda k: np.take(per_drone[k], ic)  # noqa: E731
            if all_rows:
                peer = lambda x: x[start:stop]  # noqa: E731
            else:
                jc = j[start:stop]
                peer = lambda x: np.take(x, jc)  # noqa: E731
            drop, d, dx, dy, dz = _chunk(own, peer)
            keep = ~drop
            if radius is not None:
                # the radius test of _candidate_pairs on the same d (d computed as np.linalg.norm does)
                inside = d <= np.take(radius, ic)
                outside = np.flatnonzero(~inside)
                if outside.size:
                    counted = counted - np.bincount(np.take(ic, outside), minlength=n)
                keep &= inside
            keep = np.flatnonzero(keep)
            kept.append(keep + start)
            xs.append((np.take(dx, keep), np.take(dy, keep), np.take(dz, keep)))
            ds_.append(np.take(d, keep))
        cat = (lambda parts: parts[0]) if len(kept) == 1 else np.concatenate  # noqa: E731
        keep, d = cat(kept), cat(ds_)
        if counted is not None:
            counted = counted.astype(np.int64)
        x = np.empty((keep.size, 3))
        for k in range(3):
            x[:, k] = cat([c[k] for c in xs])
        return np.take(i, keep), np.take(j, keep), counted, (x, d)

    def _chunk(own, peer):
        """(drop, d) for one chunk; ``own(k)``: per-drone column k (a fresh array), ``peer(x)``: x per row."""
        # in-place arithmetic on 1-D columns: half the time of fresh temporaries at these sizes
        dx = own(0)
        dx -= peer(pos_t[0])
        dy = own(1)
        dy -= peer(pos_t[1])
        dz = own(2)
        dz -= peer(pos_t[2])
        d = dx * dx
        t = dy * dy
        d += t
        np.multiply(dz, dz, out=t)
        d += t
        np.sqrt(d, out=d)
        # m = min over the box of (p_e − p_j)·v = x·C − Σ_k |h_k B_k x|
        m = own(3)
        m *= dx
        np.multiply(own(4), dy, out=t)
        m += t
        np.multiply(own(5), dz, out=t)
        m += t
        adx, ady, adz = np.abs(dx), np.abs(dy), np.abs(dz)
        if rotated:
            bx = own(6)
            bx *= dx
            np.multiply(own(7), dy, out=t)
            bx += t
            np.abs(bx, out=bx)
            m -= bx
            np.multiply(own(8), dx, out=bx)
            np.multiply(own(9), dy, out=t)
            bx += t
            np.abs(bx, out=bx)
            m -= bx
            k2 = 10
        else:
            np.multiply(adx, own(6), out=t)
            m -= t
            np.multiply(ady, own(7), out=t)
            m -= t
            k2 = 8
        np.multiply(adz, h2 if h2 is not None else own(k2), out=t)
        m -= t
        ds = d_safe if scalar_d_safe else peer(d_safe)
        if velocity_model:
            gap = d - ds
            if k_lag is not None:
                gap -= own(k_lag)
                gap -= peer(lag_peer)
            ok = gap >= 0  # rows inside d_safe are left to the exact test
            np.maximum(gap, 0.0, out=gap)
            acc = adx  # a_de · d = Σ a_k |x_k|
            acc *= a0
            ady *= a1
            acc += ady
            adz *= a2
            acc += adz
            # drop when m/d ≥ b_up + tol, b_up = extra − v_next, v_next = v_max(a_de) − a_de Δt
            if tau > 0:
                a = acc / d
                np.maximum(a, 1e-12, out=a)
                v_next = gap
                v_next *= 2.0
                v_next /= a
                v_next += tau**2
                np.sqrt(v_next, out=v_next)
                v_next -= tau
                v_next *= a
                a *= dt
                v_next -= a
                v_next *= d  # d · v_next
            else:
                v_next = gap  # d · v_next = sqrt(2 (a_de d) gap d) − (a_de d) Δt
                v_next *= d
                v_next *= acc
                v_next *= 2.0
                np.sqrt(v_next, out=v_next)
                acc *= dt
                v_next -= acc
            m += v_next  # m + d v_next
            rhs = d * tol
            if extra is not None:
                np.multiply(d, peer(extra), out=t)
                rhs += t
            drop = m >= rhs
            drop &= ok
        else:  # a = Δt n̂, b = d_safe − d: drop when Δt m ≥ d (d_safe − d + tol Δt)
            gap = ds - d
            gap += tol * dt
            gap *= d
            m *= dt
            drop = m >= gap
        if not (velocity_model and min_d_safe > 1e-6):  # (else ok implies d ≥ d_safe > 1e-6)
            drop &= d > 1e-6
        return drop, d, dx, dy, dz

    return prefilter


def build_batch(
    inputs: ControlInputs, config: ControllerConfig, speed_bound_mps: np.ndarray | None = None
) -> tuple[LPBatch, np.ndarray, np.ndarray]:
    """The LPs of all drones in ``inputs``.

    Args:
        inputs: one step's inputs for N drones.
        config: the controller configuration.
        speed_bound_mps: (N,) peers are searched only as far as a drone flying at this speed could
            need (None: the fastest speed its hard box allows — every row that can ever bind).
            The controller checks afterwards that the optimum is no faster, which makes the
            smaller search exact (a peer beyond the radius is satisfied by any v that slow).
    Returns:
        (batch, finite, fresh): the LPs; (N,) bool, inputs finite (else the drone needs the
        braking fallback — its LP is built from zeros and must not be used); (N,) bool, c = 1 in (14).
    """
    p = config.profile
    n = inputs.n
    finite = (
        np.isfinite(inputs.pose).all(axis=1)
        & np.isfinite(inputs.velocity).all(axis=1)
        & np.isfinite(inputs.desired_pose).all(axis=1)
        & np.isfinite(inputs.desired_velocity).all(axis=1)
    )
    pose = np.where(finite[:, None], inputs.pose, 0.0)
    vel = np.where(finite[:, None], inputs.velocity, 0.0)
    dpose = np.where(finite[:, None], inputs.desired_pose, 0.0)
    dvel = np.where(finite[:, None], inputs.desired_velocity, 0.0)
    age = inputs.t_s - inputs.pose_stamp_s
    with np.errstate(invalid="ignore"):
        fresh = np.isfinite(age) & (age <= config.localization_timeout_s)

    v_pid = rows.pid_velocity(pose, vel, dpose, dvel, p.kp_position_per_s, p.kd_velocity, config.feedforward)
    if config.feedforward and config.accel_feedforward and inputs.desired_acceleration is not None:
        acc = np.where(finite[:, None], inputs.desired_acceleration, 0.0)
        acc = np.where(np.isfinite(acc), acc, 0.0)
        # the tilt loop around the attitude lag τ is 1/(τ/K_a s² + s/K_a + 1): a ramp trails by 1/K_a
        # (τ enters at the jerk); a lead of 1/K_a + τ overshot the end of a 2 s speed ramp by 0.19 m
        lead = np.array([1.0 / p.ka_accel_per_s] * 2 + [p.vertical_lag_s, p.yaw_lag_s])
        if p.command_mode == "velocity":
            lead = np.array([p.vertical_lag_s] * 3 + [p.yaw_lag_s])
        v_pid = v_pid + acc * lead
    if config.cap_target_speed:
        v_pid = _cap_horizontal(v_pid, p.max_horizontal_speed_mps)
    box_rot, lo, hi, kind = _hard_box(inputs, config, pose, vel, v_pid)

    lo, hi = rows.localization_gate(fresh, np.asarray(p.gate_bound_M, dtype=float), lo, hi)

    a_max = np.asarray(config.a_max_mps2, dtype=float)
    own_pos = pose[:, :3]
    lag_h, lag_v = _response_lags(config)
    peer_est = None  # the peers' velocity estimates for the lag distance, once per build
    if config.lag_in_bound and config.safety_model == "velocity":
        peer_est, peer_est_ok, peer_est_speed = _peer_estimates(inputs, config)
        own_speed = np.sqrt(np.einsum("nj,nj->n", vel[:, :3], vel[:, :3]))
    # Farthest any feasible v can move along any direction: a bound for exact pruning.
    vcap = np.sqrt((np.maximum(np.abs(lo[:, :3]), np.abs(hi[:, :3])) ** 2).sum(axis=1))
    speed = vcap if speed_bound_mps is None else np.minimum(vcap, speed_bound_mps)

    parts_owner, parts_a, parts_b, parts_kind, parts_ref, parts_dir, parts_free = [], [], [], [], [], [], []
    parts_bside: list[np.ndarray] = []  # the b a row's sidestep is measured against
    sidestep_unsure = np.zeros(n, dtype=bool)

    # --- peers: safe distance (7)–(13) -------------------------------------------------------
    shared = inputs.shared
    margin_max = 0.0 if shared.margin_m is None or shared.n == 0 else float(np.max(shared.margin_m))
    d_reach = config.d_safe_m + margin_max
    peer_vel = _peer_velocities(inputs, config)  # once per build: radius, sidestep sides, avoidance
    if config.prune_redundant:
        if config.safety_model == "velocity":
            # A row −v·n̂ ≤ v_next(d) + c binds for some v with ‖v‖ ≤ s only if v_next(d) < s + c,
            # c the shared-velocity term (relative: the peer's closing speed, ≤ ‖v_j‖; reciprocal:
            # −v·n̂ ≤ (c_i − c_j + v_next)/2 binds only if v_next < 2s + ‖v_e‖ + ‖v_j‖). v_next(d) ≥
            # v_max(d − d_reach; a_min, τ) − a_sum Δt, and v_max(g) < S ⇔ g < S²/2a + Sτ.
            closing = speed
            if config.peer_model != "static" and shared.velocities_mps is not None and shared.n:
                v_sh = peer_vel[0]
                vj_max = float(np.sqrt(np.einsum("mj,mj->m", v_sh, v_sh)).max())
                if config.peer_model == "relative":
                    closing = speed + vj_max
                else:
                    closing = 2 * speed + np.sqrt(np.einsum("nj,nj->n", vel[:, :3], vel[:, :3])) + vj_max
            s_eff = closing + a_max.sum() * config.dt_s
            radius = d_reach + s_eff**2 / (2 * a_max.min()) + s_eff * config.reaction_time_s
            if peer_est is not None:  # the gap is taken less T·c_e, c_e ≤ ‖v_e‖ + max‖v_j‖
                radius = radius + max(lag_h, lag_v) * (own_speed + (float(peer_est_speed.max()) if shared.n else 0.0))
        else:
            radius = d_reach + speed * config.dt_s
        radius = radius + 1e-6
    else:
        radius = np.full(n, np.inf)
    def prefilter():
        lag_own = lag_peer = None
        if peer_est is not None:
            t_max = max(lag_h, lag_v)
            lag_own = t_max * own_speed
            lag_peer = t_max * peer_est_speed
        return _peer_prefilter(config, shared, own_pos, box_rot, lo, hi, a_max, True,
                               lag_own, lag_peer)

    i, j, n_candidates, geometry = _candidate_pairs(own_pos, inputs.ids, shared, radius, prefilter)
    if i.size:
        if geometry is None:
            normals, dist = rows.peer_geometry(own_pos[i], shared.positions_m[j])
        else:
            normals, dist = _unit_normals(*geometry)
        d_safe = config.d_safe_m + (0.0 if shared.margin_m is None else shared.margin_m[j])
        if config.safety_model == "velocity":
            dist_b = dist
            if peer_est is not None:
                v_j = np.take(peer_est, j, axis=0)
                v_j[~np.take(peer_est_ok, j)] = 0.0
                lag = rows.lag_distance(normals, np.take(vel[:, :3], i, axis=0), v_j,
                                        rows.response_lag(normals, lag_h, lag_v))
                dist_b = rows.lag_reduced_distance(dist, d_safe, lag)
            a, b = rows.safe_distance_velocity_rows(normals, dist_b, d_safe, a_max, p.kp_push_per_s, config.dt_s,
                                                    config.reaction_time_s)
            if config.peer_model != "static" and shared.velocities_mps is not None:
                own = vel[:, :3]
                if config.peer_model == "reciprocal" and shared.intents_mps is not None:
                    own = _own_shared_velocity(inputs, config, vel, peer_vel)
                b = rows.shared_velocity_bound(
                    b, normals, own[i], shared.velocities_mps[j],
                    (inputs.t_s - shared.stamps_s[j]) <= config.localization_timeout_s, config.peer_model,
                    None if shared.intents_mps is None else shared.intents_mps[j])
        else:
            a, b = rows.safe_distance_position_rows(normals, dist, d_safe, config.dt_s)

        parts_owner.append(i)
        parts_a.append(a)
        parts_b.append(b)
        parts_kind.append(np.full(i.size, int(Active.PEER)))
        parts_ref.append(shared.ids[j])
        parts_dir.append(normals)
        # the avoidance rows' side rule ("always right" round a settled drone pushed a drone slotting
        # into the 100-drone swap's goal ring into the next one, seed 2)
        parts_free.append(_pass_side(np.take(peer_vel[0], j, axis=0), np.take(peer_vel[1], j)))
        parts_bside.append(b)

    if config.avoidance == "orca" and shared.n:
        oi, oj = _nearest_pairs(own_pos, inputs.ids, shared, config.avoidance_neighbors)
        if oi.size:
            o_r = config.d_safe_m + config.avoidance_margin_m + (0.0 if shared.margin_m is None else shared.margin_m[oj])
            oi, oa, ob, oref, odir, ofree, obside = _avoidance_rows(inputs, config, oi, oj, vel, o_r, peer_vel)
            parts_dir.append(odir)
            parts_free.append(ofree)
            parts_bside.append(obside)
            parts_owner.append(oi)
            parts_a.append(oa)
            parts_b.append(ob)
            parts_kind.append(np.full(oi.size, int(Active.AVOID)))
            parts_ref.append(oref)

    # --- geofence (Sec. IV-C) ----------------------------------------------------------------
    if config.fence is not None:
        pn, po = config.fence.planes()
        d = own_pos @ pn.T - po  # (N, 6), positive inside
        use = np.ones((n, 6), dtype=bool)
        # The ground is not a fence: the floor is left out while the *setpoint* is near it (take-off,
        # landing). Not while only the drone is low: a drone pushed down in a crowd lost its floor
        # and sank to the ground (swap100, seed 2).
        low = dpose[:, 2] - config.ground_z_m < config.floor_release_height_m
        use[:, 4] = ~low
        owner, plane = np.nonzero(use)
        normals = pn[plane]
        dist = d[owner, plane]
        if config.safety_model == "velocity":
            if config.lag_in_bound:  # (the fence stands still: c_e = the drone's own outward speed)
                lag = rows.lag_distance(normals, np.take(vel[:, :3], owner, axis=0), np.zeros_like(normals),
                                        rows.response_lag(normals, lag_h, lag_v))
                dist = rows.lag_reduced_distance(dist, 0.0, lag)
            a, b = rows.safe_distance_velocity_rows(normals, dist, 0.0, a_max, p.kp_push_per_s, config.dt_s)
        else:
            a, b = rows.safe_distance_position_rows(normals, dist, 0.0, config.dt_s)
        parts_owner.append(owner)
        parts_a.append(a)
        parts_b.append(b)
        parts_kind.append(np.full(owner.size, int(Active.FENCE)))
        parts_ref.append(plane.astype(np.int64))
        parts_dir.append(normals)
        parts_free.append(np.zeros(owner.size))
        parts_bside.append(b)
        n_candidates = n_candidates + use.sum(axis=1)

    if parts_owner:
        cat = (lambda parts: parts[0]) if len(parts_owner) == 1 else np.concatenate  # noqa: E731
        owner = cat(parts_owner)
        a = cat(parts_a)
        b = cat(parts_b)
        skind = cat(parts_kind)
        sref = cat(parts_ref)
        sdir = cat(parts_dir)
        sfree = cat(parts_free)
        sbside = cat(parts_bside)
        sidestepping = owner.size and (config.sidestep_gain > 0
                                       or (config.avoidance != "none" and config.avoidance_sidestep_gain > 0))
        m_box = None
        if config.prune_redundant and owner.size:
            m_box = rows.min_over_box(a, np.take(box_rot[:, 0, 0], owner), np.take(box_rot[:, 0, 1], owner),
                                      np.take(lo[:, :3], owner, axis=0), np.take(hi[:, :3], owner, axis=0))
        if sidestepping:
            # The right-hand rule runs before exact pruning, on every row whose side rule can be
            # throttled somewhere in the hard box (min_over_box(a) < b_side): an avoidance row's
            # b_side can exceed its b (inside the radius it is n̂·v_j less the dead band), so a row
            # pruning drops from the LP can still push the target (pruning first moved v_pid by up
            # to 0.3 m/s). The throttle is measured at v_pid brought into the hard box.
            v_ref = rows.clip_to_box(v_pid[:, :3], box_rot, lo[:, :3], hi[:, :3])
            sidestep_unsure = np.linalg.norm(v_ref, axis=1) > speed + 1e-9
            scale = 1.0 if config.safety_model == "velocity" else config.dt_s
            v_pid = v_pid.copy()
            avoid = skind == int(Active.AVOID)
            peer = (skind == int(Active.PEER)) | avoid
            if m_box is not None:
                peer &= m_box < sbside
            sel = np.flatnonzero(peer)
            avoid_sel = np.take(avoid, sel)
            # per-row gain / scale back to m/s (avoidance rows carry their weight w/ω)
            gain = np.where(avoid_sel, config.avoidance_sidestep_gain, config.sidestep_gain)
            s_scale = np.where(avoid_sel, config.avoidance_weight / config.omega, scale)
            s_owner, s_a, s_b = np.take(owner, sel), np.take(a, sel, axis=0) * gain[:, None], np.take(sbside, sel) * gain
            if SIDESTEP_LIVE_ROWS_ONLY:
                # a row v_ref satisfies adds exactly 0 to the push: hand add_sidestep only the others
                # (same excess expression as add_sidestep's; NaN kept)
                live = np.flatnonzero(~((s_b - np.einsum("mj,mj->m", s_a, np.take(v_ref, s_owner, axis=0))) / s_scale <= 0))
                sel = np.take(sel, live)
                s_owner, s_a, s_b, s_scale = (np.take(x, live, axis=0) for x in (s_owner, s_a, s_b, s_scale))
            rows.add_sidestep(v_pid, s_owner, s_a, s_b, np.take(sdir, sel, axis=0),
                              1.0, config.sidestep_max_mps, scale=s_scale, v_ref=v_ref,
                              free_side=np.take(sfree, sel))
            if config.cap_target_speed:
                v_pid = _cap_horizontal(v_pid, p.max_horizontal_speed_mps)
        index = None  # the rows kept, in drone order (one gather per array for pruning and order)
        if m_box is not None:
            # Exact: a row that every v in the hard box satisfies can never bind or need slack.
            index = np.flatnonzero(m_box < b)
        kept_owner = owner if index is None else np.take(owner, index)
        if kept_owner.size > 1 and np.any(kept_owner[1:] < kept_owner[:-1]):
            order = np.argsort(kept_owner, kind="stable")
            index = order if index is None else np.take(index, order)
        if index is not None:
            owner, a, b, skind, sref = (np.take(x, index, axis=0) for x in (owner, a, b, skind, sref))
        if config.slide:
            # from v_pid in the hard box, where every pruned row holds (exactness is kept)
            x0 = rows.clip_to_box(v_pid[:, :3], box_rot, lo[:, :3], hi[:, :3])
            target, moved, reach = rows.slide_target(x0, owner, a, b, box_rot, lo, hi, return_reach=True)
            # the slide tests rows at points up to `reach` fast (x0 for every drone, rows or not): a
            # peer beyond the search radius holds only up to `speed`, so a faster point forces the
            # full search, as a faster optimum does (exactness)
            sidestep_unsure |= reach > speed + 1e-9
            if moved.any():
                v_pid = v_pid.copy()
                v_pid[moved, :3] = target[moved]
    else:
        owner = np.zeros(0, np.int64)
        a = np.zeros((0, 3))
        b = np.zeros(0)
        skind = np.zeros(0, np.int64)
        sref = np.zeros(0, np.int64)
        if shared.n and (config.slide or config.sidestep_gain > 0 or config.avoidance_sidestep_gain > 0):
            # no row within the search: the target shaping would have tested the rows beyond it at
            # v_pid in the box, which hold only up to `speed`
            x0 = rows.clip_to_box(v_pid[:, :3], box_rot, lo[:, :3], hi[:, :3])
            sidestep_unsure = np.sqrt(np.einsum("nj,nj->n", x0, x0)) > speed + 1e-9
    offsets = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=n))]).astype(np.int64)

    batch = LPBatch(
        v_pid=v_pid, omega=config.omega, box_rot=box_rot, lo=lo, hi=hi, box_kind=kind,
        gated=~fresh, soft_a=a, soft_b=b, soft_kind=skind, soft_ref=sref, soft_offsets=offsets,
        n_candidates=n_candidates, speed_cap=vcap, speed_searched=np.where(sidestep_unsure, -1.0, speed),
    )
    return batch, finite, fresh
