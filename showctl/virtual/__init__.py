"""Virtual drones: simulated vehicles that speak ArduCopter's MAVLink on loopback.

- :mod:`showctl.virtual.ardupilot` — what they copy from ArduCopter 4.7: modes, MAVLink numbers,
  parameter names and defaults, the reasons for refusing (:class:`Refusal`);
- :mod:`showctl.virtual.autopilot` — :class:`VirtualAutopilot`, one vehicle's firmware: modes,
  arming, take-off, landing, setpoint checks and timeouts, GCS failsafe (pure);
- :mod:`showctl.virtual.server` — :class:`VirtualDrones`, N vehicles on UDP ports, flown by the
  simulator (:class:`~showctl.fleet.sim.SimFleet`).
"""

from showctl.virtual.ardupilot import DEFAULT_PARAMS, Refusal
from showctl.virtual.autopilot import RefusalRecord, VirtualAutopilot
from showctl.virtual.server import VirtualDrones, fleet_yaml

__all__ = ["DEFAULT_PARAMS", "Refusal", "RefusalRecord", "VirtualAutopilot", "VirtualDrones",
           "fleet_yaml"]
