"""State messages over Zenoh on loopback: validation (invalid and spoofed messages), the bus, the
agent's refusal of a wrong show, a wrong clock, missing keys or an unsigned conductor. Peer mode,
multicast scouting off, one peer listening on a free loopback port, the others connected to it.
(The signed messages and the attacks: tests/security.)"""

import json
import math
import time

import numpy as np
import pytest

from showctl.runtime.bus import StateMessage
from showctl.runtime.conductor import free_port
from showctl.runtime.zenoh_bus import DOWN_STATUS, SYNC_KEY, StateValidator, ZenohBus, encode_state, open_session, show_prefix, state_key

NAMES = ("ana", "ben", "cleo")
P = "showctl/abcdef123456"


def good(name="ben", index=1, t=1.0, seq=1, **over):
    d = {"drone": name, "index": index, "t_s": t, "position_m": [1.0, 2.0, 1.5], "velocity_mps": [0.0, 0.1, 0.0],
         "status": "SHOW", "seq": seq}
    d.update(over)
    return json.dumps(d).encode()


def test_valid_message_accepted_then_show_time_must_increase():
    v = StateValidator(NAMES)
    assert v.check(state_key(P, "ben"), good()) is not None
    assert v.check(state_key(P, "ben"), good(t=1.0, seq=2)) is None  # same time
    assert v.check(state_key(P, "ben"), good(t=0.5, seq=3)) is None  # older
    # order is by show time: sequence numbers are the signed envelope's window's (a seq of 2**62
    # in one message used to lock a drone's true states out)
    assert v.check(state_key(P, "ben"), good(t=2.0, seq=1)) is not None
    assert v.check(state_key(P, "ben"), good(t=3.0, seq=4)) is not None
    assert v.accepted == 3 and v.rejected["not newer"] == 2


def test_a_stamp_far_ahead_of_the_show_clock_is_rejected_and_locks_nothing_out():
    now = [10.0]
    v = StateValidator(NAMES, now_s=lambda: now[0])
    assert v.check(state_key(P, "ben"), good(t=1e9, seq=2**62)) is None
    assert v.rejected["timestamp ahead of the show clock"] == 1
    assert v.check(state_key(P, "ben"), good(t=10.4, seq=3)) is not None  # within the 0.5 s bound
    assert v.check(state_key(P, "ben"), good(t=11.0, seq=4)) is None
    now[0] = 11.0
    assert v.check(state_key(P, "ben"), good(t=11.0, seq=4)) is not None


@pytest.mark.parametrize("payload, reason", [
    (b"{not json", "not JSON"),
    (b"[1, 2]", "schema"),
    (json.dumps({"drone": "ben", "index": 1}).encode(), "schema"),
    (good(extra=1), "schema"),
    (good(position_m=[1.0, 2.0]), "schema"),
    (good(index="1"), "schema"),
    (good(t="soon"), "schema"),
    (b'{"drone": "ben", "index": 1, "t_s": NaN, "position_m": [1, 2, 3], "velocity_mps": [0, 0, 0], '
     b'"status": "SHOW", "seq": 1}', "non-finite"),
    (good(position_m=[1.0, float("inf"), 1.0]), "non-finite"),
])
def test_invalid_messages_are_dropped_and_counted(payload, reason):
    v = StateValidator(NAMES)
    assert v.check(state_key(P, "ben"), payload) is None
    assert v.rejected[reason] == 1 and v.accepted == 0


def test_spoofed_messages_are_dropped():
    v = StateValidator(NAMES)
    assert v.check(state_key(P, "ben"), good(name="cleo", index=2)) is None  # cleo's state on ben's key
    assert v.check(state_key(P, "ben"), good(index=2)) is None  # ben with cleo's index
    assert v.check(state_key(P, "mallory"), good(name="mallory", index=1)) is None  # not in the show
    assert v.rejected["name does not match key"] == 1 and v.rejected["unknown drone or index"] == 2


def _wait(cond, timeout_s=5.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_bus_over_zenoh_shares_states_and_rejects_bad_ones():
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = open_session([ep], [])
    b = open_session([], [ep])
    try:
        bus_a = ZenohBus(a, P, NAMES, 0, peer_max_speed_mps=2.0, silent_after_s=0.2)
        bus_b = ZenohBus(b, P, NAMES, 1)
        raw = b.declare_publisher(state_key(P, "ben"))
        assert _wait(lambda: (bus_b.put(time.monotonic(), [1.0, 2.0, 1.5], [0, 0, 0]) or True)
                     and np.isfinite(bus_a.peers.positions_m[1]).all())
        # ben is silent from here on; a message still in flight may refresh his stamp, so ages are
        # judged against the stamp each snapshot itself carries (no waiting on the clock)
        s0 = float(bus_a.peers.stamps_s[1])
        snap = bus_a.snapshot(s0)
        assert list(snap.ids) == [2]  # ben = index 1 → id 2 (the agent itself is id 0)
        assert np.allclose(snap.positions_m[0], [1.0, 2.0, 1.5])
        # a silent peer keeps its last position with a margin growing with its age, capped
        t_later = s0 + 1.2
        later = bus_a.snapshot(t_later)
        assert later.margin_m[0] == pytest.approx(2.0 * (t_later - later.stamps_s[0] - 0.2))
        assert later.margin_m[0] > 1.0
        assert bus_a.snapshot(s0 + 100).margin_m[0] == pytest.approx(3.0)
        # ben's last word is that he is down on the ground: however long he is silent after it
        # (his agent has exited), he stays where he is, with no margin to flee from
        assert _wait(lambda: (bus_b.put(time.monotonic(), [1.0, 2.0, 0.0], [0, 0, 0], status=DOWN_STATUS) or True)
                     and bus_a.peers.status[1] == DOWN_STATUS)
        s1 = float(bus_a.peers.stamps_s[1])
        down = bus_a.snapshot(s1 + 100)
        assert down.margin_m is None or down.margin_m[0] == 0.0
        assert np.allclose(down.positions_m[0], [1.0, 2.0, 0.0])
        before = bus_a.validator.n_rejected
        raw.put(good(name="cleo", index=2, t=1e9, seq=10**6))  # spoofed: cleo on ben's key
        raw.put(b'{"drone": "ben"')  # invalid
        raw.put(good(t=1e9, seq=10**6, position_m=[float("nan"), 0.0, 0.0]))
        assert _wait(lambda: bus_a.validator.n_rejected >= before + 3)
        assert np.allclose(bus_a.peers.positions_m[1], [1.0, 2.0, 0.0])  # ben's last true word
        assert not np.isfinite(bus_a.peers.positions_m[2]).any()
    finally:
        b.close()
        a.close()


def _fake_conductor(session, keys, hash_, offset_s=0.0, signed=True):
    """A conductor's sync queryable: signed with the conductor's key in ``keys`` (or not)."""
    from showctl.security.envelope import Sealer
    from showctl.security.keyring import load_keyring

    sealer = Sealer(load_keyring(keys, "conductor").signing_key, hash_, 42)

    def on_query(q):
        nonce = json.loads(q.payload.to_bytes())["nonce"]
        body = json.dumps({"hash": hash_, "wall_s": time.time() + offset_s, "nonce": nonce, "epoch": 42}).encode()
        q.reply(SYNC_KEY, sealer.seal(SYNC_KEY, body) if signed else body)

    return session.declare_queryable(SYNC_KEY, on_query)


@pytest.fixture(scope="module")
def hop_keys(tmp_path_factory, hop_show):
    from showctl.security.keyring import make_keyring

    d = tmp_path_factory.mktemp("keys") / "hop"
    make_keyring(d, hop_show.drone_names, tls=False)
    return d


@pytest.mark.parametrize("case", ["hash", "clock", "unsigned"])
def test_agent_refuses_another_show_a_clock_too_far_off_or_an_unsigned_conductor(hop_show, hop_keys, case):
    from showctl.runtime.agent import AgentConfig, run_agent

    ep = f"tcp/127.0.0.1:{free_port()}"
    cond = open_session([ep], [])
    try:
        h = hop_show.content_hash()
        q = _fake_conductor(cond, hop_keys, "0" * 64 if case == "hash" else h, offset_s=1.0 if case == "clock" else 0.0,
                            signed=case != "unsigned")
        said = []
        code = run_agent(hop_show, AgentConfig(drone="ben", connect=[ep], wait_s=2.0 if case == "unsigned" else 5.0,
                                               key_dir=hop_keys), log=said.append)
        assert code == 2
        want = {"hash": "hash mismatch", "clock": "clock offset", "unsigned": "with a reply signed by its key"}[case]
        assert want in " ".join(said), said
        q.undeclare()
    finally:
        cond.close()


def test_agent_refuses_to_start_without_its_keys(hop_show, hop_keys, tmp_path):
    import os
    import shutil

    from showctl.runtime.agent import AgentConfig, run_agent

    said = []
    assert run_agent(hop_show, AgentConfig(drone="ben", connect=["tcp/127.0.0.1:9"], key_dir=None), log=said.append) == 2
    assert "needs its keys" in said[-1]
    open_keys = tmp_path / "k"
    shutil.copytree(hop_keys, open_keys)
    os.chmod(open_keys / "drones" / "ben" / "sign.key", 0o644)
    assert run_agent(hop_show, AgentConfig(drone="ben", connect=["tcp/127.0.0.1:9"], key_dir=open_keys),
                     log=said.append) == 2
    assert "may be read by others" in said[-1] and "chmod 600" in said[-1]


def test_an_agent_shares_down_only_when_its_drone_is_on_the_ground_after_its_show():
    from types import SimpleNamespace

    from showctl.records import DroneMode
    from showctl.runtime.agent import shared_status

    def runner(mode, on_ground):
        return SimpleNamespace(mode=np.array([int(mode)]),
                               last_state=SimpleNamespace(on_ground=np.array([on_ground])))

    assert shared_status(runner(DroneMode.LANDED, True)) == DOWN_STATUS
    assert shared_status(runner(DroneMode.STOPPED, True)) == DOWN_STATUS
    assert shared_status(runner(DroneMode.LANDED, False)) == "LANDED"  # the autopilot still descends
    assert shared_status(runner(DroneMode.GROUND, True)) == "GROUND"  # before take-off: it will fly
    assert shared_status(runner(DroneMode.SHOW, False)) == "SHOW"
    assert shared_status(SimpleNamespace(mode=np.array([int(DroneMode.SHOW)]), last_state=None)) == "SHOW"
