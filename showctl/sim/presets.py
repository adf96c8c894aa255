"""Sensor-and-fault profiles and their named presets: ideal, lab, paper, stage, harsh.

A :class:`SensorProfile` is everything about a simulated flight that is not the show or the
controller: the localization pose and velocity estimate (rate, noise, latency), the command latency,
how far the airframes are off the platform profile, dropouts, wind and stopped drones. The numbers of
every preset are tabled in ``docs/sensor-presets.md`` (a test checks the table against this module).

``lab`` and ``paper`` are fixed by issue 4 so that later work cannot grade itself:

- ``lab``: poses 100 Hz, σ 1 cm, 20 ms late; velocity 100 Hz, σ 2 cm/s, 20 ms late; commands 20 ms
  late; truth 10 % off the profile; no dropouts;
- ``paper``: the paper's Bebop system — camera poses 24 Hz, σ 2 cm, 40 ms late; the Bebop's velocity
  estimate 5 Hz, σ 5 cm/s, 200 ms late; commands 50 ms late.

Presets are overridden field by field (nested dicts, e.g. from YAML) with
:meth:`SensorProfile.with_overrides`; scheduled faults are added with :meth:`SensorProfile.with_dropout`,
:meth:`SensorProfile.with_stop` and :meth:`SensorProfile.with_gust`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from showctl.errors import ConfigError
from showctl.yamlfile import read_yaml_mapping
from showctl.sim.faults import GustModel, RandomDropouts, ScheduledDropout, ScheduledGust, StopFault
from showctl.sim.sensors import PoseSensor, VelocitySensor
from showctl.sim.truth import ModelMismatch


class SensorProfile(BaseModel):
    """Sensors, latencies, model mismatch and faults of one simulated flight."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "custom"
    """Preset name (or ``custom``)."""
    pose: PoseSensor = PoseSensor()
    """Localization pose [x, y, z, ψ]."""
    velocity: VelocitySensor = VelocitySensor()
    """Velocity estimate [ẋ, ẏ, ż, ψ̇]."""
    command_latency_s: float | None = Field(default=None, ge=0.0)
    """Delay from sending a command to the airframe acting on it, s; None = the platform
    profile's ``command_latency_s``."""
    mismatch: ModelMismatch = ModelMismatch()
    """How far the simulated airframes are off the platform profile."""
    dropouts: tuple[ScheduledDropout, ...] = ()
    """Scheduled localization dropouts."""
    random_dropouts: RandomDropouts = RandomDropouts()
    """Random localization dropouts."""
    gusts: GustModel = GustModel()
    """Random gusts and steady wind."""
    scheduled_gusts: tuple[ScheduledGust, ...] = ()
    """Gusts at known times."""
    stops: tuple[StopFault, ...] = ()
    """Drones that stop responding."""

    # ------------------------------------------------------------------------------------------
    def with_overrides(self, overrides: dict[str, Any] | None) -> SensorProfile:
        """A copy with fields replaced; nested dicts merge field by field.

        ``{"pose": {"sigma_m": 0.05}, "mismatch": {"relative": 0.2}}`` changes two numbers and keeps
        the rest. Lists (dropouts, stops, scheduled_gusts) are replaced, not appended.

        Raises:
            ConfigError: unknown field or bad value.
        """
        if not overrides:
            return self
        data = _deep_merge(self.model_dump(), overrides)
        if "name" not in overrides and data.get("name") != "custom":
            data["name"] = f"{self.name}+overrides"
        try:
            return SensorProfile.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err["loc"])
            raise ConfigError(
                f"invalid sensor/fault override: {loc}: {err['msg']}",
                hint=f"top-level fields: {', '.join(SensorProfile.model_fields)}",
            ) from None

    def with_dropout(self, drone: int, start_s: float, end_s: float) -> SensorProfile:
        """A copy with one more scheduled localization dropout."""
        return self.model_copy(update={"dropouts": self.dropouts + (
            ScheduledDropout(drone=drone, start_s=start_s, end_s=end_s),)})

    def with_stop(
        self,
        drone: int,
        t_s: float,
        mode: Literal["hold_last", "hover", "motors_off"] = "hold_last",
        link_lost: bool = True,
    ) -> SensorProfile:
        """A copy with one more drone that stops responding."""
        return self.model_copy(update={"stops": self.stops + (
            StopFault(drone=drone, t_s=t_s, mode=mode, link_lost=link_lost),)})

    def with_gust(
        self,
        drone: int | None,
        start_s: float,
        accel_mps2: tuple[float, float],
        rise_s: float = 0.5,
        decay_s: float = 1.5,
    ) -> SensorProfile:
        """A copy with one more scheduled gust (drone None = all drones)."""
        return self.model_copy(update={"scheduled_gusts": self.scheduled_gusts + (
            ScheduledGust(drone=drone, start_s=start_s, accel_mps2=accel_mps2,
                          rise_s=rise_s, decay_s=decay_s),)})


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


PRESETS: dict[str, SensorProfile] = {
    "ideal": SensorProfile(
        name="ideal",
        pose=PoseSensor(rate_hz=None),
        velocity=VelocitySensor(rate_hz=None),
        command_latency_s=0.0,
    ),
    "lab": SensorProfile(
        name="lab",
        pose=PoseSensor(rate_hz=100.0, sigma_m=0.01, sigma_yaw_rad=0.01, latency_s=0.020),
        velocity=VelocitySensor(rate_hz=100.0, sigma_mps=0.02, sigma_yaw_rate_radps=0.02,
                                latency_s=0.020),
        command_latency_s=0.020,
        mismatch=ModelMismatch(relative=0.10),
    ),
    "paper": SensorProfile(
        name="paper",
        pose=PoseSensor(rate_hz=24.0, sigma_m=0.02, sigma_yaw_rad=0.02, latency_s=0.040),
        velocity=VelocitySensor(rate_hz=5.0, sigma_mps=0.05, sigma_yaw_rate_radps=0.05,
                                latency_s=0.200),
        command_latency_s=0.050,
        mismatch=ModelMismatch(relative=0.10),
    ),
    "stage": SensorProfile(
        name="stage",
        pose=PoseSensor(rate_hz=60.0, sigma_m=0.015, sigma_yaw_rad=0.015, latency_s=0.030,
                        latency_jitter_s=0.005),
        velocity=VelocitySensor(rate_hz=50.0, sigma_mps=0.03, sigma_yaw_rate_radps=0.03,
                                latency_s=0.040, latency_jitter_s=0.010),
        command_latency_s=0.040,
        mismatch=ModelMismatch(relative=0.15),
        random_dropouts=RandomDropouts(rate_per_min=0.5, mean_duration_s=0.5),
        gusts=GustModel(rate_per_min=1.0, peak_accel_mps2=0.3, rise_s=0.5, decay_s=1.5),
    ),
    "harsh": SensorProfile(
        name="harsh",
        pose=PoseSensor(rate_hz=30.0, sigma_m=0.03, sigma_yaw_rad=0.035, latency_s=0.060,
                        latency_jitter_s=0.020),
        velocity=VelocitySensor(rate_hz=10.0, sigma_mps=0.08, sigma_yaw_rate_radps=0.08,
                                latency_s=0.150, latency_jitter_s=0.030),
        command_latency_s=0.100,
        mismatch=ModelMismatch(relative=0.20),
        random_dropouts=RandomDropouts(rate_per_min=2.0, mean_duration_s=1.0),
        gusts=GustModel(rate_per_min=3.0, peak_accel_mps2=0.8, rise_s=0.3, decay_s=2.0,
                        steady_accel_mps2=(0.1, 0.0)),
    ),
}
"""The named presets (module-level constants, frozen)."""


def load_sensor_profile(
    name_or_path: str | Path | SensorProfile = "ideal", overrides: dict[str, Any] | None = None
) -> SensorProfile:
    """A preset by name, a profile from a YAML file (``base: <preset>`` plus fields), or a
    :class:`SensorProfile` as is — with optional field-by-field overrides.

    Raises:
        ConfigError: unknown name, unreadable file, or invalid fields.
    """
    if isinstance(name_or_path, SensorProfile):
        return name_or_path.with_overrides(overrides)
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key].with_overrides(overrides)
    path = Path(key)
    if path.suffix not in (".yaml", ".yml") or not path.exists():
        raise ConfigError(
            f"unknown sensor/fault preset {key!r}",
            hint=f"use one of {', '.join(PRESETS)} or a path to a .yaml file with `base: <preset>`",
        )
    data = read_yaml_mapping(path, "sensor profile")
    base_name = str(data.pop("base", "ideal"))
    base = PRESETS.get(base_name)
    if base is None:
        raise ConfigError(f"sensor profile {path}: unknown base {base_name!r}",
                          hint=f"one of {', '.join(PRESETS)}")
    data.setdefault("name", f"{base_name}+{path.stem}")
    return base.with_overrides({**data, **(overrides or {})})


_TABLE_ROWS: tuple[tuple[str, str], ...] = (
    ("pose.rate_hz", "localization pose rate, Hz (— = every physics step)"),
    ("pose.sigma_m", "pose noise σ per axis, m"),
    ("pose.sigma_yaw_rad", "pose yaw noise σ, rad"),
    ("pose.latency_s", "pose latency, s"),
    ("pose.latency_jitter_s", "pose latency jitter (uniform, added), s"),
    ("velocity.rate_hz", "velocity estimate rate, Hz (— = every physics step)"),
    ("velocity.sigma_mps", "velocity noise σ per axis, m/s"),
    ("velocity.sigma_yaw_rate_radps", "yaw-rate noise σ, rad/s"),
    ("velocity.latency_s", "velocity latency, s"),
    ("velocity.latency_jitter_s", "velocity latency jitter (uniform, added), s"),
    ("command_latency_s", "command latency, s (— = the platform profile's)"),
    ("mismatch.relative", "truth model off the profile (relative, per drone and parameter)"),
    ("mismatch.draw", "how the mismatch is drawn"),
    ("random_dropouts.rate_per_min", "random localization dropouts per drone per minute"),
    ("random_dropouts.mean_duration_s", "mean dropout duration (exponential), s"),
    ("gusts.rate_per_min", "random gusts per drone per minute"),
    ("gusts.peak_accel_mps2", "typical gust peak (each drawn ×U(0.5, 1.5)), m/s²"),
    ("gusts.rise_s", "gust rise time (linear), s"),
    ("gusts.decay_s", "gust decay time constant (exponential), s"),
    ("gusts.steady_accel_mps2", "steady wind [east, north], m/s²"),
    ("dropouts", "scheduled dropouts"),
    ("stops", "drones that stop responding"),
)


def _cell(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, tuple) and (not value or isinstance(value[0], BaseModel)):
        return str(len(value)) if value else "none"
    if isinstance(value, tuple):
        return "(" + ", ".join(_cell(v) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def presets_table_markdown(presets: dict[str, SensorProfile] | None = None) -> str:
    """The Markdown table of every preset's numbers (the one in ``docs/sensor-presets.md``)."""
    presets = PRESETS if presets is None else presets
    names = list(presets)
    lines = ["| field | meaning | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|---|" + "---|" * len(names)]
    for path, meaning in _TABLE_ROWS:
        cells = []
        for n in names:
            obj: Any = presets[n]
            for part in path.split("."):
                obj = getattr(obj, part)
            cells.append(_cell(obj))
        lines.append(f"| `{path}` | {meaning} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
