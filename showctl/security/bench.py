"""What signing costs: ``showctl bench security`` (medians of repeated blocks, in one process).

Measured, each against its unsigned counterpart in the same run:

* Ed25519 alone: sign and verify a state-sized message;
* a state message sent: ``encode_state`` vs ``encode_state`` + :meth:`Sealer.seal`;
* a state message received through :class:`~showctl.runtime.zenoh_bus.ZenohBus` (payload checks,
  peer table): unsigned vs signed (envelope, epoch, window, budget, signature), and signed but taken
  on the word of mutual TLS (``transport_origin``: envelope, epoch, window, no signature);
* the cheap rejections (replayed, wrong epoch: no signature checked) and a forged message
  (signature checked and failed).

From these follows the CPU an agent spends on its peers' states at 40 Hz beyond what unsigned
states cost — over plain TCP every state of the peers within the verify radius and the others once
a second; over mutual TLS audits only (one a second within the radius, one per 10 s beyond) — and
the conductor on its agents' telemetry, against the budget (:data:`AGENT_BUDGET_CORE_SHARE` of one core: over mutual TLS
with :data:`BUDGET_NEAR_PEERS` peers within the radius and :data:`BUDGET_FAR_PEERS` beyond, over
plain TCP with :data:`BUDGET_NEAR_PEERS_TCP` within the radius).
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

AGENT_BUDGET_CORE_SHARE = 0.10
"""An agent's signature work (signing its own messages, checking its peers'): at most this share
of one core at 40 Hz..."""
BUDGET_NEAR_PEERS = 16
BUDGET_FAR_PEERS = 50
"""...over mutual TLS (the default, and the only transport off loopback) with this many peers
within its verify radius and this many beyond..."""
BUDGET_NEAR_PEERS_TCP = 8
"""...and over plain tcp/ (loopback only: every state of a peer within the radius verified) with
this many peers within the radius."""
RATE_HZ = 40.0
FAR_PERIOD_S = 1.0


@dataclass
class SecurityBench:
    """Medians in µs per message (``*_us``), ratios signed ÷ unsigned, and derived CPU shares."""

    sign_us: float
    verify_us: float
    send_unsigned_us: float
    send_signed_us: float
    receive_unsigned_us: float
    receive_signed_us: float
    receive_tls_origin_us: float
    reject_replayed_us: float
    reject_wrong_epoch_us: float
    reject_forged_us: float
    repeats: int
    block: int
    send_ratio: float = 0.0
    receive_ratio: float = 0.0
    cpu_share: dict[str, float] = field(default_factory=dict)
    """Derived shares of one core (verify and sign at 40 Hz)."""
    budget: dict[str, float] = field(default_factory=dict)
    """The budget's cases and their shares of one core."""
    budget_met: bool = False

    def as_dict(self) -> dict:
        return asdict(self)


def _median_us(fn: Callable[[int], None], block: int, repeats: int) -> float:
    """Median over ``repeats`` of (time of ``fn(block)``) / block, µs (the garbage collector is
    run before and kept off during each block: its passes are not what is measured)."""
    out = []
    for _ in range(repeats):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            fn(block)
            out.append((time.perf_counter() - t0) / block * 1e6)
        finally:
            gc.enable()
    return float(statistics.median(out))


def _interleaved_medians_us(fns: list[Callable[[int], None]], block: int, repeats: int) -> list[float]:
    """Like :func:`_median_us` for several functions, their blocks taken in turn (one of each per
    repeat), so that a change of the machine's load falls on all of them alike."""
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            out[k].append(_median_us(fn, block, 1))
    return [float(statistics.median(o)) for o in out]


class _Handle:
    def put(self, payload) -> None:
        self.last = payload

    def undeclare(self) -> None:
        pass


class _Session:
    """Enough of a Zenoh session for a ZenohBus (nothing on the wire)."""

    def declare_publisher(self, key):
        return _Handle()

    def declare_subscriber(self, key, callback):
        return _Handle()


class _Sample:
    """A Zenoh sample as a subscriber callback gets it (key, payload.to_bytes())."""

    __slots__ = ("key_expr", "_data")

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self._data = data

    @property
    def payload(self) -> _Sample:
        return self

    def to_bytes(self) -> bytes:
        return self._data


def run_security_bench(block: int = 300, repeats: int = 7) -> SecurityBench:
    """Measure (see the module docstring); ``block`` messages per timed block."""
    import secrets
    import tempfile
    from pathlib import Path

    from showctl.runtime.bus import StateMessage
    from showctl.runtime.zenoh_bus import ZenohBus, encode_state, key_owner, state_key
    from showctl.security import envelope as env_mod
    from showctl.security.envelope import Sealer
    from showctl.security.keyring import load_keyring, make_keyring
    from showctl.security.verifier import Verifier

    names = ("ana", "ben")
    show_hash = secrets.token_hex(32)
    prefix = f"showctl/{show_hash[:12]}"
    epoch = 7
    with tempfile.TemporaryDirectory() as tmp:
        make_keyring(Path(tmp) / "k", names, tls=False)
        ben = load_keyring(Path(tmp) / "k", "ben")
        bundle = ben.bundle
    key = state_key(prefix, "ben")
    sealer = Sealer(ben.signing_key, show_hash, epoch)

    def msg(i: int) -> StateMessage:
        return StateMessage("ben", 1, float(i) * 0.025, (1.0, 2.0, 1.5), (0.1, 0.0, 0.0), "SHOW", i)

    payload = encode_state(msg(1), (0.1, 0.0, 0.0))
    env_sig = sealer.seal(key, payload, seq=1)[-env_mod.SIGNATURE_LEN:]
    signed = env_mod.signed_bytes(key, env_mod.show_hash_bytes(show_hash), epoch, 1, payload)
    sign_us = _median_us(lambda b: [ben.signing_key.sign(signed) for _ in range(b)], block, repeats)
    pub = bundle.drones["ben"]
    verify_us = _median_us(lambda b: [pub.verify(env_sig, signed) for _ in range(b)], block, repeats)

    def send_unsigned(b: int) -> None:
        for i in range(b):
            encode_state(msg(i + 1), (0.1, 0.0, 0.0))

    def send_signed(b: int) -> None:
        for i in range(b):
            sealer.seal(key, encode_state(msg(i + 1), (0.1, 0.0, 0.0)), seq=i + 1)

    send_unsigned_us, send_signed_us = _interleaved_medians_us([send_unsigned, send_signed], block, repeats)

    # receiving: the real bus, fed samples as Zenoh's callback would
    n_msgs = block * repeats + 10
    plain = [_Sample(key, encode_state(msg(i + 1), (0.1, 0.0, 0.0))) for i in range(n_msgs)]
    seals = [_Sample(key, sealer.seal(key, encode_state(msg(i + 1), (0.1, 0.0, 0.0)), seq=i + 1)) for i in range(n_msgs)]
    bus_u = ZenohBus(_Session(), prefix, names, 0)
    verifier = Verifier(bundle, show_hash, key_owner(prefix, names), epoch, rate_hz=1e12, burst=1e12)
    bus_s = ZenohBus(_Session(), prefix, names, 0, verifier=verifier)
    v_tls = Verifier(bundle, show_hash, key_owner(prefix, names), epoch, rate_hz=1e12, burst=1e12)
    bus_t = ZenohBus(_Session(), prefix, names, 0, verifier=v_tls, transport_origin=True, far_verify_period_s=1e9)
    it_u, it_s, it_t = iter(plain), iter(seals), iter(seals)
    receive_unsigned_us, receive_signed_us, receive_tls_origin_us = _interleaved_medians_us(
        [lambda b: [bus_u._on_sample(next(it_u)) for _ in range(b)],
         lambda b: [bus_s._on_sample(next(it_s)) for _ in range(b)],
         lambda b: [bus_t._on_sample(next(it_t)) for _ in range(b)]], block, repeats)
    assert bus_s.n_rejected == 0 and verifier.accepted == block * repeats, "the signed messages were not all accepted"
    assert v_tls.taken_unverified == block * repeats - 1, "over TLS the states were not taken on the transport's word"
    replay = seals[0]
    reject_replayed_us = _median_us(lambda b: [bus_s._on_sample(replay) for _ in range(b)], block, repeats)
    other = Sealer(ben.signing_key, show_hash, epoch + 1)
    wrong_epoch = _Sample(key, other.seal(key, payload, seq=10 ** 6))
    reject_wrong_epoch_us = _median_us(lambda b: [bus_s._on_sample(wrong_epoch) for _ in range(b)], block, repeats)
    forged_wire = bytearray(sealer.seal(key, encode_state(msg(n_msgs + 5), None), seq=n_msgs + 5))
    forged_wire[-64] ^= 0x01  # in R: a full verification (a changed S is refused before it, cheaply)
    forged = _Sample(key, bytes(forged_wire))
    reject_forged_us = _median_us(lambda b: [bus_s._on_sample(forged) for _ in range(b)], block, repeats)


    res = SecurityBench(sign_us, verify_us, send_unsigned_us, send_signed_us, receive_unsigned_us, receive_signed_us,
                        receive_tls_origin_us, reject_replayed_us, reject_wrong_epoch_us, reject_forged_us, repeats,
                        block)
    res.send_ratio = send_signed_us / send_unsigned_us
    res.receive_ratio = receive_signed_us / receive_unsigned_us
    extra = (receive_signed_us - receive_unsigned_us) * 1e-6  # s per received state, signed over unsigned
    extra_tls = max(0.0, receive_tls_origin_us - receive_unsigned_us) * 1e-6
    own = (send_signed_us - send_unsigned_us) * 1e-6  # the agent signs its state and telemetry
    shares = {}
    for near, far_n in ((4, 0), (BUDGET_NEAR_PEERS_TCP, 0), (BUDGET_NEAR_PEERS, 0), (BUDGET_NEAR_PEERS, 1000)):
        verified = near * RATE_HZ + far_n / FAR_PERIOD_S
        shares[f"agent, tcp: {near} peers within the radius at 40 Hz + {far_n} beyond at 1 Hz"] = \
            extra * verified + own * 2 * RATE_HZ
    for near, far_n in ((BUDGET_NEAR_PEERS, 0), (BUDGET_NEAR_PEERS, BUDGET_FAR_PEERS)):
        audits = near / FAR_PERIOD_S + far_n / 10.0
        shares[f"agent, tls: {near} peers within the radius + {far_n} beyond (audits 1 Hz / 0.1 Hz)"] = \
            extra * audits + extra_tls * ((near + far_n) * RATE_HZ - audits) + own * 2 * RATE_HZ
    for n in (5, 20, 50):
        shares[f"conductor, tcp: telemetry of {n} drones at 40 Hz"] = extra * n * RATE_HZ
        shares[f"conductor, tls: telemetry of {n} drones (audits 1 Hz)"] = extra * n + extra_tls * n * (RATE_HZ - 1)
    res.cpu_share = shares
    res.budget = {
        f"tls, {BUDGET_NEAR_PEERS} + {BUDGET_FAR_PEERS} peers":
            shares[f"agent, tls: {BUDGET_NEAR_PEERS} peers within the radius + {BUDGET_FAR_PEERS} beyond "
                   "(audits 1 Hz / 0.1 Hz)"],
        f"tcp, {BUDGET_NEAR_PEERS_TCP} peers":
            shares[f"agent, tcp: {BUDGET_NEAR_PEERS_TCP} peers within the radius at 40 Hz + 0 beyond at 1 Hz"]}
    res.budget_met = all(v <= AGENT_BUDGET_CORE_SHARE for v in res.budget.values())
    return res
