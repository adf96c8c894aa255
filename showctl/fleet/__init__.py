"""Fleets: one interface (:mod:`showctl.fleet.base`) for every backend.

Backends: :class:`showctl.fleet.sim.SimFleet` (in-process simulator). MAVLink will follow.
"""

from showctl.fleet.base import CommandMode, DroneReading, Fleet, FleetState

__all__ = ["CommandMode", "DroneReading", "Fleet", "FleetState"]
