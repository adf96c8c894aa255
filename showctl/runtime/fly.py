"""The performance: a show flown in real time, with the operator's hands on it.

:class:`FlySession` wraps the :class:`~showctl.runtime.runner.ShowRunner` for ``showctl fly`` (and
for each ``showctl agent``): a real-time show clock, the flight log written off the loop
(``FlightLogWriter(background=True)``), operator actions taken from any thread through a queue and
applied at the next tick (so hold and land reach every drone within one tick), and the rule that
the loop **never ends with a drone in the air**: after the show (plus ``settle_timeout_s``) every
drone still flying is landed in place, ``quit`` lands everyone first, and the loop ends only when
every drone is on the ground (landed or stopped) or declared lost (no link: its own failsafe acts).

The loop hands its latest tick to :class:`LiveTelemetry` (one reference assignment); the dashboard
renders from there in its own thread and never blocks the loop.

Pure core: no printing, no terminal; time comes from the injected clock.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from showctl.compiled import CompiledShow
from showctl.control import LPController
from showctl.fleet.base import Fleet, FleetState
from showctl.records import DroneMode, Event, EventKind, TickRecord
from showctl.runtime.clock import RealTimeClock
from showctl.runtime.runner import _CONTROLLED, OperatorCommands, RunOptions, ShowRunner
from showctl.runtime.summary import RunSummary
from showctl.runtime.verdict import FlightVerdict, flight_verdict

ActionKind = Literal["hold", "resume", "land", "stop", "quit"]
_FLYING = (int(DroneMode.SHOW), int(DroneMode.HOLD), int(DroneMode.LANDING))


@dataclass(frozen=True)
class OperatorAction:
    """One operator action.

    Attributes:
        kind: hold (hover in place), resume (rejoin the trajectory at a bounded speed), land (in
            place, through the controllers), stop (cut the motors — confirmed by the caller),
            quit (land everyone, then end).
        drones: indices of the drones it applies to; None = all.
    """

    kind: ActionKind
    drones: tuple[int, ...] | None = None

    def to_json_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "drones": None if self.drones is None else list(self.drones)}

    @staticmethod
    def from_json_dict(d: dict[str, Any]) -> OperatorAction:
        kind = d.get("kind")
        if kind not in ("hold", "resume", "land", "stop", "quit"):
            raise ValueError(f"unknown operator action {kind!r}")
        drones = d.get("drones")
        return OperatorAction(kind, None if drones is None else tuple(int(i) for i in drones))


def apply_action(op: OperatorCommands, action: OperatorAction) -> None:
    """Add ``action`` to the runner's pending operator commands (applied at the next tick)."""
    every = action.drones is None
    ids = set() if every else set(action.drones)  # type: ignore[arg-type]
    if action.kind == "hold":
        op.hold_all |= every
        op.hold |= ids
    elif action.kind == "resume":
        op.resume_all |= every
        op.resume |= ids
    elif action.kind in ("land", "quit"):
        op.land_all |= every or action.kind == "quit"
        op.land |= ids
    elif action.kind == "stop":
        op.stop_all |= every
        op.stop |= ids


@dataclass
class FlyOptions:
    """How ``fly`` runs the loop.

    Attributes:
        rate_hz: control rate (the paper's 40 Hz).
        settle_timeout_s: show time after the show's end before every drone still in the air is
            landed in place.
        link_lost_after_s: a drone without link this long is declared LOST.
        rejoin_speed_mps: the speed bound of ``resume``.
        land_outside_fence: land a drone found outside the outer fence.
        deadline_hover: a second late tick in a row sends the braking (hover) command.
    """

    rate_hz: float = 40.0
    settle_timeout_s: float = 20.0
    link_lost_after_s: float = 1.0
    rejoin_speed_mps: float = 0.5
    land_outside_fence: bool = True
    deadline_hover: bool = True
    landing_stuck_s: float = 5.0
    """A landing drone that has not come 5 cm lower in this long (hemmed in by its peers'
    constraints, e.g. a lost peer's growing margin) is handed to its autopilot's land-in-place."""
    disarm_timeout_s: float = 15.0
    """A real fleet: after the loop, how long to wait for every vehicle showctl armed to say disarmed."""
    background_physics: bool = True
    """Virtual drones (the simulator fleet) integrate their physics in their own thread while the
    loop sleeps until the next tick, as real drones fly on their own; the results are the same
    (every fleet call waits for it), and the tick's work is then the runner's alone."""

    def run_options(self) -> RunOptions:
        return RunOptions(dt_s=1.0 / self.rate_hz, settle_s=math.inf, rejoin_speed_mps=self.rejoin_speed_mps,
                          land_outside_fence=self.land_outside_fence, deadline_hover=self.deadline_hover,
                          link_lost_after_s=self.link_lost_after_s, skip_late_ticks=True)


def show_clock(start_in_s: float = 0.0, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic,
               sleep: Callable[[float], None] = time.sleep, start_wall_s: float | None = None) -> RealTimeClock:
    """A real-time show clock: show time 0 at ``wall() + start_in_s`` (or at ``start_wall_s``).

    ``speedup`` > 1 runs the show clock faster than real time (tests only): show time
    t happens at wall time ``start + t / speedup``.
    """
    if not (speedup > 0 and math.isfinite(speedup)):
        from showctl.errors import ConfigError

        raise ConfigError(f"speedup must be positive, got {speedup}")
    w0 = wall() + start_in_s if start_wall_s is None else start_wall_s
    return RealTimeClock(start_wall_s=w0 * speedup, monotonic=lambda: wall() * speedup,
                         sleep=lambda d: sleep(d / speedup))


class TimedClock:
    """Wraps a show clock and measures each tick's work: wall time from the return of one
    ``wait_until`` to the next call (the loop's own cost, sleeping excluded).

    Attributes:
        work_s: per-tick work durations (s), appended by the loop thread.
        on_idle: called with the next tick's time when the loop goes to sleep (virtual drones
            integrate their physics then, in their own thread).
    """

    def __init__(self, clock, perf: Callable[[], float] = time.perf_counter,
                 on_idle: Callable[[float], None] | None = None) -> None:
        self.clock = clock
        self.realtime = getattr(clock, "realtime", True)
        self._perf = perf
        self._back: float | None = None
        self.work_s: list[float] = []
        self.on_idle = on_idle

    def now_s(self) -> float:
        return self.clock.now_s()

    def wait_until(self, t_s: float) -> float:
        if self._back is not None:
            self.work_s.append(self._perf() - self._back)
        if self.on_idle is not None:
            self.on_idle(t_s)
        late = self.clock.wait_until(t_s)
        self._back = self._perf()
        return late

    def percentile_ms(self, q: float) -> float:
        return float(np.percentile(self.work_s, q) * 1e3) if self.work_s else math.nan


@dataclass
class LiveView:
    """What the dashboard draws: the latest tick and what came with it (read-only for readers)."""

    show: CompiledShow
    record: TickRecord | None = None
    state: FleetState | None = None
    events: list[Event] = field(default_factory=list)
    phase: str = "preflight"
    prompt: str = ""
    links: np.ndarray | None = None
    """(N,) bool link state where the state has none (distributed conductor)."""
    battery: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class LiveTelemetry:
    """The hand-over point between the loop (writer) and the dashboard (reader).

    The loop calls :meth:`publish` (a few reference assignments, never blocking); the renderer
    calls :meth:`view`. Events are an append-only list shared by reference.
    """

    def __init__(self, show: CompiledShow) -> None:
        self._view = LiveView(show)

    def publish(self, record: TickRecord | None = None, state: FleetState | None = None,
                events: list[Event] | None = None, **kw: Any) -> None:
        v = self._view
        nv = LiveView(v.show, record if record is not None else v.record, state if state is not None else v.state,
                      events if events is not None else v.events, kw.get("phase", v.phase), kw.get("prompt", v.prompt),
                      kw.get("links", v.links), kw.get("battery", v.battery), kw.get("extra", v.extra))
        self._view = nv

    def view(self) -> LiveView:
        return self._view


@dataclass
class FlyResult:
    """How the performance ended.

    Attributes:
        summary: the run summary.
        events: every event.
        landed: names of the drones on the ground at the end.
        lost: names of the drones declared lost (state unknown: their own failsafe acts).
        log_path: the flight log, None when none was written.
        quit: the operator ended the show early.
    """

    summary: RunSummary
    events: list[Event]
    landed: list[str]
    lost: list[str]
    log_path: Path | None
    quit: bool = False
    tick_p50_ms: float = math.nan
    tick_p99_ms: float = math.nan
    """Work per tick of the control loop (sleep excluded), wall ms."""
    tick_max_ms: float = math.nan
    released: list[str] = field(default_factory=list)
    """Drones released to their autopilots (they left the guided mode mid-show)."""
    left_armed: list[str] = field(default_factory=list)
    """Vehicles showctl armed that still said armed at the end."""
    stopped: list[str] = field(default_factory=list)
    log_health: Any = None
    """The flight log writer's :class:`~showctl.flightlog.writer.LogHealth` at the end (None
    without a log): an incomplete log fails the run (:attr:`ok`) beside a flown show."""
    end_s: float = math.nan
    """Show time of the last tick."""

    @property
    def log_ok(self) -> bool:
        return self.log_health is None or bool(self.log_health.ok)

    @property
    def verdict(self) -> FlightVerdict:
        """Flown, or not with every reason (:mod:`showctl.runtime.verdict`)."""
        return flight_verdict(self.summary, self.landed, self.lost, self.released, self.left_armed, self.stopped)

    @property
    def ok(self) -> bool:
        """The show was flown (all took off, tracked within the bound, held the hard limits,
        landed and disarmed; none lost or released) and its flight log is complete."""
        return self.verdict.flown and self.log_ok


class FlySession:
    """One performance on one fleet.

    Args:
        show: the compiled show.
        fleet: the drones, in show order.
        controller: the LP controller.
        clock: the real-time show clock (:func:`show_clock`).
        options: loop options.
        writer: a FlightLogWriter (background=True recommended), closed by :meth:`run`.
        bus: state-sharing bus for the runner (None = in-process).
        key_source: object with ``poll(t_s) -> list[str]`` (terminal or scripted keys).
        keys: a key interpreter with ``feed(ch) -> list[OperatorAction]`` and ``prompt``.
        on_tick: called after each tick with (record, session) (agents publish telemetry here).
    """

    def __init__(self, show: CompiledShow, fleet: Fleet, controller: LPController, clock,
                 options: FlyOptions | None = None, writer=None, bus=None, key_source=None, keys=None,
                 on_tick: Callable[[TickRecord, FlySession], None] | None = None) -> None:
        self.show = show
        self.fleet = fleet
        self.options = options or FlyOptions()
        idle = getattr(fleet, "advance_in_background", None) if self.options.background_physics else None
        self.clock = TimedClock(clock, on_idle=idle)
        self.runner = ShowRunner(show, fleet, controller, self.options.run_options(), self.clock, bus=bus)
        self.writer = writer
        self.key_source = key_source
        self.keys = keys
        self.on_tick = on_tick
        self.actions: queue.SimpleQueue[OperatorAction] = queue.SimpleQueue()
        self.telemetry = LiveTelemetry(show)
        self.telemetry.publish(events=self.runner.events, phase="ready")
        self.quitting = False
        self._auto_landed = False
        self._n_logged = 0
        n = show.n_drones
        self._land_best_z = np.full(n, np.inf)
        self._land_since = np.full(n, np.nan)
        self._next_log_check_s = -math.inf
        self._log_alarmed = False
        self._dead_writer = None

    # --- any thread -----------------------------------------------------------------------------
    def submit(self, action: OperatorAction) -> None:
        """Queue an action for the next tick (thread-safe; signal handlers may call it)."""
        self.actions.put(action)

    # --- the loop ---------------------------------------------------------------------------------
    def _event(self, t_s: float, kind: EventKind, message: str, drones=()) -> None:
        self.runner._event(t_s, kind, drones, message)

    def _log(self, rec: TickRecord | None) -> None:
        if self.writer is None:
            return
        try:
            for ev in self.runner.events[self._n_logged:]:
                self.writer.write_event(ev)
            self._n_logged = len(self.runner.events)
            if rec is not None:
                self.writer.write_tick(rec)
        except Exception as exc:  # the log must never stop the show
            w, self.writer = self.writer, None
            self._dead_writer = w
            msg = f"flight log stopped: {exc}"
            self._event(rec.t_s if rec is not None else math.nan, EventKind.INFO, msg)
            self.telemetry.publish(extra={**self.telemetry.view().extra, "log_alarm": msg})
            try:
                w.close()
            except Exception:
                pass
            return
        if rec is not None and rec.t_s >= self._next_log_check_s:
            self._next_log_check_s = rec.t_s + 1.0
            self._check_log(rec.t_s)

    def _check_log(self, t_s: float) -> None:
        """Once a second of show time: a writer that lost records or hit a write error is an event
        and a dashboard alarm (once), never an exception in the loop."""
        health = getattr(self.writer, "health", None)
        if not callable(health) or self._log_alarmed:
            return
        h = health()
        if h.ok:
            return
        self._log_alarmed = True
        msg = h.describe()
        self._event(t_s, EventKind.INFO, f"flight log: {msg}")
        self.telemetry.publish(extra={**self.telemetry.view().extra, "log_alarm": msg})

    def _take_actions(self, t_s: float) -> None:
        if self.key_source is not None and self.keys is not None:
            for ch in self.key_source.poll(t_s):
                for a in self.keys.feed(ch):
                    self.submit(a)
            self.telemetry.publish(prompt=self.keys.prompt)
        while True:
            try:
                a = self.actions.get_nowait()
            except queue.Empty:
                break
            if a.kind == "quit" and not self.quitting:
                self.quitting = True
                self.runner.end_when_settled = True
                self._event(t_s, EventKind.OPERATOR, "quit: landing everyone, the show ends when all are down")
            apply_action(self.runner.operator, a)

    def _landing_watchdog(self, rec: TickRecord) -> None:
        mode = self.runner.mode
        landing = mode == int(DroneMode.LANDING)
        z = rec.est_pose[:, 2]
        lower = landing & (z < self._land_best_z - 0.05)
        start = landing & ~np.isfinite(self._land_since)
        self._land_best_z[lower | start] = z[lower | start]
        self._land_since[lower | start] = rec.t_s
        self._land_since[~landing] = np.nan
        self._land_best_z[~landing] = np.inf
        stuck = landing & (rec.t_s - self._land_since > self.options.landing_stuck_s)
        for i in np.flatnonzero(stuck):
            mode[i] = int(DroneMode.LANDED)  # the runner sends the autopilot's steady descent
            self._event(rec.t_s, EventKind.INFO, f"{self.show.drone_names[i]}: landing blocked for "
                        f"{self.options.landing_stuck_s:.0f} s, handed to the autopilot to land in place", (i,))

    def run(self) -> FlyResult:
        """Fly to the end (see the module docstring for when that is)."""
        runner = self.runner
        show = self.show
        end = show.end_s
        self.telemetry.publish(phase="show")
        try:
            for rec in runner.ticks():
                self._log(rec)
                self.telemetry.publish(rec, runner.last_state,
                                       phase="landing" if self.quitting or self._auto_landed else "show")
                if self.on_tick is not None:
                    self.on_tick(rec, self)
                self._take_actions(rec.t_s)
                self._landing_watchdog(rec)
                if (not self._auto_landed and rec.t_s >= end + self.options.settle_timeout_s
                        and _CONTROLLED[runner.mode].any()):
                    self._auto_landed = True
                    self._event(rec.t_s, EventKind.INFO, "the show is over: landing every drone still in the air")
                    runner.operator.land_all = True
        except BaseException:
            _emergency_land(self.fleet)
            raise
        finally:
            self._log(None)
            writer = self.writer if self.writer is not None else self._dead_writer
            if self.writer is not None:
                self.writer.close()
            self.telemetry.publish(phase="done")
        health = getattr(writer, "health", None)
        log_health = health() if callable(health) else None
        assert runner.summary is not None
        names = show.drone_names
        state = runner.last_state
        on_ground = np.asarray(state.on_ground) if state is not None else np.zeros(show.n_drones, bool)
        lost = [names[i] for i in np.flatnonzero(runner.mode == int(DroneMode.LOST))]
        released = [names[i] for i in np.flatnonzero(runner.mode == int(DroneMode.RELEASED))]
        stopped = [names[i] for i in np.flatnonzero(runner.mode == int(DroneMode.STOPPED))]
        # a lost or released drone's landing is its autopilot's, not the show's
        mine = (runner.mode != int(DroneMode.LOST)) & (runner.mode != int(DroneMode.RELEASED))
        landed = [names[i] for i in np.flatnonzero(on_ground & mine)]
        left_armed: list[str] = []
        wait_disarmed = getattr(self.fleet, "wait_disarmed", None)
        if callable(wait_disarmed):  # "landed" means disarmed for a real vehicle
            left_armed = list(wait_disarmed(self.options.disarm_timeout_s))
            landed = [n for n in landed if n not in left_armed]
        log_path = getattr(writer, "path", None)
        return FlyResult(runner.summary, runner.events, landed, lost, log_path, self.quitting,
                         self.clock.percentile_ms(50), self.clock.percentile_ms(99), self.clock.percentile_ms(100),
                         released, left_armed, stopped, log_health, float(runner.summary.duration_s))


def _emergency_land(fleet: Fleet) -> None:
    """The loop died: hand every drone to its autopilot's land-in-place where the backend can."""
    land = getattr(fleet, "land", None)
    if callable(land):
        try:
            land()
        except Exception:
            pass


def virtual_fleet(show: CompiledShow, faults: str = "lab", seed: int = 0, drones: list[int] | None = None,
                  physics_rate_hz: float = 400.0):
    """The built-in simulator as the fleet: drones at the show's homes (all, or ``drones``)."""
    from showctl.fleet.sim import SimFleet

    idx = list(range(show.n_drones)) if drones is None else list(drones)
    yaw0 = show.trajectories.evaluate(show.start_s, 0)[idx, 3]
    return SimFleet(show.homes_m[idx], show.profile, faults, seed=seed, physics_rate_hz=physics_rate_hz,
                    names=tuple(show.drone_names[i] for i in idx), initial_yaw_rad=yaw0,
                    ground_z_m=show.stage.ground_z_m)


def sub_show(show: CompiledShow, drone: int) -> CompiledShow:
    """The show as one drone sees it: its own trajectory and home (for ``showctl agent``)."""
    from dataclasses import replace

    from showctl.trajectory import TrajectorySet

    return replace(show, drone_names=(show.drone_names[drone],),
                   trajectories=TrajectorySet([show.trajectories.trajectories[drone]]),
                   homes_m=np.asarray(show.homes_m)[drone:drone + 1].copy())
