"""Zenoh mutual TLS and the access control showctl configures (loopback, peer mode, multicast
scouting off, free ports): a peer without a certificate from the show's CA cannot connect to a
tls/ endpoint; a drone's certificate can put on its own keys only, never on the control key or
another drone's, and cannot answer the sync query."""

import json
import time

import pytest
import zenoh

from showctl.runtime.conductor import free_port
from showctl.runtime.zenoh_bus import SYNC_KEY, control_key, open_session, state_key, telemetry_key, zenoh_config
from showctl.security.transport import access_control, is_loopback, tls_config
from tests.security.conftest import NAMES, PREFIX, wait_for


def _open(rings, party, listen=(), connect=()):
    return open_session(list(listen), list(connect), rings[party], PREFIX, NAMES)


def test_the_access_control_list_names_each_party():
    acl = access_control(PREFIX, NAMES)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["conductor"]["key_exprs"] == [f"{PREFIX}/conductor/**"]
    assert rules["conductor-sync"]["messages"] == ["declare_queryable", "reply"]
    assert rules["drone-1"]["key_exprs"] == [f"{PREFIX}/drone/ben/**"] and rules["drone-1"]["messages"] == ["put"]
    cns = {s["id"]: s.get("cert_common_names") for s in acl["subjects"]}
    assert cns["conductor"] == ["showctl-conductor"] and cns["drone-1"] == ["showctl-drone-ben"]
    assert is_loopback("tls/127.0.0.1:7447") and is_loopback("tcp/[::1]:1") and not is_loopback("tls/10.0.0.2:7447")


def test_a_tls_endpoint_needs_keys():
    from showctl.errors import ConfigError

    with pytest.raises(ConfigError, match="needs keys"):
        open_session([f"tls/127.0.0.1:{free_port()}"], [])


def test_a_peer_without_a_certificate_from_the_shows_ca_cannot_connect(rings, tmp_path):
    from showctl.security.keyring import load_keyring, make_keyring

    ep = f"tls/127.0.0.1:{free_port()}"
    conductor = _open(rings, "conductor", listen=[ep])
    got = []
    sub = conductor.declare_subscriber("showctl/**", lambda s: got.append(str(s.key_expr)))
    make_keyring(tmp_path / "other", NAMES)  # another CA, even with the conductor's name in it
    other = load_keyring(tmp_path / "other", "conductor")
    no_client_cert = {"root_ca_certificate": str(rings["ana"].ca_cert_path)}
    outsiders = [
        open_session([], [ep], other, PREFIX, NAMES),
        zenoh.open(zenoh_config([], [ep], tls=no_client_cert)),
        zenoh.open(zenoh_config([], [f"tcp/127.0.0.1:{ep.rsplit(':', 1)[1]}"])),
    ]
    member = _open(rings, "ana", connect=[ep])
    try:
        assert wait_for(lambda: len(list(conductor.info.peers_zid())) == 1)  # the member only
        for s in outsiders:
            s.put(control_key(PREFIX), b"stop")
            s.put(state_key(PREFIX, "ana"), b"phantom")
        member.put(state_key(PREFIX, "ana"), b"true")
        assert wait_for(lambda: got == [state_key(PREFIX, "ana")])
        time.sleep(0.5)
        assert got == [state_key(PREFIX, "ana")] and len(list(conductor.info.peers_zid())) == 1
        for s in outsiders:
            assert list(s.info.peers_zid()) == []
    finally:
        sub.undeclare()
        for s in (*outsiders, member, conductor):
            s.close()


def test_a_drones_certificate_puts_on_its_own_keys_only_and_cannot_answer_sync(rings):
    ep = f"tls/127.0.0.1:{free_port()}"
    conductor = _open(rings, "conductor", listen=[ep])
    ana = _open(rings, "ana", listen=["tls/127.0.0.1:0"], connect=[ep])
    ben = _open(rings, "ben", listen=["tls/127.0.0.1:0"], connect=[ep])
    at_conductor, at_ben = [], []
    subs = [conductor.declare_subscriber("showctl/**", lambda s: at_conductor.append((str(s.key_expr), s.payload.to_bytes()))),
            ben.declare_subscriber("showctl/**", lambda s: at_ben.append((str(s.key_expr), s.payload.to_bytes())))]
    qs = [conductor.declare_queryable(SYNC_KEY, lambda q: q.reply(SYNC_KEY, b"conductor")),
          ana.declare_queryable(SYNC_KEY, lambda q: q.reply(SYNC_KEY, b"ana"))]
    try:
        assert wait_for(lambda: len(list(ben.info.peers_zid())) == 2 and len(list(ana.info.peers_zid())) == 2)
        mine = state_key(PREFIX, "ana")
        assert wait_for(lambda: (ana.put(mine, b"mine") or True) and (mine, b"mine") in at_ben
                        and (mine, b"mine") in at_conductor)
        ana.put(telemetry_key(PREFIX, "ana"), b"tel")
        ana.put(state_key(PREFIX, "ben"), b"forged by ana")
        ana.put(telemetry_key(PREFIX, "cleo"), b"forged by ana")
        ana.put(control_key(PREFIX), b"stop, by ana")
        conductor.put(control_key(PREFIX), b"the conductor's")
        conductor.put(state_key(PREFIX, "ben"), b"forged by the conductor")
        assert wait_for(lambda: (control_key(PREFIX), b"the conductor's") in at_ben)
        time.sleep(0.3)
        assert [p for _, p in at_ben + at_conductor if b"by ana" in p] == []
        assert [p for _, p in at_ben if b"forged" in p] == []  # (the conductor's own subscriber sees its own put)
        assert (telemetry_key(PREFIX, "ana"), b"tel") in at_conductor
        replies = [r.ok.payload.to_bytes() for r in ben.get(SYNC_KEY, timeout=1.0, target=zenoh.QueryTarget.ALL,
                                                           consolidation=zenoh.ConsolidationMode.NONE) if r.ok]
        assert replies == [b"conductor"]
    finally:
        for h in (*subs, *qs):
            h.undeclare()
        for s in (ben, ana, conductor):
            s.close()


def test_tls_config_uses_the_partys_own_certificate(rings):
    c = tls_config(rings["ben"])
    assert c["enable_mtls"] and c["verify_name_on_connect"]
    assert c["listen_certificate"] == c["connect_certificate"] == str(rings["ben"].tls_cert_path)
    assert json.dumps(c)
