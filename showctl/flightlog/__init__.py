"""Flight logs: one MCAP file per run (simulated or flown), readable by showctl and Foxglove.

``FlightLogWriter`` writes ticks and events crash-safely, never blocking a real-time loop
(``background=True``; ``health()`` returns a ``LogHealth``); ``read_log`` loads a log (complete,
truncated or damaged) into arrays over time × drone. File layout and design decisions:
``docs/flightlog.md``.
"""

from showctl.flightlog.reader import FlightLog, read_log
from showctl.flightlog.writer import FlightLogWriter, LogHealth

__all__ = ["FlightLog", "FlightLogWriter", "LogHealth", "read_log"]
