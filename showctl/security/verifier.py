"""Receiving signed messages: the checks, in order of cost, and the count of every rejection.

For a message on key K (:meth:`Verifier.precheck`, then :meth:`Verifier.verify`):

1. an envelope at all (``unsigned or malformed``);
2. K is a signed stream and its owner has a public key (``not a signed key``);
3. the run's epoch (``wrong epoch``: another run, or a replay of one);
4. the stream's :class:`~showctl.security.window.ReplayWindow` (``replayed``, ``seq too far ahead``);
5. the stream's :class:`~showctl.security.rate.TokenBucket` (``over verify budget``): what a flood
   of forged messages can cost in verifications is bounded;
6. the Ed25519 signature (``bad signature``), then the window records the sequence number.

Callers add their own reasons (:meth:`Verifier.reject`: schema, a timestamp ahead of the show
clock, …). Every rejection is counted by key and reason (:class:`Rejections`), which also gives
throttled alarms for the conductor's events and each agent's log.

Verification runs in the thread that calls it — Zenoh's callback thread in showctl — never in the
control loop's (the counters per thread, :attr:`Verifier.verified_by_thread`, let tests check it).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from showctl.security import envelope as _env
from showctl.security.keyring import PublicBundle
from showctl.security.rate import TokenBucket
from showctl.security.window import DEFAULT_MAX_AHEAD, DEFAULT_SIZE, ReplayWindow

UNSIGNED = "unsigned or malformed"
NOT_SIGNED_KEY = "not a signed key"
WRONG_EPOCH = "wrong epoch"
OVER_BUDGET = "over verify budget"
BAD_SIGNATURE = "bad signature"
FUTURE = "timestamp ahead of the show clock"


@dataclass(frozen=True)
class Alarm:
    """New rejections of one key and reason since the last alarm for them.

    Attributes:
        key_expr: the key they arrived on.
        reason: why they were rejected.
        new: how many since the last alarm of this key and reason.
        total: how many in all.
    """

    key_expr: str
    reason: str
    new: int
    total: int

    def message(self, who: str = "") -> str:
        by = f" by {who}" if who else ""
        return (f"SECURITY: {self.new} message{'s' if self.new != 1 else ''} on {self.key_expr} rejected{by} "
                f"({self.reason}; {self.total} in all)")


class Rejections:
    """Rejected messages counted by (key expression, reason); thread-safe.

    Args:
        alarm_every_s: after the first alarm of a key and reason, at most one more per this
            many seconds (a flood gives a line a second, not a line a message).
        clock: monotonic seconds (injected).
    """

    def __init__(self, alarm_every_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.counts: Counter[tuple[str, str]] = Counter()
        self._alarmed: dict[tuple[str, str], tuple[int, float]] = {}
        self.alarm_every_s = alarm_every_s
        self._clock = clock
        self._lock = threading.Lock()

    def add(self, key_expr: str, reason: str) -> None:
        with self._lock:
            self.counts[(str(key_expr), reason)] += 1

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def by_reason(self) -> dict[str, int]:
        out: Counter[str] = Counter()
        with self._lock:
            for (_, reason), n in self.counts.items():
                out[reason] += n
        return dict(out)

    def as_json(self) -> dict[str, int]:
        """``{"<key> | <reason>": count}`` (what an agent reports in its telemetry)."""
        with self._lock:
            return {f"{k} | {r}": n for (k, r), n in sorted(self.counts.items())}

    def alarms(self) -> list[Alarm]:
        """Alarms due now: a key and reason rejected since its last alarm, the first at once,
        later ones at most every ``alarm_every_s``."""
        now = self._clock()
        out = []
        with self._lock:
            for pair, total in self.counts.items():
                seen, at = self._alarmed.get(pair, (0, -math.inf))
                if total > seen and now - at >= self.alarm_every_s:
                    out.append(Alarm(pair[0], pair[1], total - seen, total))
                    self._alarmed[pair] = (total, now)
        return out


class Verifier:
    """Verifies the signed messages one party receives.

    Args:
        bundle: everyone's public keys.
        show_hash: the show's hex SHA-256 (signatures cover it).
        owner: the party whose key signs messages on a key expression ("conductor", a drone
            name), None for a key that carries no signed messages.
        epoch: the run's epoch; None until known (an agent learns it from the sync reply).
        rate_hz / burst: each stream's verification budget (:class:`TokenBucket`).
        clock: monotonic seconds for the budgets and the alarms (injected).
        window_size / max_ahead: each stream's :class:`ReplayWindow`.
    """

    def __init__(self, bundle: PublicBundle, show_hash: str, owner: Callable[[str], str | None],
                 epoch: int | None = None, rate_hz: float = 120.0, burst: float = 60.0,
                 clock: Callable[[], float] = time.monotonic, window_size: int = DEFAULT_SIZE,
                 max_ahead: int = DEFAULT_MAX_AHEAD) -> None:
        self.bundle = bundle
        self.show_hash = _env.show_hash_bytes(show_hash)
        self.owner = owner
        self.epoch = epoch
        self.rate_hz = rate_hz
        self.burst = burst
        self.clock = clock
        self.window_size = window_size
        self.max_ahead = max_ahead
        self.rejections = Rejections(clock=clock)
        self.accepted = 0
        self.n_verified = 0
        """Signature verifications done (accepted or not)."""
        self.verified_by_thread: Counter[int] = Counter()
        """Verifications by thread ident (tests: none on the control thread)."""
        self.taken_unverified = 0
        """Messages taken on the transport's word (:meth:`take_unverified`), included in ``accepted``."""
        self._windows: dict[str, ReplayWindow] = {}
        self._owners: dict[str, str | None] = {}
        self._buckets: dict[str, TokenBucket] = {}
        self._lock = threading.Lock()

    # --- counting -----------------------------------------------------------------------------
    def reject(self, key_expr: str, reason: str) -> None:
        """Count a rejection found by the caller (schema, timestamp, …)."""
        self.rejections.add(key_expr, reason)

    @property
    def n_rejected(self) -> int:
        return self.rejections.total

    # --- the checks ---------------------------------------------------------------------------
    def precheck(self, key_expr: str, data: bytes) -> _env.Envelope | None:
        """Steps 1–4 (cheap: no signature yet): the envelope, or None (counted)."""
        key_expr = str(key_expr)
        env = _env.parse(key_expr, data)
        if env is None:
            self.reject(key_expr, UNSIGNED)
            return None
        party = self._owner(key_expr)
        if party is None or self.bundle.public_key(party) is None:
            self.reject(key_expr, NOT_SIGNED_KEY)
            return None
        if self.epoch is None or env.epoch != self.epoch:
            self.reject(key_expr, WRONG_EPOCH)
            return None
        with self._lock:
            why = self._window(key_expr).check(env.seq)
        if why:
            self.reject(key_expr, why)
            return None
        return env

    def verify(self, env: _env.Envelope) -> bool:
        """Steps 5–6: the budget and the signature; True (and the seq recorded) when it holds."""
        return not self.verify_reason(env)

    def verify_reason(self, env: _env.Envelope) -> str:
        """Like :meth:`verify`: '' when it holds, else the reason (counted)."""
        key = env.key_expr
        with self._lock:
            bucket = self._buckets.get(key)
            if bucket is None:
                bucket = self._buckets[key] = TokenBucket(self.rate_hz, self.burst, self.clock)
            ok = bucket.take()
        if not ok:
            self.reject(key, OVER_BUDGET)
            return OVER_BUDGET
        pub = self.bundle.public_key(self._owner(key) or "")
        good = pub is not None and _env.verify(pub, env, self.show_hash)
        with self._lock:
            self.n_verified += 1
            self.verified_by_thread[threading.get_ident()] += 1
        if not good:
            self.reject(key, BAD_SIGNATURE)
            return BAD_SIGNATURE
        return self._commit(env)

    def take_unverified(self, env: _env.Envelope) -> bool:
        """Take a message whose origin the transport guarantees (mutual TLS and access control)
        without checking its signature: the window still records it (a replay is still refused).
        Counted in :attr:`taken_unverified`."""
        if self._commit(env):
            return False
        with self._lock:
            self.taken_unverified += 1
        return True

    def _commit(self, env: _env.Envelope) -> str:
        with self._lock:
            w = self._window(env.key_expr)
            why = w.check(env.seq)  # again: the same message may have come twice meanwhile
            if not why:
                w.commit(env.seq)
                self.accepted += 1
        if why:
            self.reject(env.key_expr, why)
        return why

    def open(self, key_expr: str, data: bytes) -> _env.Envelope | None:
        """All the checks: the verified envelope (its payload is the sender's), or None."""
        env = self.precheck(key_expr, data)
        if env is None or not self.verify(env):
            return None
        return env

    def _owner(self, key: str) -> str | None:
        """``owner(key)``, remembered for the show's few keys (a flood of new keys is not remembered)."""
        try:
            return self._owners[key]
        except KeyError:
            party = self.owner(key)
            if party is not None and len(self._owners) < 4096:
                self._owners[key] = party
            return party

    def _window(self, key: str) -> ReplayWindow:
        w = self._windows.get(key)
        if w is None:
            w = self._windows[key] = ReplayWindow(self.window_size, self.max_ahead)
        return w
