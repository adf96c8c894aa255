"""Wrap trajectories built in code into a CompiledShow."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from showctl.compiled import CompiledShow, SourceRef
from showctl.platform import PlatformProfile, load_profile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet


def make_show(
    trajectories: Sequence[Trajectory],
    stage: Stage | None = None,
    profile: PlatformProfile | None = None,
    name: str = "scenario",
    homes_m: np.ndarray | None = None,
    names: Sequence[str] | None = None,
) -> CompiledShow:
    """A CompiledShow from code-built trajectories.

    Homes default to each trajectory's start position; the stage to a fence around the
    trajectories' bounding box with 2 m to spare (floor at the ground).
    """
    ts = TrajectorySet(trajectories)
    start = ts.evaluate(ts.start_s, 0)[:, :3]
    homes = start if homes_m is None else np.asarray(homes_m, float)
    if stage is None:
        t = np.linspace(ts.start_s, ts.end_s, 200)
        pos = ts.evaluate(t, 0)[..., :3].reshape(-1, 3)
        lo = np.minimum(pos.min(axis=0), homes.min(axis=0)) - 2.0
        hi = np.maximum(pos.max(axis=0), homes.max(axis=0)) + 2.0
        lo[2] = min(0.0, float(homes[:, 2].min()))
        hi[2] = max(hi[2], lo[2] + 3.0)
        stage = Stage(geofence=Geofence(min_m=tuple(lo), max_m=tuple(hi)))
    n = len(trajectories)
    drone_names = tuple(names) if names is not None else tuple(f"d{i:02d}" for i in range(n))
    return CompiledShow(
        name=name, drone_names=drone_names, trajectories=ts, homes_m=homes, stage=stage,
        profile=profile or load_profile(), sources=(SourceRef(file="<scenario>", label=name),),
        origin="scenario",
    )


def constant_trajectory(pose: Sequence[float], duration_s: float) -> Trajectory:
    """Hold one pose for ``duration_s``."""
    coeffs = np.zeros((1, 1, 4))
    coeffs[0, 0] = pose
    return Trajectory(np.array([0.0, duration_s]), coeffs, np.zeros(1, np.int64))
