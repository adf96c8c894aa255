"""The per-drone linear-programming controller (the paper's Section IV) and its solver backends."""

from showctl.control.config import ControllerConfig
from showctl.control.controller import DroneResult, LPController, StepResult
from showctl.control.inputs import ControlInputs, SharedStates

__all__ = ["ControlInputs", "ControllerConfig", "DroneResult", "LPController", "SharedStates", "StepResult"]
