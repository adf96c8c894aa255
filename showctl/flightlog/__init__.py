"""Flight logs: one MCAP file per run (simulated or flown), readable by showctl and Foxglove.

``FlightLogWriter`` writes ticks and events crash-safely; ``read_log`` loads a log (complete or
truncated) into arrays over time × drone. File layout and design decisions: ``docs/flightlog.md``.
"""

from showctl.flightlog.reader import FlightLog, read_log
from showctl.flightlog.writer import FlightLogWriter

__all__ = ["FlightLog", "FlightLogWriter", "read_log"]
