"""Platform profiles: what an airframe can fly and how the controller models it.

Frames (see ``docs/frames.md``): world ENU, body FLU. ``tilt_fwd`` > 0 accelerates along
+x_body and ``tilt_left`` > 0 along +y_body (roll = -tilt_left, FRD pitch = -tilt_fwd).

Every default names its source: the paper (ICUAS 2017, Section IV), Parrot's Bebop 2
documentation, or "chosen", in which case a test fixes the behaviour it was chosen for.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from showctl.errors import ConfigError
from showctl.yamlfile import read_yaml_mapping

Vec2 = tuple[float, float]
Vec4 = tuple[float, float, float, float]


class PlatformProfile(BaseModel):
    """Limits, gains and the simplified dynamic model of one airframe type.

    All angles in radians, speeds in m/s, accelerations in m/s², times in seconds.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "bebop2"
    """Profile name, as given in show files (``fleet.platform``)."""

    command_mode: Literal["attitude", "velocity"] = "attitude"
    """What the vehicle takes: ``attitude`` = u = [tilt_fwd, tilt_left, ż, ψ̇] (the paper's
    Bebop, eq. 15) or ``velocity`` = world velocity setpoints (PX4 offboard, ArduPilot GUIDED)."""

    # --- command limits (16) --------------------------------------------------------------
    max_tilt_rad: float = Field(default=math.radians(20.0), gt=0, lt=math.pi / 2)
    """Tilt limit for |tilt_fwd| and |tilt_left|. Bebop ARSDK PilotingSettings.MaxTilt allows
    5–35°; chosen 20° (terminal speed G·tan(tilt)/k ≈ 6 m/s > the 3.5 m/s the paper estimates;
    see tests/control/test_rows.py::test_tilt_bounds_are_box_in_body_frame)."""

    max_horizontal_speed_mps: float = Field(default=3.5, gt=0)
    """Horizontal speed the compiler plans within. Paper, Sec. IV-D: max velocity ≈ 3.5 m/s."""

    max_horizontal_accel_mps2: float = Field(default=2.5, gt=0)
    """Horizontal acceleration the compiler plans within. Chosen below G·tan(max_tilt) − k·v
    at full speed (3.57 − 2.0 ≈ 1.5 m/s² spare at 3.5 m/s needs planning margin; 2.5 at low speed);
    see tests/platform/test_profile.py::test_planning_accel_within_tilt_authority."""

    max_climb_speed_mps: float = Field(default=1.0, gt=0)
    """Vertical speed up. Bebop ARSDK SpeedSettings.MaxVerticalSpeed default 1 m/s."""

    max_descent_speed_mps: float = Field(default=0.8, gt=0)
    """Vertical speed down. Chosen below the climb speed (descending into one's own downwash)."""

    max_vertical_accel_mps2: float = Field(default=4.0, gt=0)
    """Thrust authority above/below hover, used by the simulator's thrust saturation. Chosen."""

    max_yaw_rate_radps: float = Field(default=math.radians(100.0), gt=0)
    """Yaw-rate limit. Bebop ARSDK SpeedSettings.MaxRotationSpeed default 100 °/s."""

    # --- simplified dynamic model (20) ------------------------------------------------------
    drag_per_s: Vec2 = (0.576335778073963, 0.584975281133000)
    """k in b_a_h = -k ∘ b_v_h + G ∘ tilt (body x, body y). Paper eq. 20 (printed as -C with C
    negative; the physical sign is used, see lp-controller.md)."""

    tilt_gain_mps2: Vec2 = (9.81, 9.81)
    """G in eq. 20 (body x ← tilt_fwd, body y ← tilt_left). Paper."""

    # --- responses the simulator uses -------------------------------------------------------
    attitude_lag_s: float = Field(default=0.15, gt=0)
    """First-order time constant from commanded to reached tilt. Chosen (typical small quad)."""

    vertical_lag_s: float = Field(default=0.3, gt=0)
    """First-order time constant of the vertical-speed loop. Chosen."""

    yaw_lag_s: float = Field(default=0.2, gt=0)
    """First-order time constant of the yaw-rate loop. Chosen."""

    command_latency_s: float = Field(default=0.05, ge=0)
    """Delay from sending a command to the airframe acting on it (Wi-Fi link). Chosen; the
    ``paper`` sensor preset uses this value."""

    battery_flight_time_s: float = Field(default=25 * 60.0, gt=0)
    """Flight time of one battery. Parrot Bebop 2 specification: about 25 minutes."""

    battery_reserve_s: float = Field(default=3 * 60.0, ge=0)
    """Flight time kept in reserve when validating a show's duration. Chosen."""

    # --- controller gains -----------------------------------------------------------------
    kp_position_per_s: float = Field(default=1.5, gt=0)
    """K_P of the PD velocity controller (eq. 3). The reference prototype's value."""

    kd_velocity: float = Field(default=0.2, ge=0)
    """K_D of the PD velocity controller (eq. 3), dimensionless. Chosen; see
    tests/sim/test_closed_loop.py::test_step_response."""

    ka_accel_per_s: float = Field(default=3.0, gt=0)
    """K_a of the acceleration controller (eq. 17). lp-controller.md: 3 (1.5 doubled overshoot)."""

    kp_push_per_s: float = Field(default=1.0, gt=0)
    """k_p of eq. 11, the push-away gain when d < d_safe. Chosen."""

    max_velocity_estimate: Vec4 = (3.5, 3.5, 3.5, 10 * math.pi / 9)
    """Estimated maximum velocity [ẋ ẏ ż ψ̇] (m/s, rad/s). Paper, Sec. IV-D."""

    gate_bound_M: Vec4 = (10.0, 10.0, 10.0, 10.0)
    """M of eq. 14, sufficiently larger than the maximum velocity. Paper, Sec. IV-D."""

    velocity_mode_max_accel_mps2: float = Field(default=2.5, gt=0)
    """For ``command_mode: velocity``: the bound ‖v − v_ref‖ ≤ a·Δt on the horizontal norm (the
    vertical change bounded on its own). Chosen."""

    @model_validator(mode="after")
    def _check_gains(self) -> PlatformProfile:
        for name in ("drag_per_s", "tilt_gain_mps2"):
            if any(not math.isfinite(x) or x <= 0 for x in getattr(self, name)):
                raise ValueError(f"{name} must be positive and finite")
        if any(x <= 0 for x in self.gate_bound_M):
            raise ValueError("gate_bound_M must be positive")
        return self

    # ----------------------------------------------------------------------------------------
    @property
    def max_tilt_accel_mps2(self) -> float:
        """Horizontal acceleration at full tilt from hover, G·tilt (the LP's small-angle model)."""
        return min(self.tilt_gain_mps2) * self.max_tilt_rad

    def with_overrides(self, overrides: dict[str, Any] | None) -> PlatformProfile:
        """A copy with fields replaced; unknown fields or bad values raise ConfigError."""
        if not overrides:
            return self
        data = self.model_dump()
        data.update(overrides)
        try:
            return PlatformProfile.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(
                f"invalid platform override: {_first_error(exc)}",
                hint=f"fields of a profile: {', '.join(sorted(PlatformProfile.model_fields))}",
            ) from None


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    return f"{loc}: {err['msg']}"


def _generic_velocity() -> PlatformProfile:
    return PlatformProfile(
        name="generic_velocity",
        command_mode="velocity",
        max_horizontal_speed_mps=3.0,
        max_horizontal_accel_mps2=2.0,
        max_climb_speed_mps=1.5,
        max_descent_speed_mps=1.0,
        velocity_mode_max_accel_mps2=2.5,
    )


def _sitl_copter() -> PlatformProfile:
    """ArduCopter SITL's quad (``--model +``) flown in GUIDED with velocity setpoints.

    Limits from its defaults (ArduCopter 4.7: WPNAV_SPEED_UP 250 cm/s, WPNAV_SPEED_DN 150 cm/s,
    WPNAV_ACCEL 250 cm/s², ANGLE_MAX 30°), planned within with room for its position controller:
    the show plans 3 m/s and 2 m/s² horizontally, 1.5 / 1.0 m/s vertically. The response fields
    (attitude lag 0.3 s, vertical lag 0.4 s, command latency 0.1 s for the UDP link and the 40 Hz
    tick) are chosen, not yet identified on SITL; flown with them on SITL, intro_5 tracked
    0.09–0.11 m RMS (docs/mavlink.md)."""
    return PlatformProfile(
        name="sitl-copter",
        command_mode="velocity",
        max_tilt_rad=math.radians(30.0),
        max_horizontal_speed_mps=3.0,
        max_horizontal_accel_mps2=2.0,
        max_climb_speed_mps=1.5,
        max_descent_speed_mps=1.0,
        max_yaw_rate_radps=math.radians(90.0),
        attitude_lag_s=0.3,
        vertical_lag_s=0.4,
        command_latency_s=0.1,
        velocity_mode_max_accel_mps2=2.5,
        battery_flight_time_s=20 * 60.0,
    )


PROFILES: dict[str, PlatformProfile] = {
    "bebop2": PlatformProfile(),
    "generic_velocity": _generic_velocity(),
    "sitl-copter": _sitl_copter(),
}
"""Built-in profiles by name."""


def load_profile(
    name_or_path: str | Path = "bebop2", overrides: dict[str, Any] | None = None
) -> PlatformProfile:
    """A built-in profile by name, or one read from a YAML file, with optional overrides.

    A YAML file holds profile fields; ``base: <name>`` starts from a built-in profile.

    Raises:
        ConfigError: unknown name, unreadable file, or invalid fields.
    """
    key = str(name_or_path)
    if key in PROFILES:
        return PROFILES[key].with_overrides(overrides)
    path = Path(key)
    if path.suffix not in (".yaml", ".yml") or not path.exists():
        raise ConfigError(
            f"unknown platform profile {key!r}",
            hint=f"use one of {', '.join(sorted(PROFILES))} or a path to a profile .yaml file",
        )
    data = read_yaml_mapping(path, "platform profile")
    base = PROFILES.get(str(data.pop("base", "bebop2")))
    if base is None:
        raise ConfigError(f"profile {path}: unknown base", hint=f"one of {sorted(PROFILES)}")
    return base.with_overrides({**data, **(overrides or {})})
