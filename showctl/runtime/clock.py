"""Show clocks: as fast as possible (rehearsals) or in real time (fly). Time is injected."""

from __future__ import annotations

import time
from collections.abc import Callable


class FastClock:
    """No waiting: the loop runs as fast as the machine allows."""

    realtime = False

    def wait_until(self, t_s: float) -> float:
        """Returns lateness (always 0)."""
        return 0.0

    def now_s(self) -> float:
        return float("nan")


class RealTimeClock:
    """Show time t_s happens at wall time ``start + t_s``.

    Args:
        start_wall_s: wall time of show time 0 (default: now + 0).
        monotonic: the wall clock (injected for tests).
        sleep: the sleeping function (injected for tests).
    """

    realtime = True

    def __init__(self, start_wall_s: float | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._mono = monotonic
        self._sleep = sleep
        self.start_wall_s = monotonic() if start_wall_s is None else start_wall_s

    def now_s(self) -> float:
        """Current show time."""
        return self._mono() - self.start_wall_s

    def wait_until(self, t_s: float) -> float:
        """Sleep until show time t_s; returns how late we are (s, ≥ 0)."""
        delay = t_s - self.now_s()
        if delay > 0:
            self._sleep(delay)
            return 0.0
        return -delay
