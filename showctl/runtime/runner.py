"""The closed loop: play a compiled show on a fleet with one LP controller per drone.

Each tick (Δt = 1/40 s by default)::

    fleet.advance_to(t); state = fleet.read_state(t)       # what has arrived, with its stamps
    pose = predict(state.pose → t)                          # localization, age kept
    x_d, v_d = trajectory(t)                                # exact derivatives
    shared = bus.snapshot(t)                                # what the others shared (pos + vel)
    result = controller.step(...)                           # one LP per drone, decentralized
    fleet.send(t, result.command); bus.publish(...)
    → one TickRecord for all drones, events, the running summary

Each controller sees only what it would see in flight: its own estimated state and the shared
states with their ages. The ground truth (simulator) is used only to judge and record.
Take-off and landing are flown by the controllers (the fence floor is released near the ground);
the last centimetres of a landing are handed to the autopilot.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from showctl.compiled import CompiledShow
from showctl.control import ControlInputs, LPController
from showctl.control.fallback import braking_command
from showctl.fleet.base import Fleet
from showctl.localization import predict_poses
from showctl.localization.velocity import CommandHistory, predict_velocity
from showctl.records import DroneMode, Event, EventKind, LPStatus, TickRecord
from showctl.runtime.bus import InProcessBus
from showctl.runtime.clock import FastClock
from showctl.runtime.summary import RunSummary, SummaryAccumulator


_FALLBACKS = np.array([int(s) for s in LPStatus if s.is_fallback])


def _mode_table(*modes: DroneMode) -> np.ndarray:
    """Lookup table: ``table[mode]`` is True for the given modes (np.isin without its overhead)."""
    table = np.zeros(max(int(m) for m in DroneMode) + 1, dtype=bool)
    table[[int(m) for m in modes]] = True
    return table


_CONTROLLED = _mode_table(DroneMode.SHOW, DroneMode.HOLD, DroneMode.LANDING)
_IN_SHOW = _mode_table(DroneMode.SHOW, DroneMode.HOLD)
_DOWN = _mode_table(DroneMode.LANDED, DroneMode.STOPPED)
_AUTOPILOT_OWNS = _mode_table(DroneMode.LOST, DroneMode.RELEASED)
"""Drones whose own autopilot flies them now: the loop does not wait for them to land."""
_IS_FALLBACK = np.zeros(max(int(s) for s in LPStatus) + 1, dtype=bool)
_IS_FALLBACK[_FALLBACKS] = True
SAFETY_DENSE_MAX = 256
"""Up to this many drones the nearest neighbours are found with dense distances, above it with a k-d tree."""
GROUND_TOLERANCE_M = 0.05
"""Below ground + this, the outer fence floor is not judged (poses are noisy, the ground is solid)."""


@dataclass
class RunOptions:
    """How the loop runs.

    Attributes:
        dt_s: control period.
        settle_s: how long after the show's end to wait for every drone to land.
        handover_height_m: below this height, at the end of its trajectory, a drone's landing is
            handed to the autopilot (a steady descent until ground contact).
        handover_descent_mps: the autopilot's final descent speed.
        start_s / end_s: the part of the show to run (end_s None = to the end).
    """

    dt_s: float = 1.0 / 40.0
    settle_s: float = 8.0
    handover_height_m: float = 0.08
    handover_descent_mps: float = 0.3
    start_s: float = 0.0
    end_s: float | None = None
    share_intent: bool = True
    """Share, besides the estimated velocity, the velocity each controller commands for its next
    step (its intent); the LP takes whichever closes faster (issue 9)."""
    predict_velocity: bool = True
    """Bring late velocity estimates to the tick by replaying the commands sent since (showctl's
    default; off = the paper's controller, which uses the estimate as it arrives)."""
    rejoin_speed_mps: float = 0.5
    """After ``resume``, a held drone's target moves from where it held to its trajectory at most
    this fast (then follows the trajectory again)."""
    rejoin_yaw_rate_radps: float = 0.5
    """The same bound for the yaw of the target while rejoining."""
    land_outside_fence: bool = False
    """Land (in place, through the controller) a drone found outside the outer fence (fly)."""
    deadline_hover: bool = False
    """Real time: a tick that starts more than one period late means the vehicles reused their
    last command once; at the second late tick in a row the drones are sent the braking (hover)
    command instead of the LP's (fly)."""
    link_lost_after_s: float | None = None
    """A drone whose link has been down this long is marked LOST (None = never; fly sets it)."""
    skip_late_ticks: bool = False
    """Real time: a tick more than one period late skips ahead to the current period, so show
    time stays with the wall clock (and the music, and the other agents); it still counts as a
    deadline miss (fly sets it)."""


@dataclass
class OperatorCommands:
    """Operator actions the loop applies at the next tick (fly's dashboard fills these)."""

    hold_all: bool = False
    land_all: bool = False
    hold: set[int] = field(default_factory=set)
    land: set[int] = field(default_factory=set)
    resume_all: bool = False
    """Held drones rejoin their trajectories at ``RunOptions.rejoin_speed_mps``."""
    resume: set[int] = field(default_factory=set)
    stop_all: bool = False
    """Emergency stop: cut the motors (the drones fall). The caller confirms first."""
    stop: set[int] = field(default_factory=set)


class ShowRunner:
    """Runs a compiled show on a fleet.

    Args:
        show: the compiled show.
        fleet: the drones (simulated or real), in show order.
        controller: the LP controller (its config sets d_safe, fence, model).
        options: loop options.
        clock: FastClock (rehearsal) or RealTimeClock (fly).
    """

    def __init__(self, show: CompiledShow, fleet: Fleet, controller: LPController,
                 options: RunOptions | None = None, clock=None, bus=None) -> None:
        if fleet.n_drones != show.n_drones:
            from showctl.errors import FleetError

            raise FleetError(f"the fleet has {fleet.n_drones} drones, the show {show.n_drones}",
                             hint="give one fleet entry per drone of the show")
        self.show = show
        self.fleet = fleet
        self.controller = controller
        self.options = options or RunOptions()
        self.clock = clock or FastClock()
        n = show.n_drones
        # any object with publish(mask, pos, vel, stamps) and snapshot(t) -> SharedStates
        # (showctl agent passes a Zenoh bus)
        self.bus = bus if bus is not None else InProcessBus(
            n, peer_max_speed_mps=show.profile.max_horizontal_speed_mps,
            silent_after_s=controller.config.localization_timeout_s)
        self.mode = np.full(n, int(DroneMode.SHOW), dtype=np.int64)
        self.events: list[Event] = []
        self.operator = OperatorCommands()
        self._hold_pose = np.full((n, 4), np.nan)
        self._was_fresh = np.ones(n, dtype=bool)
        self._in_violation: set[tuple[int, int]] = set()
        self._in_dsafe: set[tuple[int, int]] = set()
        self._outside = np.zeros(n, dtype=bool)
        stage = show.stage
        self._summary = SummaryAccumulator(list(show.drone_names), stage.min_separation_m, stage.d_safe_m)
        self._traj_end = np.array([t.end_s for t in show.trajectories.trajectories])
        self.summary: RunSummary | None = None
        self._history = CommandHistory(dt_s=self.options.dt_s)
        self._rejoin = np.zeros(n, dtype=bool)
        self._rejoin_ref = np.full((n, 4), np.nan)
        self._link_was_ok = np.ones(n, dtype=bool)
        self._link_down_since = np.full(n, np.nan)
        self._late_streak = 0
        self.last_state = None
        self._released = getattr(fleet, "released", None)
        self._poll_events = getattr(fleet, "poll_events", None)
        self._hand_over = getattr(fleet, "hand_over_landing", None)
        self._taking_off = getattr(fleet, "taking_off", None)
        self._vehicle_status = getattr(fleet, "vehicle_status_arrays", None)
        self._peer_faulted: set[int] = set()
        """A real fleet's hooks: vehicles that left showctl's guided mode, the autopilots' own
        events, the landing's hand-over to the autopilot (LAND mode); the simulator has none."""
        self._command_reference = (fleet.command_mode == "velocity"
                                   and getattr(fleet, "velocity_reference", "estimate") == "command")
        self._last_command = np.full((n, 4), np.nan)
        self.end_when_settled = False
        """End as soon as every drone is down, before the show's end (fly sets it on quit)."""
        """The FleetState of the latest tick (link, battery, on_ground for the dashboard)."""

    # ------------------------------------------------------------------------------------------
    def _event(self, t_s: float, kind: EventKind, drones=(), message: str = "", value=float("nan"),
               limit=float("nan"), **data) -> None:
        self.events.append(Event(t_s, kind, tuple(int(d) for d in drones), message, float(value), float(limit), data))

    def _safety(self, t_s: float, pos: np.ndarray) -> tuple[np.ndarray, tuple[float, int, int] | None]:
        """Nearest-neighbour distance per drone, the closest pair, and separation events."""
        n = pos.shape[0]
        stage = self.show.stage
        names = self.show.drone_names
        if n < 2 or not np.isfinite(pos).all():
            return np.full(n, np.inf), None
        if n <= SAFETY_DENSE_MAX:
            diff = pos[:, None, :] - pos[None, :, :]
            dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(dist, np.inf)
            jn = np.argmin(dist, axis=1)
            nearest = dist[np.arange(n), jn]
            i_min = int(np.argmin(nearest))
            pair = (float(nearest[i_min]), min(i_min, int(jn[i_min])), max(i_min, int(jn[i_min])))
            ci, cj = np.nonzero(np.triu(dist <= stage.d_safe_m, 1))
            close = np.stack([ci, cj], axis=1)
        else:
            tree = cKDTree(pos)
            d, j = tree.query(pos, k=2)
            nearest = d[:, 1]
            i_min = int(np.argmin(nearest))
            pair = (float(nearest[i_min]), min(i_min, int(j[i_min, 1])), max(i_min, int(j[i_min, 1])))
            close = tree.query_pairs(stage.d_safe_m, output_type="ndarray")
        now_dsafe, now_viol = set(), set()
        dists = np.linalg.norm(pos[close[:, 0]] - pos[close[:, 1]], axis=1) if len(close) else np.zeros(0)
        for (a, b), dist in zip(close.tolist(), dists.tolist()):
            key = (a, b)
            if dist < stage.d_safe_m:
                now_dsafe.add(key)
                if key not in self._in_dsafe:
                    self._event(t_s, EventKind.D_SAFE_VIOLATION, key,
                                f"{names[a]}–{names[b]} {dist:.2f} m < d_safe {stage.d_safe_m:.2f} m", dist, stage.d_safe_m)
            if dist < stage.min_separation_m:
                now_viol.add(key)
                if key not in self._in_violation:
                    self._event(t_s, EventKind.SEPARATION_VIOLATION, key,
                                f"{names[a]}–{names[b]} {dist:.2f} m < minimum separation {stage.min_separation_m:.2f} m",
                                dist, stage.min_separation_m)
        self._in_dsafe, self._in_violation = now_dsafe, now_viol
        return nearest, pair

    def _targets(self, t_s: float, est: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        traj = self.show.trajectories
        dpose = traj.evaluate(t_s, 0)
        self._nominal_pose = dpose.copy()
        dvel = traj.evaluate(t_s, 1)
        dacc = traj.evaluate(t_s, 2)
        rejoin = self._rejoin & (self.mode == int(DroneMode.SHOW))
        if rejoin.any():
            # the target walks from the hold pose to the trajectory at a bounded speed
            ref = self._rejoin_ref[rejoin]
            gap = dpose[rejoin, :3] - ref[:, :3]
            dist = np.linalg.norm(gap, axis=1)
            step = self.options.rejoin_speed_mps * self.options.dt_s
            scale = np.minimum(1.0, step / np.maximum(dist, 1e-12))
            dyaw = (dpose[rejoin, 3] - ref[:, 3] + np.pi) % (2 * np.pi) - np.pi
            ystep = self.options.rejoin_yaw_rate_radps * self.options.dt_s
            new = ref.copy()
            new[:, :3] += gap * scale[:, None]
            new[:, 3] += np.clip(dyaw, -ystep, ystep)
            caught = (dist <= step) & (np.abs(dyaw) <= ystep)
            vel_ref = np.zeros((new.shape[0], 4))
            vel_ref[:, :3] = gap * scale[:, None] / self.options.dt_s
            vel_ref[:, 3] = np.clip(dyaw, -ystep, ystep) / self.options.dt_s
            idx = np.flatnonzero(rejoin)
            dpose[idx[~caught]] = new[~caught]
            dvel[idx[~caught]] = vel_ref[~caught]
            dacc[idx[~caught]] = 0.0
            self._rejoin_ref[idx] = new
            self._rejoin[idx[caught]] = False
        holding = self.mode == int(DroneMode.HOLD)
        if holding.any():
            dpose[holding] = self._hold_pose[holding]
            dvel[holding] = 0.0
            dacc[holding] = 0.0
        landing = self.mode == int(DroneMode.LANDING)
        if landing.any():
            # land in place through the controllers: descend at the handover speed
            target = self._hold_pose[landing].copy()
            target[:, 2] = np.maximum(self.show.stage.ground_z_m, est[landing, 2] - 0.5)
            dpose[landing] = target
            dvel[landing] = 0.0
            dvel[landing, 2] = -self.options.handover_descent_mps
            dacc[landing] = 0.0
        return dpose, dvel, dacc

    def _apply_operator(self, t_s: float, est: np.ndarray) -> None:
        op = self.operator
        flying = (self.mode == int(DroneMode.SHOW)) | (self.mode == int(DroneMode.HOLD))
        hold = set(op.hold) | (set(np.flatnonzero(flying).tolist()) if op.hold_all else set())
        land = set(op.land) | (set(np.flatnonzero(flying).tolist()) if op.land_all else set())
        stop = set(op.stop) | (set(range(self.show.n_drones)) if op.stop_all else set())
        stop = {i for i in stop if self.mode[i] != int(DroneMode.STOPPED)}
        if stop:
            for i in sorted(stop):
                self.mode[i] = int(DroneMode.STOPPED)
                self._event(t_s, EventKind.OPERATOR, (i,), f"EMERGENCY STOP {self.show.drone_names[i]}: motors cut")
            _cut_motors(self.fleet, t_s, sorted(stop))
        held = self.mode == int(DroneMode.HOLD)
        resume = set(op.resume) | (set(np.flatnonzero(held).tolist()) if op.resume_all else set())
        for i in sorted(resume - hold - land - stop):
            if self.mode[i] == int(DroneMode.HOLD):
                self.mode[i] = int(DroneMode.SHOW)
                self._rejoin[i] = True
                self._rejoin_ref[i] = self._hold_pose[i]
                self._event(t_s, EventKind.OPERATOR, (i,), f"resume {self.show.drone_names[i]}")
        land -= stop
        hold -= stop
        for i in sorted(hold - land):
            if self.mode[i] == int(DroneMode.SHOW):
                self.mode[i] = int(DroneMode.HOLD)
                self._rejoin[i] = False
                self._hold_pose[i] = est[i]
                self._event(t_s, EventKind.OPERATOR, (i,), f"hold {self.show.drone_names[i]}")
        for i in sorted(land):
            if self.mode[i] in (int(DroneMode.SHOW), int(DroneMode.HOLD)):
                self.mode[i] = int(DroneMode.LANDING)
                self._rejoin[i] = False
                self._hold_pose[i] = est[i]
                self._event(t_s, EventKind.OPERATOR, (i,), f"land {self.show.drone_names[i]}")
        self.operator = OperatorCommands()

    # ------------------------------------------------------------------------------------------
    def ticks(self) -> Iterator[TickRecord]:
        """Run the loop, yielding one record per tick (events accumulate in ``self.events``)."""
        opts = self.options
        show = self.show
        stage = show.stage
        cfg = self.controller.config
        n = show.n_drones
        ids = np.arange(n)
        end = show.end_s if opts.end_s is None else min(opts.end_s, show.end_s)
        deadline = end + opts.settle_s
        outer = stage.geofence
        inner = stage.inner_fence
        wall0 = time.perf_counter()
        k = 0
        while True:
            t = opts.start_s + k * opts.dt_s
            late = self.clock.wait_until(t)
            if opts.skip_late_ticks and late > opts.dt_s:
                skip = int(late // opts.dt_s)
                k += skip
                t = opts.start_s + k * opts.dt_s  # the vehicles kept their last command meanwhile
            self.fleet.advance_to(t)
            state = self.fleet.read_state(t)
            vel = state.velocity
            if opts.predict_velocity and self.fleet.command_mode == "attitude":
                vel = predict_velocity(vel, state.velocity_stamp_s, t, self._history, cfg.profile)
            est = predict_poses(state.pose, state.pose_stamp_s, vel, t, cfg.localization_timeout_s)
            lp_vel = vel
            if self._command_reference:
                # the autopilot shapes its velocity target itself (accel and jerk limits): the LP's
                # step |v − v_ref| ≤ a·Δt is taken from the target it holds, not from a measured
                # velocity that trails it by the vehicle's lag (which held the command to the
                # measurement ± 6 cm/s and let the vehicle coast past its trajectory, SITL)
                have = np.isfinite(self._last_command).all(axis=1)
                lp_vel = np.where(have[:, None], self._last_command, vel)
            self._apply_operator(t, est)
            self._links(t, state, est)
            self._autopilots(t)

            # landing handover: the end of the trajectory near the ground goes to the autopilot
            done = (t >= self._traj_end) | (self.mode == int(DroneMode.LANDING))
            low = est[:, 2] - stage.ground_z_m < opts.handover_height_m
            hand = done & low & _CONTROLLED[self.mode]
            if hand.any():
                self.mode[hand] = int(DroneMode.LANDED)  # autopilot descends; controller off
                for i in np.flatnonzero(hand):
                    self._event(t, EventKind.DRONE_LANDED, (i,), f"{show.drone_names[i]} handed to the autopilot to land")
                if self._hand_over is not None:
                    self._hand_over(np.flatnonzero(hand).tolist())

            dpose, dvel, dacc = self._targets(t, est)
            control = _CONTROLLED[self.mode] & state.link_ok
            shared = self.bus.snapshot(t)
            inputs = ControlInputs(t, ids[control], est[control], lp_vel[control],
                                   state.pose_stamp_s[control], dpose[control], dvel[control], shared,
                                   dacc[control])
            command = np.zeros((n, 4))
            lp_v = np.zeros((n, 4))
            status = np.full(n, int(LPStatus.NOT_RUN), dtype=np.int64)
            active = np.zeros(n, dtype=np.int64)
            objective = np.full(n, np.nan)
            max_slack = np.zeros(n)
            n_rows = np.zeros(n, dtype=np.int64)
            solve_s = np.zeros(n)
            fresh = np.isfinite(state.pose_stamp_s) & (t - state.pose_stamp_s <= cfg.localization_timeout_s)
            if control.any():
                res = self.controller.step(inputs)
                command[control], lp_v[control], status[control] = res.command, res.velocity, res.status
                active[control], objective[control], max_slack[control] = res.active, res.objective, res.max_slack
                n_rows[control], solve_s[control] = res.n_constraints, res.solve_time_s
                self._peer_fault_events(t, getattr(res, "peer_faults", None))
                fell = _IS_FALLBACK[res.status]
                if fell.any():
                    idx = np.flatnonzero(control)
                    for j in np.flatnonzero(fell):  # not k: k counts the ticks
                        self._event(t, EventKind.FALLBACK, (idx[j],), f"{show.drone_names[idx[j]]}: {res.reasons[j]}")
            self._late_streak = self._late_streak + 1 if late > opts.dt_s else 0
            if self._late_streak == 1:
                self._event(t, EventKind.DEADLINE_MISS, (), f"control tick {late * 1e3:.1f} ms late: the last command was reused",
                            late, opts.dt_s)
            elif self._late_streak >= 2 and opts.deadline_hover and control.any():
                command[control] = braking_command(est[control], vel[control], cfg.profile)
                if self._late_streak == 2:
                    self._event(t, EventKind.DEADLINE_MISS, (), "second late tick in a row: hovering until the loop catches up",
                                late, opts.dt_s)
            autopilot = self.mode == int(DroneMode.LANDED)
            command[autopilot] = 0.0
            command[autopilot & ~state.on_ground, 2] = -opts.handover_descent_mps
            self.fleet.send(t, command, control | autopilot)
            if self._command_reference:
                self._last_command = np.where(control[:, None], command, np.nan)
            self._history.add(t, command, est[:, 3])
            intents = np.where(control[:, None], lp_v[:, :3], vel[:, :3]) if opts.share_intent else None
            # every drone with a link shares, landed ones too: a silent landed drone would
            # otherwise become an obstacle whose margin grows without end
            self.bus.publish(np.asarray(state.link_ok, dtype=bool), est[:, :3], vel[:, :3], state.pose_stamp_s, intents)

            # localization transitions
            lost_now = self._was_fresh & ~fresh & control
            for i in np.flatnonzero(lost_now):
                self._event(t, EventKind.LOCALIZATION_LOST, (i,), f"{show.drone_names[i]}: localization lost, hovering")
            for i in np.flatnonzero(~self._was_fresh & fresh):
                self._event(t, EventKind.LOCALIZATION_REGAINED, (i,), f"{show.drone_names[i]}: localization back")
            self._was_fresh = fresh

            # judge on truth where the backend has it
            judge = np.where(np.isfinite(state.true_pose), state.true_pose, est)
            nearest, pair = self._safety(t, judge[:, :3])
            # the floor of the outer fence is not judged within 5 cm of the ground: a drone cannot
            # be below the ground, a pose a centimetre under it is localization noise
            near_ground = judge[:, 2] - stage.ground_z_m < GROUND_TOLERANCE_M
            fence_out = _outside_box(judge[:, :3], outer.min_m, outer.max_m, skip_floor=near_ground)
            airborne = ~state.on_ground
            fence_out[~airborne] = 0.0
            # the inner floor is released in the take-off/landing band, so it is not judged there
            band = judge[:, 2] - stage.ground_z_m < cfg.floor_release_height_m
            inner_out = _outside_box(judge[:, :3], inner.min_m, inner.max_m, skip_floor=band)
            inner_out[~airborne] = 0.0
            out_now = fence_out > 0
            for i in np.flatnonzero(out_now & ~self._outside):
                self._event(t, EventKind.FENCE_VIOLATION, (i,), f"{show.drone_names[i]} outside the geofence by {fence_out[i]:.2f} m",
                            fence_out[i], 0.0)
            if opts.land_outside_fence:
                for i in np.flatnonzero(out_now & _IN_SHOW[self.mode]):
                    if i not in self.operator.land:
                        self.operator.land.add(int(i))
                        self._event(t, EventKind.INFO, (i,), f"{show.drone_names[i]} outside the outer fence: landing it in place")
            self._outside = out_now
            tracking = np.linalg.norm(judge[:, :3] - self._nominal_pose[:, :3], axis=1)
            tracked = self.mode == int(DroneMode.SHOW)
            if self._taking_off is not None:  # the autopilot's own take-off is not the LP's tracking
                tracked = tracked & ~np.asarray(self._taking_off(), dtype=bool)
            self._summary.add(t, pair, tracking, tracked, fence_out, inner_out, status, solve_s, lost_now, late > opts.dt_s,
                              judge[:, 2] - stage.ground_z_m)

            rec = TickRecord(
                tick=k, t_s=t, true_pose=np.array(state.true_pose), true_velocity=np.array(state.true_velocity),
                est_pose=est, est_velocity=np.array(vel), pose_age_s=t - state.pose_stamp_s,
                localized=fresh, desired_pose=dpose, desired_velocity=dvel, command=command,
                lp_velocity=lp_v, status=status, active=active, objective=objective, max_slack=max_slack,
                n_constraints=n_rows, solve_time_s=solve_s, mode=self.mode.copy(), nearest_m=nearest,
                deadline_missed=bool(late > opts.dt_s), battery_frac=np.array(state.battery_frac, dtype=float),
            )
            if self._vehicle_status is not None:  # a real autopilot's own mode, armed flag, estimator
                rec.vehicle_mode, rec.armed, rec.estimator_ok = self._vehicle_status()
            self.last_state = state
            yield rec
            k += 1
            down = _DOWN[self.mode] & state.on_ground
            settled = np.all(down | _AUTOPILOT_OWNS[self.mode])
            if (t >= end or self.end_when_settled) and (settled or t >= deadline):
                break
        landed = int(np.sum(state.on_ground))
        self.summary = self._summary.finish(time.perf_counter() - wall0, landed, len(self.events))
        self.summary.tracking_limit_m = stage.tracking_limit_m
        self.summary.max_late_tick_share = stage.max_late_tick_share

    def _peer_fault_events(self, t_s: float, faults) -> None:
        """A peer whose shared data is not finite is a localization fault of that peer: one event
        when it starts (not every tick), again after it cleared."""
        now: set[int] = set()
        if faults is not None and faults.n:
            for pid, reason in zip(faults.ids.tolist(), faults.reasons):
                pid = int(pid)
                now.add(pid)
                if pid not in self._peer_faulted and 0 <= pid < self.show.n_drones:
                    self._event(t_s, EventKind.LOCALIZATION_LOST, (pid,),
                                f"{self.show.drone_names[pid]}: {reason}")
        self._peer_faulted = now

    def _autopilots(self, t_s: float) -> None:
        """A real fleet's news: its autopilots' events, and vehicles released from showctl (they
        left the guided mode): marked RELEASED, no longer commanded, still the others' peers."""
        if self._poll_events is not None:
            for i, message in self._poll_events():
                self._event(t_s, EventKind.INFO, (int(i),), message)
        if self._released is None:
            return
        gone = np.asarray(self._released(), dtype=bool) & (self.mode != int(DroneMode.RELEASED))
        for i in np.flatnonzero(gone & (self.mode != int(DroneMode.STOPPED))):
            was = DroneMode(int(self.mode[i])).name
            self.mode[i] = int(DroneMode.RELEASED)
            self._event(t_s, EventKind.LINK_LOST, (i,), f"{self.show.drone_names[i]}: released from the show "
                        f"while {was}: its autopilot flies it (the others keep clear of it)")

    def _links(self, t_s: float, state, est: np.ndarray) -> None:
        """Link-loss events; a drone down longer than ``link_lost_after_s`` is marked LOST, and
        held in place when its link comes back."""
        ok = np.asarray(state.link_ok, dtype=bool)
        names = self.show.drone_names
        for i in np.flatnonzero(self._link_was_ok & ~ok):
            self._link_down_since[i] = t_s
            self._event(t_s, EventKind.LINK_LOST, (i,), f"{names[i]}: link lost (the others keep clear of its last position)")
        for i in np.flatnonzero(~self._link_was_ok & ok):
            self._link_down_since[i] = np.nan
            self._event(t_s, EventKind.LINK_REGAINED, (i,), f"{names[i]}: link back")
            if self.mode[i] == int(DroneMode.LOST):
                self.mode[i] = int(DroneMode.HOLD)
                self._hold_pose[i] = est[i]
                self._event(t_s, EventKind.OPERATOR, (i,), f"hold {names[i]} (link back after loss)")
        self._link_was_ok = ok.copy()
        limit = self.options.link_lost_after_s
        if limit is not None:
            flying = _CONTROLLED[self.mode]
            lost = flying & ~ok & (t_s - self._link_down_since >= limit)
            for i in np.flatnonzero(lost):
                self.mode[i] = int(DroneMode.LOST)
                self._event(t_s, EventKind.LINK_LOST, (i,), f"{names[i]}: no link for {limit:.1f} s, declared lost "
                            "(its own failsafe acts)")

    def run(self, on_tick: Callable[[TickRecord], None] | None = None, keep_records: bool = False) -> tuple[RunSummary, list[TickRecord]]:
        """Run to the end. Returns the summary and, with ``keep_records``, every record."""
        kept: list[TickRecord] = []
        for rec in self.ticks():
            if on_tick is not None:
                on_tick(rec)
            if keep_records:
                kept.append(rec)
        assert self.summary is not None
        return self.summary, kept


def _cut_motors(fleet: Fleet, t_s: float, drones: list[int]) -> None:
    """Emergency stop through whatever the backend offers: MAVLink force-disarm, or the
    simulator's motors-off."""
    stop = getattr(fleet, "emergency_stop", None)
    if callable(stop):
        stop(drones)
        return
    responding = getattr(fleet, "stop_responding", None)
    if callable(responding):
        for i in drones:
            responding(int(i), t_s, "motors_off", link_lost=False)


def _outside_box(p: np.ndarray, lo, hi, skip_floor: np.ndarray) -> np.ndarray:
    """(N,) distance outside the box (0 inside), the floor face left out where ``skip_floor``."""
    faces = np.concatenate([p - np.asarray(lo), np.asarray(hi) - p], axis=1)  # (N, 6)
    faces[skip_floor, 2] = np.inf
    return np.maximum(0.0, -faces.min(axis=1))
