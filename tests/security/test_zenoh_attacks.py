"""The attacks of issue 20 played on loopback against the signed messages: a forged stop (seq
1e12), replayed and far-future sequence numbers, a forged state (t_s = 1e9, seq 2^62), forged
telemetry, start and heartbeat, a rogue sync reply, and a flood. Every one is rejected and
counted, the real conductor keeps command and can land everyone, every drone stays visible to
its peers, and the verification never runs on the control thread.

In-process with stepped clocks where the check allows it; real Zenoh sessions (peer mode,
multicast scouting off, plain tcp/ on free loopback ports: the signatures alone, no TLS) where
the path over the wire matters. TLS and access control: test_transport.py."""

import json
import threading
import time

import numpy as np
import pytest

from showctl.runtime.agent import AgentRefused, ControlReceiver, sync_with_conductor
from showctl.runtime.bus import StateMessage
from showctl.runtime.conductor import _Agents, free_port
from showctl.runtime.fly import OperatorAction
from showctl.runtime.zenoh_bus import SYNC_KEY, ZenohBus, control_key, encode_state, open_session, state_key, telemetry_key
from tests.security.conftest import (EPOCH, NAMES, PREFIX, SHOW_HASH, FakeSample, FakeSession, SteppedClock, sealer_for,
                                     verifier_for, wait_for)

CTL = control_key(PREFIX)


def _control(kind="heartbeat", wall_s=1000.0, start=1003.0, action=None):
    d = {"type": kind, "start_wall_s": start, "wall_s": wall_s}
    if action is not None:
        d["action"] = action.to_json_dict()
    return json.dumps(d).encode()


def _stop_json(seq=10 ** 12):
    # the attack as it was played: an unsigned stop for one drone with a huge seq
    return json.dumps({"type": "action", "seq": seq, "action": {"kind": "stop", "drones": [1]},
                       "start_wall_s": 1003.0, "wall_s": 1000.0}).encode()


def _receiver(rings, mono=None, wall=None):
    v = verifier_for(rings, clock=mono or SteppedClock())
    return ControlReceiver(v, CTL, offset_s=0.0, wall=wall or (lambda: 1000.0), mono=mono or SteppedClock()), v


# --- control: stop, replay, far-future seq, start, heartbeat ----------------------------------------

def test_a_forged_stop_is_rejected_and_the_conductor_keeps_command(rings):
    rx, v = _receiver(rings)
    cond = sealer_for(rings, "conductor")
    assert rx.feed(CTL, cond.seal(CTL, _control("start")))
    assert not rx.feed(CTL, _stop_json())  # unsigned, seq 1e12
    assert not rx.feed(CTL, sealer_for(rings, "ben").seal(CTL, _stop_json(), seq=2))  # a drone's key
    forged = bytearray(cond.seal(CTL, _stop_json(), seq=3))
    forged[-1] ^= 1  # a changed byte of the signature
    assert not rx.feed(CTL, bytes(forged))
    actions, _ = rx.take_actions()
    assert actions == []  # no stop reached the drone
    # the real conductor's land is taken next (no seq of the attacker's moved its window)
    assert rx.feed(CTL, cond.seal(CTL, _control("action", action=OperatorAction("land"))))
    assert rx.take_actions()[0] == [OperatorAction("land")]
    assert v.rejections.by_reason() == {"unsigned or malformed": 1, "bad signature": 2}
    assert {k for k, _ in v.rejections.counts} == {CTL}


def test_replayed_and_far_future_sequence_numbers_lock_no_one_out(rings):
    rx, v = _receiver(rings)
    cond = sealer_for(rings, "conductor")
    land = cond.seal(CTL, _control("action", action=OperatorAction("land", (0,))))
    assert rx.feed(CTL, land)
    assert not rx.feed(CTL, land)  # the same message again: replayed
    # another run's stop (the conductor's key, the last epoch) does not count in this one
    old_run = sealer_for(rings, "conductor", epoch=EPOCH - 1)
    assert not rx.feed(CTL, old_run.seal(CTL, _control("action", action=OperatorAction("stop")), seq=50))
    # even a validly signed message cannot move the window more than max_ahead (65,536)
    assert not rx.feed(CTL, cond.seal(CTL, _control("action", action=OperatorAction("stop")), seq=10 ** 12))
    assert rx.feed(CTL, cond.seal(CTL, _control("action", action=OperatorAction("resume"))))
    assert rx.take_actions()[0] == [OperatorAction("land", (0,)), OperatorAction("resume")]
    assert v.rejections.by_reason() == {"replayed": 1, "wrong epoch": 1, "seq too far ahead": 1}


def test_a_forged_start_or_heartbeat_changes_nothing(rings):
    mono = SteppedClock()
    rx, v = _receiver(rings, mono=mono)
    cond = sealer_for(rings, "conductor")
    assert not rx.feed(CTL, _control("start", start=5000.0))  # unsigned start
    assert not rx.started.is_set() and rx.start_wall_s is None
    assert rx.feed(CTL, cond.seal(CTL, _control("start", start=1003.0)))
    assert rx.start_wall_s == 1003.0
    assert not rx.feed(CTL, sealer_for(rings, "cleo").seal(CTL, _control("start", start=9.0), seq=7))
    assert rx.start_wall_s == 1003.0  # the first signed start is kept
    mono.step(2.0)
    for _ in range(20):  # forged heartbeats do not keep a dead conductor alive
        rx.feed(CTL, _control("heartbeat"))
    assert rx.take_actions()[1] == pytest.approx(2.0)
    assert rx.feed(CTL, cond.seal(CTL, _control("heartbeat")))
    assert rx.take_actions()[1] == pytest.approx(0.0)
    # a signed message stamped beyond the bound ahead of the conductor's clock is refused
    assert not rx.feed(CTL, cond.seal(CTL, _control("heartbeat", wall_s=1000.0 + 5.0)))
    assert v.rejections.by_reason() == {"unsigned or malformed": 21, "bad signature": 1,
                                        "timestamp ahead of the conductor's clock": 1}


def test_over_zenoh_the_forged_stop_reaches_no_agent_and_the_conductor_lands_everyone(rings):
    ep = f"tcp/127.0.0.1:{free_port()}"
    conductor = open_session([ep], [])
    agents = [open_session(["tcp/127.0.0.1:0"], [ep]) for _ in NAMES]
    attacker = open_session([], [ep])  # reaches the agents as the attacker did (gossip)
    try:
        rxs, subs = [], []
        for s in agents:
            rx = ControlReceiver(verifier_for(rings), CTL)
            rxs.append(rx)
            subs.append(s.declare_subscriber(CTL, rx.on_sample))
        cond = sealer_for(rings, "conductor")
        pub = conductor.declare_publisher(CTL)
        assert wait_for(lambda: (pub.put(cond.seal(CTL, _control("heartbeat"))) or True) and all(r.accepted for r in rxs))
        evil = attacker.declare_publisher(CTL)
        assert wait_for(lambda: (evil.put(_stop_json()) or True)
                        and all(r.verifier.rejections.total >= 1 for r in rxs))
        pub.put(cond.seal(CTL, _control("action", action=OperatorAction("land"))))
        assert wait_for(lambda: all(OperatorAction("land") in r.actions for r in rxs))
        for r in rxs:
            assert all(a.kind != "stop" for a in r.actions)
            assert set(r.verifier.rejections.by_reason()) == {"unsigned or malformed"}
    finally:
        for s in (attacker, *agents, conductor):
            s.close()


# --- state: the phantom that hid a drone --------------------------------------------------------------

def _state(name, i, t, seq, pos=(1.0, 2.0, 1.5)):
    return encode_state(StateMessage(name, i, t, pos, (0.0, 0.0, 0.0), "SHOW", seq))


def test_a_forged_state_hides_no_drone(rings):
    show_t = [10.0]
    mono = SteppedClock()
    v = verifier_for(rings, clock=mono)
    bus = ZenohBus(FakeSession(), PREFIX, NAMES, 0, verifier=v, now_s=lambda: show_t[0])
    key = state_key(PREFIX, "ben")
    ben = sealer_for(rings, "ben")
    bus._on_sample(FakeSample(key, ben.seal(key, _state("ben", 1, 10.0, 1), seq=1)))
    # the attack as played: t_s = 1e9, seq 2^62, unsigned; then with ana's key; then a valid
    # signature on a stamp far ahead (a key holder's bug)
    bus._on_sample(FakeSample(key, _state("ben", 1, 1e9, 2 ** 62, pos=(50.0, 50.0, 5.0))))
    bus._on_sample(FakeSample(key, sealer_for(rings, "ana").seal(key, _state("ben", 1, 10.01, 2, pos=(50, 50, 5)), seq=2)))
    bus._on_sample(FakeSample(key, ben.seal(key, _state("ben", 1, 1e9, 3, pos=(50.0, 50.0, 5.0)), seq=3)))
    bus._on_sample(FakeSample(key, ben.seal(key, _state("ben", 1, 10.0, 1), seq=1)))  # a replay
    assert v.rejections.by_reason() == {"unsigned or malformed": 1, "bad signature": 1,
                                        "timestamp ahead of the show clock": 1, "replayed": 1}
    # ben's next true states are all taken: he stays where he is for his peers
    for k in range(4, 400):  # at 40 Hz
        show_t[0] = 10.0 + k * 0.025
        mono.step(0.025)
        bus._on_sample(FakeSample(key, ben.seal(key, _state("ben", 1, show_t[0], k, pos=(1.0 + k * 1e-3, 2.0, 1.5)), seq=k)))
    assert v.accepted == 1 + 396
    assert np.allclose(bus.peers.positions_m[1], [1.0 + 399e-3, 2.0, 1.5])
    snap = bus.snapshot(show_t[0])
    assert list(snap.ids) == [2] and np.allclose(snap.positions_m[0], [1.399, 2.0, 1.5])


def test_over_zenoh_a_forged_state_is_rejected_and_the_true_one_shared(rings):
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = open_session([ep], [])
    b = open_session(["tcp/127.0.0.1:0"], [ep])
    evil = open_session([], [ep])
    try:
        now = lambda: time.monotonic()  # noqa: E731  (show time = monotonic seconds here)
        bus_a = ZenohBus(a, PREFIX, NAMES, 0, verifier=verifier_for(rings), sealer=sealer_for(rings, "ana"), now_s=now)
        bus_b = ZenohBus(b, PREFIX, NAMES, 1, verifier=verifier_for(rings), sealer=sealer_for(rings, "ben"), now_s=now)
        raw = evil.declare_publisher(state_key(PREFIX, "ben"))
        assert wait_for(lambda: (bus_b.put(time.monotonic(), [1.0, 2.0, 1.5], [0, 0, 0]) or True)
                        and np.isfinite(bus_a.peers.positions_m[1]).all())
        assert wait_for(lambda: (bus_a.put(time.monotonic(), [0.0, 0.0, 1.5], [0, 0, 0]) or True)
                        and np.isfinite(bus_b.peers.positions_m[0]).all())
        assert wait_for(lambda: (raw.put(_state("ben", 1, 1e9, 2 ** 62, pos=(40.0, 40.0, 5.0))) or True)
                        and bus_a.n_rejected >= 1)
        assert wait_for(lambda: (bus_b.put(time.monotonic(), [1.1, 2.0, 1.5], [0, 0, 0]) or True)
                        and np.allclose(bus_a.peers.positions_m[1], [1.1, 2.0, 1.5]))
        assert set(bus_a.verifier.rejections.by_reason()) == {"unsigned or malformed"}
    finally:
        for s in (evil, b, a):
            s.close()


# --- telemetry: the forged "done" ----------------------------------------------------------------------

def test_forged_telemetry_counts_no_drone_finished(rings):
    agents = _Agents(NAMES)
    v = verifier_for(rings)
    key = telemetry_key(PREFIX, "cleo")
    done = json.dumps({"drone": "cleo", "index": 2, "phase": "done", "landed": True}).encode()
    assert not agents.take_telemetry(key, done, v, now_s=5.0)  # unsigned
    assert not agents.take_telemetry(key, sealer_for(rings, "ana").seal(key, done, seq=9), v, now_s=5.0)
    assert not agents.take_telemetry(key, sealer_for(rings, "cleo", epoch=EPOCH + 1).seal(key, done), v, now_s=5.0)
    row = {"t_s": 1e6, "mode": [1]}
    fly = json.dumps({"drone": "cleo", "index": 2, "phase": "flying", "record": row}).encode()
    cleo = sealer_for(rings, "cleo")
    assert not agents.take_telemetry(key, cleo.seal(key, fly), v, now_s=5.0)  # stamped far ahead
    assert agents.phase[2] == "starting" and agents.landed_word[2] is None
    assert agents.take_telemetry(key, cleo.seal(key, done), v, now_s=5.0)
    assert agents.phase[2] == "done" and agents.landed_word[2] is True
    assert v.rejections.by_reason() == {"unsigned or malformed": 1, "bad signature": 1, "wrong epoch": 1,
                                        "timestamp ahead of the show clock": 1}


# --- sync: the rogue reply -----------------------------------------------------------------------------

def _queryable(session, reply):
    return session.declare_queryable(SYNC_KEY, lambda q: reply(q, json.loads(q.payload.to_bytes())["nonce"]))


def _sync_body(nonce, epoch=EPOCH, hash_=SHOW_HASH, offset_s=0.0):
    return json.dumps({"hash": hash_, "wall_s": time.time() + offset_s, "nonce": nonce, "epoch": epoch}).encode()


def test_a_rogue_sync_reply_is_never_taken(rings):
    ep = f"tcp/127.0.0.1:{free_port()}"
    conductor = open_session([ep], [])
    rogue = open_session(["tcp/127.0.0.1:0"], [ep])
    agent = open_session([], [ep])
    cond = sealer_for(rings, "conductor")
    captured = []
    try:
        def real(q, nonce):
            wire = cond.seal(SYNC_KEY, _sync_body(nonce))
            captured.append(wire)
            q.reply(SYNC_KEY, wire)

        def evil(q, nonce):
            # unsigned (a clock 10 s off), signed with a drone's key, and the conductor's own
            # answer to an earlier question replayed
            q.reply(SYNC_KEY, _sync_body(nonce, epoch=1, offset_s=10.0))
            q.reply(SYNC_KEY, sealer_for(rings, "ben", epoch=1).seal(SYNC_KEY, _sync_body(nonce, epoch=1, offset_s=10.0)))
            if captured:
                q.reply(SYNC_KEY, captured[0])

        q1 = _queryable(conductor, real)
        q2 = _queryable(rogue, evil)
        v = verifier_for(rings, epoch=None)
        import zenoh

        assert wait_for(lambda: len(list(agent.get(SYNC_KEY, payload=b'{"nonce": "x"}', timeout=1.0,
                                                   target=zenoh.QueryTarget.ALL,
                                                   consolidation=zenoh.ConsolidationMode.NONE))) >= 3)
        captured[:] = captured[-1:]  # an answer to another question
        sync = sync_with_conductor(agent, rings["ben"].bundle, SHOW_HASH, wait_s=10.0, tries=3, rejections=v.rejections)
        assert sync.epoch == EPOCH and sync.content_hash == SHOW_HASH and abs(sync.offset_s) < 1.0
        got = v.rejections.by_reason()
        assert got["unsigned or malformed"] >= 3 and got["bad signature"] >= 3 and got["wrong nonce (an old answer)"] >= 3
        q1.undeclare()
        time.sleep(0.2)
        with pytest.raises(AgentRefused, match="signed by its key"):  # rogue answers only: no start
            sync_with_conductor(agent, rings["ben"].bundle, SHOW_HASH, wait_s=1.5, tries=2)
        q2.undeclare()
    finally:
        for s in (agent, rogue, conductor):
            s.close()


# --- a flood never reaches the control thread ------------------------------------------------------

def test_a_flood_of_forged_states_costs_a_bounded_budget_off_the_control_thread(rings):
    mono = SteppedClock()
    v = verifier_for(rings, clock=mono, rate_hz=120.0, burst=60.0)
    bus = ZenohBus(FakeSession(), PREFIX, NAMES, 0, verifier=v, now_s=lambda: 1e9)
    key = state_key(PREFIX, "ben")
    ben = sealer_for(rings, "ben")
    held_during_verify = []
    real_verify = v.verify

    class OwnedLock:
        """The peer table's lock, knowing who holds it."""

        def __init__(self):
            self._lock, self.owner = threading.Lock(), None

        def __enter__(self):
            self._lock.acquire()
            self.owner = threading.get_ident()

        def __exit__(self, *exc):
            self.owner = None
            self._lock.release()

    bus.peers.lock = OwnedLock()

    def watched(env):  # the verifying thread never holds the peer table (what the control thread reads)
        held_during_verify.append(bus.peers.lock.owner == threading.get_ident())
        return real_verify(env)

    v.verify = watched
    control = threading.get_ident()
    ticks = []
    stop = threading.Event()

    def flood():
        for k in range(2000):  # 2 s of stepped time: forged states, each passing the cheap checks
            bad = bytearray(ben.seal(key, _state("ben", 1, 1.0 + k, k + 1), seq=k + 1))
            bad[-1] ^= 0xFF
            bus._on_sample(FakeSample(key, bytes(bad)))
            mono.step(0.001)
        stop.set()

    th = threading.Thread(target=flood, name="zenoh-callback")
    th.start()
    while not stop.is_set() or len(ticks) < 40:  # the control loop's ticks meanwhile
        ticks.append(bus.snapshot(float(len(ticks))))
    th.join()
    assert v.rejections.total == 2000
    assert v.n_verified <= 60 + 120 * 2.0 + 1  # the budget: burst + rate × stepped time
    assert v.rejections.by_reason()["over verify budget"] >= 2000 - 301
    assert control not in v.verified_by_thread and sum(v.verified_by_thread.values()) == v.n_verified
    assert not any(held_during_verify)
    # ben's true state gets through once the budget refills: he stays visible
    mono.step(1.0)
    bus._on_sample(FakeSample(key, ben.seal(key, _state("ben", 1, 5000.0, 5000), seq=5000)))
    assert bus.peers.stamps_s[1] == 5000.0


def test_far_peers_are_verified_once_a_period_near_ones_every_time(rings):
    mono = SteppedClock()
    v = verifier_for(rings, clock=mono, rate_hz=1e9, burst=1e9)
    bus = ZenohBus(FakeSession(), PREFIX, NAMES, 0, verifier=v, verify_radius_m=10.0, far_verify_period_s=1.0, mono=mono)
    bus.put(1.0, [0.0, 0.0, 1.0], [0, 0, 0])  # this drone at the origin
    ben, cleo = sealer_for(rings, "ben"), sealer_for(rings, "cleo")
    kb, kc = state_key(PREFIX, "ben"), state_key(PREFIX, "cleo")
    for k in range(1, 81):  # 2 s at 40 Hz
        t = 1.0 + k * 0.025
        bus._on_sample(FakeSample(kb, ben.seal(kb, _state("ben", 1, t, k, pos=(3.0, 0.0, 1.0)), seq=k)))
        bus._on_sample(FakeSample(kc, cleo.seal(kc, _state("cleo", 2, t, k, pos=(50.0, 0.0, 1.0)), seq=k)))
        mono.step(0.025)
    assert bus.peers.stamps_s[1] == pytest.approx(3.0)  # ben: every state
    assert 2 <= v.accepted - 80 <= 3  # cleo, 47 m away: about once a second
    assert bus.deferred == 80 - (v.accepted - 80)
    # cleo claims to come near: verified at once (and a forged claim would be rejected)
    bus._on_sample(FakeSample(kc, cleo.seal(kc, _state("cleo", 2, 3.1, 81, pos=(5.0, 0.0, 1.0)), seq=81)))
    assert np.allclose(bus.peers.positions_m[2], [5.0, 0.0, 1.0])


# --- over mutual TLS: the transport vouches for the sender, audits check it -------------------------

def test_over_tls_states_are_taken_on_the_transports_word_and_audited(rings):
    mono = SteppedClock()
    v = verifier_for(rings, clock=mono)
    bus = ZenohBus(FakeSession(), PREFIX, NAMES, 0, verifier=v, transport_origin=True, verify_radius_m=10.0,
                   far_verify_period_s=1.0, mono=mono)
    bus.put(1.0, [0.0, 0.0, 1.0], [0, 0, 0])
    key = state_key(PREFIX, "ben")
    ben = sealer_for(rings, "ben")

    def send(k, pos=(3.0, 0.0, 1.0), sealer=ben, status="SHOW"):
        msg = encode_state(StateMessage("ben", 1, 1.0 + k * 0.025, pos, (0, 0, 0), status, k))
        bus._on_sample(FakeSample(key, sealer.seal(key, msg, seq=k)))

    for k in range(1, 81):  # 2 s at 40 Hz: the first state and one a second later are verified
        send(k)
        mono.step(0.025)
    assert v.accepted == 80 and v.n_verified == 2 and v.taken_unverified == 78
    send(80)  # the window still refuses a replay
    assert v.rejections.by_reason() == {"replayed": 1}
    send(81, status="LANDING")  # a status change is verified at once
    assert v.n_verified == 3
    # someone with ben's TLS key but not his signing key: the next audit catches the forgery, and
    # from then on every state of ben's is verified
    mono.step(1.0)
    forger = sealer_for(rings, "ana")
    send(82, sealer=forger, status="LANDING", pos=(40.0, 40.0, 1.0))
    assert bus.suspects[1] and v.rejections.by_reason()["bad signature"] == 1
    send(83, sealer=forger, status="LANDING", pos=(40.0, 40.0, 1.0))
    assert v.rejections.by_reason()["bad signature"] == 2
    assert np.allclose(bus.peers.positions_m[1], [3.0, 0.0, 1.0])
    n = v.n_verified
    send(84, status="LANDING")
    assert v.n_verified == n + 1 and np.allclose(bus.peers.stamps_s[1], 1.0 + 84 * 0.025)


def test_over_tls_telemetry_phase_changes_and_events_are_always_verified(rings):
    mono = SteppedClock()
    agents = _Agents(NAMES)
    v = verifier_for(rings, clock=mono)
    key = telemetry_key(PREFIX, "cleo")
    cleo = sealer_for(rings, "cleo")

    def fly(k, events=()):
        return json.dumps({"drone": "cleo", "index": 2, "phase": "flying", "events": list(events),
                           "record": {"t_s": k * 0.025, "mode": [1]}}).encode()

    for k in range(1, 41):
        assert agents.take_telemetry(key, cleo.seal(key, fly(k)), v, now_s=5.0, transport_origin=True, mono=mono)
        mono.step(0.025)
    assert v.n_verified == 1 and v.taken_unverified == 39  # the first (a phase change); the audit is due at 1 s
    assert agents.take_telemetry(key, cleo.seal(key, fly(41)), v, now_s=5.0, transport_origin=True, mono=mono)
    assert v.n_verified == 2
    ev = {"t_s": 1.0, "kind": "INFO", "drones": [2], "message": "x"}
    assert agents.take_telemetry(key, cleo.seal(key, fly(42, [ev])), v, now_s=5.0, transport_origin=True, mono=mono)
    assert v.n_verified == 3
    done = json.dumps({"drone": "cleo", "index": 2, "phase": "done", "landed": True}).encode()
    assert not agents.take_telemetry(key, sealer_for(rings, "ana").seal(key, done, seq=99), v, now_s=5.0,
                                     transport_origin=True, mono=mono)
    assert agents.phase[2] == "flying" and agents.suspects[2]
    assert agents.take_telemetry(key, cleo.seal(key, done), v, now_s=5.0, transport_origin=True, mono=mono)
    assert agents.landed_word[2] is True
