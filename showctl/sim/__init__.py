"""Vectorized multi-drone simulation: physics, truth model, sensors, faults and their presets.

- :mod:`showctl.sim.physics` — :class:`QuadPhysics`, :class:`PhysicsState` (the airframe);
- :mod:`showctl.sim.truth` — :class:`ModelMismatch`, :class:`TruthModel`, :func:`draw_truth`;
- :mod:`showctl.sim.latency` — :class:`CommandDelayLine`;
- :mod:`showctl.sim.sensors` — :class:`PoseSensor`, :class:`VelocitySensor`, :class:`DelayedChannel`;
- :mod:`showctl.sim.faults` — dropouts, gusts, stopped drones;
- :mod:`showctl.sim.presets` — :class:`SensorProfile`, ``PRESETS``, :func:`load_sensor_profile`.

The simulator as a fleet backend is :class:`showctl.fleet.sim.SimFleet`.
"""

from showctl.sim.physics import PhysicsState, QuadPhysics
from showctl.sim.presets import PRESETS, SensorProfile, load_sensor_profile
from showctl.sim.truth import ModelMismatch, TruthModel, draw_truth

__all__ = [
    "PRESETS",
    "ModelMismatch",
    "PhysicsState",
    "QuadPhysics",
    "SensorProfile",
    "TruthModel",
    "draw_truth",
    "load_sensor_profile",
]
