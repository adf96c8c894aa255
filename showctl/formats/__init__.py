"""Other systems' show formats: Skybrush ``.skyc`` and Crazyswarm trajectory CSVs.

Frames and signs at these boundaries, and every export's time origin, are described in
``docs/frames.md``; the Crazyflie's trajectory memory and the refit that fits it in
:mod:`showctl.formats.poly4d` and :mod:`showctl.formats.refit`.
"""

from showctl.formats.crazyswarm import crazyswarm_export, read_crazyswarm, read_crazyswarm_export, write_crazyswarm
from showctl.formats.pieces import velocity_jumps
from showctl.formats.skyc import read_skyc, write_skyc

__all__ = ["read_skyc", "write_skyc", "read_crazyswarm", "read_crazyswarm_export", "write_crazyswarm",
           "crazyswarm_export", "velocity_jumps"]
