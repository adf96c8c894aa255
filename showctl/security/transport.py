"""Transport security for Zenoh: mutual TLS and the access control showctl configures.

With a ``tls/`` endpoint every party (conductor and agents, all Zenoh peers) listens and connects
with its own certificate from the show's CA (:mod:`showctl.security.certs`), ``enable_mtls`` on:
a peer without such a certificate cannot complete the handshake, so it can neither send nor
receive anything. On top, every party applies the same access-control list to what it *receives*
(:func:`access_control`, default deny), matching the sender by its certificate's common name:

=====================  ===============================================================
subject                may send (ingress at every other party)
=====================  ===============================================================
any show certificate   subscriptions (``declare_subscriber``) and queries on ``showctl/**``
conductor              ``put`` on ``<prefix>/conductor/**``; ``declare_queryable`` and
                       ``reply`` on ``showctl/sync``
drone ``<name>``       ``put`` on ``<prefix>/drone/<name>/**`` only
=====================  ===============================================================

So only the conductor's certificate can put on the control key or answer the sync query, and a
drone's certificate can put only on its own keys (tested in ``tests/security``). Zenoh peers do
not forward between peers, so the link a message arrives on is its sender's. The signatures
(:mod:`showctl.security.envelope`) still decide what a message means: the transport decides who
may talk at all (and keeps the states and commands private on the network).

The keys of this module are those of eclipse-zenoh 1.x (``transport/link/tls``,
``access_control``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from showctl.security.certs import common_name
from showctl.security.keyring import CONDUCTOR, Keyring

SYNC_KEY = "showctl/sync"
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def tls_config(keyring: Keyring) -> dict[str, Any]:
    """``transport/link/tls`` for one party: its certificate on both sides, the show's CA, mutual."""
    if not keyring.has_tls:
        from showctl.security.errors import KeyringError

        raise KeyringError(f"{keyring.root} has no TLS certificate for {keyring.party} (a tls/ endpoint needs one)",
                           hint="make the keys with TLS (`showctl keys make`), or use a tcp/ endpoint on loopback")
    cert, key = str(keyring.tls_cert_path), str(keyring.tls_key_path)
    return {"root_ca_certificate": str(keyring.ca_cert_path), "listen_certificate": cert,
            "listen_private_key": key, "connect_certificate": cert, "connect_private_key": key,
            "enable_mtls": True, "verify_name_on_connect": True}


def access_control(prefix: str, drones: Sequence[str]) -> dict[str, Any]:
    """The access-control list every party of the show ``prefix`` applies (see the module docstring)."""
    rules = [
        {"id": "send-anything", "permission": "allow", "flows": ["egress"], "messages": _ALL_MESSAGES,
         "key_exprs": ["**"]},
        {"id": "subscribe-and-ask", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query"], "key_exprs": ["showctl/**"]},
        {"id": "conductor", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": [f"{prefix}/conductor/**"]},
        {"id": "conductor-sync", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_queryable", "reply"], "key_exprs": [SYNC_KEY]},
    ]
    subjects = [{"id": "show"}, {"id": CONDUCTOR, "cert_common_names": [common_name(CONDUCTOR)]}]
    policies = [{"id": "everyone", "rules": ["send-anything", "subscribe-and-ask"], "subjects": ["show"]},
                {"id": "the-conductor", "rules": ["conductor", "conductor-sync"], "subjects": [CONDUCTOR]}]
    for i, name in enumerate(drones):
        rid, sid = f"drone-{i}", f"drone-{i}"
        rules.append({"id": rid, "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [f"{prefix}/drone/{name}/**"]})
        subjects.append({"id": sid, "cert_common_names": [common_name(name)]})
        policies.append({"id": f"policy-{i}", "rules": [rid], "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def is_tls(endpoint: str) -> bool:
    return str(endpoint).startswith("tls/")


def endpoint_host(endpoint: str) -> str:
    """``tcp/127.0.0.1:7447`` → ``127.0.0.1`` (``[::1]`` → ``::1``)."""
    rest = str(endpoint).split("/", 1)[-1].split("#", 1)[0]
    host = rest.rsplit(":", 1)[0]
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback(endpoint: str) -> bool:
    """True for an endpoint on 127.0.0.0/8, ::1 or localhost."""
    host = endpoint_host(endpoint)
    if host == "localhost":
        return True
    import ipaddress

    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
