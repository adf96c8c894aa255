"""Pre-show clearance: static checks of a compiled show and the clearance report.

``validate_show(show)`` proves separation between samples, finds the exact extremes of what the
show asks of each drone, and warns where the LP's safety constraints would be active. It never
prints; ``showctl validate`` presents the report.
"""

from showctl.validate.report import ClearanceReport, Finding, Peak
from showctl.validate.separation import SeparationResult, check_separation
from showctl.validate.static import ValidateOptions, validate_show

__all__ = [
    "ClearanceReport",
    "Finding",
    "Peak",
    "SeparationResult",
    "ValidateOptions",
    "check_separation",
    "validate_show",
]
