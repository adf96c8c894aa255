"""Reading small YAML configuration files (profiles, presets) into a mapping, with typed errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from showctl.errors import ConfigError


def read_yaml_mapping(path: Path, what: str) -> dict[str, Any]:
    """The top-level mapping of a YAML file (safe loader: no tags construct objects).

    Args:
        path: the file.
        what: what the file is, for messages ("platform profile", "sensor profile").
    Raises:
        ConfigError: unreadable, not YAML, or not a mapping.
    """
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path} must be a mapping of fields", hint="write one `field: value` per line")
    return data
