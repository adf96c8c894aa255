"""Fixtures for the report tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from report_fixtures import write_known_log  # noqa: E402


@pytest.fixture
def known_log(tmp_path: Path) -> Path:
    """A log of the constructed run: alpha and bravo come within exactly 1.234 m at tick 57."""
    return write_known_log(tmp_path / "known.mcap")
