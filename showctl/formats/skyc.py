"""Skybrush ``.skyc`` shows: export a CompiledShow, import one as a CompiledShow.

A ``.skyc`` file is a ZIP whose root ``show.json`` (``version: 1``) lists ``swarm.drones[]``;
sub-documents may be linked with ``{"$ref": "./drones/drone_01/trajectory.json#"}``. A trajectory
is ``{version: 1, points: [[t, [x, y, z], [control points]], ...], takeoffTime}``: point k's
control points shape the segment that *ends* at point k (none: straight line, one: quadratic,
two: cubic Bézier); times are relative to ``takeoffTime``; before its first point and after its
last a drone holds still.

Frames: an indoor show (``environment.type: indoor``) is in the stage frame, which Skybrush
uploads unchanged, and showctl reads and writes it unchanged (x audience-right, y upstage, z up:
the frame of the Crazyswarm export too). An outdoor show is in Skybrush's local NWU frame (x north,
y west, z up), converted with :mod:`showctl.frames` (NWU (x, y, z) → ENU (−y, x, z)). showctl's own
exports say which in ``meta.showctl.frame``, and their time origin in ``meta.showctl.time_origin``.

Export resamples every drone's curve (degree ≤ 7) into cubic Hermite segments that match
position and velocity at every knot, stay within ``tolerance_m`` of it, and begin and end on the
whole-millisecond grid of the export's clock (t = 0 the music's start by default), so Skybrush's
conversion into its upload format, which counts milliseconds, loses no time. Import keeps the
file's own curves exactly (Bézier → power-basis pieces); they are continuous in position only.

Reading never extracts anything: the archive is read into memory with size limits, and ``$ref``
links are resolved only to members of that archive.
"""

from __future__ import annotations

import io
import json
import lzma
import math
import posixpath
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from showctl.compiled import CompiledShow, SourceRef
from showctl.errors import ShapeError, ShowError
from showctl.formats.bezier import GRID_S, bezier_to_power, cubic_segments_ms
from showctl.formats.origin import STAGE_FRAME, TimeOrigin, resolve_time_origin
from showctl.formats.pieces import refine_breaks, velocity_jumps
from showctl.frames import nwu_to_enu
from showctl.platform import PlatformProfile, load_profile
from showctl.stage import Geofence, Stage
from showctl.trajectory import Trajectory, TrajectorySet

__all__ = ["read_skyc", "skyc_bytes", "write_skyc", "velocity_jumps"]

# --- limits against hostile archives (chosen: a 10,000-drone, 30-minute show fits easily) ------
MAX_FILE_BYTES = 512 * 2**20
"""Largest .skyc file read."""
MAX_MEMBER_BYTES = 256 * 2**20
"""Largest uncompressed member (checked while reading, not only from the header)."""
MAX_TOTAL_BYTES = 1024 * 2**20
"""Largest sum of uncompressed members read."""
MAX_MEMBERS = 100_000
MAX_DRONES = 10_000
MAX_POINTS_PER_DRONE = 2_000_000

DEFAULT_FENCE_PAD_M = 1.0
"""Margin added around the trajectories' bounding box when the file has no geofence. Chosen:
more than twice the default controller fence margin (0.5 m), so an inner fence always exists."""
ZERO_SEGMENT_JUMP_M = 1e-3
"""A zero-duration segment moving less than this is dropped; a larger one is a teleport (error)."""
MIN_SEGMENT_S = 1e-6
"""Segments shorter than this count as zero-duration (their power basis would overflow)."""
MAX_COORDINATE_M = 1e6
"""Coordinates beyond 1000 km from the show origin are rejected as corrupt."""
MAX_TIME_S = 1e7
"""Times beyond about 115 days are rejected as corrupt."""
POSITION_DECIMALS = 6
"""Positions and times are written rounded to micrometres / microseconds."""
DEFAULT_TOLERANCE_M = 2.5e-4
"""Export resampling tolerance: a quarter of the 1 mm round-trip promise."""

_HINT_SKYC = "export it again from Skybrush Studio, or check that it is a .skyc show file"


# ============================================================================================
# export
# ============================================================================================
def _round(a: np.ndarray) -> list:
    return np.round(np.asarray(a, dtype=float), POSITION_DECIMALS).tolist()


def _trajectory_json(traj: Trajectory, tolerance_m: float, origin_s: float) -> dict[str, Any]:
    times, knots, controls = cubic_segments_ms(traj, tolerance_m)
    # Whole milliseconds, counted from the export's origin (Skybrush's show clock).
    ms = np.round((times - origin_s) / GRID_S).astype(np.int64)
    takeoff_ms = int(ms[0])
    rel = [(int(m) - takeoff_ms) / 1000 for m in ms]
    # A segment that is a straight line at constant speed needs no control points.
    p0, p1 = knots[:-1], knots[1:]
    straight = (
        np.linalg.norm(controls[:, 0] - (2 * p0 + p1) / 3, axis=1) < 1e-9
    ) & (np.linalg.norm(controls[:, 1] - (p0 + 2 * p1) / 3, axis=1) < 1e-9)
    k_list = _round(knots)
    c_list = _round(controls)
    points: list[list[Any]] = [[rel[0], k_list[0], []]]
    for m in range(len(c_list)):
        points.append([rel[m + 1], k_list[m + 1], [] if straight[m] else c_list[m]])
    return {
        "version": 1,
        "points": points,
        "takeoffTime": takeoff_ms / 1000,
        "landingTime": int(ms[-1]) / 1000,
    }


def _geofence_json(stage: Stage) -> dict[str, Any]:
    lo, hi = stage.geofence.min_m, stage.geofence.max_m
    corners_enu = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
    corners = corners_enu.copy()  # the stage frame, unchanged (indoor)
    corners[:, 2] = 0.0  # Skybrush polygons are horizontal; heights go in the altitude limits
    return {
        "version": 1,
        "polygons": [{"isInclusion": True, "points": _round(corners)}],
        "minAltitude": lo[2] - stage.ground_z_m,
        "maxAltitude": hi[2] - stage.ground_z_m,
    }


def skyc_document(show: CompiledShow, tolerance_m: float = DEFAULT_TOLERANCE_M,
                  time_origin: str | float | TimeOrigin | None = None) -> dict[str, Any]:
    """The ``show.json`` document for a show (all trajectories inline, stage-frame coordinates).

    ``meta.showctl`` states the time origin (t = 0 is the music's start unless ``time_origin``
    says otherwise) and the frame (the stage frame unchanged, as Skybrush uploads an indoor show).
    """
    origin = time_origin if isinstance(time_origin, TimeOrigin) else resolve_time_origin(show, time_origin)
    homes = np.asarray(show.homes_m, dtype=float).reshape(-1, 3)
    drones = []
    for i, (name, traj) in enumerate(zip(show.drone_names, show.trajectories.trajectories)):
        drones.append(
            {
                "type": "generic",
                "settings": {
                    "name": name,
                    "home": _round(homes[i]),
                    "trajectory": _trajectory_json(traj, tolerance_m, origin.show_time_s),
                },
            }
        )
    p = show.profile
    stage = show.stage
    return {
        "version": 1,
        "meta": {"title": show.name, "showctl": {"version": 1, "time_origin": origin.describe(), "frame": STAGE_FRAME,
                                                 "segment_times": "whole milliseconds"}},
        "environment": {"type": "indoor"},
        "settings": {
            "geofence": _geofence_json(stage),
            "validation": {
                "minDistance": stage.min_separation_m,
                "maxAltitude": stage.geofence.max_m[2] - stage.ground_z_m,
                "maxVelocityXY": p.max_horizontal_speed_mps,
                "maxVelocityZ": p.max_descent_speed_mps,
                "maxVelocityZUp": p.max_climb_speed_mps,
                "maxAccelerationXY": p.max_horizontal_accel_mps2,
            },
        },
        "swarm": {"drones": drones},
    }


def skyc_bytes(show: CompiledShow, tolerance_m: float = DEFAULT_TOLERANCE_M,
               time_origin: str | float | TimeOrigin | None = None) -> bytes:
    """The bytes of a ``.skyc`` file for a show (a ZIP holding ``show.json``; see :func:`write_skyc`)."""
    data = json.dumps(skyc_document(show, tolerance_m, time_origin), separators=(",", ":"), allow_nan=False)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        info = zipfile.ZipInfo("show.json", date_time=(2020, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16  # a regular file, readable by all
        zf.writestr(info, data)
    return buf.getvalue()


def write_skyc(show: CompiledShow, path: str | Path, tolerance_m: float = DEFAULT_TOLERANCE_M, *,
               overwrite: bool = True, time_origin: str | float | TimeOrigin | None = None) -> Path:
    """Write a show as a Skybrush ``.skyc`` file.

    Positions are the stage frame unchanged (an indoor show: Skybrush uploads it unchanged); each
    curve becomes cubic Bézier segments within ``tolerance_m`` of it, their boundaries on the
    whole-millisecond grid of the export's clock (t = 0 the music's start unless ``time_origin``
    says otherwise). Yaw is not written (see docs/frames.md). The file is written to a temporary name beside it and moved into place
    (:func:`showctl.outputs.write_atomic`), so a reader never sees half a file; it gets the mode
    the umask gives (``0o666 & ~umask``).

    Args:
        show: the compiled (or imported) show.
        path: output file.
        tolerance_m: resampling tolerance.
        overwrite: replace an existing file; False refuses one.
    Returns:
        The path written.
    Raises:
        ShowError: the file cannot be written (exists without ``overwrite``, unwritable, ...).
    """
    from showctl.outputs import OutputError, write_atomic

    path = Path(path)
    data = skyc_bytes(show, tolerance_m, time_origin)
    try:
        return write_atomic(path, data, replace=overwrite)
    except OutputError as exc:
        raise ShowError(f"cannot write: {exc.message}", file=str(path), hint=exc.hint) from None


# ============================================================================================
# import
# ============================================================================================
class _Archive:
    """A .skyc ZIP held in memory; members are read with size limits and cached."""

    def __init__(self, raw: bytes, file: str) -> None:
        self.file = file
        try:
            self.zf = zipfile.ZipFile(io.BytesIO(raw))
            infos = self.zf.infolist()
        except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
            raise ShowError(f"not a readable .skyc (ZIP) file: {exc}", file=file, hint=_HINT_SKYC) from None
        if len(infos) > MAX_MEMBERS:
            raise ShowError(f"archive has {len(infos)} members (limit {MAX_MEMBERS})", file=file, hint=_HINT_SKYC)
        self.members = {i.filename: i for i in infos if not i.is_dir()}
        self.total = 0
        self.cache: dict[str, Any] = {}

    def error(self, message: str, hint: str = _HINT_SKYC) -> ShowError:
        return ShowError(message, file=self.file, hint=hint)

    def read_json(self, name: str) -> Any:
        if name in self.cache:
            return self.cache[name]
        info = self.members.get(name)
        if info is None:
            raise self.error(f"archive has no member {name!r}")
        if info.file_size > MAX_MEMBER_BYTES:
            raise self.error(f"member {name!r} is {info.file_size} bytes uncompressed (limit {MAX_MEMBER_BYTES})")
        try:
            with self.zf.open(info) as f:
                # Read one byte past the limit: the header's size may lie (a ZIP bomb).
                data = f.read(MAX_MEMBER_BYTES + 1)
        except (zipfile.BadZipFile, RuntimeError, ValueError, OSError, EOFError, NotImplementedError,
                zlib.error, lzma.LZMAError) as exc:  # zlib.error: a damaged deflate stream
            raise self.error(f"cannot read member {name!r}: the archive is damaged ({exc})") from None
        if len(data) > MAX_MEMBER_BYTES:
            raise self.error(f"member {name!r} expands beyond {MAX_MEMBER_BYTES} bytes")
        self.total += len(data)
        if self.total > MAX_TOTAL_BYTES:
            raise self.error(f"archive expands beyond {MAX_TOTAL_BYTES} bytes")
        try:
            doc = json.loads(data.decode("utf-8"), parse_constant=_reject_constant)
        except UnicodeDecodeError:
            raise self.error(f"{name} is not UTF-8 text") from None
        except RecursionError:
            raise self.error(f"{name} is nested too deeply") from None
        except ValueError as exc:
            raise self.error(f"{name} is not valid JSON: {exc}") from None
        self.cache[name] = doc
        return doc

    def resolve(self, node: Any, base: str, where: str) -> Any:
        """Follow ``{"$ref": "./path#"}`` links inside the archive (one level, no escapes)."""
        if not (isinstance(node, dict) and "$ref" in node):
            return node
        ref = node["$ref"]
        if not isinstance(ref, str):
            raise self.error(f"{where}: $ref must be a string")
        target, _, fragment = ref.partition("#")
        if fragment not in ("", "/"):
            raise self.error(f"{where}: $ref fragments are not supported ({ref!r})")
        if "\\" in target or target.startswith("/") or ":" in target:
            raise self.error(f"{where}: $ref {ref!r} must be a relative path inside the archive")
        name = posixpath.normpath(posixpath.join(posixpath.dirname(base), target))
        if name.startswith("../") or name == ".." or name.startswith("/"):
            raise self.error(f"{where}: $ref {ref!r} points outside the archive")
        doc = self.read_json(name)
        if isinstance(doc, dict) and "$ref" in doc:
            raise self.error(f"{where}: $ref {ref!r} points to another $ref (not supported)")
        return doc


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number")


def _num(x: Any, where: str, arc: _Archive) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise arc.error(f"{where} must be a finite number, got {str(x)[:40]!r}")
    return float(x)


def _vec3(x: Any, where: str, arc: _Archive) -> list[float]:
    if not isinstance(x, list) or len(x) != 3:
        raise arc.error(f"{where} must be [x, y, z], got {str(x)[:60]!r}")
    out = [_num(v, f"{where}[{i}]", arc) for i, v in enumerate(x)]
    if any(abs(v) > MAX_COORDINATE_M for v in out):
        raise arc.error(f"{where}: coordinates beyond {MAX_COORDINATE_M:g} m", hint="coordinates are local metres")
    return out


def _time(x: Any, where: str, arc: _Archive) -> float:
    t = _num(x, where, arc)
    if abs(t) > MAX_TIME_S:
        raise arc.error(f"{where}: time {t:g} s is out of range", hint="times are seconds")
    return t


def _dict(x: Any, where: str, arc: _Archive) -> dict:
    if not isinstance(x, dict):
        raise arc.error(f"{where} must be an object")
    return x


def _opt_num(d: dict, key: str, where: str, arc: _Archive) -> float | None:
    v = d.get(key)
    return None if v is None else _num(v, f"{where}.{key}", arc)


def _parse_trajectory(
    traj: Any, where: str, arc: _Archive
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skybrush trajectory → breaks (K+1,) absolute s, coeffs (K, 4, 3) NWU, control hull (P, 3) NWU."""
    traj = _dict(traj, where, arc)
    if traj.get("version") != 1:
        raise arc.error(f"{where}: trajectory version {traj.get('version')!r} is not supported (expected 1)")
    points = traj.get("points")
    if not isinstance(points, list) or not points:
        raise arc.error(f"{where}.points must be a non-empty list")
    if len(points) > MAX_POINTS_PER_DRONE:
        raise arc.error(f"{where}: {len(points)} points (limit {MAX_POINTS_PER_DRONE})")
    takeoff = _time(traj["takeoffTime"], f"{where}.takeoffTime", arc) if traj.get("takeoffTime") is not None else 0.0
    times: list[float] = []
    knots: list[list[float]] = []
    ctrls: list[list[list[float]]] = []
    for k, pt in enumerate(points):
        w = f"{where}.points[{k}]"
        if not isinstance(pt, list) or len(pt) not in (2, 3):
            raise arc.error(f"{w} must be [t, [x, y, z], [control points]]")
        t = _time(pt[0], f"{w}[0]", arc)
        p = _vec3(pt[1], f"{w}[1]", arc)
        cps = pt[2] if len(pt) == 3 else []
        if cps is None:
            cps = []
        if not isinstance(cps, list) or len(cps) > 2:
            raise arc.error(f"{w}: at most 2 control points (a cubic Bézier) are supported",
                            hint="Skybrush segments are straight, quadratic or cubic")
        cps = [_vec3(c, f"{w}[2][{j}]", arc) for j, c in enumerate(cps)]
        if times:
            dt = t - times[-1]
            if dt < 0:
                raise arc.error(f"{w}: time {t} is before the previous point's {times[-1]}",
                                hint="trajectory times must increase")
            if dt < MIN_SEGMENT_S:
                if math.dist(p, knots[-1]) > ZERO_SEGMENT_JUMP_M:
                    raise arc.error(f"{w}: the drone jumps {math.dist(p, knots[-1]):.3f} m in zero time",
                                    hint="a trajectory must be continuous in position")
                continue
        times.append(t)
        knots.append(p)
        ctrls.append(cps)
    t_arr = np.asarray(times) + takeoff
    kn = np.asarray(knots, dtype=float)
    hull = [kn]
    if len(times) == 1:  # a single point: the drone holds there (a short hold piece)
        coeffs = np.zeros((1, 4, 3))
        coeffs[0, 0] = kn[0]
        return np.array([t_arr[0], t_arr[0] + 1.0]), coeffs, kn
    k_seg = len(times) - 1
    coeffs = np.zeros((k_seg, 4, 3))
    dur = np.diff(t_arr)
    n_cp = np.array([len(c) for c in ctrls[1:]])
    for q in (0, 1, 2):
        idx = np.nonzero(n_cp == q)[0]
        if idx.size == 0:
            continue
        pts = np.empty((idx.size, q + 2, 3))
        pts[:, 0] = kn[idx]
        pts[:, -1] = kn[idx + 1]
        if q:
            inner = np.asarray([ctrls[i + 1] for i in idx], dtype=float)
            pts[:, 1:-1] = inner
            hull.append(inner.reshape(-1, 3))
        coeffs[idx, : q + 2] = bezier_to_power(pts, dur[idx])
    return t_arr, coeffs, np.concatenate(hull)


def _parse_yaw(
    node: Any, where: str, arc: _Archive, warnings: list[str], name: str, yaw_offset_rad: float = np.pi / 2
) -> tuple[np.ndarray, np.ndarray] | None:
    """yawControl → (times_s, yaw_enu_rad) of a piecewise-linear yaw, or None."""
    node = _dict(node, where, arc)
    if node.get("version") != 1:
        raise arc.error(f"{where}: yaw control version {node.get('version')!r} is not supported")
    if node.get("autoYaw"):
        warnings.append(f"{name}: Skybrush autoYaw is not supported; yaw held at 0")
        return None
    sp = node.get("setpoints")
    if not isinstance(sp, list):
        raise arc.error(f"{where}.setpoints must be a list")
    if not sp:
        return None
    t, y = [], []
    for k, s in enumerate(sp):
        if not isinstance(s, list) or len(s) < 2:
            raise arc.error(f"{where}.setpoints[{k}] must be [t, yaw_deg]")
        t.append(_time(s[0], f"{where}.setpoints[{k}][0]", arc))
        y.append(_num(s[1], f"{where}.setpoints[{k}][1]", arc))
        if abs(y[-1]) > 1e6:
            raise arc.error(f"{where}.setpoints[{k}]: yaw {y[-1]:g}° is out of range")
    t_arr = np.asarray(t)
    if np.any(np.diff(t_arr) <= 0):
        raise arc.error(f"{where}: yaw setpoint times must increase")
    offset = _opt_num(node, "autoYawOffset", where, arc) or 0.0
    # Assumed: Skybrush yaw in degrees, counter-clockwise about z up in the file's frame (NWU
    # outdoors: +90° to ENU; the stage frame indoors: unchanged).
    yaw_enu = np.radians(np.asarray(y) + offset) + yaw_offset_rad
    return t_arr, yaw_enu


def _with_yaw(breaks: np.ndarray, coeffs_enu: np.ndarray, yaw: tuple[np.ndarray, np.ndarray] | None) -> Trajectory:
    full = np.zeros((coeffs_enu.shape[0], 4, 4))
    full[:, :, :3] = coeffs_enu
    traj = Trajectory(breaks, full)
    if yaw is None:
        return traj
    yt, yv = yaw
    b, c, s = refine_breaks(traj, yt)
    a, e = b[:-1], b[1:]
    ya, ye = np.interp(a, yt, yv), np.interp(e, yt, yv)
    c = c.copy()
    c[:, :, 3] = 0.0
    c[:, 0, 3] = ya
    c[:, 1, 3] = (ye - ya) / (e - a)  # no setpoint lies inside a refined piece
    return Trajectory(b, c, s)


def _polygon_box(geo: dict, arc: _Archive, warnings: list[str], to_enu: Any = nwu_to_enu) -> tuple[np.ndarray, np.ndarray] | None:
    """Horizontal (x, y) ENU bounding box of the inclusion polygons, or None."""
    if geo.get("version", 1) != 1:
        raise arc.error(f"settings.geofence: version {geo.get('version')!r} is not supported")
    polys = geo.get("polygons") or []
    if not isinstance(polys, list):
        raise arc.error("settings.geofence.polygons must be a list")
    pts_all = []
    for k, poly in enumerate(polys):
        poly = _dict(poly, f"settings.geofence.polygons[{k}]", arc)
        pts = poly.get("points")
        if not isinstance(pts, list) or len(pts) < 3:
            raise arc.error(f"settings.geofence.polygons[{k}].points must list at least 3 points")
        xy = []
        for j, p in enumerate(pts):
            if not isinstance(p, list) or len(p) not in (2, 3):
                raise arc.error(f"settings.geofence.polygons[{k}].points[{j}] must be [x, y] or [x, y, z]")
            xy.append([_num(v, f"settings.geofence.polygons[{k}].points[{j}]", arc) for v in p[:2]])
        if not poly.get("isInclusion", False):
            warnings.append("the geofence's exclusion polygons are not supported and were ignored")
            continue
        enu = to_enu(np.column_stack([np.asarray(xy), np.zeros(len(xy))]))[:, :2]
        ux = np.unique(np.round(enu[:, 0], 6))
        uy = np.unique(np.round(enu[:, 1], 6))
        if ux.size > 2 or uy.size > 2:
            warnings.append("the geofence polygon is not an axis-aligned rectangle in ENU; "
                            "its bounding box (larger than the polygon) is used")
        pts_all.append(enu)
    if not pts_all:
        return None
    allp = np.concatenate(pts_all)
    return allp.min(axis=0), allp.max(axis=0)


def read_skyc(
    path: str | Path, profile: PlatformProfile | None = None, fence_pad_m: float = DEFAULT_FENCE_PAD_M
) -> CompiledShow:
    """Load a Skybrush ``.skyc`` show as a CompiledShow that keeps the file's own curves.

    - names: ``settings.name``, else ``drone_01``, ``drone_02``, … in file order;
    - homes: ``settings.home`` (NWU → ENU); missing → the first point on the ground, with a warning;
    - geofence: the inclusion polygons' box (altitudes from the geofence or the validation
      block); missing → the bounding box of all Bézier control points and homes plus
      ``fence_pad_m``, with a warning;
    - ``Stage.min_separation_m`` from ``settings.validation.minDistance`` (else the default);
      the validation block is kept in ``metadata["skyc_validation"]``;
    - yaw from ``yawControl`` when present (assumed degrees CCW in NWU), else 0.

    Args:
        path: the .skyc file.
        profile: the platform the show is flown on (default: the built-in default profile).
        fence_pad_m: margin around the default geofence.
    Raises:
        ShowError: unreadable, hostile or malformed files.
    """
    path = Path(path)
    file = str(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ShowError(f"file is {size} bytes (limit {MAX_FILE_BYTES})", file=file, hint=_HINT_SKYC)
        raw = path.read_bytes()
    except OSError as exc:
        raise ShowError(f"cannot read file: {exc.strerror or exc}", file=file) from None
    arc = _Archive(raw, file)
    try:
        return _build_show(arc, path, profile, fence_pad_m)
    except ShowError:
        raise
    except (ShapeError, RecursionError, MemoryError, OverflowError) as exc:  # last line of defence
        raise arc.error(f"cannot load show: {type(exc).__name__}") from None


def _identity(v: Any) -> np.ndarray:
    return np.array(v, dtype=float)


def _is_stage_frame(doc: dict) -> bool:
    """Whether the file's coordinates are the stage frame (read unchanged) rather than NWU.

    ``meta.showctl.frame`` (showctl's own exports) decides; else ``environment.type: indoor``
    (Skybrush uploads an indoor show unchanged); else, outdoors, Skybrush's local NWU frame.
    """
    meta = doc.get("meta")
    own = meta.get("showctl") if isinstance(meta, dict) else None
    frame = own.get("frame") if isinstance(own, dict) else None
    if isinstance(frame, dict) and isinstance(frame.get("name"), str):
        return frame["name"] == "stage"
    env = doc.get("environment")
    return isinstance(env, dict) and env.get("type") == "indoor"


def _build_show(arc: _Archive, path: Path, profile: PlatformProfile | None, fence_pad_m: float) -> CompiledShow:
    doc = _dict(arc.read_json("show.json"), "show.json", arc)
    if doc.get("version") != 1:
        raise arc.error(f"show.json version {doc.get('version')!r} is not supported (expected 1)")
    swarm = _dict(arc.resolve(doc.get("swarm"), "show.json", "swarm"), "swarm", arc)
    drones = swarm.get("drones")
    if not isinstance(drones, list) or not drones:
        raise arc.error("swarm.drones must be a non-empty list", hint="the show has no drones")
    if len(drones) > MAX_DRONES:
        raise arc.error(f"{len(drones)} drones (limit {MAX_DRONES})")
    settings_doc = doc.get("settings")
    settings_doc = {} if settings_doc is None else _dict(settings_doc, "settings", arc)
    validation = settings_doc.get("validation")
    if validation is not None:
        validation = _dict(validation, "settings.validation", arc)

    warnings: list[str] = []
    indoor = _is_stage_frame(doc)
    to_enu = _identity if indoor else nwu_to_enu
    width = max(2, len(str(len(drones))))
    names: list[str] = []
    homes: list[np.ndarray] = []
    trajs: list[Trajectory] = []
    hulls: list[np.ndarray] = []
    missing_home = []
    for i, drone in enumerate(drones):
        where = f"swarm.drones[{i}]"
        drone = _dict(drone, where, arc)
        st = _dict(drone.get("settings"), f"{where}.settings", arc)
        name = st.get("name")
        if name is None:
            name = f"drone_{i + 1:0{width}d}"
        elif not isinstance(name, str) or not name.strip() or len(name) > 200:
            raise arc.error(f"{where}.settings.name must be a non-empty string")
        if "trajectory" not in st:
            raise arc.error(f"{where}.settings has no trajectory")
        t_node = arc.resolve(st["trajectory"], "show.json", f"{where}.settings.trajectory")
        breaks, coeffs_nwu, hull_nwu = _parse_trajectory(t_node, f"{where}.settings.trajectory", arc)
        coeffs_enu = to_enu(coeffs_nwu)
        yaw = None
        if st.get("yawControl") is not None:
            y_node = arc.resolve(st["yawControl"], "show.json", f"{where}.settings.yawControl")
            yaw = _parse_yaw(y_node, f"{where}.settings.yawControl", arc, warnings, name, 0.0 if indoor else np.pi / 2)
        traj = _with_yaw(breaks, coeffs_enu, yaw)
        trajs.append(Trajectory(traj.breaks_s, traj.coeffs, np.full(traj.n_pieces, i)))
        if st.get("home") is not None:
            home = to_enu(np.asarray(_vec3(st["home"], f"{where}.settings.home", arc)))
        else:
            home = to_enu(coeffs_nwu[0, 0])
            missing_home.append(name)
        homes.append(home)
        hulls.append(to_enu(hull_nwu))
        names.append(name)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise arc.error(f"drone names repeat: {', '.join(dup[:5])}", hint="give every drone its own name")
    homes_m = np.asarray(homes)
    ground = float(np.min(homes_m[:, 2])) if not missing_home else 0.0
    if missing_home:
        homes_m[[names.index(n) for n in missing_home], 2] = ground
        warnings.append(f"no home for {', '.join(missing_home[:5])}{'…' if len(missing_home) > 5 else ''}: "
                        "the first trajectory point on the ground is used")
    any_yaw = any(np.any(t.coeffs[:, :, 3] != 0) for t in trajs)
    if any_yaw:
        warnings.append("yaw read from Skybrush yawControl assuming degrees counter-clockwise in "
                        + ("the stage frame" if indoor else "NWU"))

    # --- geofence ---------------------------------------------------------------------------
    pts = np.concatenate(hulls + [homes_m])
    lo, hi = pts.min(axis=0) - fence_pad_m, pts.max(axis=0) + fence_pad_m
    geo = settings_doc.get("geofence")
    box = None
    if geo:
        geo = _dict(arc.resolve(geo, "show.json", "settings.geofence"), "settings.geofence", arc)
        box = _polygon_box(geo, arc, warnings, to_enu)
    if box is not None:
        lo[:2], hi[:2] = box
        zmin = _opt_num(geo, "minAltitude", "settings.geofence", arc)
        zmax = _opt_num(geo, "maxAltitude", "settings.geofence", arc)
        if zmax is None and validation is not None:
            zmax = _opt_num(validation, "maxAltitude", "settings.validation", arc)
        if zmin is not None:
            lo[2] = ground + zmin
        if zmax is not None:
            hi[2] = ground + zmax
    else:
        warnings.append(f"the file has no geofence polygon: using the trajectories' bounding box (homes included) "
                        f"plus {fence_pad_m:g} m as the default geofence")
    stage_kwargs: dict[str, Any] = {"ground_z_m": ground}
    if validation is not None and validation.get("minDistance") is not None:
        stage_kwargs["min_separation_m"] = _num(validation["minDistance"], "settings.validation.minDistance", arc)
    try:
        stage = Stage(geofence=Geofence(min_m=tuple(lo), max_m=tuple(hi)), **stage_kwargs)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise arc.error(f"the show's geofence or validation settings are unusable: {err['msg']}",
                        hint="check settings.geofence and settings.validation") from None

    meta = doc.get("meta") if isinstance(doc.get("meta"), dict) else {}
    title = meta.get("title")
    name = title if isinstance(title, str) and title.strip() else path.stem
    metadata: dict[str, Any] = {"skyc_file": path.name, "skyc_frame": "stage" if indoor else "nwu"}
    own = meta.get("showctl") if isinstance(meta, dict) else None
    if isinstance(own, dict) and isinstance(own.get("time_origin"), dict):
        metadata["skyc_time_origin"] = json.loads(json.dumps(own["time_origin"]))
    if validation is not None:
        metadata["skyc_validation"] = json.loads(json.dumps(validation))
    return CompiledShow(
        name=name,
        drone_names=tuple(names),
        trajectories=TrajectorySet(trajs),
        homes_m=homes_m,
        stage=stage,
        profile=profile if profile is not None else load_profile(),
        music=None,
        sources=tuple(SourceRef(file=str(path), label=f"{n} trajectory") for n in names),
        origin="imported:skyc",
        warnings=tuple(warnings),
        metadata=metadata,
    )
