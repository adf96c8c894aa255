"""Sequence numbers inside an epoch: a bounded anti-replay window (one per sender and key).

A receiver keeps, for each stream (key expression) of the current epoch, the highest sequence
number it has accepted, H, and which of the ``size`` numbers below H it has seen. A verified
message with sequence number s is

* new when ``H < s ≤ H + max_ahead`` (H becomes s),
* late but fresh when ``H − size < s ≤ H`` and s was not seen (out of order on another link),
* ``replayed`` when s ≤ H was already seen or is older than the window,
* ``seq too far ahead`` when ``s > H + max_ahead``: one message, even a validly signed one, can
  move H by at most ``max_ahead`` (65,536 messages: 27 minutes of a 40 Hz stream), so no single
  message can lock a sender out, as the seq of 10¹² did before (issue 20).

Only messages whose signature verified are committed; a check before the signature is the
cheap first filter (a replay costs no verification).
"""

from __future__ import annotations

DEFAULT_SIZE = 64
DEFAULT_MAX_AHEAD = 1 << 16


class ReplayWindow:
    """One stream's window (not thread-safe: the verifier holds a lock around it)."""

    def __init__(self, size: int = DEFAULT_SIZE, max_ahead: int = DEFAULT_MAX_AHEAD) -> None:
        if size < 1 or max_ahead < 1:
            raise ValueError("window size and max_ahead must be positive")
        self.size = int(size)
        self.max_ahead = int(max_ahead)
        self.highest = 0
        self._seen = 0  # bit i: highest − i was accepted

    def check(self, seq: int) -> str:
        """'' when ``seq`` would be accepted, else the reason it would not."""
        if seq < 1:
            return "replayed"
        if seq > self.highest:
            return "" if seq - self.highest <= self.max_ahead else "seq too far ahead"
        back = self.highest - seq
        if back >= self.size or (self._seen >> back) & 1:
            return "replayed"
        return ""

    def commit(self, seq: int) -> None:
        """Record ``seq`` as accepted (after :meth:`check` said '' and the signature verified)."""
        if seq > self.highest:
            shift = seq - self.highest
            self._seen = ((self._seen << shift) | 1) & ((1 << self.size) - 1) if shift < self.size else 1
            self.highest = seq
        else:
            self._seen |= 1 << (self.highest - seq)
