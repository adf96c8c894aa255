"""A token bucket: how many signatures a receiver verifies per stream and second, at most.

Verifying costs about 120 µs (``showctl bench security``). Forged messages that pass the cheap
checks (envelope, epoch, window) would each cost one verification; the bucket caps that cost per
stream whatever the flood, and the excess is dropped unverified (counted, reason
``over verify budget``). Time is injected (a stepped clock in tests).
"""

from __future__ import annotations

import time
from collections.abc import Callable


class TokenBucket:
    """``rate_hz`` tokens a second, at most ``burst`` saved up.

    Args:
        rate_hz: sustained verifications per second.
        burst: the bucket's size (verifications allowed at once after a quiet spell).
        clock: monotonic seconds (injected).
    """

    def __init__(self, rate_hz: float, burst: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate_hz = float(rate_hz)
        self.burst = float(burst)
        self._clock = clock
        self._tokens = float(burst)
        self._t = clock()

    def take(self) -> bool:
        """Spend one token if there is one."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_hz)
        self._t = now
        if self._tokens >= 1.0 - 1e-9:  # a stepped clock's 0.1 s × 10/s is 0.99999...
            self._tokens -= 1.0
            return True
        return False
