"""Post-show report: analysis (pure), plots (matplotlib Agg), one self-contained HTML page, and
the terminal summary. ``showctl report LOG.mcap [LOG2.mcap] [--html FILE] [--json]``."""

from showctl.report.analysis import RunAnalysis, analyze
from showctl.report.compare import Comparison, compare

__all__ = ["Comparison", "RunAnalysis", "analyze", "compare"]
