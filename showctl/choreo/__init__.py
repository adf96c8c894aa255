"""The choreography compiler: ShowSpec → CompiledShow (smooth per-drone trajectories).

Public API: :func:`compile_show`, :func:`load_show`, :func:`compile_spec`, and
:func:`~showctl.choreo.metrics.show_metrics` for summaries.
"""

from showctl.choreo.compiler import compile_spec
from showctl.choreo.loader import compile_show, load_show

__all__ = ["compile_show", "compile_spec", "load_show"]
