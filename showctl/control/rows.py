"""Pure functions that build the rows of each constraint family of the per-drone LP.

Equation numbers are the paper's (Dancing UAVs, ICUAS 2017, Section IV); the model with the
decisions taken where the paper is ambiguous is ``shared/design/lp-controller.md``.

Decision variables: v = [ẋ ẏ ż ψ̇] (world frame), Δv (4), one slack ε_j ≥ 0 per soft row.
Soft rows are written in one form, ``a_j · v_trans + ε_j ≥ b_j``:

* velocity level (13): −v·n̂ ≤ v_next + ε  ⇔  n̂·v + ε ≥ −v_next   (a = n̂, b = −v_next, m/s)
* position level (9):  (p_e + Δt v − p_i)·n̂ ≥ d_safe − ε  ⇔  Δt n̂·v + ε ≥ d_safe − d   (m)

Hard limits are box bounds on linear functions of v (``lo ≤ rows @ v ≤ hi``) and column bounds.
The command u = [tilt_fwd, tilt_left, ż, ψ̇] (15) is eliminated: ż and ψ̇ are v's own, and the
tilt is an affine function of v_h through (17)–(20), so the tilt bounds (16) become a box on the
body-frame horizontal velocity w = R(ψ_e)ᵀ v_h.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (−π, π]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def pid_velocity(
    pose: np.ndarray,
    velocity: np.ndarray,
    desired_pose: np.ndarray,
    desired_velocity: np.ndarray,
    kp_per_s: float,
    kd: float,
    feedforward: bool,
) -> np.ndarray:
    """v_pid of eq. (3), with the optional feed-forward term (lp-controller.md Decision).

    v_pid = [v_d +] K_P (x_d − x_e) + K_D (v_d − v_e), the yaw error wrapped to (−π, π].

    Args:
        pose, desired_pose: (..., 4) [x y z ψ] in m and rad.
        velocity, desired_velocity: (..., 4) [ẋ ẏ ż ψ̇] in m/s and rad/s.
    Returns:
        (..., 4) m/s and rad/s.
    """
    err = np.asarray(desired_pose, float) - np.asarray(pose, float)
    err = err.copy()
    err[..., 3] = wrap_angle(err[..., 3])
    v = kp_per_s * err + kd * (np.asarray(desired_velocity, float) - np.asarray(velocity, float))
    if feedforward:
        v = v + desired_velocity
    return v


def deceleration_along(normals: np.ndarray, a_max_mps2: np.ndarray) -> np.ndarray:
    """a_de of eq. (10): a_max · |n̂|, the braking acceleration available along each normal.

    Args:
        normals: (m, 3) unit normals.
        a_max_mps2: (3,).
    Returns:
        (m,) m/s².
    """
    a = np.asarray(a_max_mps2, dtype=float)
    n = np.asarray(normals, dtype=float)
    # by coordinate, not `@`: BLAS picks its kernel by the number of rows, and the last bit of a
    # row's a_de must not depend on which other rows are built with it
    return np.abs(n[:, 0]) * a[0] + np.abs(n[:, 1]) * a[1] + np.abs(n[:, 2]) * a[2]


def velocity_level_bound(
    distance_m: np.ndarray,
    d_safe_m: float | np.ndarray,
    a_de_mps2: np.ndarray,
    kp_push_per_s: float,
    dt_s: float,
    reaction_s: float = 0.0,
) -> np.ndarray:
    """v_next of eqs. (11)–(12): the largest allowed closing speed in the next step.

    v_max = sqrt(2 a_de (d − d_safe)) if d ≥ d_safe, else k_p (d − d_safe) (negative: push away);
    v_next = v_max − a_de Δt.

    With a reaction time τ (beyond the paper: the closed loop's lag before braking takes hold),
    v_max is the largest v with v τ + v²/(2 a_de) ≤ d − d_safe, i.e.
    v_max = a_de (sqrt(τ² + 2 (d − d_safe)/a_de) − τ), which is sqrt(2 a_de (d − d_safe)) at τ = 0.

    Returns:
        (m,) m/s.
    """
    gap = np.asarray(distance_m, float) - d_safe_m
    g = np.maximum(gap, 0.0)
    if reaction_s > 0:
        a = np.maximum(a_de_mps2, 1e-12)
        brake = a * (np.sqrt(reaction_s**2 + 2.0 * g / a) - reaction_s)
    else:
        brake = np.sqrt(2.0 * a_de_mps2 * g)
    v_max = np.where(gap >= 0, brake, kp_push_per_s * gap)
    return v_max - a_de_mps2 * dt_s


def response_lag(normals: np.ndarray, lag_horizontal_s: float, lag_vertical_s: float) -> np.ndarray:
    """(m,) the closed loop's lag along each unit normal: T_h |n̂_h|² + T_v n̂_z² (s)."""
    nz2 = normals[:, 2] ** 2
    return lag_horizontal_s * (1.0 - nz2) + lag_vertical_s * nz2


def lag_distance(
    normals: np.ndarray, own_velocity_mps: np.ndarray, peer_velocity_mps: np.ndarray, lag_s: np.ndarray,
) -> np.ndarray:
    """How far a pair keeps closing while the closed loop catches up with a braking command (m).

    A velocity that follows its command with a first-order lag T covers ∫v dt = ∫v_cmd dt + T (v(0)
    − v(∞)): braking from now to a stop takes T·c_e more than the command's own profile, c_e the
    present closing speed −(v_e − v_j)·n̂. The braking bound is taken at the gap less this.

    Args:
        normals: (m, 3) unit normals from the peer to the drone.
        own_velocity_mps, peer_velocity_mps: (m, 3) the drone's estimate and the peer's (0 if unknown).
        lag_s: (m,) T along each normal (:func:`response_lag`).
    Returns:
        (m,) T·max(c_e, 0), ≥ 0.
    """
    closing = -np.einsum("mj,mj->m", own_velocity_mps - peer_velocity_mps, normals)
    out = lag_s * np.maximum(closing, 0.0)
    return np.where(np.isfinite(out), out, 0.0)


def lag_reduced_distance(distance_m: np.ndarray, d_safe_m, lag_m: np.ndarray) -> np.ndarray:
    """The distance the braking bound is taken at: d less the lag distance, but never below d_safe
    when d is outside it (the lag asks a drone to stop closing, not to push away: pairs holding a
    formation at d_safe otherwise pushed, sidestepped and orbited each other). Inside d_safe, d."""
    d = np.asarray(distance_m, float)
    room = np.maximum(d - d_safe_m, 0.0)
    return d - np.minimum(lag_m, room)


def peer_geometry(
    own_position_m: np.ndarray, peer_positions_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals n̂ = (p_e − p_i)/|p_e − p_i| and distances d (eqs. 8, 10).

    A peer at exactly the same position gets the normal +z (a defined, upward push-away) rather
    than NaN.

    Args:
        own_position_m: (3,), or (m, 3) one own position per row.
        peer_positions_m: (m, 3).
    Returns:
        normals (m, 3), distances (m,).
    """
    n = np.asarray(own_position_m, float) - np.asarray(peer_positions_m, float)
    d = np.linalg.norm(n, axis=1)
    coincident = d < 1e-9
    safe_d = np.where(coincident, 1.0, d)
    normals = n / safe_d[:, None]
    if np.any(coincident):
        normals[coincident] = (0.0, 0.0, 1.0)
    return normals, d


def safe_distance_velocity_rows(
    normals: np.ndarray,
    distances_m: np.ndarray,
    d_safe_m: float | np.ndarray,
    a_max_mps2: np.ndarray,
    kp_push_per_s: float,
    dt_s: float,
    reaction_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity-level safe distance, eqs. (10)–(13), as rows ``a · v_trans + ε ≥ b``
    (``reaction_s``: see :func:`velocity_level_bound`).

    Args:
        normals: (m, 3) unit normals pointing from each obstacle to the drone.
        distances_m: (m,) current distances (for a fence plane: signed distance, d_safe 0).
    Returns:
        a (m, 3) = n̂, b (m,) = −v_next (m/s).
    """
    a_de = deceleration_along(normals, a_max_mps2)
    v_next = velocity_level_bound(distances_m, d_safe_m, a_de, kp_push_per_s, dt_s, reaction_s)
    return np.array(normals, dtype=float), -v_next


def safe_distance_position_rows(
    normals: np.ndarray, distances_m: np.ndarray, d_safe_m: float | np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position-level safe distance, eqs. (7)–(9), as rows ``a · v_trans + ε ≥ b``.

    (p_e + Δt v − p_i)·n̂ ≥ d_safe − ε, and (p_e − p_i)·n̂ = d, so Δt n̂·v + ε ≥ d_safe − d.

    Returns:
        a (m, 3) = Δt n̂ (s), b (m,) = d_safe − d (m).
    """
    return dt_s * np.asarray(normals, float), d_safe_m - np.asarray(distances_m, float)


def geofence_geometry(
    own_position_m: np.ndarray, plane_normals: np.ndarray, plane_offsets_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Inward normals and signed distances (positive inside) to the fence planes (Sec. IV-C).

    Args:
        own_position_m: (3,).
        plane_normals: (6, 3) inward unit normals; plane_offsets_m: (6,) with n̂·p − offset = d.
    """
    d = np.asarray(plane_normals, float) @ np.asarray(own_position_m, float) - plane_offsets_m
    return np.asarray(plane_normals, float), d


def body_rotation_rows(yaw_rad: float) -> np.ndarray:
    """Rows mapping world v to body-frame horizontal velocity w = R(ψ)ᵀ v_h (eqs. 18–19).

    Returns:
        (2, 4): w_fwd = cos ψ ẋ + sin ψ ẏ, w_left = −sin ψ ẋ + cos ψ ẏ.
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, s, 0.0, 0.0], [-s, c, 0.0, 0.0]])


def tilt_velocity_box(
    body_velocity_mps: np.ndarray,
    max_tilt_rad: float,
    ka_per_s: float,
    drag_per_s: np.ndarray,
    tilt_gain_mps2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The tilt limits (16) through (17)–(20) as a box on the next body-frame velocity w.

    tilt = (K_a (w − w_e) + k ∘ w_e) / G  (b_a_h = K_a (w − w_e) by (17)–(18); (20) with drag
    opposing motion: b_a_h = −k ∘ w_e + G ∘ tilt). |tilt| ≤ T gives
    w ∈ [w_e + (−T G − k w_e)/K_a, w_e + (T G − k w_e)/K_a] per body axis.

    Args:
        body_velocity_mps: (2,) current body-frame velocity w_e = R(ψ_e)ᵀ v_e,h.
    Returns:
        lo (2,), hi (2,) in m/s.
    """
    we = np.asarray(body_velocity_mps, float)
    k = np.asarray(drag_per_s, float)
    g = np.asarray(tilt_gain_mps2, float)
    lo = we + (-max_tilt_rad * g - k * we) / ka_per_s
    hi = we + (max_tilt_rad * g - k * we) / ka_per_s
    return lo, hi


def tilt_from_velocity(
    body_velocity_next_mps: np.ndarray,
    body_velocity_mps: np.ndarray,
    ka_per_s: float,
    drag_per_s: np.ndarray,
    tilt_gain_mps2: np.ndarray,
) -> np.ndarray:
    """[tilt_fwd, tilt_left] (rad) that (17)–(20) need to reach w from w_e: (K_a (w − w_e) + k w_e)/G.

    Args:
        body_velocity_next_mps, body_velocity_mps: (..., 2).
    """
    w = np.asarray(body_velocity_next_mps, float)
    we = np.asarray(body_velocity_mps, float)
    return (ka_per_s * (w - we) + np.asarray(drag_per_s) * we) / np.asarray(tilt_gain_mps2)


def velocity_command_box(
    velocity_mps: np.ndarray,
    target_mps: np.ndarray,
    max_horizontal_mps: float,
    max_climb_mps: float,
    max_descent_mps: float,
    max_yaw_rate_radps: float,
    max_accel_mps2: float,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Hard box for platforms that take velocity setpoints (lp-controller.md Decision), with the
    limits on the norm, as the profile states them: ‖v_h‖ ≤ V (its max horizontal *speed*) and
    ‖v_h − c_h‖ ≤ aΔt (the horizontal acceleration; the vertical speed and its change are bounded
    apart, as autopilots do: PX4 MPC_ACC_HOR / MPC_ACC_UP_MAX, ArduPilot WPNAV_ACCEL / _ACCEL_Z).
    The yaw rate has its own limit only (an acceleration in m/s² does not bound a rate in rad/s).

    Two discs are not a box, so the box is one inscribed in both, in a frame turned about z so
    that its diagonal points along the change the target asks for, d̂ = (v_pid,h − c_h)/‖·‖ (else
    along c_h, else x): the acceleration disc gives the square of half-width aΔt/√2 round c_h, whose
    corner c_h + aΔt d̂ is the full acceleration towards the target; the speed disc gives the
    rectangle |u_k| ≤ A_k with A = |u_c| + μ(h, h) grown from c_h's own coordinates u_c until ‖A‖ = V
    (μ ≤ 1), so the box's corners lie within both discs and c_h lies in it. A drone at full speed
    can hold it along its path (c_h is a corner), and can turn by slowing — what the disc allows.

    c = v_e brought into the limits (horizontal part scaled to ‖·‖ ≤ V, vertical clipped): a
    drone pushed beyond them is brought back at the acceleration limit, and the box never empties.

    Args:
        velocity_mps: (N, 4) v_e (finite); target_mps: (N, 4) v_pid (only its direction is used).
    Returns:
        rot (N, 3, 3) the frame (yaw-only rotation, world → box), lo (N, 4), hi (N, 4) in box
        coordinates, and accel (N, 4) bool: the acceleration bound is a face of that axis.
    """
    v = np.asarray(velocity_mps, float)
    n = v.shape[0]
    vmax = np.float64(max_horizontal_mps)  # (numpy scalars: a 1e300 limit squared is inf, not OverflowError)
    r = np.float64(max_accel_mps2) * dt_s
    h = r / np.sqrt(2.0)
    with np.errstate(over="ignore", invalid="ignore"):
        sp = np.hypot(v[:, 0], v[:, 1])
        ch = v[:, :2] * np.minimum(1.0, vmax / np.where(sp > 0, sp, 1.0))[:, None]
        d = np.asarray(target_mps, float)[:, :2] - ch
        dn = np.hypot(d[:, 0], d[:, 1])
    cn = np.hypot(ch[:, 0], ch[:, 1])
    use_d = np.isfinite(dn) & (dn > 1e-9)
    use_c = ~use_d & (cn > 1e-9)
    ang = np.where(use_d, np.arctan2(d[:, 1], d[:, 0]), np.where(use_c, np.arctan2(ch[:, 1], ch[:, 0]), 0.0))
    th = np.where(use_d, ang, np.where(use_c, ang, np.pi / 4)) - np.pi / 4  # diagonal along d̂
    c, s = np.cos(th), np.sin(th)
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1] = c, s
    rot[:, 1, 0], rot[:, 1, 1] = -s, c
    rot[:, 2, 2] = 1.0
    u = np.stack([c * ch[:, 0] + s * ch[:, 1], -s * ch[:, 0] + c * ch[:, 1]], axis=1)
    au = np.abs(u)
    # largest μ ∈ [0, 1] with ‖|u| + μ h (1, 1)‖ ≤ V (the discriminant 2V² − (a1 − a2)² ≥ 0 as ‖u‖ ≤ V)
    ssum = au.sum(axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        disc = np.maximum(2 * vmax**2 - (au[:, 0] - au[:, 1]) ** 2, 0.0)
        mu = np.clip((np.sqrt(disc) - ssum) / (2 * h), 0.0, 1.0) if h > 0 else np.zeros(n)
    mu = np.where(np.isnan(mu), 1.0, mu)
    big = np.minimum(au + (mu * h)[:, None], vmax)  # the speed rectangle's half widths
    lo = np.empty((n, 4))
    hi = np.empty((n, 4))
    lo[:, :2] = np.maximum(-big, u - h)
    hi[:, :2] = np.minimum(big, u + h)
    cz = np.clip(v[:, 2], -max_descent_mps, max_climb_mps)
    lo[:, 2] = np.maximum(-max_descent_mps, cz - r)
    hi[:, 2] = np.minimum(max_climb_mps, cz + r)
    lo[:, 3], hi[:, 3] = -max_yaw_rate_radps, max_yaw_rate_radps
    accel = np.zeros((n, 4), dtype=bool)
    accel[:, :2] = (u - h > -big) | (u + h < big)
    accel[:, 2] = (cz - r > -max_descent_mps) | (cz + r < max_climb_mps)
    return rot, lo, hi, accel


def localization_gate(
    fresh: bool | np.ndarray, gate_bound: np.ndarray, hard_lo: np.ndarray, hard_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (14), −cM ≤ v ≤ cM, made always feasible (lp-controller.md Decision).

    With c = 1 the bound is ±M. With c = 0 the paper demands v = 0, which the tilt limits may
    forbid for a fast drone; the gate then pins v to the point of the hard box nearest to zero —
    the strongest braking the limits allow — so "hover" means "brake as hard as allowed, then
    hold". The box is expressed in the coordinates of ``hard_lo``/``hard_hi`` (for attitude
    platforms the horizontal axes are body axes; v = 0 is the same point in either frame).

    The physical limits come first in either case: with c = 1, an axis whose hard interval lies
    wholly outside ±M (a drone faster than M — about 14 m/s for the Bebop's tilt box at M = 10
    — whose strongest braking still leaves it above M) is pinned to the point of the hard
    interval nearest ±M, never to an empty interval. The rows stay feasible for any finite v_e.

    Args:
        fresh: c = 1, a bool or (N,) per drone; gate_bound: (4,) M; hard_lo, hard_hi: (4,) or (N, 4).
    Returns:
        the gated lo, hi (same shape as hard_lo).
    """
    c = np.asarray(fresh, dtype=bool)[..., None]
    pin = np.clip(0.0, hard_lo, hard_hi)
    # [hard_lo, hard_hi] ∩ [−M, M] where they meet, else the point of the hard interval nearest it
    lo = np.where(c, np.maximum(hard_lo, np.minimum(-gate_bound, hard_hi)), pin)
    hi = np.where(c, np.minimum(hard_hi, np.maximum(gate_bound, hard_lo)), pin)
    return lo, hi


def min_over_box(a: np.ndarray, yaw_cos: np.ndarray, yaw_sin: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """min of a·v_trans over the hard box ``lo ≤ B v ≤ hi``, B the yaw rotation R(ψ)ᵀ on x, y.

    With w = B v, a·v = (B a)·w, minimized per coordinate at lo or hi. A row with
    ``min_over_box(a) ≥ b`` holds for every feasible v: it can never bind (exact pruning).

    Args:
        a: (R, 3); yaw_cos, yaw_sin: (R,) of each row's drone (1, 0 for velocity platforms);
        lo, hi: (R, 3).
    Returns:
        (R,)
    """
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0 = yaw_cos * a0 + yaw_sin * a1
    b1 = -yaw_sin * a0 + yaw_cos * a1
    # per coordinate and summed in coordinate order (the same sums as a row-wise .sum(axis=1))
    out = np.minimum(b0 * lo[:, 0], b0 * hi[:, 0])
    out += np.minimum(b1 * lo[:, 1], b1 * hi[:, 1])
    out += np.minimum(a2 * lo[:, 2], a2 * hi[:, 2])
    return out


def closing_speed_bound(normals: np.ndarray, yaw_rad: float, box_lo: np.ndarray, box_hi: np.ndarray) -> np.ndarray:
    """The largest −n̂·v_trans any v in the hard box can reach, per normal: −min_over_box(n̂).

    Args:
        normals: (m, 3); yaw_rad: the drone's yaw (the box's rotation); box_lo, box_hi: (3,).
    Returns:
        (m,) m/s.
    """
    m = normals.shape[0]
    c = np.full(m, np.cos(yaw_rad))
    s = np.full(m, np.sin(yaw_rad))
    return -min_over_box(normals, c, s, np.broadcast_to(box_lo, (m, 3)), np.broadcast_to(box_hi, (m, 3)))


def shared_velocity_bound(
    b: np.ndarray, normals: np.ndarray, own_velocity_mps: np.ndarray, peer_velocity_mps: np.ndarray,
    peer_fresh: np.ndarray, model: str, peer_intent_mps: np.ndarray | None = None,
) -> np.ndarray:
    """Velocity-level rows (b = −v_next) with the peers' shared velocities (beyond the paper).

    With c_i = −v_e·n̂ (own closing speed now) and c_j = v_j·n̂ (the peer's closing speed towards
    the drone):

    * ``relative``: −(v − v_j)·n̂ ≤ v_next, i.e. b' = −v_next + c_j;
    * ``reciprocal``: −v·n̂ ≤ (c_i − c_j + v_next)/2, i.e. b' = −(c_i − c_j + v_next)/2 — if both
      drones do this, the relative closing speed meets v_next exactly (ORCA's half responsibility).

    Rows whose peer is not fresh keep the static bound. With ``peer_intent_mps`` (the velocity the
    peer's controller commanded for its next step) c_j is taken from the intent: drones that
    accelerate together then see no closing speed although their estimates lag. (Taking the larger
    of the two readings was measured too: it kept a line from tracking within 0.2 m at 2 m/s and
    did not prevent the 100-drone swap's violations; docs/safety.md.)

    Args:
        b: (m,) static rows' right-hand sides (−v_next).
        normals: (m, 3); own_velocity_mps: (m, 3) the owner's velocity per row — for ``reciprocal``
        the builder passes the drone's own shared intent, so that both drones of a pair split the
        same closing speed (with v_e against the peer's intent the halves did not add up);
        peer_velocity_mps: (m, 3);
        peer_fresh: (m,) bool.
    """
    v_next = -b
    c_j = np.einsum("mj,mj->m", peer_velocity_mps, normals)
    if peer_intent_mps is not None:
        c_j = np.einsum("mj,mj->m", peer_intent_mps, normals)
    if model == "relative":
        out = -(v_next - c_j)
    elif model == "reciprocal":
        c_i = -np.einsum("mj,mj->m", own_velocity_mps, normals)
        out = -(c_i - c_j + v_next) / 2.0
    else:
        raise ValueError(f"unknown peer model {model!r}")
    ok = peer_fresh & np.isfinite(out)
    return np.where(ok, out, b)


def add_sidestep(
    v_pid: np.ndarray, owner: np.ndarray, a: np.ndarray, b: np.ndarray, normals: np.ndarray,
    gain: float, max_mps: float, scale: float | np.ndarray = 1.0, v_ref: np.ndarray | None = None,
    free_side: np.ndarray | None = None,
) -> None:
    """Right-hand rule: move each drone's tracking target to the right of the peers that throttle it.

    For a row a·v + ε ≥ b, v_pid violates it by e = (b − a·v_pid)/scale (m/s). The target moves by
    gain·e along t̂ = ẑ × n̂ (horizontal, the drone's right when it faces the peer), summed over
    rows and capped at ``max_mps``. Modifies ``v_pid`` (N, 4) in place. ``v_ref`` (N, 3) is where
    the throttle is measured (default: v_pid itself). ``free_side`` (m,) says, per row, how far the
    target must lean to the left (v_pid·t̂ < −free_side·|v_pid,h|, and by at least 1 mm/s) for
    the drone to pass on the left: 0 for an obstacle that does not take part (a silent peer, a
    fence: no partner needs to agree, and a right-hand rule against a wall fights the target for
    ever), more for a peer that stands still, inf (always the right) for a peer on the move.
    """
    if owner.size == 0:
        return
    ref = v_pid[:, :3] if v_ref is None else v_ref
    excess = np.maximum(0.0, (b - np.einsum("mj,mj->m", a, ref[owner])) / scale)
    if not np.any(excess > 0):
        return
    tangent = np.column_stack([-normals[:, 1], normals[:, 0]])  # ẑ × n̂, horizontal part
    norm = np.linalg.norm(tangent, axis=1)
    tangent = tangent / np.where(norm > 1e-9, norm, 1.0)[:, None] * (norm > 1e-9)[:, None]
    if free_side is not None and np.any(np.isfinite(free_side)):
        vh = v_pid[owner, :2]
        lean = np.einsum("mj,mj->m", vh, tangent)
        need = np.full(owner.size, np.inf)
        fin = np.isfinite(free_side)
        need[fin] = free_side[fin] * np.linalg.norm(vh[fin], axis=1)
        flip = lean < -np.maximum(1e-3, need)
        tangent[flip] *= -1.0
    push = np.zeros((v_pid.shape[0], 2))
    np.add.at(push, owner, gain * excess[:, None] * tangent)
    mag = np.linalg.norm(push, axis=1)
    push *= np.minimum(1.0, max_mps / np.maximum(mag, 1e-12))[:, None]
    v_pid[:, :2] += push


OVERLAP_SEPARATION_S = 1.0
"""A pair inside the avoidance radius is asked to stop closing and to regain the radius in this time."""


def orca_planes(
    rel_pos_m: np.ndarray, rel_vel_mps: np.ndarray, radius_m: float | np.ndarray, horizon_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ORCA's half-spaces in 3-D (van den Berg et al. 2011), for time-horizon avoidance rows.

    The velocity obstacle VO^τ is the set of relative velocities x = v_i − v_j that bring the
    centres within ``radius_m`` of each other within τ: ∪_{0<t≤τ} Ball(P/t, R/t) with
    P = p_j − p_i — a cone of half-angle α (sin α = R/|P|) around P, cut off near the origin by
    the sphere Ball(P/τ, R/τ). For the current relative velocity x₀ this returns the outward
    normal n̂ of VO^τ at the boundary point nearest x₀ and u = (that point − x₀) = depth · n̂
    (depth > 0: x₀ is inside, a collision within τ is coming; < 0: the margin to the obstacle).
    ORCA's half-space for drone i taking a share ρ of the change is n̂·v ≥ n̂·(v_i + ρu).

    A head-on x₀ on the cone's axis has no nearest side; the drone's right, ẑ × P̂, is taken (the
    peer, seeing −P, takes the same side of the pair, so the two agree). Pairs already closer than
    R (no cone) get n̂ = −P̂ and depth x₀·P̂ + (R − |P|)/1 s: x₀ + u opens the pair at
    (R − |P|)/1 s, back to R within about a second (a pair already opening faster is left alone;
    with max(x₀·P̂, 0) the opening was asked for on top of the present one, tick after tick, and a
    formation held at d_safe, inside R, drifted apart).

    Args:
        rel_pos_m: (m, 3) P = p_j − p_i.
        rel_vel_mps: (m, 3) x₀ = v_i − v_j.
        radius_m: combined radius R, scalar or (m,).
        horizon_s: τ > 0.
    Returns:
        normals (m, 3), u (m, 3) in m/s, depth (m,) in m/s.
    """
    p = np.asarray(rel_pos_m, float)
    x = np.asarray(rel_vel_mps, float)
    r = np.broadcast_to(np.asarray(radius_m, float), (p.shape[0],))
    dist = np.linalg.norm(p, axis=1)
    ok = dist > r
    safe_dist = np.where(dist > 1e-12, dist, 1.0)
    axis = p / safe_dist[:, None]
    axis[dist <= 1e-12] = (1.0, 0.0, 0.0)
    sin_a = np.where(ok, r / safe_dist, 1.0)
    cos_a = np.sqrt(np.maximum(0.0, 1.0 - sin_a**2))

    # cut-off sphere: centre P/τ, radius R/τ
    w = x - p / horizon_s
    w_len = np.linalg.norm(w, axis=1)
    w_dir = w / np.where(w_len > 1e-12, w_len, 1.0)[:, None]
    w_dir[w_len <= 1e-12] = -axis[w_len <= 1e-12]
    on_cap = np.einsum("mj,mj->m", w_dir, axis) < -sin_a
    depth_cap = r / horizon_s - w_len

    # cone legs, in the half-plane spanned by the axis and x₀
    s = np.einsum("mj,mj->m", x, axis)
    perp = x - s[:, None] * axis
    r_perp = np.linalg.norm(perp, axis=1)
    right = np.column_stack([axis[:, 1], -axis[:, 0], np.zeros_like(s)])  # ẑ × P̂ … as seen from i
    right_len = np.linalg.norm(right, axis=1)
    right = np.where(right_len[:, None] > 1e-9, right / np.where(right_len > 1e-9, right_len, 1.0)[:, None],
                     np.array([0.0, 1.0, 0.0]))
    e_perp = np.where(r_perp[:, None] > 1e-9, perp / np.where(r_perp > 1e-9, r_perp, 1.0)[:, None], right)
    n_leg = -sin_a[:, None] * axis + cos_a[:, None] * e_perp
    depth_leg = s * sin_a - r_perp * cos_a

    normals = np.where(on_cap[:, None], w_dir, n_leg)
    depth = np.where(on_cap, depth_cap, depth_leg)
    normals = np.where(ok[:, None], normals, -axis)
    depth = np.where(ok, depth, s + (r - dist) / OVERLAP_SEPARATION_S)
    return normals, depth[:, None] * normals, depth


def clip_to_box(v: np.ndarray, box_rot: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n, 3) v brought into the hard box lo ≤ B v ≤ hi (B orthonormal, so Bᵀ undoes it); where the
    sidestep measures throttles and the slide starts (every pruned row holds there)."""
    bp = np.einsum("nkj,nj->nk", box_rot, v)
    return np.einsum("nkj,nk->nj", box_rot, np.clip(bp, lo, hi))


SLIDE_ROUNDS = 3
"""Rows the slide target can rest on at once (a point in 3-D has at most three independent ones)."""


def slide_target(
    x0: np.ndarray, owner: np.ndarray, a: np.ndarray, b: np.ndarray, box_rot: np.ndarray, lo: np.ndarray,
    hi: np.ndarray, rounds: int = SLIDE_ROUNDS, tol: float = 1e-9, return_reach: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The point nearest x0 (Euclidean) on the rows a·v ≥ b, found by a small active set.

    ORCA chooses the velocity nearest the preferred one inside its half-planes; an L1 tracking
    objective instead pays a sideways m/s in full for a forward fraction, so a drone whose way is
    blocked by a peer almost straight ahead stops where ORCA would slide along the peer. Moving
    the LP's tracking target here gives the LP that choice while it keeps every constraint.

    Each round adds the row the current point violates most (by distance, b − a·v over ‖a‖),
    projects x0 onto the planes of the active rows (dropping one whose multiplier turns negative),
    and brings the point into the hard box. Every point tested lies in the box, where rows that
    exact pruning drops hold, so the result does not depend on pruning. Exact for up to two rows
    in a box that does not clip (tests/control/test_slide.py); with more it is the usual
    active-set approximation after ``rounds`` rounds.

    Args:
        x0: (N, 3) targets, inside the box.
        owner: (m,) drone of each row, ascending; a: (m, 3); b: (m,) rows a·v ≥ b (any scale).
        box_rot, lo, hi: (N, 3, 3), (N, ≥3), (N, ≥3) the hard box.
    Returns:
        ((N, 3) targets, (N,) bool whether a row moved the target), and with ``return_reach``
        (N,) the largest speed ‖x‖ of the points at which the drone's rows were tested (x0 and
        the points of later rounds): rows that hold for every v up to that speed cannot change
        the result (the builder's peer search relies on it).
    """
    n = x0.shape[0]
    x = x0.copy()
    moved = np.zeros(n, dtype=bool)
    reach = np.sqrt(np.einsum("nj,nj->n", x0, x0)) if return_reach else None
    if owner.size == 0:
        return (x, moved, reach) if return_reach else (x, moved)
    norm = np.sqrt(np.einsum("mj,mj->m", a, a))
    ok = norm > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, norm, 1.0), 0.0)
    b_u = np.where(ok, b * inv, -np.inf)
    unit = _UnitRows(a, inv)
    active = np.full((n, rounds), -1, dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    lo3, hi3 = lo[:, :3], hi[:, :3]
    # A row's residual at x exceeds its residual r0 at x0 by at most ‖x − x0‖ (a_u is unit): later
    # rounds look only at rows of moving drones that the distance moved so far can have reached.
    r0 = b_u - np.einsum("mj,mj->m", a, np.take(x0, owner, axis=0)) * inv
    r0[np.isnan(r0)] = -np.inf  # (every segment must find its worst row below)
    rows_idx = np.arange(owner.size)
    own, res = owner, r0
    for k in range(rounds):
        if k:
            step = x - x0
            dist = np.sqrt((step * step).sum(axis=1))
            dist[~going] = -np.inf
            keep = np.flatnonzero(r0 + np.take(dist, owner) > tol)
            if keep.size == 0:
                break
            if return_reach:
                g = np.flatnonzero(going)
                np.maximum.at(reach, g, np.sqrt(np.einsum("nj,nj->n", x[g], x[g])))
            rows_idx, own = keep, np.take(owner, keep)
            res = np.take(b_u, keep) - np.einsum("mj,mj->m", np.take(a, keep, axis=0),
                                                 np.take(x, own, axis=0)) * np.take(inv, keep)
            res[np.isnan(res)] = -np.inf
        change = np.empty(own.size, dtype=bool)
        change[0] = True
        np.not_equal(own[1:], own[:-1], out=change[1:])
        starts = np.flatnonzero(change)
        worst = np.maximum.reduceat(res, starts)
        need = worst > tol
        if not need.any():
            break
        seg = np.cumsum(change) - 1  # each row's segment
        hit = np.flatnonzero(res == np.take(worst, seg))
        head = np.empty(hit.size, dtype=bool)
        head[0] = True
        np.not_equal(own[hit[1:]], own[hit[:-1]], out=head[1:])
        first = hit[head]  # first row at each drone's worst
        drones = own[starts[need]]
        going = np.zeros(n, dtype=bool)
        going[drones] = True
        active[drones, count[drones]] = rows_idx[first[need]]
        count[drones] += 1
        moved[drones] = True
        xd, active[drones], count[drones] = _project_active(x0[drones], active[drones], count[drones], unit, b_u)
        x[drones] = clip_to_box(xd, box_rot[drones], lo3[drones], hi3[drones])
    return (x, moved, reach) if return_reach else (x, moved)


class _UnitRows:
    """a/‖a‖ gathered on demand (only the active rows are ever needed)."""

    def __init__(self, a, inv):
        self.a, self.inv = a, inv

    def __getitem__(self, idx):
        return self.a[idx] * self.inv[idx][..., None]


def _solve_active(x0, act, k, a_u, b_u):
    """λ and the projection of x0 onto the planes of the first k rows of ``act`` (all with one k)."""
    A = a_u[act[:, :k]]  # (d, k, 3)
    c = b_u[act[:, :k]] - np.einsum("dkj,dj->dk", A, x0)
    if k == 1:
        lam = c
    else:
        G = np.einsum("dkj,dlj->dkl", A, A) + 1e-12 * np.eye(k)  # (parallel rows stay solvable)
        lam = np.linalg.solve(G, c[..., None])[..., 0]
    return lam, x0 + np.einsum("dk,dkj->dj", lam, A)


def _project_active(x0, act, count, a_u, b_u):
    """Projections of x0 (d, 3) onto each drone's active planes; a row whose multiplier is negative
    (the point would pull x0 towards a row it would rather leave) is dropped, one at a time.
    Returns the points and the active sets and counts after the drops."""
    out = x0.copy()
    act = act.copy()
    count = count.copy()
    top = int(count.max()) if count.size else 0
    for k in range(top, 0, -1):
        sel = np.flatnonzero(count == k) if top > 1 else np.arange(count.size)
        if sel.size == 0:
            continue
        lam, x = _solve_active(x0[sel], act[sel], int(k), a_u, b_u)
        neg = (lam < 0).any(axis=1)
        if neg.any() and k > 1:
            sub = sel[neg]
            act2, cnt2 = _drop_most_negative(act[sub], lam[neg], int(k))
            x[neg], act2, cnt2 = _project_active(x0[sub], act2, cnt2, a_u, b_u)
            act[sub], count[sub] = act2, cnt2
        out[sel] = x
    return out, act, count


def _drop_most_negative(act, lam, k):
    drop = np.argmin(lam, axis=1)
    keep = np.ones((act.shape[0], k), dtype=bool)
    keep[np.arange(act.shape[0]), drop] = False
    act2 = np.full_like(act, -1)
    act2[:, : k - 1] = act[:, :k][keep].reshape(act.shape[0], k - 1)
    return act2, np.full(act.shape[0], k - 1)
