"""Shared pieces of the security tests: a key directory for three drones (with TLS), a show hash,
a stepped clock, and Zenoh sessions on loopback (peer mode, multicast scouting off, free ports)."""

import secrets
import time

import pytest

NAMES = ("ana", "ben", "cleo")
SHOW_HASH = secrets.token_hex(32)
PREFIX = f"showctl/{SHOW_HASH[:12]}"
EPOCH = 0x5EC0_0001


class SteppedClock:
    """A clock that moves only when told (monotonic seconds)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def step(self, dt: float) -> None:
        self.t += dt


@pytest.fixture(scope="session")
def keys(tmp_path_factory):
    """A key directory (conductor, ana, ben, cleo; TLS) made once."""
    from showctl.security.keyring import make_keyring

    d = tmp_path_factory.mktemp("security") / "keys"
    make_keyring(d, NAMES, tls=True, title="test")
    return d


@pytest.fixture(scope="session")
def rings(keys):
    from showctl.security.keyring import load_keyring

    return {p: load_keyring(keys, p) for p in ("conductor", *NAMES)}


def verifier_for(rings, epoch=EPOCH, clock=time.monotonic, **kw):
    from showctl.runtime.zenoh_bus import key_owner
    from showctl.security.verifier import Verifier

    return Verifier(rings["conductor"].bundle, SHOW_HASH, key_owner(PREFIX, NAMES), epoch, clock=clock, **kw)


def sealer_for(rings, party, epoch=EPOCH):
    from showctl.security.envelope import Sealer

    return Sealer(rings[party].signing_key, SHOW_HASH, epoch)


def wait_for(cond, timeout_s=5.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if cond():
            return True
        time.sleep(0.01)
    return False


class FakeSample:
    """What a Zenoh subscriber callback receives (key and payload)."""

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self._data = data
        self.payload = self

    def to_bytes(self) -> bytes:
        return self._data


class Handle:
    def __init__(self):
        self.sent = []

    def put(self, payload):
        self.sent.append(payload)

    def undeclare(self):
        pass


class FakeSession:
    """Enough of a Zenoh session for a ZenohBus (nothing goes over the wire)."""

    def __init__(self):
        self.publishers = {}

    def declare_publisher(self, key):
        return self.publishers.setdefault(key, Handle())

    def declare_subscriber(self, key, callback):
        return Handle()


@pytest.fixture(scope="session")
def hop_show():
    from showctl.choreo import load_show
    from tests.fly.conftest import HOP

    return load_show(HOP)
