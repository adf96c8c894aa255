"""Hand-made shows for the validate tests: trajectories built piece by piece, no compiler."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from showctl.compiled import CompiledShow, SourceRef
from showctl.platform import PlatformProfile
from showctl.stage import Geofence, Music, Stage
from showctl.trajectory import Trajectory, TrajectorySet

SOURCES = tuple(SourceRef("show.yaml", line=10 + k, column=5, label=f"move {k}") for k in range(8))
"""Source k is show.yaml line 10 + k."""


def poly(breaks: Sequence[float], *pieces: Sequence[Sequence[float]], source: int | Sequence[int] = 0) -> Trajectory:
    """A trajectory from per-piece coefficient rows: each piece is a list of [x, y, z, yaw] rows,
    row j holding the τ^j coefficients."""
    k = len(pieces)
    deg = max(len(p) for p in pieces)
    c = np.zeros((k, deg, 4))
    for i, p in enumerate(pieces):
        c[i, : len(p)] = np.asarray(p, dtype=float)
    src = np.full(k, source) if np.ndim(source) == 0 else np.asarray(source)
    return Trajectory(np.asarray(breaks, dtype=float), c, src)


def line(p0: Sequence[float], v: Sequence[float], t0: float, t1: float, source: int = 0) -> Trajectory:
    """Straight flight p0 + v (t − t0) on [t0, t1] (yaw 0)."""
    return poly([t0, t1], [[*p0, 0.0], [*v, 0.0]], source=source)


def hover(p: Sequence[float], t0: float, t1: float, source: int = 0) -> Trajectory:
    return poly([t0, t1], [[*p, 0.0]], source=source)


def make_show(
    trajs: Sequence[Trajectory],
    *,
    homes: np.ndarray | None = None,
    stage: Stage | None = None,
    profile: PlatformProfile | None = None,
    origin: str = "compiled",
    metadata: dict | None = None,
    music: Music | None = None,
) -> CompiledShow:
    """A CompiledShow; homes default to the start positions, the stage to a 20 × 20 × 6 m box."""
    ts = TrajectorySet(list(trajs))
    if homes is None:
        homes = np.array([t.evaluate(t.start_s)[:3] for t in ts.trajectories])
    return CompiledShow(
        name="test",
        drone_names=tuple(f"d{i}" for i in range(len(trajs))),
        trajectories=ts,
        homes_m=np.asarray(homes, dtype=float),
        stage=stage or Stage(geofence=Geofence(min_m=(-10, -10, 0), max_m=(10, 10, 6))),
        profile=profile or PlatformProfile(),
        music=music,
        sources=SOURCES,
        origin=origin,
        metadata=metadata or {},
    )


def kinds(report, severity: str | None = None) -> set[str]:  # noqa: ANN001
    return {f.kind for f in report.findings if severity is None or f.severity == severity}


def only(report, kind: str):  # noqa: ANN001, ANN201
    found = [f for f in report.findings if f.kind == kind]
    assert len(found) == 1, [f.kind for f in report.findings]
    return found[0]
