"""Controller configuration: what one drone's LP is built from, besides its inputs."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from showctl.platform import PlatformProfile
from showctl.stage import Geofence, Stage

Vec3 = tuple[float, float, float]


PAPER_LP: dict[str, Any] = dict(peer_model="static", sidestep_gain=0.0, avoidance_sidestep_gain=0.0, avoidance="none",
                                slide=False, lag_in_bound=False, cap_target_speed=False)
"""The paper's LP as ControllerConfig overrides: only positions shared, none of showctl's additions
(sidestep, avoidance rows, slide, lag distance, target cap). Feed-forward is set separately."""


class ControllerConfig(BaseModel):
    """Parameters of the per-drone LP (lp-controller.md).

    The same configuration serves every drone of a show; each drone's LP depends only on its own
    inputs and what the others shared.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    profile: PlatformProfile = Field(default_factory=PlatformProfile)
    """Limits, gains and dynamic model (eq. 3, 11, 14, 16–20)."""
    safety_model: Literal["velocity", "position"] = "velocity"
    """Safe distance and geofence at position level (7–9) or velocity level (10–13)."""
    d_safe_m: float = Field(default=1.1, gt=0)
    """The controller's safe distance (min separation + inflation)."""
    a_max_mps2: Vec3 = (0.2, 0.2, 0.2)
    """a_max of eq. 10."""
    omega: float = Field(default=1000.0, gt=0)
    """Weight ω of the slacks in the objective (eq. 9, 13)."""
    localization_timeout_s: float = Field(default=0.2, gt=0)
    """c = 0 in eq. 14 when the pose is older than this."""
    dt_s: float = Field(default=1.0 / 40.0, gt=0)
    """Control period Δt (the paper runs at 40 Hz)."""
    feedforward: bool = True
    """v_pid = v_d + K_P e + K_D ė (showctl's default) instead of the paper's K_P e + K_D ė."""
    accel_feedforward: bool = True
    """With feed-forward on and ẍ_d given, add ẍ_d / K_a horizontally and
    ẍ_d · vertical lag vertically (ψ̈_d · yaw lag for yaw): the lead the model (17)–(20) and the
    profile's response lags need so that v_e reaches v_d on time. The tilt loop closed round the
    attitude lag τ trails a ramp by 1/K_a only (τ enters at the jerk): a lead of 1/K_a + τ overshot
    the end of a 2 s speed ramp to 2 m/s by 0.19 m (0.07 m with 1/K_a). Off = velocity feed-forward
    only."""
    fence: Geofence | None = None
    """The inner fence the controller works against; None = no geofence constraints."""
    ground_z_m: float = 0.0
    floor_release_height_m: float = Field(default=1.0, ge=0)
    """The fence floor is left out while the setpoint is below ground + this (take-off, landing);
    a drone pushed low while its setpoint is high keeps its floor."""
    prune_redundant: bool = True
    """Drop safe-distance rows that no feasible v can violate (exact; see rows.closing_speed_bound)."""
    peer_model: Literal["static", "relative", "reciprocal"] = "relative"
    """How a peer's shared velocity enters the velocity-level bound (10)–(13):
    ``static`` = the paper (peers treated as standing still, only positions shared);
    ``relative`` = the bound limits the *relative* closing speed, −(v − v_j)·n̂ ≤ v_next, each drone
    taking all of the responsibility; ``reciprocal`` = each drone takes half of the change needed
    (as ORCA does): −v·n̂ ≤ (c_i − c_j + v_next)/2 with c_i = −v_e·n̂, c_j = v_j·n̂. Peers whose
    shared state is older than the localization timeout, or that share no velocity, are static.
    Default ``relative``, chosen by `showctl bench safety` (docs/safety.md): it lets a line of
    drones fly along itself at 2 m/s where ``reciprocal`` oscillated and ``static`` throttled."""
    sidestep_gain: float = Field(default=3.0, ge=0)
    """Right-hand rule: when a peer row would throttle v_pid by e (m/s), the tracking target moves
    by gain·e to the drone's right of the peer (ẑ × n̂), so that head-on meetings resolve by both
    drones sidestepping the same way instead of freezing. Only the objective's target moves; the
    constraints and their guarantees are unchanged. 0 = off (the paper)."""
    slide: bool = True
    """The tracking target is moved to the velocity nearest it (Euclidean) that its peer, fence
    and avoidance rows allow — ORCA's own choice — before the LP runs (rows.slide_target): L1
    tracking pays a sideways m/s in full for a forward fraction, so a drone whose way is blocked by
    a peer almost straight ahead stopped where it could slide round it (the last drones slotting
    into the 100-drone swap's goal ring waited there for tens of seconds). Only the target moves.
    Off = the paper."""
    sidestep_max_mps: float = Field(default=2.0, ge=0)
    """Largest sidestep added to the tracking target."""
    reaction_time_s: float = Field(default=0.0, ge=0)
    """τ of the peer rows' braking bound (rows.velocity_level_bound): closing speeds are limited
    so that v τ + v²/2a_de fits the gap — the distance flown before braking takes hold counts.
    0 = the paper's sqrt(2 a_de gap)."""
    lag_in_bound: bool = True
    """The peer rows' braking distance counts the closed loop's lag (rows.lag_distance): a vehicle
    that follows its command with a first-order lag T keeps closing for about T × its present
    closing speed c_e after the command drops, so the bound is taken at the gap less T·max(c_e, 0)
    (T = 1/K_a + attitude lag horizontally, the vertical lag vertically; c_e from the drone's
    estimate and the peer's shared velocity; for a fence plane the drone's outward speed). In the 100-drone swap the commanded closing speeds
    kept to the bound while the true ones ran 0.4–0.7 m/s above it, and pairs came to 0.85 m.
    Off = the paper's bound on the command alone."""
    cap_target_speed: bool = True
    """v_pid's horizontal part (with any sidestep) is capped at the profile's
    max_horizontal_speed_mps: a drone far behind its trajectory (held up in a crowd, blown off)
    catches up at cruise speed, not at the 15 m/s that K_P × 10 m asks for. Off = the paper."""
    avoidance: Literal["none", "orca"] = "orca"
    """Time-horizon avoidance rows beside the safe-distance rows: ``orca`` adds, per peer whose
    velocity obstacle is within reach, ORCA's half-space n̂·v ≥ n̂·(v_e + ρu) (rows.orca_planes) as
    a soft row weighted ``avoidance_weight`` — above tracking, far below ω, so it steers drones
    round each other early and the same way, and never outweighs the safe distance. ρ = ½ for a
    peer that shares a fresh velocity (each takes half, as ORCA does), 1 otherwise."""
    avoidance_sidestep_gain: float = Field(default=0.7, ge=0)
    """The right-hand rule's gain for avoidance rows (``sidestep_gain`` is the safe-distance rows'):
    a ring of drones all meeting in the middle is a symmetric equilibrium of ORCA (every drone
    stopped), and this breaks it the same way for all."""
    avoidance_margin_m: float = Field(default=0.15, ge=0)
    """Added to d_safe in the velocity obstacles' radius: room for how far the closed loop lags
    the commanded velocity when drones pass each other closely."""
    avoidance_sidestep_deadband_mps: float = Field(default=0.2, ge=0)
    """The avoidance rows' right-hand rule ignores throttles up to this (m/s)."""
    avoidance_neighbors: int = Field(default=24, ge=1)
    """Avoidance rows are made for each drone's this many nearest peers (RVO2's maxNeighbors),
    those whose velocity obstacle is within reach."""
    avoidance_horizon_s: float = Field(default=2.0, gt=0)
    """τ of the velocity obstacle: conflicts closer than this in time are avoided."""
    avoidance_weight: float = Field(default=60.0, gt=0)
    """Cost per m/s by which v falls short of an avoidance half-space (tracking costs 1 per m/s
    per axis; a safe-distance row costs ω)."""

    @model_validator(mode="after")
    def _check(self) -> ControllerConfig:
        if any(not math.isfinite(a) or a <= 0 for a in self.a_max_mps2):
            raise ValueError("a_max must be positive and finite")
        return self

    @staticmethod
    def paper(**overrides: Any) -> ControllerConfig:
        """The paper's controller: its LP (:data:`PAPER_LP`) and no feed-forward."""
        base: dict[str, Any] = dict(PAPER_LP, feedforward=False, accel_feedforward=False)
        base.update(overrides)
        return ControllerConfig(**base)

    @staticmethod
    def from_stage(stage: Stage, profile: PlatformProfile, **overrides: Any) -> ControllerConfig:
        """The configuration a show's stage implies (d_safe, a_max, inner fence, floor band).

        A stage that asks for all of the paper's LP — ``peer_model: static``, ``sidestep: false``,
        ``braking_lag: false``, ``avoidance: none`` — gets the paper's controller, as
        :meth:`paper` and docs/controller.md say: :data:`PAPER_LP` (no target cap either) and no
        feed-forward. ``overrides`` still win (``simulate --feedforward``)."""
        paper_stage = (stage.peer_model == "static" and stage.sidestep is False and stage.braking_lag is False
                       and stage.avoidance == "none")
        base: dict[str, Any] = dict(PAPER_LP, feedforward=False, accel_feedforward=False) if paper_stage else {}
        base.update(
            profile=profile,
            safety_model=stage.safety_model,
            d_safe_m=stage.d_safe_m,
            a_max_mps2=stage.a_max_mps2,
            fence=stage.inner_fence,
            ground_z_m=stage.ground_z_m,
            floor_release_height_m=stage.floor_release_height_m,
        )
        if stage.peer_model is not None:
            base["peer_model"] = stage.peer_model
        if stage.avoidance is not None:
            base["avoidance"] = stage.avoidance
        if stage.braking_lag is not None:
            base["lag_in_bound"] = stage.braking_lag
        if stage.sidestep is False:
            base["sidestep_gain"] = 0.0
            base["avoidance_sidestep_gain"] = 0.0
            base["slide"] = False
        base.update(overrides)
        return ControllerConfig(**base)
