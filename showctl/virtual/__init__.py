"""Virtual drones: simulated vehicles that speak showctl's MAVLink subset on loopback.

- :mod:`showctl.virtual.autopilot` — :class:`VirtualAutopilot`, one vehicle's arming, take-off,
  landing, setpoint timeouts and GCS failsafe (pure);
- :mod:`showctl.virtual.server` — :class:`VirtualDrones`, N vehicles on UDP ports, flown by the
  simulator (:class:`~showctl.fleet.sim.SimFleet`).
"""

from showctl.virtual.autopilot import DEFAULT_PARAMS, VirtualAutopilot
from showctl.virtual.server import VirtualDrones, fleet_yaml

__all__ = ["DEFAULT_PARAMS", "VirtualAutopilot", "VirtualDrones", "fleet_yaml"]
