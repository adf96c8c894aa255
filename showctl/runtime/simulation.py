"""One simulated run of a show: fleet, controllers, loop, optional log — the core of `simulate`,
`validate --rehearse`, the experiments and the benchmarks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from showctl.compiled import CompiledShow
from showctl.control import ControllerConfig, LPController
from showctl.records import Event, TickRecord
from showctl.runtime.runner import RunOptions, ShowRunner
from showctl.runtime.summary import RunSummary


@dataclass
class SimulationConfig:
    """What to rehearse and how.

    Attributes:
        faults: sensor/fault preset name (ideal, lab, paper, stage, harsh) or a YAML path.
        seed: seed of every random draw (the same seed reproduces the run).
        safety_model / a_max_mps2 / d_safe_m / feedforward: controller overrides (None = the show's).
        profile_overrides: platform profile fields to replace.
        backend: LP backend name.
        physics_rate_hz: simulator rate.
        log_path: write a flight log (MCAP) here.
        end_s: stop early.
        sensor_overrides: fields of the sensor profile to replace.
        controller_overrides: any other ControllerConfig fields.
    """

    faults: str = "lab"
    seed: int = 0
    safety_model: Literal["velocity", "position"] | None = None
    a_max_mps2: tuple[float, float, float] | None = None
    d_safe_m: float | None = None
    feedforward: bool | None = None
    profile_overrides: dict[str, Any] = field(default_factory=dict)
    backend: str = "vertex"
    physics_rate_hz: float = 400.0
    log_path: Path | None = None
    end_s: float | None = None
    sensor_overrides: dict[str, Any] = field(default_factory=dict)
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    predict_velocity: bool = True

    def controller_config(self, show: CompiledShow) -> ControllerConfig:
        profile = show.profile.with_overrides(self.profile_overrides)
        over: dict[str, Any] = dict(self.controller_overrides)
        if self.safety_model is not None:
            over["safety_model"] = self.safety_model
        if self.a_max_mps2 is not None:
            over["a_max_mps2"] = tuple(self.a_max_mps2)
        if self.d_safe_m is not None:
            over["d_safe_m"] = self.d_safe_m
        if self.feedforward is not None:
            over["feedforward"] = self.feedforward
        return ControllerConfig.from_stage(show.stage, profile, **over)

    def as_dict(self) -> dict[str, Any]:
        return {
            "faults": self.faults, "seed": self.seed, "safety_model": self.safety_model,
            "a_max_mps2": self.a_max_mps2, "d_safe_m": self.d_safe_m, "feedforward": self.feedforward,
            "profile_overrides": self.profile_overrides, "backend": self.backend,
            "physics_rate_hz": self.physics_rate_hz, "end_s": self.end_s,
            "sensor_overrides": self.sensor_overrides, "controller_overrides": self.controller_overrides,
            "predict_velocity": self.predict_velocity,
        }


@dataclass
class SimulationResult:
    summary: RunSummary
    events: list[Event]
    config: ControllerConfig
    records: list[TickRecord]
    log_path: Path | None


def simulate_show(
    show: CompiledShow, sim: SimulationConfig, on_tick: Callable[[TickRecord], None] | None = None,
    keep_records: bool = False,
) -> SimulationResult:
    """Rehearse ``show`` on simulated drones with one LP controller per drone."""
    from showctl.fleet.sim import SimFleet
    from showctl.sim.presets import load_sensor_profile

    cfg = sim.controller_config(show)
    sensors = load_sensor_profile(sim.faults, sim.sensor_overrides or None)
    yaw0 = show.trajectories.evaluate(show.start_s, 0)[:, 3]
    fleet = SimFleet(show.homes_m, cfg.profile, sensors, seed=sim.seed, physics_rate_hz=sim.physics_rate_hz,
                     names=show.drone_names, initial_yaw_rad=yaw0, ground_z_m=show.stage.ground_z_m)
    runner = ShowRunner(show, fleet, LPController(cfg, sim.backend), RunOptions(dt_s=cfg.dt_s, end_s=sim.end_s, predict_velocity=sim.predict_velocity))
    writer = None
    if sim.log_path is not None:
        from showctl.flightlog.writer import FlightLogWriter

        writer = FlightLogWriter(sim.log_path, show, {"kind": "simulate", **sim.as_dict(),
                                                     "controller": cfg.model_dump(mode="json")})
    kept: list[TickRecord] = []
    n_events = 0
    try:
        for rec in runner.ticks():
            if writer is not None:
                for ev in runner.events[n_events:]:
                    writer.write_event(ev)
                n_events = len(runner.events)
                writer.write_tick(rec)
            if on_tick is not None:
                on_tick(rec)
            if keep_records:
                kept.append(rec)
        if writer is not None:
            for ev in runner.events[n_events:]:
                writer.write_event(ev)
    finally:
        if writer is not None:
            writer.close()
        fleet.close()
    assert runner.summary is not None
    return SimulationResult(runner.summary, runner.events, cfg, kept, sim.log_path)
