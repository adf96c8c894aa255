"""The per-drone LP controller, stepped for a batch of drones.

Each drone's LP depends only on its own inputs and what the others shared: stepping N drones
together is N independent controllers run side by side (vectorized building, one solver call per
drone or one batched call).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from showctl.control.backends import Backend, get_backend
from showctl.control.build import build_batch
from showctl.control.config import ControllerConfig
from showctl.control.fallback import braking_command
from showctl.control.inputs import ControlInputs, PeerFaults, finite_peers
from showctl.control.problem import ACTIVE_TOL, LPBatch
from showctl.records import Active, LPStatus

FEASIBILITY_TOL = 1e-6
"""A backend's v may exceed a hard bound by this much (m/s) before it is refused."""
SPEED_GUESS_MARGIN_MPS = 0.3
"""Added to the drone's current and desired speeds for the first peer search."""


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
    peer_faults: PeerFaults | None = None
    """Shared rows that were not finite (localization faults of those peers; see
    inputs.finite_peers): left out, or taken as peers that share no velocity."""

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


def _drones(inputs: ControlInputs, index: np.ndarray) -> ControlInputs:
    """The inputs of the drones in ``index`` (the shared states unchanged)."""
    acc = inputs.desired_acceleration
    return ControlInputs(inputs.t_s, inputs.ids[index], inputs.pose[index], inputs.velocity[index],
                         inputs.pose_stamp_s[index], inputs.desired_pose[index], inputs.desired_velocity[index],
                         inputs.shared, None if acc is None else acc[index])


def _finite0(a: np.ndarray) -> np.ndarray:
    """Non-finite entries as 0 (for norms that only size a search)."""
    return np.where(np.isfinite(a), a, 0.0)


class LPController:
    """The paper's LPC for a batch of drones.

    Args:
        config: the LP's parameters.
        backend: a registered backend name (``highs``, ``scipy``, ``clp``, ...) or an instance.
    """

    def __init__(self, config: ControllerConfig, backend: str | Backend = "highs", warm_start: bool = True,
                 **backend_options) -> None:
        self.config = config
        self.backend = get_backend(backend, **backend_options) if isinstance(backend, str) else backend
        self.redo_count = 0
        """Drone-steps whose optimum was faster than the first peer search assumed (re-solved)."""
        self.warm_start = warm_start
        """Hand the backend the rows (drone, family, peer or plane) that were tight at each drone's
        previous optimum (``LPBatch.warm``); a hint for cutting-plane solvers, never a constraint."""
        self._warm_keys = np.zeros(0, dtype=np.int64)

    @staticmethod
    def _row_keys(ids: np.ndarray, batch: LPBatch) -> np.ndarray:
        owner = np.repeat(np.asarray(ids, dtype=np.int64), np.diff(batch.soft_offsets))
        return (owner << 32) | (batch.soft_kind.astype(np.int64) << 24) | (batch.soft_ref.astype(np.int64) & 0xFFFFFF)

    def _with_warm(self, batch: LPBatch, ids: np.ndarray) -> LPBatch:
        if not self.warm_start or self._warm_keys.size == 0 or batch.soft_b.size == 0:
            return batch
        keys = self._row_keys(ids, batch)
        pos = np.minimum(np.searchsorted(self._warm_keys, keys), self._warm_keys.size - 1)
        return replace(batch, warm=self._warm_keys[pos] == keys)

    def step(self, inputs: ControlInputs) -> StepResult:
        """One control step. Never raises on sensor data: non-finite inputs, solver errors and
        non-optimal statuses give the braking fallback with the reason in ``reasons``; every
        command is finite and within the profile's limits, whatever the inputs (NaN, inf, 1e300:
        ``tests/control/test_properties.py``). Floating-point warnings of absurd inputs are not
        raised or printed (the results say what happened)."""
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            return self._step(inputs)

    def _step(self, inputs: ControlInputs) -> StepResult:
        cfg = self.config
        prof = cfg.profile
        n = inputs.n
        t0 = time.perf_counter()
        shared, peer_faults = finite_peers(inputs.shared)
        if shared is not inputs.shared:
            inputs = replace(inputs, shared=shared)
        guess = None
        if cfg.prune_redundant:
            # search peers for the speed the drone is likely to fly; verified after the solve
            prof_ = cfg.profile
            v_e = np.linalg.norm(_finite0(inputs.velocity[:, :3]), axis=1)
            v_d = np.linalg.norm(_finite0(inputs.desired_velocity[:, :3]), axis=1)
            err = np.linalg.norm(_finite0(inputs.desired_pose[:, :3] - inputs.pose[:, :3]), axis=1)
            pid = v_d * (1.0 + prof_.kd_velocity) + prof_.kp_position_per_s * err + prof_.kd_velocity * v_e
            guess = np.maximum(v_e, pid) + SPEED_GUESS_MARGIN_MPS
        batch, finite, fresh = build_batch(inputs, cfg, guess)
        batch = self._with_warm(batch, inputs.ids)
        build_s = time.perf_counter() - t0

        velocity = np.zeros((n, 4))
        status = np.full(n, int(LPStatus.OPTIMAL), dtype=np.int64)
        objective = np.full(n, np.nan)
        reasons = [""] * n
        solve_times = np.zeros(n)

        todo = np.flatnonzero(finite)
        t1 = time.perf_counter()
        ok_all = np.zeros(n, dtype=bool)
        v_all = np.full((n, 4), np.nan)
        st_all = np.full(n, "", dtype=object)
        if todo.size:
            sub = batch if todo.size == n else batch.subset(todo)
            try:
                sol = self.backend.solve_batch(sub)
                ok_all[todo], v_all[todo], times = sol.ok, sol.v, sol.solve_time_s
                st_all[todo] = np.asarray(sol.status, dtype=object)
            except Exception as exc:  # never let a solver failure take the fleet down
                times = np.zeros(todo.size)
                for i in todo:
                    st_all[i] = f"error: {exc}"
            solve_times[todo] = times
        if guess is not None and todo.size:
            fast = finite & ok_all & (np.linalg.norm(_finite0(v_all[:, :3]), axis=1) > batch.speed_searched + 1e-9)
            if fast.any():
                # the optimum is faster than the search assumed: search as far as the box allows
                # (only those drones are rebuilt: a drone's LP depends on its own inputs and the
                # shared states alone)
                t2 = time.perf_counter()
                redo = np.flatnonzero(fast)
                sub, _, _ = build_batch(_drones(inputs, redo), cfg, np.full(redo.size, np.inf))
                sub = self._with_warm(sub, inputs.ids[redo])
                batch = batch.with_drones(redo, sub)
                build_s += time.perf_counter() - t2
                self.redo_count += int(redo.size)
                try:
                    sol = self.backend.solve_batch(sub)
                    ok_all[redo], v_all[redo] = sol.ok, sol.v
                    st_all[redo] = np.asarray(sol.status, dtype=object)
                    solve_times[redo] += sol.solve_time_s
                except Exception as exc:  # the same guard as the first solve: fall back, never raise
                    ok_all[redo] = False
                    v_all[redo] = np.nan
                    for i in redo:
                        st_all[i] = f"error: {exc}"
        solve_total = time.perf_counter() - t1

        # Judge every solution by the problem itself, not by the backend's word.
        owner = np.repeat(np.arange(n), np.diff(batch.soft_offsets))
        v_safe = np.where(np.isfinite(v_all), v_all, 0.0)
        bv = np.concatenate([np.einsum("nkj,nj->nk", batch.box_rot, v_safe[:, :3]), v_safe[:, 3:4]], axis=1)
        viol = np.maximum(np.max(batch.lo - bv, axis=1), np.max(bv - batch.hi, axis=1)).clip(min=0.0)
        good = finite & ok_all & np.isfinite(v_all).all(axis=1) & (viol <= FEASIBILITY_TOL)
        for i in np.flatnonzero(finite & ~good):
            if not ok_all[i] or not np.isfinite(v_all[i]).all():
                status[i] = int(LPStatus.FALLBACK_SOLVER_ERROR if st_all[i].startswith("error")
                                else LPStatus.FALLBACK_NOT_OPTIMAL)
                reasons[i] = f"solver: {st_all[i]}"
            else:
                status[i] = int(LPStatus.FALLBACK_NOT_OPTIMAL)
                reasons[i] = f"solver returned a point {viol[i]:.2e} outside the hard limits"
        velocity[good] = v_all[good]
        residual = np.einsum("rj,rj->r", batch.soft_a, velocity[owner, :3]) - batch.soft_b
        slack = np.maximum(-residual, 0.0)
        slack_sum = np.bincount(owner, weights=slack, minlength=n)
        objective[good] = (np.abs(velocity - batch.v_pid).sum(axis=1) + batch.omega * slack_sum)[good]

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
        # the last word: a command that is not finite (huge inputs overflow in (17)–(20)) is never sent
        wild = opt & ~np.isfinite(command).all(axis=1)
        for i in np.flatnonzero(wild):
            status[i] = int(LPStatus.FALLBACK_NONFINITE_INPUT)
            reasons[i] = "command not finite (inputs too large for the model)"
        opt &= ~wild
        objective[wild] = np.nan
        fb = ~opt
        if fb.any():
            command[fb] = braking_command(inputs.pose[fb], inputs.velocity[fb], prof)
            velocity[fb] = 0.0

        # Active families, vectorized: box axes at a bound, soft rows tight or violated.
        bv = np.concatenate([np.einsum("nkj,nj->nk", batch.box_rot, velocity[:, :3]), velocity[:, 3:4]], axis=1)
        at = (bv <= batch.lo + ACTIVE_TOL) | (bv >= batch.hi - ACTIVE_TOL)
        active = np.bitwise_or.reduce(np.where(at, batch.box_kind, 0), axis=1).astype(np.int64)
        tight = (residual <= ACTIVE_TOL) & opt[owner]
        np.bitwise_or.at(active, owner[tight], batch.soft_kind[tight])
        if self.warm_start:
            self._warm_keys = np.sort(self._row_keys(inputs.ids, batch)[tight])
        active[~opt] = 0
        active[~fresh] |= int(Active.GATE)
        max_slack = np.zeros(n)
        np.maximum.at(max_slack, owner, np.where(opt[owner], slack, 0.0))
        counts = np.diff(batch.soft_offsets)

        per_drone_build = build_s / max(n, 1)
        return StepResult(
            command=command, velocity=velocity, status=status, objective=objective, active=active,
            max_slack=max_slack, n_constraints=counts.astype(np.int64),
            solve_time_s=solve_times + per_drone_build, fresh=fresh, reasons=tuple(reasons),
            batch=batch, build_time_s=build_s, solve_total_s=solve_total, peer_faults=peer_faults,
        )
