"""Crazyswarm trajectory CSVs: one file per drone, one row per degree-7 polynomial piece.

Header ``duration,x^0,…,x^7,y^0,…,y^7,z^0,…,z^7,yaw^0,…,yaw^7`` (Crazyswarm's own files end
every line with a comma, and so does this writer). Each axis is a polynomial in the time since
the piece's start.

**Fits the Crazyflie.** The Crazyflie holds an uploaded trajectory in 4096 bytes, 31 ``poly4d``
pieces (:mod:`showctl.formats.poly4d`). When a show's compiled pieces do not fit, the export refits
every drone with fewer, longer degree-7 pieces within a position tolerance (2 cm by default) and
a yaw tolerance (1°), continuous to acceleration, and validates the refitted show again
(:func:`crazyswarm_export`); a drone that needs more pieces is an error naming it. ``max_pieces``
is for firmware with more memory.

**Time and frame** (:mod:`showctl.formats.origin`). A CSV holds durations only; every file's t = 0
is the export's time origin, the music's start by default, and a drone that starts later gets a
leading hold. Coordinates are the stage frame unchanged (x audience-right, y upstage, z up, yaw
counter-clockwise in radians), Crazyswarm's motion-capture frame. Both are stated in a sidecar,
:data:`SIDECAR_NAME`, beside the CSVs (the CSV header is fixed).

**Reading** is tolerant of what Crazyswarm's own example files do: a header in any letter case,
with or without a trailing comma, blank lines, ``#`` comment lines, trailing commas. What it cannot
read is a :class:`~showctl.errors.ShowError` with the file, line and column.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from showctl.compiled import CompiledShow
from showctl.errors import ShapeError, ShowctlError, ShowError
from showctl.formats.origin import STAGE_FRAME, TimeOrigin, resolve_time_origin
from showctl.formats.poly4d import MAX_PIECES as MAX_PIECES_CRAZYFLIE
from showctl.formats.refit import KinematicBounds, refit, refit_error
from showctl.outputs import OutputError, write_atomic
from showctl.trajectory import AXES, Trajectory, TrajectorySet, derivative_coeffs

__all__ = ["read_crazyswarm", "read_crazyswarm_export", "write_crazyswarm", "crazyswarm_export", "crazyswarm_pieces", "format_crazyswarm_csv",
           "read_sidecar", "CrazyswarmExport", "CrazyflieMemoryError", "RefitNotClearError", "HEADER",
           "SIDECAR_NAME", "MAX_PIECES_CRAZYFLIE"]

DEGREE = 7
HEADER = ["duration"] + [f"{a}^{j}" for a in AXES for j in range(DEGREE + 1)]
"""The 33 column names, in file order."""
MAX_FILE_BYTES = 64 * 2**20
MAX_PIECES = 1_000_000
"""Most rows read from one file (a guard against runaway files, not the Crazyflie's limit)."""
MAX_SEGMENTS_PER_PIECE = 10_000
DEFAULT_REFIT_TOLERANCE_M = 0.02
"""Position tolerance of the refit: 2 cm, well inside the 0.3 m inflation the controller is given."""
DEFAULT_REFIT_YAW_TOLERANCE_RAD = math.radians(1.0)
"""Yaw tolerance of the refit (1°)."""
SIDECAR_NAME = "showctl-export.json"
"""The sidecar beside the CSVs: time origin, frame, refit figures."""
SIDECAR_FORMAT = "showctl.crazyswarm-export"
_HINT = "a Crazyswarm trajectory CSV has the header duration,x^0..x^7,y^0..y^7,z^0..z^7,yaw^0..yaw^7"


# --- export --------------------------------------------------------------------------------
def _hermite7(c: np.ndarray, dur: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degree-7 pieces matching value, 1st, 2nd and 3rd derivative at both ends of every sub-piece.

    Args:
        c: (K, D+1, 4) pieces of degree D > 7; dur (K,); counts (K,) sub-pieces per piece.
    Returns:
        piece index (M,), sub-piece durations (M,), coefficients (M, 8, 4).
    """
    k = c.shape[0]
    piece = np.repeat(np.arange(k), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    j = np.arange(piece.size) - first[piece]
    h = dur[piece] / counts[piece]
    tau0 = j * h
    derivs = [derivative_coeffs(c, r)[piece] for r in range(4)]  # each (M, D+1, 4)

    def at(cc: np.ndarray, tau: np.ndarray) -> np.ndarray:
        powers = tau[:, None] ** np.arange(cc.shape[1])[None, :]
        return np.einsum("mj,mja->ma", powers, cc)

    rhs = np.concatenate(
        [np.stack([at(d, tau0) for d in derivs], 1), np.stack([at(d, tau0 + h) for d in derivs], 1)], axis=1
    )  # (M, 8, 4): derivatives 0..3 at the start, then at the end
    a = np.zeros((piece.size, 8, 8))
    n = np.arange(8)
    for r in range(4):
        fall = np.array([math.perm(int(i), r) if i >= r else 0 for i in n], dtype=float)
        a[:, r, :] = np.where(n == r, fall, 0.0)  # at τ = 0 only τ^r survives
        a[:, 4 + r, :] = fall[None, :] * h[:, None] ** np.maximum(n - r, 0)[None, :]
    out = np.linalg.solve(a, rhs)
    return piece, h, out


def crazyswarm_pieces(trajectory: Trajectory, tolerance_m: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Durations (K',) and degree-7 coefficients (K', 8, 4) for a trajectory.

    Pieces of degree ≤ 7 (or whose coefficients above degree 7 are zero) are copied exactly;
    a higher-degree piece is refitted by degree-7 Hermite pieces (value and three derivatives
    matched at both ends, so continuity is kept) split until within ``tolerance_m`` at checked
    points.
    """
    c = trajectory.coeffs
    dur = np.diff(trajectory.breaks_s)
    if c.shape[1] <= DEGREE + 1:
        out = np.zeros((c.shape[0], DEGREE + 1, 4))
        out[:, : c.shape[1]] = c
        return dur, out
    high = np.any(c[:, DEGREE + 1 :, :] != 0, axis=(1, 2))
    exact = np.zeros((c.shape[0], DEGREE + 1, 4))
    exact[:] = c[:, : DEGREE + 1]
    if not high.any():
        return dur, exact
    idx = np.nonzero(high)[0]
    counts = np.ones(idx.size, dtype=np.int64)
    s = np.linspace(0, 1, 11)[1:-1]
    while True:
        piece, h, fit = _hermite7(c[idx], dur[idx], counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        j = np.arange(piece.size) - first[piece]
        tau = (j * h)[:, None] + h[:, None] * s[None, :]  # (M, S) in the original piece's time
        ref = np.einsum("msj,mja->msa", tau[..., None] ** np.arange(c.shape[1]), c[idx][piece])
        loc = (h[:, None] * s[None, :])[..., None] ** np.arange(DEGREE + 1)
        got = np.einsum("msj,mja->msa", loc, fit)
        err = np.linalg.norm(ref[..., :3] - got[..., :3], axis=-1).max(axis=1)
        bad = np.zeros(idx.size, dtype=bool)
        np.logical_or.at(bad, piece, err > tolerance_m)
        if not bad.any() or np.all(counts[bad] >= MAX_SEGMENTS_PER_PIECE):
            break
        counts = np.where(bad, np.minimum(counts * 2, MAX_SEGMENTS_PER_PIECE), counts)
    # Splice the refitted sub-pieces in, in time order.
    rows_d, rows_c = [], []
    fit_by_piece = {int(p): np.nonzero(piece == n)[0] for n, p in enumerate(idx)}
    for kk in range(c.shape[0]):
        if high[kk]:
            sel = fit_by_piece[kk]
            rows_d.append(h[sel])
            rows_c.append(fit[sel])
        else:
            rows_d.append(dur[kk : kk + 1])
            rows_c.append(exact[kk : kk + 1])
    return np.concatenate(rows_d), np.concatenate(rows_c)


def _fmt(x: float, float_format: str | None) -> str:
    return repr(float(x)) if float_format is None else float_format % x


def format_crazyswarm_csv(durations_s: np.ndarray, coeffs: np.ndarray, float_format: str | None = None) -> str:
    """CSV text for pieces: durations (K,), coeffs (K, 8, 4).

    Args:
        float_format: ``None`` writes each number in its shortest exact form (lossless);
            ``"%f"`` writes six decimals like Crazyswarm's own files (and reproduces them).
    """
    lines = [",".join(HEADER) + ",\n"]
    for d, c in zip(durations_s, coeffs):
        vals = [d] + [c[j, a] for a in range(4) for j in range(DEGREE + 1)]
        lines.append(",".join(_fmt(v, float_format) for v in vals) + ",\n")
    return "".join(lines)


def _safe_filename(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "drone"
    return s[:100]


class CrazyflieMemoryError(ShowctlError, ValueError):
    """A drone's trajectory does not fit the Crazyflie's trajectory memory within the tolerance."""


class RefitNotClearError(ShowctlError, ValueError):
    """The refitted trajectories fail the clearance the compiled ones passed."""


@dataclass(frozen=True)
class CrazyswarmExport:
    """Every drone's pieces for Crazyswarm, and what the export promises.

    Attributes:
        drone_names: N names, in show order.
        durations_s: per drone (K_i,) piece durations, seconds.
        coeffs: per drone (K_i, 8, 4) coefficients of τ^j, x, y, z (m) and yaw (rad).
        origin: the show time that is every file's t = 0.
        refitted: True when the pieces are a refit (fewer, longer pieces), False when they are
            the compiled pieces copied exactly.
        max_pieces: the limit the export was made for.
        tolerance_m: the refit's position tolerance.
        yaw_tolerance_rad: the refit's yaw tolerance.
        max_position_error_m: (N,) worst distance from the compiled curve at every 10 ms, as
            the firmware evaluates the pieces (float32; exact copies differ by that rounding only).
        max_yaw_error_rad: (N,) the same for yaw.
        clearance: the refitted show's clearance report (None when nothing was refitted or
            validation was not asked for).
    """

    drone_names: tuple[str, ...]
    durations_s: tuple[np.ndarray, ...]
    coeffs: tuple[np.ndarray, ...]
    origin: TimeOrigin
    refitted: bool
    max_pieces: int
    tolerance_m: float
    yaw_tolerance_rad: float
    max_position_error_m: np.ndarray
    max_yaw_error_rad: np.ndarray
    clearance: Any = None

    @property
    def piece_counts(self) -> np.ndarray:
        """(N,) pieces per drone."""
        return np.array([d.size for d in self.durations_s])

    def trajectories(self) -> list[Trajectory]:
        """The exported curves in show time (each starts at the origin)."""
        t0 = self.origin.show_time_s
        return [Trajectory(t0 + np.concatenate([[0.0], np.cumsum(d)]), c) for d, c in zip(self.durations_s, self.coeffs)]

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: counts, errors, tolerance, the refitted show's verdict."""
        out: dict[str, Any] = {
            "format": "crazyswarm",
            "time_origin": self.origin.describe(),
            "frame": STAGE_FRAME,
            "refitted": self.refitted,
            "max_pieces": self.max_pieces,
            "pieces_max": int(self.piece_counts.max()),
            "pieces_min": int(self.piece_counts.min()),
            "tolerance_m": self.tolerance_m,
            "yaw_tolerance_rad": self.yaw_tolerance_rad,
            "max_position_error_m": float(self.max_position_error_m.max()),
            "max_yaw_error_rad": float(self.max_yaw_error_rad.max()),
        }
        if self.clearance is not None:
            out["refit_clearance"] = "CLEAR" if self.clearance.clear else "NOT CLEAR"
            out["refit_clearance_errors"] = len(self.clearance.errors)
        return out


def _exact_pieces(show: CompiledShow, origin_s: float, tolerance_m: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The compiled pieces as degree-7 rows, each drone padded with a hold from the origin to its start."""
    ds, cs = [], []
    for traj in show.trajectories.trajectories:
        dur, coeffs = crazyswarm_pieces(traj, tolerance_m)
        lead = traj.start_s - origin_s
        if lead > 1e-9:
            hold = np.zeros((1, DEGREE + 1, 4))
            hold[0, 0] = traj.evaluate(traj.start_s)
            dur, coeffs = np.concatenate([[lead], dur]), np.concatenate([hold, coeffs])
        ds.append(dur)
        cs.append(coeffs)
    return ds, cs


GROUND_BAND_M = 0.01
"""A compiled piece with an end this close to the ground (m) is copied exactly by the refit."""


def fixed_knots(trajectory: Trajectory, ground_z_m: float) -> np.ndarray:
    """Show times that must be refit knots: the curve's start and end, and both ends of every piece
    that begins or ends on the ground. Copied exactly, take-off and landing never dip below the
    floor as a refit across them could (by 0.1 mm on intro_5). (Knots at every rest, the ends of
    every move, were tried too: formations_50 then needs 26-30 pieces instead of 20-25.)"""
    b = trajectory.breaks_s
    z0 = trajectory.coeffs[:, 0, 2]
    z1 = trajectory.evaluate(b[1:] - 1e-12)[:, 2]
    near = (z0 <= ground_z_m + GROUND_BAND_M) | (z1 <= ground_z_m + GROUND_BAND_M)
    return np.unique(np.concatenate([b[:1], b[-1:], b[:-1][near], b[1:][near]]))


def crazyswarm_export(
    show: CompiledShow,
    *,
    max_pieces: int = MAX_PIECES_CRAZYFLIE,
    tolerance_m: float = DEFAULT_REFIT_TOLERANCE_M,
    yaw_tolerance_rad: float = DEFAULT_REFIT_YAW_TOLERANCE_RAD,
    time_origin: str | float | None = None,
    validate: bool = True,
    exact_tolerance_m: float = 1e-6,
) -> CrazyswarmExport:
    """The pieces of a Crazyswarm export that fits ``max_pieces`` per drone.

    When every drone's compiled pieces (plus a leading hold) fit, they are copied exactly.
    Otherwise every drone is refitted (:mod:`showctl.formats.refit`) within ``tolerance_m`` and
    ``yaw_tolerance_rad``, and the refitted show is validated again (``showctl.validate``), since
    the clearance was proven on the compiled curves.

    Raises:
        TimeOriginError: the origin lies after the show's start.
        CrazyflieMemoryError: a drone needs more than ``max_pieces`` pieces even refitted.
        RefitNotClearError: the refitted show is not clear (``validate=True``).
    """
    if not 1 <= max_pieces <= 1_000_000:
        raise CrazyflieMemoryError(f"--max-pieces must be at least 1, got {max_pieces}",
                                   hint=f"the Crazyflie holds {MAX_PIECES_CRAZYFLIE}")
    if not (0 < tolerance_m <= 1.0) or not (0 < yaw_tolerance_rad <= math.pi):
        raise CrazyflieMemoryError(f"the refit tolerance must be in (0, 1] m, got {tolerance_m:g} m",
                                   hint="the default is 0.02 m")
    origin = resolve_time_origin(show, time_origin)
    names = show.drone_names
    ds, cs = _exact_pieces(show, origin.show_time_s, exact_tolerance_m)
    counts = np.array([d.size for d in ds])
    if counts.max() <= max_pieces:
        pos_err, yaw_err = refit_error(list(show.trajectories.trajectories), origin.show_time_s, tuple(ds), tuple(cs))
        return CrazyswarmExport(names, tuple(ds), tuple(cs), origin, False, max_pieces, tolerance_m,
                                yaw_tolerance_rad, pos_err, yaw_err)
    fit = refit(list(show.trajectories.trajectories), origin.show_time_s, tolerance_m, yaw_tolerance_rad, max_pieces,
                knots_s=[fixed_knots(t, show.stage.ground_z_m) for t in show.trajectories.trajectories],
                bounds=KinematicBounds.for_show(show.trajectories, show.profile))
    over = np.nonzero(fit.piece_counts > max_pieces)[0]
    if over.size:
        i = int(over[0])
        others = f" (and {over.size - 1} more drones)" if over.size > 1 else ""
        raise CrazyflieMemoryError(
            f"drone {names[i]!r} needs more than {max_pieces} pieces within {tolerance_m:g} m "
            f"({counts[i]} compiled pieces; the limit is {max_pieces}){others}",
            hint=f"the Crazyflie's trajectory memory holds {MAX_PIECES_CRAZYFLIE} pieces; give --refit-tolerance "
                 f"a larger value, split the show, or --max-pieces for firmware with more memory")
    export = CrazyswarmExport(names, fit.durations_s, fit.coeffs, origin, True, max_pieces, tolerance_m,
                              yaw_tolerance_rad, fit.max_position_error_m, fit.max_yaw_error_rad)
    if validate:
        from showctl.validate import validate_show

        refitted = dataclasses.replace(show, trajectories=TrajectorySet(export.trajectories()))
        report = validate_show(refitted)
        export = dataclasses.replace(export, clearance=report)
        if not report.clear:
            first = report.errors[0]
            raise RefitNotClearError(
                f"the refitted trajectories are not clear: {len(report.errors)} errors, the first: {first.message}",
                hint="lower --refit-tolerance (the refit then needs more pieces) or raise --max-pieces")
    return export


def sidecar_document(show: CompiledShow, export: CrazyswarmExport, files: list[str]) -> dict[str, Any]:
    """The sidecar beside the CSVs: time origin, frame, refit figures, one entry per drone."""
    figures = {k: v for k, v in export.summary().items() if k != "format"}
    return {
        "format": SIDECAR_FORMAT,
        "version": 1,
        "show": show.name,
        **figures,
        "drones": [
            {"name": name, "file": f, "pieces": int(d.size), "duration_s": float(d.sum()),
             "max_position_error_m": float(e), "max_yaw_error_rad": float(y)}
            for name, f, d, e, y in zip(export.drone_names, files, export.durations_s,
                                        export.max_position_error_m, export.max_yaw_error_rad)
        ],
    }


def write_crazyswarm(
    show: CompiledShow, out_dir: str | Path, float_format: str | None = None, *,
    export: CrazyswarmExport | None = None, **options: Any,
) -> list[Path]:
    """Write one Crazyswarm CSV per drone (``<name>.csv``) and the sidecar :data:`SIDECAR_NAME`
    into ``out_dir`` (created if needed).

    Every file's t = 0 is the export's time origin (the music's start unless
    ``time_origin`` says otherwise); coordinates are the stage frame unchanged. The pieces are
    those of ``export``, else of :func:`crazyswarm_export` called with ``options`` (it fits the
    Crazyflie's 31 pieces by default).

    Returns:
        The CSV paths in drone order, then the sidecar's path.
    """
    if export is None:
        export = crazyswarm_export(show, **options)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ShowError(f"cannot create the output directory: {exc.strerror or exc}", file=str(out),
                        hint="choose a writable directory") from None
    paths: list[Path] = []
    used: set[str] = {Path(SIDECAR_NAME).stem.lower()}
    for name, dur, coeffs in zip(export.drone_names, export.durations_s, export.coeffs):
        base = _safe_filename(name)
        stem, n = base, 2
        while stem.lower() in used:
            stem, n = f"{base}_{n}", n + 1
        used.add(stem.lower())
        paths.append(out / f"{stem}.csv")
        _write(paths[-1], format_crazyswarm_csv(dur, coeffs, float_format))
    side = out / SIDECAR_NAME
    doc = sidecar_document(show, export, [p.name for p in paths])
    _write(side, json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return paths + [side]


def _write(p: Path, text: str) -> None:
    try:  # whole files, moved into place (a reader never sees half a file)
        write_atomic(p, text, replace=True)
    except OutputError as exc:
        raise ShowError(f"cannot write: {exc.message}", file=str(p), hint="choose a writable directory") from None


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """The sidecar document of a Crazyswarm export folder (or file path), parsed."""
    p = Path(path)
    if p.is_dir():
        p = p / SIDECAR_NAME
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ShowError(f"cannot read the export's sidecar: {exc}", file=str(p),
                        hint=f"{SIDECAR_NAME} sits beside the CSVs showctl writes") from None
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT:
        raise ShowError("not a showctl Crazyswarm sidecar", file=str(p))
    return doc


def read_crazyswarm_export(folder: str | Path) -> dict[str, Trajectory]:
    """A folder showctl exported: each drone's CSV read back in show time (the sidecar's origin
    added), by drone name.

    Raises:
        ShowError: no sidecar, or a CSV it names cannot be read.
    """
    folder = Path(folder)
    doc = read_sidecar(folder)
    try:
        t0 = float(doc["time_origin"]["show_time_s"])
        entries = [(str(d["name"]), str(d["file"])) for d in doc["drones"]]
    except (KeyError, TypeError, ValueError):
        raise ShowError("the sidecar lacks the time origin or the drones", file=str(folder / SIDECAR_NAME),
                        hint="export the show again with showctl compile --export crazyswarm") from None
    out = {}
    for name, f in entries:
        if Path(f).name != f:
            raise ShowError(f"the sidecar names a file outside the folder: {f!r}", file=str(folder / SIDECAR_NAME))
        traj = read_crazyswarm(folder / f)
        out[name] = Trajectory(traj.breaks_s + t0, traj.coeffs)
    return out


# --- import --------------------------------------------------------------------------------
_WAYPOINT_HEADER = re.compile(r"^\s*id\s*,\s*x", re.IGNORECASE)


def _cells(line: str) -> list[tuple[int, str]]:
    """(1-based column, stripped text) of each comma-separated cell, trailing empty cells dropped."""
    out, col = [], 1
    for part in line.split(","):
        out.append((col + len(part) - len(part.lstrip()), part.strip()))
        col += len(part) + 1
    while out and out[-1][1] == "":
        out.pop()
    return out


def _header_order(cells: list[tuple[int, str]], file: str, line: int) -> list[int]:
    """Column index of each of :data:`HEADER`'s names, from a header row in any case and order."""
    names = [c.lower().replace(" ", "") for _, c in cells]
    missing = [h for h in HEADER if h not in names]
    if missing or len(set(names)) != len(names):
        try:
            [float(c) for _, c in cells]
        except ValueError:
            pass
        else:  # Crazyswarm's uploader skips the first line: this file's first piece would be lost
            raise ShowError("the file has no header: its first line holds numbers", file=file, line=line, column=1,
                            hint=_HINT + " (Crazyswarm skips the first line, so it would lose a piece)")
        what = f"missing column {missing[0]!r}" if missing else "a column name repeats"
        raise ShowError(f"not a Crazyswarm trajectory header: {what}", file=file, line=line, column=1, hint=_HINT)
    extra = [c for c in names if c not in HEADER]
    if extra:
        raise ShowError(f"unknown column {extra[0]!r} in the header", file=file, line=line,
                        column=cells[names.index(extra[0])][0], hint=_HINT)
    return [names.index(h) for h in HEADER]


def read_crazyswarm(path: str | Path) -> Trajectory:
    """Load a Crazyswarm trajectory CSV as a Trajectory starting at t = 0 (stage frame, yaw in rad).

    Tolerated: a UTF-8 byte-order mark, header names in any letter case and order (``Duration``),
    a trailing comma or none, blank lines and lines of commas, ``#`` comment lines (the
    Crazyswarm 2 system tests' files), CRLF line ends.

    Raises:
        ShowError: with file, line and column: an unreadable file, no header or a wrong one (a
            waypoints file ``id,x,y,z,t`` is named as such), a value that is not a finite number,
            a duration that is not positive, a row with too few or too many values, no pieces.
    """
    path = Path(path)
    file = str(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ShowError(f"file is larger than {MAX_FILE_BYTES} bytes", file=file, hint=_HINT)
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ShowError(f"cannot read file: {exc.strerror or exc}", file=file) from None
    except UnicodeDecodeError as exc:
        raise ShowError(f"file is not UTF-8 text (byte {exc.start})", file=file, hint=_HINT) from None
    if "\x00" in text:
        raise ShowError("file is binary, not CSV text", file=file, hint=_HINT)
    order: list[int] | None = None
    data: list[list[float]] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped or stripped.startswith("#") or not stripped.strip(", \t"):
            continue
        cells = _cells(raw)
        if order is None:
            if _WAYPOINT_HEADER.match(raw):
                raise ShowError("this is a waypoints file (id, x, y, z, t), not a trajectory of polynomial pieces",
                                file=file, line=n, column=1,
                                hint="generate a trajectory from the waypoints first (uav_trajectories' genTrajectory)")
            order = _header_order(cells, file, n)
            continue
        if len(cells) != len(HEADER):
            col = cells[len(HEADER)][0] if len(cells) > len(HEADER) else len(raw.rstrip(", \t")) + 1
            raise ShowError(f"expected {len(HEADER)} values, got {len(cells)}", file=file, line=n, column=col, hint=_HINT)
        row = []
        for col, c in cells:
            try:
                v = float(c)
            except ValueError:
                raise ShowError(f"{c[:20]!r} is not a number", file=file, line=n, column=col, hint=_HINT) from None
            if not math.isfinite(v):
                raise ShowError(f"values must be finite, got {c[:20]!r}", file=file, line=n, column=col, hint=_HINT)
            row.append(v)
        row = [row[i] for i in order]
        if not row[0] > 0:
            raise ShowError(f"duration must be positive, got {row[0]:g}", file=file, line=n,
                            column=cells[order[0]][0], hint=_HINT)
        data.append(row)
        if len(data) > MAX_PIECES:
            raise ShowError(f"more than {MAX_PIECES} pieces", file=file, line=n, hint=_HINT)
    if order is None:
        raise ShowError("missing header: the file is empty", file=file, line=1, hint=_HINT)
    if not data:
        raise ShowError("no trajectory pieces", file=file, hint=_HINT)
    arr = np.asarray(data)
    breaks = np.concatenate([[0.0], np.cumsum(arr[:, 0])])
    coeffs = arr[:, 1:].reshape(-1, 4, DEGREE + 1).transpose(0, 2, 1)  # (K, 8, 4)
    try:
        return Trajectory(breaks, coeffs)
    except ShapeError as exc:  # durations so small that the breaks collapse
        raise ShowError(f"unusable durations: {exc}", file=file, hint=_HINT) from None
