"""Shared fixtures: the sample shows, compiled once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from showctl.choreo import compile_show
from showctl.compiled import CompiledShow

SHOWS_DIR = Path(__file__).resolve().parents[2] / "shows"
SAMPLE_SHOWS = sorted(p.name for p in SHOWS_DIR.glob("*.yaml"))


@pytest.fixture(scope="session")
def compiled_shows() -> dict[str, CompiledShow]:
    return {name: compile_show(SHOWS_DIR / name) for name in SAMPLE_SHOWS}
