"""showctl: a command-line show runner for choreographed drone shows.

The core packages (dsl, choreo, trajectory, validate, control, sim) are pure: they never print,
never read the wall clock and never use global randomness. ``showctl.cli`` is the only shell.
"""

__version__ = "0.1.0"
