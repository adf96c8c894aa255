"""The Fleet interface: states and pose timestamps in, commands out.

Every backend — the in-process simulator (:class:`showctl.fleet.sim.SimFleet`), MAVLink over UDP
later — implements :class:`Fleet`. The runner's tick is::

    fleet.advance_to(t)            # simulator: integrate physics up to t; real fleet: no-op
    state = fleet.read_state(t)    # what has *arrived* by t, with measurement stamps
    ...controllers...
    fleet.send(t, commands, mask)  # commands of drones not in mask keep their last command

Conventions: N drones in fleet order (``drone_names``); world ENU (x east, y north, z up), yaw ψ
CCW from +x; poses [x, y, z, ψ] in metres and radians, velocities [ẋ, ẏ, ż, ψ̇] in m/s and rad/s
(world frame). Commands are in the backend's ``command_mode``:

- ``attitude``: u = [tilt_fwd_rad, tilt_left_rad, vz_mps, yaw_rate_radps]; tilt_fwd > 0 accelerates
  along +x_body, tilt_left > 0 along +y_body (FLU);
- ``velocity``: u = [vx_mps, vy_mps, vz_mps, yaw_rate_radps] in the world frame.

Each backend converts to its protocol's frames and signs at its own boundary (MAVLink: NED/FRD).

Batch methods delegate to per-drone hooks (:meth:`Fleet.send_one`, :meth:`Fleet.read_one`), so a backend that talks to each
drone separately (one MAVLink link per vehicle) implements only the hook; a vectorized backend (the
simulator) overrides the batch method.
"""

from __future__ import annotations

from abc import ABC
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from showctl.errors import ShapeError

CommandMode = Literal["attitude", "velocity"]


@dataclass(frozen=True)
class FleetState:
    """What the ground station knows about N drones at time ``t_s`` (arrays are read-only copies).

    Attributes:
        t_s: show time of the reading, s.
        pose: (N, 4) latest localization pose [x, y, z, ψ] *as delivered* (noisy, late); NaN before
            the first.
        pose_stamp_s: (N,) measurement time of ``pose`` (not its arrival), −inf before the first.
            The localization freshness rule (eq. 14) judges age ``t_s − pose_stamp_s``.
        velocity: (N, 4) latest velocity estimate [ẋ, ẏ, ż, ψ̇]; NaN before the first.
        velocity_stamp_s: (N,) measurement time of ``velocity``, −inf before the first.
        true_pose: (N, 4) ground-truth pose at ``t_s``; NaN when the backend has none (flight).
        true_velocity: (N, 4) ground-truth velocity; NaN when unknown.
        link_ok: (N,) bool, the link to the drone is up (commands are taken).
        battery_frac: (N,) remaining battery in [0, 1]; NaN when unknown.
        on_ground: (N,) bool, the drone is resting on the ground (landed or not yet taken off).
    """

    t_s: float
    pose: np.ndarray
    pose_stamp_s: np.ndarray
    velocity: np.ndarray
    velocity_stamp_s: np.ndarray
    true_pose: np.ndarray
    true_velocity: np.ndarray
    link_ok: np.ndarray
    battery_frac: np.ndarray
    on_ground: np.ndarray

    def __post_init__(self) -> None:
        n = self.pose.shape[0] if self.pose.ndim == 2 else -1
        shapes = {
            "pose": (n, 4), "pose_stamp_s": (n,), "velocity": (n, 4), "velocity_stamp_s": (n,),
            "true_pose": (n, 4), "true_velocity": (n, 4), "link_ok": (n,), "battery_frac": (n,),
            "on_ground": (n,),
        }
        for name, shape in shapes.items():
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray) or arr.shape != shape:
                got = getattr(arr, "shape", type(arr).__name__)
                raise ShapeError(f"FleetState.{name} must have shape {shape}, got {got}")
            arr.setflags(write=False)

    @property
    def n_drones(self) -> int:
        return int(self.pose.shape[0])

    def pose_age_s(self) -> np.ndarray:
        """(N,) age of the latest pose at ``t_s`` (inf before the first)."""
        return self.t_s - self.pose_stamp_s

    def velocity_age_s(self) -> np.ndarray:
        """(N,) age of the latest velocity estimate at ``t_s`` (inf before the first)."""
        return self.t_s - self.velocity_stamp_s

    def drone(self, i: int) -> DroneReading:
        """Row ``i`` as a :class:`DroneReading` (what drone i's own agent sees of itself)."""
        return DroneReading(
            pose=self.pose[i].copy(), pose_stamp_s=float(self.pose_stamp_s[i]),
            velocity=self.velocity[i].copy(), velocity_stamp_s=float(self.velocity_stamp_s[i]),
            true_pose=self.true_pose[i].copy(), true_velocity=self.true_velocity[i].copy(),
            link_ok=bool(self.link_ok[i]), battery_frac=float(self.battery_frac[i]),
            on_ground=bool(self.on_ground[i]),
        )

    @staticmethod
    def from_readings(t_s: float, readings: list[DroneReading] | tuple[DroneReading, ...]) -> FleetState:
        """Stack N per-drone readings (the per-drone backends' path) into one state."""
        if not readings:
            raise ShapeError("a fleet state needs at least one drone reading")
        r = readings
        return FleetState(
            t_s=float(t_s),
            pose=np.array([x.pose for x in r], dtype=float).reshape(len(r), 4),
            pose_stamp_s=np.array([x.pose_stamp_s for x in r], dtype=float),
            velocity=np.array([x.velocity for x in r], dtype=float).reshape(len(r), 4),
            velocity_stamp_s=np.array([x.velocity_stamp_s for x in r], dtype=float),
            true_pose=np.array([x.true_pose for x in r], dtype=float).reshape(len(r), 4),
            true_velocity=np.array([x.true_velocity for x in r], dtype=float).reshape(len(r), 4),
            link_ok=np.array([x.link_ok for x in r], dtype=bool),
            battery_frac=np.array([x.battery_frac for x in r], dtype=float),
            on_ground=np.array([x.on_ground for x in r], dtype=bool),
        )


_NAN4 = (float("nan"),) * 4


@dataclass(frozen=True)
class DroneReading:
    """One drone's part of a :class:`FleetState` (same fields, scalars and (4,) arrays).

    Per-drone backends (one MAVLink link per vehicle) return these from :meth:`Fleet.read_one`;
    unknown values are NaN (stamps −inf).
    """

    pose: np.ndarray
    pose_stamp_s: float
    velocity: np.ndarray
    velocity_stamp_s: float
    true_pose: np.ndarray = field(default_factory=lambda: np.array(_NAN4))
    true_velocity: np.ndarray = field(default_factory=lambda: np.array(_NAN4))
    link_ok: bool = True
    battery_frac: float = float("nan")
    on_ground: bool = False


class Fleet(ABC):
    """N drones behind one interface.

    Attributes:
        drone_names: the drones' names, in fleet order (index i ↔ row i of every array).
        command_mode: what :meth:`send` takes, ``attitude`` or ``velocity`` (see module docstring).
    """

    drone_names: tuple[str, ...]
    command_mode: CommandMode

    @property
    def n_drones(self) -> int:
        return len(self.drone_names)

    def read_state(self, t_s: float) -> FleetState:
        """The latest state that has arrived by show time ``t_s`` (monotonic in ``t_s``).

        The default stacks :meth:`read_one` for every drone; vectorized backends override it.
        """
        return FleetState.from_readings(t_s, [self.read_one(t_s, i) for i in range(self.n_drones)])

    def read_one(self, t_s: float, drone: int) -> DroneReading:
        """What has arrived from drone ``drone`` by ``t_s`` (the per-drone hook)."""
        raise NotImplementedError(f"{type(self).__name__} implements neither read_state nor read_one")

    def send(self, t_s: float, commands: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Send ``commands`` (N, 4) at ``t_s`` to the drones in ``mask`` (N,) bool (None = all).

        Drones not in the mask keep their last command. The default delegates to
        :meth:`send_one` per masked drone; vectorized backends override it.
        """
        cmd, m = self.check_commands(commands, mask)
        for i in np.flatnonzero(m):
            self.send_one(t_s, int(i), cmd[i])

    def send_one(self, t_s: float, drone: int, command: np.ndarray) -> None:
        """Send one (4,) command to drone ``drone`` at ``t_s`` (the per-drone hook)."""
        raise NotImplementedError(f"{type(self).__name__} implements neither send nor send_one")

    def advance_to(self, t_s: float) -> None:
        """Let show time reach ``t_s``: a simulator integrates up to it; a real fleet returns."""

    def close(self) -> None:
        """Release links and resources; after it the fleet takes no more commands."""

    # ------------------------------------------------------------------------------------------
    def check_commands(
        self, commands: np.ndarray, mask: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Validate shapes: (N, 4) float commands and an (N,) bool mask (None → all True)."""
        n = self.n_drones
        cmd = np.asarray(commands, dtype=float)
        if cmd.shape != (n, 4):
            raise ShapeError(f"commands must be (N, 4) = ({n}, 4), got {cmd.shape}")
        m = np.ones(n, dtype=bool) if mask is None else np.asarray(mask)
        if m.shape != (n,) or m.dtype != bool:
            raise ShapeError(f"mask must be a bool array of shape ({n},), got {m.dtype} {m.shape}")
        return cmd, m

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
