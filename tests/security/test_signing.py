"""The signed envelope, the anti-replay window, the verification budget and the rejection alarms
(pure, stepped clocks)."""

import pytest

from showctl.security import envelope
from showctl.security.rate import TokenBucket
from showctl.security.verifier import BAD_SIGNATURE, OVER_BUDGET, UNSIGNED, WRONG_EPOCH, Rejections
from showctl.security.window import ReplayWindow
from tests.security.conftest import EPOCH, PREFIX, SHOW_HASH, SteppedClock, sealer_for, verifier_for

KEY = f"{PREFIX}/drone/ben/state"


def test_the_signature_covers_key_show_epoch_seq_and_payload(rings):
    s = sealer_for(rings, "ben")
    wire = s.seal(KEY, b'{"x": 1}', seq=5)
    env = envelope.parse(KEY, wire)
    pub = rings["ben"].bundle.drones["ben"]
    h = envelope.show_hash_bytes(SHOW_HASH)
    assert env.epoch == EPOCH and env.seq == 5 and env.payload == b'{"x": 1}'
    assert envelope.verify(pub, env, h)
    other_hash = envelope.show_hash_bytes("ab" * 32)
    for changed in (envelope.Envelope(f"{PREFIX}/drone/ana/state", env.epoch, 5, env.payload, env.signature),
                    envelope.Envelope(KEY, env.epoch + 1, 5, env.payload, env.signature),
                    envelope.Envelope(KEY, env.epoch, 6, env.payload, env.signature),
                    envelope.Envelope(KEY, env.epoch, 5, b'{"x": 2}', env.signature)):
        assert not envelope.verify(pub, changed, h)
    assert not envelope.verify(pub, env, other_hash)  # another show
    assert not envelope.verify(rings["ana"].bundle.drones["ana"], env, h)  # another drone's key
    assert envelope.parse(KEY, b'{"x": 1}') is None  # unsigned
    assert envelope.parse(KEY, wire[:40]) is None  # truncated


def test_the_window_takes_new_and_late_messages_once_and_no_single_one_locks_out():
    w = ReplayWindow(size=8, max_ahead=100)
    for s in (1, 2, 5):
        assert w.check(s) == ""
        w.commit(s)
    assert w.check(4) == ""  # late but fresh (out of order)
    w.commit(4)
    assert w.check(4) == "replayed" and w.check(5) == "replayed" and w.check(0) == "replayed"
    assert w.check(5 + 101) == "seq too far ahead"  # e.g. the seq of 1e12 of the attack
    assert w.check(10 ** 12) == "seq too far ahead" and w.highest == 5  # ... moves nothing
    assert w.check(6) == ""  # the sender carries on
    w.commit(6)
    w.commit(40)  # a legitimate jump (lost messages) within max_ahead
    assert w.check(32) == "replayed"  # older than the window (40 - 8)
    assert w.check(33) == ""


def test_the_budget_refills_with_the_injected_clock():
    clock = SteppedClock()
    b = TokenBucket(rate_hz=10.0, burst=3.0, clock=clock)
    assert [b.take() for _ in range(5)] == [True, True, True, False, False]
    clock.step(0.1)
    assert b.take() and not b.take()
    clock.step(100.0)
    assert sum(b.take() for _ in range(10)) == 3  # never more than the burst


def test_rejections_are_counted_by_key_and_reason_and_alarm_once_a_second():
    clock = SteppedClock()
    r = Rejections(alarm_every_s=1.0, clock=clock)
    for _ in range(3):
        r.add(KEY, BAD_SIGNATURE)
    r.add(f"{PREFIX}/conductor/control", UNSIGNED)
    first = {(a.key_expr, a.reason): (a.new, a.total) for a in r.alarms()}
    assert first == {(KEY, BAD_SIGNATURE): (3, 3), (f"{PREFIX}/conductor/control", UNSIGNED): (1, 1)}
    for _ in range(100):  # a flood: no alarm per message
        r.add(KEY, BAD_SIGNATURE)
    assert r.alarms() == []
    clock.step(1.0)
    (a,) = r.alarms()
    assert (a.new, a.total) == (100, 103) and "SECURITY" in a.message("ana") and "bad signature" in a.message()
    assert r.total == 104 and r.by_reason() == {BAD_SIGNATURE: 103, UNSIGNED: 1}
    assert r.as_json()[f"{KEY} | {BAD_SIGNATURE}"] == 103


def test_the_verifier_checks_cheapest_first_and_counts_every_reason(rings):
    clock = SteppedClock()
    v = verifier_for(rings, clock=clock, rate_hz=1.0, burst=2.0)
    ben = sealer_for(rings, "ben")
    assert v.open(KEY, ben.seal(KEY, b"{}")) is not None
    assert v.open(KEY, b"{}") is None  # unsigned
    assert v.open(f"{PREFIX}/drone/mallory/state", ben.seal(f"{PREFIX}/drone/mallory/state", b"{}")) is None
    assert v.open(KEY, sealer_for(rings, "ben", epoch=EPOCH + 1).seal(KEY, b"{}")) is None  # another run
    assert v.open(KEY, sealer_for(rings, "ana").seal(KEY, b"{}", seq=50)) is None  # ana's key on ben's key expression
    n = v.n_verified
    assert v.open(KEY, ben.seal(KEY, b"{}", seq=1)) is None  # replayed: no signature checked
    assert v.n_verified == n
    assert v.open(KEY, ben.seal(KEY, b"{}")) is None  # the budget (2 at once, 1/s) is spent
    clock.step(1.0)
    assert v.open(KEY, ben.seal(KEY, b"{}")) is not None
    c = v.rejections.by_reason()
    assert c == {UNSIGNED: 1, "not a signed key": 1, WRONG_EPOCH: 1, BAD_SIGNATURE: 1, "replayed": 1, OVER_BUDGET: 1}
    assert v.accepted == 2


def test_a_verifier_without_an_epoch_takes_nothing(rings):
    v = verifier_for(rings, epoch=None)
    assert v.open(KEY, sealer_for(rings, "ben").seal(KEY, b"{}")) is None
    assert v.rejections.by_reason() == {WRONG_EPOCH: 1}


@pytest.mark.parametrize("bad", [-1, 1 << 64])
def test_seal_refuses_numbers_outside_u64(rings, bad):
    with pytest.raises(ValueError):
        sealer_for(rings, "ben").seal(KEY, b"{}", seq=bad)
