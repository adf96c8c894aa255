"""Real ArduCopter firmware on this machine: boot N SITL instances for a show (``showctl sitl up``)."""

from showctl.sitl.launcher import SitlFleet, SitlInstance, find_sitl_binary

__all__ = ["SitlFleet", "SitlInstance", "find_sitl_binary"]
