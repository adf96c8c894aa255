"""_avoidance_rows gathers with np.take (each once): the same rows as the fancy-indexed original."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from showctl.control import ControlInputs, ControllerConfig, rows  # noqa: F401 (the reference's annotations)
from showctl.control.build import AVOIDANCE_REACH_MPS, STILL_LEAN, STILL_MPS, _avoidance_rows, _nearest_pairs, _peer_velocities

from .test_prefilter import _inputs


# the original (commit cf86939), kept as the reference
def _avoidance_rows_reference(inputs: ControlInputs, config: ControllerConfig, i: np.ndarray, j: np.ndarray,
                    vel: np.ndarray, radius_m: np.ndarray):
    """ORCA rows (config.avoidance) for candidate pairs (i, j), scaled to their weight.

    A row n̂·v ≥ n̂·(v_e + ρu) with slack costs ω per unit; scaled by w/ω it costs w per m/s
    (the LP is the same as one with a per-row weight). Returns owner, a, b, peer id.
    """
    shared = inputs.shared
    v_peer, fresh = _peer_velocities(inputs, config)
    radius_m = np.broadcast_to(np.asarray(radius_m, float), i.shape)
    # own velocity as the peers see it (the drone's own shared intent where there is one), so that
    # both drones of a pair compute the same relative velocity and their half-shares add up
    own_v = vel[:, :3].copy()
    if shared.n and shared.intents_mps is not None:
        order = np.argsort(shared.ids, kind="stable")
        k = np.clip(np.searchsorted(shared.ids[order], inputs.ids), 0, shared.n - 1)
        row = order[k]
        mine = (shared.ids[row] == inputs.ids) & fresh[row]
        own_v[mine] = v_peer[row[mine]]
    rel_pos = shared.positions_m[j] - inputs.pose[i, :3]
    rel_vel = own_v[i] - v_peer[j]
    tau = config.avoidance_horizon_s
    dist = np.sqrt(np.einsum("mj,mj->m", rel_pos, rel_pos))
    near = dist <= radius_m + tau * (np.sqrt(np.einsum("mj,mj->m", rel_vel, rel_vel)) + AVOIDANCE_REACH_MPS)
    dist = dist[near]
    i, j, rel_pos, rel_vel, r = i[near], j[near], rel_pos[near], rel_vel[near], radius_m[near]
    normals, u, _depth = rows.orca_planes(rel_pos, rel_vel, r, tau)
    share = np.where(fresh[j], 0.5, 1.0)
    b = np.einsum("mj,mj->m", normals, own_v[i] + share[:, None] * u)
    scale = config.avoidance_weight / config.omega
    direction = -rel_pos / np.maximum(dist, 1e-9)[:, None]  # peer → drone
    # The right-hand rule answers a throttle beyond a dead band only, and inside the radius only
    # the approach the target asks for ((v − v_j)·P̂ > 0), not the opening-up: drones whose
    # setpoints stand near d_safe apart otherwise orbited each other (tracking pulls them in, the
    # row throttles a little, the sidestep turns them, the turn adds tracking error).
    inside = dist <= r
    b_side = np.where(inside, np.einsum("mj,mj->m", normals, v_peer[j]), b) - config.avoidance_sidestep_deadband_mps
    # the side is free against a silent peer; against one that stands still (no partner turning
    # with the drone) when the target clearly leans to it
    vj = v_peer[j]
    still = np.einsum("mj,mj->m", vj, vj) < STILL_MPS**2
    free = np.where(~fresh[j], 0.0, np.where(still, STILL_LEAN, np.inf))
    return i, normals * scale, b * scale, shared.ids[j], direction, free, b_side * scale


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 80), spread=st.floats(0.3, 20.0), shares=st.booleans(),
       margins=st.booleans(), stale=st.floats(0, 1))
def test_avoidance_rows_equal_the_original(seed, n, spread, shares, margins, stale):
    rng = np.random.default_rng(seed)
    inp = _inputs(rng, n, spread, shares, margins, stale)
    cfg = ControllerConfig(d_safe_m=1.2)
    i, j = _nearest_pairs(inp.pose[:, :3], inp.ids, inp.shared, cfg.avoidance_neighbors)
    radius = cfg.d_safe_m + cfg.avoidance_margin_m + (0.0 if inp.shared.margin_m is None else inp.shared.margin_m[j])
    fast = _avoidance_rows(inp, cfg, i, j, inp.velocity, radius)
    ref = _avoidance_rows_reference(inp, cfg, i, j, inp.velocity, radius)
    for x, y in zip(fast, ref):
        np.testing.assert_array_equal(x, y)
