"""A small compiled show for the format tests: curved degree-5 and degree-7 pieces, ground to ground."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from showctl.compiled import CompiledShow, SourceRef
from showctl.platform import load_profile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet

# shared/ sits beside the checkout (CI lays a copy there); /work/shared on a developer machine
REFERENCE = next((p for p in (Path(__file__).resolve().parents[3] / "shared" / "reference" / "formats",
                              Path("/work/shared/reference/formats")) if p.exists()),
                 Path(__file__).resolve().parents[3] / "shared" / "reference" / "formats")
SKYC_REFERENCE = REFERENCE / "skybrush-test-show.skyc"
CSV_REFERENCE = REFERENCE / "crazyswarm-figure8.csv"


def hermite_piece(derivs0: np.ndarray, derivs1: np.ndarray, h: float) -> np.ndarray:
    """Power-basis coefficients (2r, A) matching derivatives 0..r−1 (rows) at τ = 0 and τ = h."""
    r = derivs0.shape[0]
    n = 2 * r
    a = np.zeros((n, n))
    for d in range(r):
        for i in range(n):
            if i >= d:
                fall = math.perm(i, d)
                a[d, i] = fall if i == d else 0.0
                a[r + d, i] = fall * h ** (i - d)
    return np.linalg.solve(a, np.concatenate([derivs0, derivs1]))


def smoothstep(s: np.ndarray, order: int) -> np.ndarray:
    """Rest-to-rest profile 10s³ − 15s⁴ + 6s⁵ and its derivatives in s (order 0..3)."""
    c = np.array([0, 0, 0, 10.0, -15.0, 6.0])
    for _ in range(order):
        c = np.polynomial.polynomial.polyder(c)
    return np.polynomial.polynomial.polyval(s, c)


def circle_trajectory(phase_rad: float, height_m: float, radius_m: float, degree: int) -> Trajectory:
    """Take off (quintic), one circle fitted by Hermite pieces of ``degree`` (5 or 7), land."""
    r = (degree + 1) // 2
    t_up, t_circle, n_circle = 4.0, 12.0, 8
    pieces, breaks = [], [0.0]
    home = np.array([radius_m * math.cos(phase_rad), radius_m * math.sin(phase_rad), 0.0])

    def vertical(z0: float, z1: float, yaw_rad: float) -> np.ndarray:
        c = np.zeros((degree + 1, 4))
        c[0, :3] = home
        c[0, 2] = z0
        prof = np.array([0, 0, 0, 10.0, -15.0, 6.0]) / t_up ** np.arange(6)
        c[:6, 2] += (z1 - z0) * prof
        c[0, 3] = yaw_rad
        return c

    pieces.append(vertical(0.0, height_m, phase_rad + math.pi / 2))
    breaks.append(t_up)

    def state(t_local: float) -> np.ndarray:
        """Derivatives 0..r−1 of (x, y, z, yaw) along the circle at local time t."""
        s = t_local / t_circle
        th = [2 * math.pi * smoothstep(s, k) / t_circle**k for k in range(4)]  # θ and derivatives
        th[0] += phase_rad
        c, sn = math.cos(th[0]), math.sin(th[0])
        # x = R cos θ, y = R sin θ: chain rule up to the 3rd derivative.
        x = [c, -sn * th[1], -c * th[1] ** 2 - sn * th[2],
             sn * th[1] ** 3 - 3 * c * th[1] * th[2] - sn * th[3]]
        y = [sn, c * th[1], -sn * th[1] ** 2 + c * th[2],
             -c * th[1] ** 3 - 3 * sn * th[1] * th[2] + c * th[3]]
        out = np.zeros((r, 4))
        for k in range(r):
            out[k, 0] = radius_m * x[k]
            out[k, 1] = radius_m * y[k]
            out[k, 2] = height_m if k == 0 else 0.0
            out[k, 3] = th[k] + (math.pi / 2 if k == 0 else 0.0)
        return out

    knots = np.linspace(0.0, t_circle, n_circle + 1)
    for a, b in zip(knots[:-1], knots[1:]):
        pieces.append(hermite_piece(state(a), state(b), b - a))
        breaks.append(t_up + b)
    pieces.append(vertical(height_m, 0.0, phase_rad + math.pi / 2 + 2 * math.pi))
    breaks.append(breaks[-1] + t_up)
    return Trajectory(np.array(breaks), np.stack(pieces), np.arange(len(pieces)) % 3)


def make_show(n: int = 3) -> CompiledShow:
    trajs = [
        circle_trajectory(2 * math.pi * i / n, 2.0 + 0.5 * i, 3.0, degree=7 if i == n - 1 else 5)
        for i in range(n)
    ]
    homes = np.array([t.evaluate(t.start_s)[:3] for t in trajs])
    stage = Stage(geofence=Geofence(min_m=(-6.0, -5.0, -1.0), max_m=(7.0, 6.0, 8.0)), min_separation_m=1.2)
    return CompiledShow(
        name="circle test",
        drone_names=tuple(f"d{i}" for i in range(n)),
        trajectories=TrajectorySet(trajs),
        homes_m=homes,
        stage=stage,
        profile=load_profile("bebop2"),
        sources=(SourceRef("show.yaml", 3, 1, "takeoff"), SourceRef("show.yaml", 7, 1, "orbit"),
                 SourceRef("show.yaml", 12, 1, "land")),
    )


@pytest.fixture(scope="session")
def circle_show() -> CompiledShow:
    return make_show()


SHOWS = Path(__file__).resolve().parents[2] / "shows"
SAMPLE_SHOWS = sorted(SHOWS.glob("*.yaml"))


@pytest.fixture(scope="session")
def intro_5() -> CompiledShow:
    """shows/intro_5.yaml compiled (71 quintic pieces a drone, music offset 0.5 s)."""
    from showctl.choreo import load_show

    return load_show(SHOWS / "intro_5.yaml")


@pytest.fixture(scope="session")
def intro_5_export(intro_5):
    """intro_5's default Crazyswarm export (refitted to ≤ 31 pieces and validated again)."""
    from showctl.formats.crazyswarm import crazyswarm_export

    return crazyswarm_export(intro_5)
