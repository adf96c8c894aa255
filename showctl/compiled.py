"""The compiled show: what simulate, validate, fly and the exporters consume.

A :class:`CompiledShow` is either compiled from a YAML show (continuous to acceleration, ground
to ground) or imported from another system (``origin`` says which; then only position continuity
is promised). It saves to and loads from one JSON file (``.showc``), and has a content hash that
distributed agents compare with the conductor's before a show starts.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from showctl.errors import ShowError
from showctl.platform import PlatformProfile
from showctl.stage import Music, Stage
from showctl.trajectory import Trajectory, TrajectorySet

FORMAT_NAME = "showctl.compiled"
FORMAT_VERSION = 1

MAX_SHOWC_BYTES = 1024 * 2**20
"""Largest uncompressed ``.showc`` read (a 10,000-drone, 30-minute show is far below)."""


@dataclass(frozen=True)
class SourceRef:
    """Where a piece of trajectory came from: a YAML node, or an imported file."""

    file: str
    line: int | None = None
    column: int | None = None
    label: str = ""
    """What the node is, for example ``goto ring`` or ``takeoff``."""

    def __str__(self) -> str:
        loc = self.file
        if self.line is not None:
            loc += f":{self.line}"
            if self.column is not None:
                loc += f":{self.column}"
        return f"{loc} ({self.label})" if self.label else loc


@dataclass(frozen=True)
class CompiledShow:
    """Per-drone trajectories with the stage and platform they are flown on.

    Attributes:
        name: show name.
        drone_names: N names, in trajectory order.
        trajectories: N trajectories (x, y, z in ENU metres, yaw in rad).
        homes_m: (N, 3) ground positions (take-off and landing spots).
        stage: geofence, distances, safety model.
        profile: platform profile with the show's overrides applied.
        music: tempo for bar:beat display, or None for a show timed in seconds.
        sources: source references indexed by ``Trajectory.sources``.
        origin: ``compiled`` or ``imported:skyc`` (continuity only guaranteed for compiled).
        warnings: notes from compiling or importing (for example a defaulted geofence).
    """

    name: str
    drone_names: tuple[str, ...]
    trajectories: TrajectorySet
    homes_m: np.ndarray
    stage: Stage
    profile: PlatformProfile
    music: Music | None = None
    sources: tuple[SourceRef, ...] = ()
    origin: str = "compiled"
    warnings: tuple[str, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_drones(self) -> int:
        return len(self.drone_names)

    @property
    def start_s(self) -> float:
        return self.trajectories.start_s

    @property
    def end_s(self) -> float:
        return self.trajectories.end_s

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def source(self, index: int) -> SourceRef | None:
        """The source reference for a piece's source index, or None."""
        if 0 <= index < len(self.sources):
            return self.sources[index]
        return None

    # --- persistence --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": self.name,
            "origin": self.origin,
            "drone_names": list(self.drone_names),
            "homes_m": np.asarray(self.homes_m).tolist(),
            "stage": self.stage.model_dump(mode="json"),
            "profile": self.profile.model_dump(mode="json"),
            "music": None if self.music is None else self.music.model_dump(mode="json"),
            "sources": [
                {"file": s.file, "line": s.line, "column": s.column, "label": s.label}
                for s in self.sources
            ],
            "warnings": list(self.warnings),
            "metadata": self.metadata,
            "trajectories": [
                {
                    "breaks_s": t.breaks_s.tolist(),
                    "coeffs": t.coeffs.tolist(),
                    "sources": t.sources.tolist(),
                }
                for t in self.trajectories.trajectories
            ],
        }

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON form (what agents compare before a show)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def to_bytes(self) -> bytes:
        """The ``.showc`` file's bytes: gzip-compressed JSON of :meth:`to_dict`."""
        data = json.dumps(self.to_dict(), separators=(",", ":")).encode()
        return gzip.compress(data, mtime=0)

    def save(self, path: str | Path, *, overwrite: bool = True) -> Path:
        """Write the show as gzip-compressed JSON (``.showc``), atomically (a reader never sees
        half a file; see :func:`showctl.outputs.write_atomic`).

        Args:
            overwrite: replace an existing file; False refuses one (OutputError).
        """
        from showctl.outputs import write_atomic

        return write_atomic(path, self.to_bytes(), replace=overwrite)

    @staticmethod
    def from_dict(data: dict[str, Any], file: str = "<compiled>") -> CompiledShow:
        if data.get("format") != FORMAT_NAME:
            raise ShowError("not a showctl compiled show", file=file, hint="compile a YAML show with `showctl compile SHOW.yaml --out FILE.showc`")
        if data.get("version") != FORMAT_VERSION:
            raise ShowError(f"compiled show version {data.get('version')} is not supported", file=file,
                            hint=f"recompile it with this showctl (version {FORMAT_VERSION})")
        try:
            trajs = [
                Trajectory(np.array(t["breaks_s"]), np.array(t["coeffs"]), np.array(t["sources"]))
                for t in data["trajectories"]
            ]
            return CompiledShow(
                name=data["name"],
                drone_names=tuple(data["drone_names"]),
                trajectories=TrajectorySet(trajs),
                homes_m=np.array(data["homes_m"], dtype=float).reshape(-1, 3),
                stage=Stage.model_validate(data["stage"]),
                profile=PlatformProfile.model_validate(data["profile"]),
                music=None if data.get("music") is None else Music.model_validate(data["music"]),
                sources=tuple(SourceRef(**s) for s in data.get("sources", [])),
                origin=data.get("origin", "compiled"),
                warnings=tuple(data.get("warnings", [])),
                metadata=dict(data.get("metadata", {})),
            )
        except ShowError:
            raise
        except Exception as exc:  # any malformed field: one typed error
            raise ShowError(f"corrupt compiled show: {exc}", file=file,
                            hint="recompile it from its YAML source") from None

    @staticmethod
    def load(path: str | Path) -> CompiledShow:
        path = Path(path)
        hint = "recompile it from its YAML source with `showctl compile SHOW.yaml --out FILE.showc`"
        try:
            raw = path.read_bytes()
            if raw[:2] == b"\x1f\x8b":
                with gzip.GzipFile(fileobj=io.BytesIO(raw)) as gz:
                    raw = gz.read(MAX_SHOWC_BYTES + 1)  # read one byte past the limit: a bomb stops here
                if len(raw) > MAX_SHOWC_BYTES:
                    raise ShowError(f"compiled show expands beyond {MAX_SHOWC_BYTES} bytes", file=str(path), hint=hint)
            data = json.loads(raw)
        except ShowError:
            raise
        except (OSError, ValueError, EOFError, zlib.error) as exc:  # zlib.error: a damaged deflate stream
            raise ShowError(f"cannot read compiled show: {exc}", file=str(path), hint=hint) from None
        except RecursionError:
            raise ShowError("cannot read compiled show: nested too deeply", file=str(path), hint=hint) from None
        if not isinstance(data, dict):
            raise ShowError("not a showctl compiled show (not a JSON object)", file=str(path), hint=hint)
        return CompiledShow.from_dict(data, file=str(path))
