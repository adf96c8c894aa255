"""Other systems' show formats: Skybrush ``.skyc`` and Crazyswarm trajectory CSVs.

Frames and signs at these boundaries are described in ``docs/frames.md``.
"""

from showctl.formats.crazyswarm import read_crazyswarm, write_crazyswarm
from showctl.formats.pieces import velocity_jumps
from showctl.formats.skyc import read_skyc, write_skyc

__all__ = ["read_skyc", "write_skyc", "read_crazyswarm", "write_crazyswarm", "velocity_jumps"]
