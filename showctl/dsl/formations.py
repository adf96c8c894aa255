"""Formations: named shapes, placed with a centre, a rotation and a scale.

A formation is a mapping with exactly one shape key (``line``, ``grid``, ``circle``, ``helix``,
``spiral``, ``points``, ``csv``) and optional placement keys. Shapes give points in a local frame;
placement maps them to the world (ENU, metres):

    p_world = center + R(yaw, pitch, roll) · (scale ∘ p_local),
    R = Rz(yaw) · Ry(pitch) · Rx(roll)   (degrees in the file).

Parametric shapes (line, circle, helix, spiral) make exactly as many points as drones fly to
them; grids, point lists and CSV files must have at least as many points as drones.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import ConfigDict, Field, model_validator
from pydantic_core import PydanticCustomError

from showctl.dsl.base import Degrees, NonNegM, Pair, PositiveM, Strict, Triple, Vec3, bounded_int, exactly_one_of

SHAPES = ("line", "grid", "circle", "helix", "spiral", "points", "csv")
MAX_POINTS = 5_000
"""Most points in one formation (bounds the assignment: 2,000 drones × 5,000 points takes ~8 s)."""
MAX_CSV_BYTES = 2 * 1024 * 1024


class FormationSizeError(ValueError):
    """A formation cannot supply the points asked of it."""


class LineShape(Strict):
    """Evenly spaced points from ``start`` to ``end`` (both included; one drone sits midway)."""

    start: Vec3
    end: Vec3


class GridShape(Strict):
    """A rectangular grid centred on the local origin, row-major from the (−,−) corner.

    ``rows``/``cols`` default to a near-square grid holding all drones.
    """

    rows: bounded_int(1, MAX_POINTS) | None = None  # type: ignore[valid-type]
    cols: bounded_int(1, MAX_POINTS) | None = None  # type: ignore[valid-type]
    spacing: PositiveM | Pair = 2.0
    """Distance between neighbours (m), one value or (along columns, along rows)."""
    plane: Literal["xy", "xz", "yz"] = "xy"
    """Plane the grid lies in: ``xy`` a carpet, ``xz`` a wall facing the audience."""
    z: float = Field(default=0.0, ge=-1e4, le=1e4)
    """Offset along the plane's normal (for ``xy``: height)."""


class CircleShape(Strict):
    """``n`` points evenly on a circle in the local xy plane."""

    radius: PositiveM
    center: Vec3 = (0.0, 0.0, 0.0)
    start_angle: Degrees = 0.0
    """Angle of the first point, degrees CCW from +x."""


class HelixShape(Strict):
    """``n`` points on a helix (``height`` > 0) or a flat spiral (``radius_end`` ≠ ``radius``).

    The curve at fraction f ∈ [0, 1]: angle ``start_angle + 360·turns·f``, radius
    ``radius + (radius_end − radius)·f``, height ``height·f`` above ``center``. The n points are
    spaced equally along its length (first at f = 0, last at f = 1).
    """

    radius: PositiveM
    radius_end: NonNegM | None = None
    height: float = Field(default=0.0, ge=-1e4, le=1e4)
    turns: float = Field(default=1.0, ge=-1000, le=1000)
    center: Vec3 = (0.0, 0.0, 0.0)
    start_angle: Degrees = 0.0


class CsvShape(Strict):
    """Points from a CSV file (path relative to the show file): columns x, y, z in metres.

    A first row that is not numeric is a header; with a header the columns named x, y, z are used.
    """

    file: str = Field(min_length=1, max_length=4096)


class RotationSpec(Strict):
    """Rotation of a formation about its local origin, degrees: R = Rz(yaw)·Ry(pitch)·Rx(roll)."""

    yaw: Degrees = 0.0
    pitch: Degrees = 0.0
    roll: Degrees = 0.0


class FormationSpec(Strict):
    """A shape and where it is placed."""

    model_config = ConfigDict(json_schema_extra=exactly_one_of(SHAPES))

    line: LineShape | None = None
    grid: GridShape | None = None
    circle: CircleShape | None = None
    helix: HelixShape | None = None
    spiral: HelixShape | None = None
    points: list[Vec3] | None = Field(default=None, min_length=1, max_length=MAX_POINTS)
    csv: CsvShape | str | None = None
    center: Vec3 = (0.0, 0.0, 0.0)
    """Where the local origin goes in the world."""
    rotation: Degrees | RotationSpec = 0.0
    """Yaw in degrees, or ``{yaw, pitch, roll}`` (``roll: 90`` stands a circle upright)."""
    scale: PositiveM | Triple = 1.0

    @model_validator(mode="after")
    def _one_shape(self) -> FormationSpec:
        given = [s for s in SHAPES if getattr(self, s) is not None]
        if len(given) != 1:
            raise PydanticCustomError(  # "exactly_one": the schema says it too (oneOf)
                "exactly_one",
                f"a formation needs exactly one shape of {', '.join(SHAPES)}; got "
                + (", ".join(given) if given else "none")
            )
        return self

    @property
    def shape(self) -> str:
        return next(s for s in SHAPES if getattr(self, s) is not None)


def rotation_matrix(rotation: float | RotationSpec) -> np.ndarray:
    """(3, 3) R = Rz(yaw)·Ry(pitch)·Rx(roll) from degrees."""
    if isinstance(rotation, RotationSpec):
        yaw, pitch, roll = rotation.yaw, rotation.pitch, rotation.roll
    else:
        yaw, pitch, roll = float(rotation), 0.0, 0.0
    y, p, r = (math.radians(a) for a in (yaw, pitch, roll))
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    return rz @ ry @ rx


def _local_points(spec: FormationSpec, n: int, base_dir: Path) -> np.ndarray:
    shape = spec.shape
    if shape == "line":
        s, e = np.asarray(spec.line.start), np.asarray(spec.line.end)  # type: ignore[union-attr]
        f = np.full(1, 0.5) if n == 1 else np.linspace(0.0, 1.0, n)
        return s + f[:, None] * (e - s)
    if shape == "grid":
        g = spec.grid
        assert g is not None
        rows, cols = g.rows, g.cols
        if rows is None and cols is None:
            cols = max(1, math.ceil(math.sqrt(n)))
        if rows is None:
            rows = max(1, math.ceil(n / cols))  # type: ignore[operator]
        if cols is None:
            cols = max(1, math.ceil(n / rows))
        if rows * cols > MAX_POINTS:
            raise FormationSizeError(f"grid of {rows}×{cols} exceeds {MAX_POINTS} points")
        dx, dy = (g.spacing, g.spacing) if isinstance(g.spacing, float) else g.spacing
        jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
        u = (jj.ravel() - (cols - 1) / 2) * dx
        v = (ii.ravel() - (rows - 1) / 2) * dy
        w = np.full_like(u, g.z)
        if g.plane == "xy":
            return np.stack([u, v, w], axis=1)
        if g.plane == "xz":
            return np.stack([u, w, v], axis=1)
        return np.stack([w, u, v], axis=1)
    if shape == "circle":
        c = spec.circle
        assert c is not None
        ang = math.radians(c.start_angle) + 2 * math.pi * np.arange(n) / n
        return np.asarray(c.center) + c.radius * np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    if shape in ("helix", "spiral"):
        h: HelixShape = getattr(spec, shape)
        r_end = h.radius if h.radius_end is None else h.radius_end
        f = np.zeros(1) if n == 1 else _equal_arc_fractions(h, r_end, n)
        r = h.radius + (r_end - h.radius) * f
        ang = math.radians(h.start_angle) + 2 * math.pi * h.turns * f
        return np.asarray(h.center) + np.stack([r * np.cos(ang), r * np.sin(ang), h.height * f], axis=1)
    if shape == "points":
        return np.asarray(spec.points, dtype=float).reshape(-1, 3)
    # csv
    file = spec.csv.file if isinstance(spec.csv, CsvShape) else str(spec.csv)
    return read_points_csv(base_dir / file)


def _equal_arc_fractions(h: HelixShape, r_end: float, n: int) -> np.ndarray:
    """(n,) curve fractions f that space the points equally along the helix/spiral's length."""
    f = np.linspace(0.0, 1.0, 4097)
    r = h.radius + (r_end - h.radius) * f
    ang_rate = 2 * math.pi * h.turns  # dθ/df
    # |dp/df| = sqrt((dr/df)² + (r·dθ/df)² + (dz/df)²)
    speed = np.sqrt((r_end - h.radius) ** 2 + (r * ang_rate) ** 2 + h.height**2)
    length = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(f))])
    if length[-1] <= 0:
        return np.linspace(0.0, 1.0, n)
    return np.interp(np.linspace(0.0, length[-1], n), length, f)


def read_points_csv(path: Path) -> np.ndarray:
    """(M, 3) points from a CSV file of x, y, z columns (metres), with an optional header."""
    try:
        if path.stat().st_size > MAX_CSV_BYTES:
            raise FormationSizeError(f"CSV file {path} is larger than {MAX_CSV_BYTES // 1024} KiB")
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise FormationSizeError(f"cannot read CSV file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise FormationSizeError(f"CSV file {path} is not UTF-8 text") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    if not rows:
        raise FormationSizeError(f"CSV file {path} has no points")
    cols = [0, 1, 2]
    try:
        [float(c) for c in rows[0][:3]]
    except ValueError:
        header = [c.strip().lower() for c in rows[0]]
        if all(k in header for k in "xyz"):
            cols = [header.index(k) for k in "xyz"]
        rows = rows[1:]
    if len(rows) > MAX_POINTS:
        raise FormationSizeError(f"CSV file {path} has more than {MAX_POINTS} points")
    out = np.empty((len(rows), 3))
    for i, r in enumerate(rows):
        try:
            out[i] = [float(r[c]) for c in cols]
        except (ValueError, IndexError):
            raise FormationSizeError(f"CSV file {path}, row {i + 1}: need three numbers x, y, z") from None
    if out.size == 0:
        raise FormationSizeError(f"CSV file {path} has no points")
    if not np.all(np.isfinite(out)) or np.any(np.abs(out) > 1e4):
        raise FormationSizeError(f"CSV file {path}: coordinates must be finite and within ±10 km")
    return out


def formation_points(spec: FormationSpec, n: int, base_dir: Path = Path(".")) -> np.ndarray:
    """World positions of a formation for ``n`` drones.

    Returns:
        (M, 3) points, M = n for parametric shapes, M ≥ n for grids, lists and CSV files.
    Raises:
        FormationSizeError: fewer points than drones, or an unreadable CSV file.
    """
    local = _local_points(spec, n, base_dir)
    if local.shape[0] < n:
        raise FormationSizeError(
            f"{spec.shape} formation has {local.shape[0]} points for {n} drones"
        )
    scale = np.asarray(spec.scale, dtype=float) * np.ones(3)
    world = np.asarray(spec.center) + (local * scale) @ rotation_matrix(spec.rotation).T
    if not np.all(np.isfinite(world)):
        raise FormationSizeError("formation points are not finite")
    return world
