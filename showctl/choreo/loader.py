"""Entry points: compile a show from a spec, a path or text; load any show file by its suffix."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from showctl.choreo.compiler import compile_spec
from showctl.compiled import CompiledShow
from showctl.dsl import ShowSpec, load_spec
from showctl.errors import ShowError
from showctl.platform import load_profile


def compile_show(
    spec_or_path: ShowSpec | str | Path | bytes,
    profile: str | None = None,
    overrides: dict | None = None,
) -> CompiledShow:
    """Compile a show: a :class:`ShowSpec`, a ``.yaml`` path, or YAML text/bytes.

    Raises:
        ShowError: any problem in the show, located at its file, line and column.
    """
    spec = spec_or_path if isinstance(spec_or_path, ShowSpec) else load_spec(spec_or_path)
    return compile_spec(spec, profile=profile, overrides=overrides)


def load_show(path: str | Path, profile: str | None = None, overrides: dict | None = None) -> CompiledShow:
    """Load a show by suffix: ``.yaml``/``.yml`` compile, ``.showc`` load, ``.skyc`` import.

    Args:
        path: the show file.
        profile: platform profile name or path (replaces the show's own; for ``.skyc`` files,
            which carry none, the profile to fly them with).
        overrides: profile fields to replace.
    Raises:
        ShowError: unknown suffix or a bad file. ConfigError: a bad profile.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return compile_show(p, profile=profile, overrides=overrides)
    if suffix == ".showc":
        show = CompiledShow.load(p)
        if profile is not None or overrides:
            prof = load_profile(profile or show.profile.name, overrides) if profile else show.profile.with_overrides(overrides)
            show = dataclasses.replace(show, profile=prof)
        return show
    if suffix == ".skyc":
        from showctl.formats.skyc import read_skyc  # lazily: the exporter package is optional here

        prof = load_profile(profile, overrides) if profile else (load_profile("bebop2", overrides) if overrides else None)
        return read_skyc(p, prof)
    raise ShowError(
        f"unknown show file type {p.suffix or '(none)'!r}",
        file=str(p),
        hint="use a .yaml choreography, a compiled .showc or a Skybrush .skyc",
    )
