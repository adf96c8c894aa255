"""Command latency: a per-drone delay line at physics resolution.

Every physics step the command each drone currently *holds* (the last one sent to it) is written
into a ring buffer; the physics applies, per drone, the entry written ``latency_steps[i]`` steps
earlier. A latency of L seconds at step dt is ``round(L / dt)`` steps (0 = applied at once).
Vectorized: one fancy-index read per step, no per-drone loop.
"""

from __future__ import annotations

import numpy as np

from showctl.errors import ShapeError


class CommandDelayLine:
    """Ring buffer of held commands, (L_max + 1, N, 4).

    Args:
        initial: (N, 4) command held before anything is sent (and assumed held in the past).
        latency_s: scalar or (N,) command latency, s.
        dt_s: physics step, s.
    """

    def __init__(self, initial: np.ndarray, latency_s: float | np.ndarray, dt_s: float) -> None:
        init = np.array(initial, dtype=float)
        if init.ndim != 2 or init.shape[1] != 4:
            raise ShapeError(f"initial command must be (N, 4), got {init.shape}")
        n = init.shape[0]
        lat = np.broadcast_to(np.asarray(latency_s, dtype=float), (n,))
        if np.any(lat < 0) or not np.all(np.isfinite(lat)):
            raise ShapeError("command latency must be finite and ≥ 0")
        self.latency_steps = np.rint(lat / dt_s).astype(np.int64)
        self._size = int(self.latency_steps.max()) + 1
        self._buf = np.broadcast_to(init, (self._size, n, 4)).copy()
        self._k = 0
        self._cols = np.arange(n)

    def push(self, held: np.ndarray) -> np.ndarray:
        """Write this step's held commands (N, 4); return the (N, 4) commands applied this step."""
        self._buf[self._k % self._size] = held
        out = self._buf[(self._k - self.latency_steps) % self._size, self._cols]
        self._k += 1
        return out
