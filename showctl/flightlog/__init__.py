"""Flight logs: one MCAP file per run (simulated or flown), readable by showctl and Foxglove.

``FlightLogWriter`` writes ticks and events crash-safely, never blocking a real-time loop
(``background=True``; ``health()`` returns a ``LogHealth``); ``read_log`` loads a log (complete,
truncated or damaged) into arrays over time × drone. File layout and design decisions:
``docs/flightlog.md``. ``read_flight`` reads a distributed flight's conductor log with its agents'
logs as one flight (``merge``).
"""

from showctl.flightlog.reader import FlightLog, read_log
from showctl.flightlog.writer import FlightLogWriter, LogHealth
from showctl.flightlog.merge import LogPart, merge_flight, read_flight

__all__ = ["FlightLog", "FlightLogWriter", "LogHealth", "LogPart", "merge_flight", "read_flight", "read_log"]
