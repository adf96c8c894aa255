"""Crazyswarm trajectory CSVs: one file per drone, one row per degree-7 polynomial piece.

Header ``duration,x^0,…,x^7,y^0,…,y^7,z^0,…,z^7,yaw^0,…,yaw^7`` (Crazyswarm's own files end
every line with a comma, and so does this writer). Each axis is a polynomial in the time since
the piece's start. Crazyswarm's world frame is the motion-capture frame, z up and right-handed,
and yaw is counter-clockwise about z in radians: showctl maps ENU x, y, z and yaw onto it
unchanged (the stage's +x east/audience-right is Crazyswarm's +x). A CSV holds durations only,
so it starts at t = 0; the writer pads a drone that starts later than the show with a hold so
that every file's t = 0 is the show's start.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from showctl.compiled import CompiledShow
from showctl.errors import ShapeError, ShowError
from showctl.outputs import OutputError, write_atomic
from showctl.trajectory import AXES, Trajectory, derivative_coeffs

__all__ = ["read_crazyswarm", "write_crazyswarm", "crazyswarm_pieces", "format_crazyswarm_csv", "HEADER"]

DEGREE = 7
HEADER = ["duration"] + [f"{a}^{j}" for a in AXES for j in range(DEGREE + 1)]
"""The 33 column names, in file order."""
MAX_FILE_BYTES = 64 * 2**20
MAX_PIECES = 1_000_000
MAX_SEGMENTS_PER_PIECE = 10_000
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


def write_crazyswarm(
    show: CompiledShow, out_dir: str | Path, float_format: str | None = None, tolerance_m: float = 1e-6
) -> list[Path]:
    """Write one Crazyswarm CSV per drone (``<name>.csv``) into ``out_dir`` (created if needed).

    Every file's t = 0 is the show's start (a later-starting drone gets a leading hold piece).
    Coordinates are ENU unchanged (Crazyswarm's frame is z up, right-handed).

    Returns:
        The paths written, in drone order.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ShowError(f"cannot create the output directory: {exc.strerror or exc}", file=str(out),
                        hint="choose a writable directory") from None
    t0 = show.start_s
    paths: list[Path] = []
    used: set[str] = set()
    for name, traj in zip(show.drone_names, show.trajectories.trajectories):
        dur, coeffs = crazyswarm_pieces(traj, tolerance_m)
        lead = traj.start_s - t0
        if lead > 1e-9:
            hold = np.zeros((1, DEGREE + 1, 4))
            hold[0, 0] = traj.evaluate(traj.start_s)
            dur, coeffs = np.concatenate([[lead], dur]), np.concatenate([hold, coeffs])
        base = _safe_filename(name)
        stem, n = base, 2
        while stem.lower() in used:
            stem, n = f"{base}_{n}", n + 1
        used.add(stem.lower())
        p = out / f"{stem}.csv"
        try:  # whole files, moved into place (a reader never sees half a file)
            write_atomic(p, format_crazyswarm_csv(dur, coeffs, float_format), replace=True)
        except OutputError as exc:
            raise ShowError(f"cannot write: {exc.message}", file=str(p), hint="choose a writable directory") from None
        paths.append(p)
    return paths


# --- import --------------------------------------------------------------------------------
def read_crazyswarm(path: str | Path) -> Trajectory:
    """Load a Crazyswarm trajectory CSV as a Trajectory starting at t = 0 (ENU, yaw in rad).

    Raises:
        ShowError: unreadable file, wrong header, a non-numeric, non-finite or non-positive
            duration, or a wrong number of columns (with the line number).
    """
    path = Path(path)
    file = str(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ShowError(f"file is larger than {MAX_FILE_BYTES} bytes", file=file, hint=_HINT)
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ShowError(f"cannot read file: {exc.strerror or exc}", file=file) from None
    except UnicodeDecodeError:
        raise ShowError("file is not UTF-8 text", file=file, hint=_HINT) from None
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise ShowError(f"not a CSV file: {exc}", file=file, hint=_HINT) from None

    def strip(row: list[str]) -> list[str]:
        return row[:-1] if row and row[-1].strip() == "" else row

    if not rows or [h.strip() for h in strip(rows[0])] != HEADER:
        raise ShowError("missing or wrong header", file=file, line=1, hint=_HINT)
    data = []
    for n, row in enumerate(rows[1:], start=2):
        row = strip(row)
        if not row or all(not v.strip() for v in row):
            continue
        if len(row) != len(HEADER):
            raise ShowError(f"expected {len(HEADER)} values, got {len(row)}", file=file, line=n, hint=_HINT)
        try:
            vals = [float(v) for v in row]
        except ValueError:
            raise ShowError("a value is not a number", file=file, line=n, hint=_HINT) from None
        if not all(math.isfinite(v) for v in vals):
            raise ShowError("values must be finite", file=file, line=n, hint=_HINT)
        if not vals[0] > 0:
            raise ShowError(f"duration must be positive, got {vals[0]}", file=file, line=n, hint=_HINT)
        data.append(vals)
        if len(data) > MAX_PIECES:
            raise ShowError(f"more than {MAX_PIECES} pieces", file=file, line=n, hint=_HINT)
    if not data:
        raise ShowError("no trajectory pieces", file=file, hint=_HINT)
    arr = np.asarray(data)
    breaks = np.concatenate([[0.0], np.cumsum(arr[:, 0])])
    coeffs = arr[:, 1:].reshape(-1, 4, DEGREE + 1).transpose(0, 2, 1)  # (K, 8, 4)
    try:
        return Trajectory(breaks, coeffs)
    except ShapeError as exc:  # durations so small that the breaks collapse
        raise ShowError(f"unusable durations: {exc}", file=file, hint=_HINT) from None
