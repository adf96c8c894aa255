"""The Crazyflie's trajectory memory: ``poly4d`` pieces packed as the firmware holds them.

The firmware (``crazyflie-firmware``, ``src/modules/interface/pptraj.h``) stores an uploaded
trajectory as an array of

    struct poly4d { float p[4][8]; float duration; }   // x, y, z, yaw; coefficient j of τ^j

packed little-endian: 4 × 8 float32 coefficients then a float32 duration, 132 bytes a piece, in a
4096-byte memory: at most 31 pieces (4092 bytes).
"""

from __future__ import annotations

import numpy as np

from showctl.errors import ShapeError

POLY4D_BYTES = 132
"""One piece: 33 little-endian float32 values."""
TRAJECTORY_MEMORY_BYTES = 4096
"""The Crazyflie's trajectory memory (``TRAJECTORY_MEMORY_SIZE`` in the firmware)."""
MAX_PIECES = TRAJECTORY_MEMORY_BYTES // POLY4D_BYTES
"""31 pieces of degree 7 fit."""

_DTYPE = np.dtype([("p", "<f4", (4, 8)), ("duration", "<f4")])
assert _DTYPE.itemsize == POLY4D_BYTES


def pack_poly4d(durations_s: np.ndarray, coeffs: np.ndarray, memory_bytes: int = TRAJECTORY_MEMORY_BYTES) -> bytes:
    """The bytes of a trajectory memory holding these pieces (unused bytes zero).

    Args:
        durations_s: (K,) piece durations.
        coeffs: (K, 8, 4) coefficients, axis order x, y, z, yaw.
        memory_bytes: the memory's size.
    Raises:
        ShapeError: wrong shapes, or the pieces do not fit the memory.
    """
    d = np.asarray(durations_s, dtype=float)
    c = np.asarray(coeffs, dtype=float)
    if d.ndim != 1 or c.shape != (d.size, 8, 4):
        raise ShapeError(f"need durations (K,) and coeffs (K, 8, 4), got {d.shape} and {c.shape}")
    if d.size * POLY4D_BYTES > memory_bytes:
        raise ShapeError(f"{d.size} pieces need {d.size * POLY4D_BYTES} bytes, the memory holds {memory_bytes}")
    rec = np.zeros(d.size, dtype=_DTYPE)
    rec["p"] = c.transpose(0, 2, 1)  # (K, axis, j)
    rec["duration"] = d
    return rec.tobytes() + bytes(memory_bytes - d.size * POLY4D_BYTES)


def unpack_poly4d(memory: bytes, n_pieces: int) -> tuple[np.ndarray, np.ndarray]:
    """The first ``n_pieces`` pieces of a trajectory memory: durations (K,) and coeffs (K, 8, 4), float32 values."""
    if n_pieces * POLY4D_BYTES > len(memory):
        raise ShapeError(f"{n_pieces} pieces need {n_pieces * POLY4D_BYTES} bytes, got {len(memory)}")
    rec = np.frombuffer(memory, dtype=_DTYPE, count=n_pieces)
    return rec["duration"].astype(float), rec["p"].transpose(0, 2, 1).astype(float)
