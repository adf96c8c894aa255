"""Vectorized multirotor physics for N drones: what the airframe does with a command it has received.

This is deliberately *not* the controller's model (eq. 20, b_a_h = −k ∘ b_v_h + G ∘ tilt):

- the commanded tilt is clipped to the vehicle's tilt limit and reached through a first-order lag;
- horizontal acceleration comes from the real tilt, ``G_true ∘ tan(tilt) · f_z/g`` (thrust vector
  direction ``[tan θ_fwd, tan θ_left, 1]`` in body axes, f_z its vertical specific force), minus
  body-frame drag ``k_true ∘ v_b``;
- the vertical speed follows its command through a first-order lag, with the vertical specific force
  bounded by thrust saturation: ``max(g − a_v, 0) ≤ f_z`` and ``|f| = f_z·√(1 + tan²θ + tan²φ) ≤ g + a_v``
  (a_v = max_vertical_accel), so a steep tilt costs climb authority;
- the yaw rate has its own lag; command limits are the vehicle's (truth model), not the LP's;
- the truth parameters may differ from the profile (:mod:`showctl.sim.truth`).

Command latency is applied *before* this module (:mod:`showctl.sim.latency`).

Integration: one step of ``dt_s`` is exact for the linear parts when the (lag-averaged) tilt and the
yaw are constant over the step — first-order lags by their exponential, drag by its exponential in
body axes, position by the integral — and falls back to constant acceleration (trapezoid) for a
saturated vertical or velocity-mode loop. At 400 Hz the remaining error (yaw turning within a step)
is far below sensor noise.

The ground is the plane z = ``ground_z_m``: no drone goes below it; a drone touching it stops
(velocity 0, no sliding) and rests while its commanded climb rate is ≤ 0 or its motors are off; it
takes off when commanded to climb with motors on.

Velocity mode (PX4 offboard, ArduPilot GUIDED): u = [ẋ, ẏ, ż, ψ̇] in the world frame; the vehicle's
own loop tracks the horizontal velocity with the vertical lag as time constant and a horizontal
acceleration limit (norm) ``velocity_mode_accel_mps2``; ż and ψ̇ as in attitude mode. Horizontal
speed setpoints are not clipped by the vehicle here (the LP bounds them). The reported tilt is the
tilt the loop would need, ``atan(a_b / g)``, for logs only.

Shapes: N drones; positions (N, 3) ENU metres; velocities (N, 3) m/s world; yaw (N,) rad CCW from +x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from showctl.errors import ShapeError
from showctl.sim.truth import GRAVITY_MPS2, TruthModel

CommandMode = Literal["attitude", "velocity"]


@dataclass
class PhysicsState:
    """True state of N drones (mutable; owned by :class:`QuadPhysics`).

    Attributes:
        position_m: (N, 3) ENU position.
        velocity_mps: (N, 3) world velocity; ``velocity_mps[:, 2]`` is the vertical-speed loop state.
        yaw_rad: (N,) yaw, wrapped to (−π, π].
        yaw_rate_radps: (N,) yaw rate (the yaw-rate loop state).
        tilt_rad: (N, 2) reached tilt [tilt_fwd, tilt_left] (attitude-loop state).
        on_ground: (N,) bool, resting on the ground.
        motors_on: (N,) bool; False after a motor stop (the drone falls, then rests for good).
    """

    position_m: np.ndarray
    velocity_mps: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_radps: np.ndarray
    tilt_rad: np.ndarray
    on_ground: np.ndarray
    motors_on: np.ndarray

    @staticmethod
    def at_rest(
        position_m: np.ndarray, yaw_rad: np.ndarray | None = None, ground_z_m: float = 0.0
    ) -> PhysicsState:
        """N drones standing still at ``position_m`` (N, 3); on the ground where z ≤ ground_z_m."""
        p = np.array(position_m, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise ShapeError(f"positions must be (N, 3), got {p.shape}")
        n = p.shape[0]
        yaw = np.zeros(n) if yaw_rad is None else np.array(yaw_rad, dtype=float).reshape(-1)
        if yaw.shape != (n,):
            raise ShapeError(f"yaw must be (N,) = ({n},), got {yaw.shape}")
        on_ground = p[:, 2] <= ground_z_m + 1e-9
        p[:, 2] = np.maximum(p[:, 2], ground_z_m)
        return PhysicsState(
            position_m=p,
            velocity_mps=np.zeros((n, 3)),
            yaw_rad=_wrap(yaw),
            yaw_rate_radps=np.zeros(n),
            tilt_rad=np.zeros((n, 2)),
            on_ground=on_ground,
            motors_on=np.ones(n, dtype=bool),
        )

    @property
    def n_drones(self) -> int:
        return int(self.position_m.shape[0])

    def pose(self) -> np.ndarray:
        """(N, 4) [x, y, z, ψ] (a new array)."""
        return np.column_stack([self.position_m, self.yaw_rad])

    def velocity4(self) -> np.ndarray:
        """(N, 4) [ẋ, ẏ, ż, ψ̇] (a new array)."""
        return np.column_stack([self.velocity_mps, self.yaw_rate_radps])

    def copy(self) -> PhysicsState:
        return PhysicsState(*(np.array(getattr(self, f)) for f in self.__dataclass_fields__))


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


class QuadPhysics:
    """Steps the true state of N drones by a fixed ``dt_s``.

    Args:
        state: the initial state (kept and mutated).
        truth: the airframes' parameters (N drones).
        dt_s: physics step, s (default callers use 1/400).
        command_mode: ``attitude`` (u = [tilt_fwd, tilt_left, ż, ψ̇]) or ``velocity``
            (u = [ẋ, ẏ, ż, ψ̇] world).
        ground_z_m: height of the ground plane.
    """

    def __init__(
        self,
        state: PhysicsState,
        truth: TruthModel,
        dt_s: float,
        command_mode: CommandMode = "attitude",
        ground_z_m: float = 0.0,
    ) -> None:
        if truth.n_drones != state.n_drones:
            raise ShapeError(f"truth model has {truth.n_drones} drones, state has {state.n_drones}")
        if not dt_s > 0:
            raise ShapeError(f"dt_s must be positive, got {dt_s}")
        if command_mode not in ("attitude", "velocity"):
            raise ShapeError(f"unknown command mode {command_mode!r}")
        self.state = state
        self.truth = truth
        self.dt_s = float(dt_s)
        self.command_mode: CommandMode = command_mode
        self.ground_z_m = float(ground_z_m)
        dt = self.dt_s
        # Per-drone step constants of the lags, computed once.
        self._a_att = np.exp(-dt / truth.attitude_lag_s)
        self._m_att = truth.attitude_lag_s * (1.0 - self._a_att) / dt  # mean-over-step weight
        self._a_vert = np.exp(-dt / truth.vertical_lag_s)
        self._i_vert = truth.vertical_lag_s * (1.0 - self._a_vert)
        self._a_yaw = np.exp(-dt / truth.yaw_lag_s)
        self._i_yaw = truth.yaw_lag_s * (1.0 - self._a_yaw)
        self._e_drag = np.exp(-truth.drag_per_s * dt)  # (N, 2)
        self._i_drag = (1.0 - self._e_drag) / truth.drag_per_s
        self._a_att2 = self._a_att[:, None]
        self._m_att2 = self._m_att[:, None]
        self._tilt_hi = truth.max_tilt_rad[:, None]
        self._vz_lo = -truth.max_descent_speed_mps
        self._vz_hi = truth.max_climb_speed_mps
        self._r_hi = truth.max_yaw_rate_radps
        self._fz_hi_num = GRAVITY_MPS2 + truth.max_vertical_accel_mps2
        self._fz_lo = np.maximum(GRAVITY_MPS2 - truth.max_vertical_accel_mps2, 0.0)

    # ------------------------------------------------------------------------------------------
    def step(self, command: np.ndarray, external_accel_mps2: np.ndarray | None = None) -> None:
        """Advance the state by one ``dt_s`` under ``command`` (already delayed by the latency).

        Args:
            command: (N, 4) applied command in the physics' command mode.
            external_accel_mps2: (N, 2) horizontal world acceleration from wind, m/s², or None.
        """
        s, tr, dt, g = self.state, self.truth, self.dt_s, GRAVITY_MPS2
        u = np.asarray(command, dtype=float)
        if u.shape != (s.n_drones, 4):
            raise ShapeError(f"command must be (N, 4) = ({s.n_drones}, 4), got {u.shape}")
        finite = np.isfinite(u)
        if not finite.all():
            # A NaN command would poison the state for good; the vehicle ignores it (level, zero).
            u = np.where(finite, u, 0.0)
        motors = s.motors_on
        off = ~motors
        any_off = bool(off.any())
        vz_cmd = np.minimum(np.maximum(u[:, 2], self._vz_lo), self._vz_hi)
        r_cmd = np.minimum(np.maximum(u[:, 3], -self._r_hi), self._r_hi)
        if any_off:
            vz_cmd = np.where(motors, vz_cmd, 0.0)
            r_cmd = np.where(motors, r_cmd, 0.0)

        # --- yaw-rate loop (exact first-order) -------------------------------------------------
        r0 = s.yaw_rate_radps
        r1 = r_cmd + (r0 - r_cmd) * self._a_yaw
        dpsi = r_cmd * dt + (r0 - r_cmd) * self._i_yaw
        psi_mid = s.yaw_rad + 0.5 * dpsi
        c, sn = np.cos(psi_mid), np.sin(psi_mid)

        v = s.velocity_mps
        vz0 = v[:, 2].copy()
        # Body-frame horizontal velocity and wind (world → body by −ψ).
        vb = np.empty((s.n_drones, 2))
        vb[:, 0] = c * v[:, 0] + sn * v[:, 1]
        vb[:, 1] = c * v[:, 1] - sn * v[:, 0]
        if external_accel_mps2 is None:
            eb = None
        else:
            ext = external_accel_mps2
            eb = np.empty((s.n_drones, 2))
            eb[:, 0] = c * ext[:, 0] + sn * ext[:, 1]
            eb[:, 1] = c * ext[:, 1] - sn * ext[:, 0]

        if self.command_mode == "attitude":
            tilt0 = s.tilt_rad
            tilt_cmd = np.minimum(np.maximum(u[:, :2], -self._tilt_hi), self._tilt_hi)
            if any_off:
                tilt_cmd = np.where(motors[:, None], tilt_cmd, tilt0)
            diff = tilt0 - tilt_cmd
            tilt1 = tilt_cmd + diff * self._a_att2
            tan_t = np.tan(tilt_cmd + diff * self._m_att2)  # tan of the step's mean tilt
            fz, vz1, dz = self._vertical(vz0, vz_cmd, tan_t)
            # Body acceleration from the thrust vector, at the realised vertical force.
            acc_b = tr.tilt_gain_mps2 * tan_t * (fz * (1.0 / g))[:, None]
            if eb is not None:
                acc_b += eb
            v_inf = acc_b / tr.drag_per_s
            dv = vb - v_inf
            vb1 = v_inf + dv * self._e_drag
            db = v_inf * dt + dv * self._i_drag
        else:
            vcmd_w = u[:, :2]
            vcmd_b = np.empty((s.n_drones, 2))
            vcmd_b[:, 0] = c * vcmd_w[:, 0] + sn * vcmd_w[:, 1]
            vcmd_b[:, 1] = c * vcmd_w[:, 1] - sn * vcmd_w[:, 0]
            tau = tr.vertical_lag_s[:, None]
            a_lag = self._a_vert[:, None]
            # The loop's own acceleration, bounded in norm; wind adds on top.
            vb_lin = vcmd_b + (vb - vcmd_b) * a_lag
            a_loop = (vb_lin - vb) / dt
            norm = np.hypot(a_loop[:, 0], a_loop[:, 1])
            scale = np.minimum(1.0, tr.velocity_mode_accel_mps2 / np.maximum(norm, 1e-12))
            sat_h = scale < 1.0
            a_loop = a_loop * scale[:, None]
            e = np.zeros_like(vb) if eb is None else eb
            vb1 = vb + (a_loop + e) * dt
            exact = vcmd_b * dt + (vb - vcmd_b) * (tau * (1.0 - a_lag)) + 0.5 * e * dt * dt
            db = np.where(sat_h[:, None], 0.5 * (vb + vb1) * dt, exact)
            tilt1 = np.minimum(np.maximum(np.arctan(a_loop / g), -self._tilt_hi), self._tilt_hi)
            fz, vz1, dz = self._vertical(vz0, vz_cmd, np.tan(tilt1))

        # --- motors off: free fall, drag only ---------------------------------------------------
        if any_off:
            vb1 = np.where(off[:, None], vb * self._e_drag, vb1)
            db = np.where(off[:, None], vb * self._i_drag, db)
            vz1 = np.where(off, vz0 - g * dt, vz1)
            dz = np.where(off, vz0 * dt - 0.5 * g * dt * dt, dz)

        # --- ground, then body → world ----------------------------------------------------------
        p = s.position_m
        z1 = p[:, 2] + dz
        rests = s.on_ground & ~(motors & (vz_cmd > 0.0))
        touch = ~rests & (z1 <= self.ground_z_m)
        still = rests | touch
        if still.any():
            moving = ~still
            vb1 = vb1 * moving[:, None]
            db = db * moving[:, None]
            vz1 = vz1 * moving
            z1 = np.where(rests, p[:, 2], np.maximum(z1, self.ground_z_m))
            dpsi = dpsi * moving
            r1 = r1 * moving
            tilt1 = tilt1 * moving[:, None]
        p[:, 0] += c * db[:, 0] - sn * db[:, 1]
        p[:, 1] += sn * db[:, 0] + c * db[:, 1]
        p[:, 2] = z1
        v[:, 0] = c * vb1[:, 0] - sn * vb1[:, 1]
        v[:, 1] = sn * vb1[:, 0] + c * vb1[:, 1]
        v[:, 2] = vz1
        s.yaw_rad = _wrap(s.yaw_rad + dpsi)
        s.yaw_rate_radps = r1
        s.tilt_rad = tilt1
        s.on_ground = still

    # ------------------------------------------------------------------------------------------
    def _vertical(
        self, vz0: np.ndarray, vz_cmd: np.ndarray, tan_t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vertical-speed loop with thrust saturation.

        Returns:
            fz: (N,) realised vertical specific force, m/s² (g at hover);
            vz1: (N,) vertical speed after the step; dz: (N,) height change over the step.
        """
        dt, g = self.dt_s, GRAVITY_MPS2
        vz_lin = vz_cmd + (vz0 - vz_cmd) * self._a_vert
        fz_want = g + (vz_lin - vz0) * (1.0 / dt)
        fz_max = self._fz_hi_num / np.sqrt(1.0 + tan_t[:, 0] ** 2 + tan_t[:, 1] ** 2)
        fz_min = np.minimum(self._fz_lo, fz_max)
        fz = np.minimum(np.maximum(fz_want, fz_min), fz_max)
        sat = np.abs(fz - fz_want) > 1e-12
        if sat.any():
            vz_sat = vz0 + (fz - g) * dt
            vz1 = np.where(sat, vz_sat, vz_lin)
            dz = np.where(sat, 0.5 * (vz0 + vz_sat) * dt,
                          vz_cmd * dt + (vz0 - vz_cmd) * self._i_vert)
        else:
            vz1 = vz_lin
            dz = vz_cmd * dt + (vz0 - vz_cmd) * self._i_vert
        return fz, vz1, dz

    def stop_motors(self, mask: np.ndarray) -> None:
        """Cut the motors of the drones in ``mask`` (N,) bool: they fall and never take off again."""
        self.state.motors_on = self.state.motors_on & ~np.asarray(mask, dtype=bool)
