"""The per-drone LP controller, stepped for a batch of drones.

Each drone's LP depends only on its own inputs and what the others shared: stepping N drones
together is N independent controllers run side by side (vectorized building, one solver call per
drone or one batched call).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from showctl.control.backends import Backend, get_backend
from showctl.control.build import build_batch
from showctl.control.config import ControllerConfig
from showctl.control.fallback import braking_command
from showctl.control.inputs import ControlInputs
from showctl.control.problem import LPBatch, active_flags
from showctl.records import Active, LPStatus

FEASIBILITY_TOL = 1e-6
"""A backend's v may exceed a hard bound by this much (m/s) before it is refused."""


@dataclass(frozen=True)
class DroneResult:
    """One drone's result of one step.

    Attributes:
        command: (4,) u sent to the vehicle.
        velocity: (4,) the LP's v (the braking target for fallbacks).
        status: optimal, or the fallback and its reason.
        reason: human-readable reason for a fallback ("" when optimal).
        objective: LP objective (NaN for fallbacks).
        slacks: (m,) slack of every soft constraint; constraint_kind / constraint_ref: (m,) what
            each is (Active.PEER with the peer id, or Active.FENCE with the plane index).
        active: Active flags of the binding families.
        solve_time_s: build and solve time attributed to this drone.
    """

    command: np.ndarray
    velocity: np.ndarray
    status: LPStatus
    reason: str
    objective: float
    slacks: np.ndarray
    constraint_kind: np.ndarray
    constraint_ref: np.ndarray
    active: Active
    solve_time_s: float
    fresh: bool

    @property
    def active_constraints(self) -> list[tuple[str, int, float]]:
        """(family, id, slack) of the soft constraints that are tight or violated."""
        out = []
        for kind, ref, s in zip(self.constraint_kind, self.constraint_ref, self.slacks):
            out.append((Active(int(kind)).name.lower(), int(ref), float(s)))
        return out


@dataclass(frozen=True)
class StepResult:
    """Results of one step for N drones (arrays), with per-drone views through ``[i]``.

    Shapes: command, velocity (N, 4); status, active, n_constraints (N,) int; objective,
    max_slack, solve_time_s (N,); fresh (N,) bool; reasons: N strings.
    """

    command: np.ndarray
    velocity: np.ndarray
    status: np.ndarray
    objective: np.ndarray
    active: np.ndarray
    max_slack: np.ndarray
    n_constraints: np.ndarray
    solve_time_s: np.ndarray
    fresh: np.ndarray
    reasons: tuple[str, ...]
    batch: LPBatch
    build_time_s: float
    solve_total_s: float

    @property
    def n(self) -> int:
        return int(self.command.shape[0])

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> DroneResult:
        p = self.batch.problem(i)
        slacks = p.slacks(self.velocity[i]) if self.status[i] == LPStatus.OPTIMAL else np.full(p.n_soft, np.nan)
        return DroneResult(
            command=self.command[i], velocity=self.velocity[i], status=LPStatus(int(self.status[i])),
            reason=self.reasons[i], objective=float(self.objective[i]), slacks=slacks,
            constraint_kind=p.soft_kind, constraint_ref=p.soft_ref, active=Active(int(self.active[i])),
            solve_time_s=float(self.solve_time_s[i]), fresh=bool(self.fresh[i]),
        )


class LPController:
    """The paper's LPC for a batch of drones.

    Args:
        config: the LP's parameters.
        backend: a registered backend name (``highs``, ``scipy``, ``clp``, ...) or an instance.
    """

    def __init__(self, config: ControllerConfig, backend: str | Backend = "highs", **backend_options) -> None:
        self.config = config
        self.backend = get_backend(backend, **backend_options) if isinstance(backend, str) else backend

    def step(self, inputs: ControlInputs) -> StepResult:
        """One control step. Never raises on sensor data: non-finite inputs, solver errors and
        non-optimal statuses give the braking fallback with the reason in ``reasons``."""
        cfg = self.config
        prof = cfg.profile
        t0 = time.perf_counter()
        batch, finite, fresh = build_batch(inputs, cfg)
        build_s = time.perf_counter() - t0
        n = inputs.n

        velocity = np.zeros((n, 4))
        status = np.full(n, int(LPStatus.OPTIMAL), dtype=np.int64)
        objective = np.full(n, np.nan)
        reasons = [""] * n
        solve_times = np.zeros(n)

        todo = np.flatnonzero(finite)
        t1 = time.perf_counter()
        if todo.size:
            sub = batch if todo.size == n else batch.subset(todo)
            try:
                sol = self.backend.solve_batch(sub)
                ok, v, st, times = sol.ok, sol.v, sol.status, sol.solve_time_s
            except Exception as exc:  # never let a solver failure take the fleet down
                ok = np.zeros(todo.size, bool)
                v = np.full((todo.size, 4), np.nan)
                st = [f"error: {exc}"] * todo.size
                times = np.zeros(todo.size)
            for k, i in enumerate(todo):
                solve_times[i] = times[k]
                if not ok[k] or not np.isfinite(v[k]).all():
                    status[i] = int(LPStatus.FALLBACK_SOLVER_ERROR if str(st[k]).startswith("error")
                                    else LPStatus.FALLBACK_NOT_OPTIMAL)
                    reasons[i] = f"solver: {st[k]}"
                    continue
                p = batch.problem(i)
                viol = p.hard_violation(v[k])
                if viol > FEASIBILITY_TOL:
                    status[i] = int(LPStatus.FALLBACK_NOT_OPTIMAL)
                    reasons[i] = f"solver returned a point {viol:.2e} outside the hard limits"
                    continue
                velocity[i] = v[k]
                objective[i] = p.objective(v[k])
        solve_total = time.perf_counter() - t1
        bad = np.flatnonzero(~finite)
        status[bad] = int(LPStatus.FALLBACK_NONFINITE_INPUT)
        for i in bad:
            reasons[i] = "non-finite input (NaN or inf in pose, velocity or setpoint)"

        # Commands from v: ż and ψ̇ are v's own; the tilt from (17)–(20).
        command = np.zeros((n, 4))
        opt = status == int(LPStatus.OPTIMAL)
        if prof.command_mode == "attitude":
            rot = batch.box_rot[:, :2, :2]
            w = np.einsum("nij,nj->ni", rot, velocity[:, :2])
            w_e = np.einsum("nij,nj->ni", rot, np.where(finite[:, None], inputs.velocity, 0.0)[:, :2])
            tilt = (prof.ka_accel_per_s * (w - w_e) + np.asarray(prof.drag_per_s) * w_e) / np.asarray(prof.tilt_gain_mps2)
            command[:, :2] = np.clip(tilt, -prof.max_tilt_rad, prof.max_tilt_rad)
            command[:, 2:] = velocity[:, 2:]
        else:
            command[:] = velocity
        fb = ~opt
        if fb.any():
            command[fb] = braking_command(inputs.pose[fb], inputs.velocity[fb], prof)
            velocity[fb] = 0.0

        active = np.zeros(n, dtype=np.int64)
        max_slack = np.zeros(n)
        counts = np.diff(batch.soft_offsets)
        for i in np.flatnonzero(opt):
            p = batch.problem(i)
            active[i] = active_flags(p, velocity[i])
            if p.n_soft:
                max_slack[i] = float(p.slacks(velocity[i]).max())
        active[~fresh] |= int(Active.GATE)

        per_drone_build = build_s / max(n, 1)
        return StepResult(
            command=command, velocity=velocity, status=status, objective=objective, active=active,
            max_slack=max_slack, n_constraints=counts.astype(np.int64),
            solve_time_s=solve_times + per_drone_build, fresh=fresh, reasons=tuple(reasons),
            batch=batch, build_time_s=build_s, solve_total_s=solve_total,
        )
