"""The choreography language: safe YAML loading with source positions, timing, models.

Public API: :func:`load_spec` (path or text → :class:`ShowSpec`), :class:`ShowSpec` and its
parts, :func:`formation_points`, and the timing helpers.
"""

from showctl.dsl.formations import FormationSizeError, FormationSpec, formation_points
from showctl.dsl.load import load_spec, spec_from_data
from showctl.dsl.moves import Step
from showctl.dsl.spec import FleetSpec, MusicSpec, ShowSpec, StageSpec
from showctl.dsl.timing import Duration, TimingError, parse_duration, parse_time_point
from showctl.dsl.yaml_source import SourceMap, load_yaml

__all__ = [
    "Duration",
    "FleetSpec",
    "FormationSizeError",
    "FormationSpec",
    "MusicSpec",
    "ShowSpec",
    "SourceMap",
    "StageSpec",
    "Step",
    "TimingError",
    "formation_points",
    "load_spec",
    "load_yaml",
    "parse_duration",
    "parse_time_point",
    "spec_from_data",
]
