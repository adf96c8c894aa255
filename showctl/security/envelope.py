"""The signed envelope every conductor and agent message travels in (Ed25519).

Wire format (big-endian)::

    b"SCs1" | epoch u64 | seq u64 | payload (JSON bytes) | signature (64 bytes)

The signature covers more than the wire carries (:func:`signed_bytes`)::

    b"showctl/signed-message/v1\\0" | len(key) u16 | key expression (UTF-8)
        | show hash (32 bytes, SHA-256 of the compiled show) | epoch u64 | seq u64 | payload

so a message signed for one key expression, show or epoch verifies for no other: a drone's state
replayed on another drone's key, into another show or into another run (the conductor draws a new
epoch at every start) fails the signature. Freshness inside an epoch is the receiver's
:class:`~showctl.security.window.ReplayWindow`.

Costs on the 2-core development machine (``showctl bench security``): about 40–60 µs to sign and
120 µs to verify a state message; the envelope adds 84 bytes.
"""

from __future__ import annotations

import struct
import threading
from collections import defaultdict
from dataclasses import dataclass

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

MAGIC = b"SCs1"
DOMAIN = b"showctl/signed-message/v1\x00"
SIGNATURE_LEN = 64
_HEAD = struct.Struct(">4sQQ")
HEADER_LEN = _HEAD.size
OVERHEAD_BYTES = HEADER_LEN + SIGNATURE_LEN
_U64 = struct.Struct(">QQ")
MAX_U64 = (1 << 64) - 1


def show_hash_bytes(show_hash: str) -> bytes:
    """The 32 bytes of a show's hex SHA-256 (:meth:`CompiledShow.content_hash`)."""
    raw = bytes.fromhex(show_hash)
    if len(raw) != 32:
        raise ValueError(f"a show hash is 64 hex digits, got {len(show_hash)}")
    return raw


def signed_bytes(key_expr: str, show_hash: bytes, epoch: int, seq: int, payload: bytes) -> bytes:
    """What the signature covers: the domain, the key expression, the show hash, epoch, seq and
    the payload (lengths fixed or prefixed, so no two inputs give the same bytes)."""
    k = key_expr.encode()
    return b"".join((DOMAIN, struct.pack(">H", len(k)), k, show_hash, _U64.pack(epoch, seq), payload))


@dataclass(frozen=True)
class Envelope:
    """One received message, parsed but not yet verified.

    Attributes:
        key_expr: the Zenoh key it arrived on.
        epoch: the run's epoch (drawn by the conductor).
        seq: the sender's sequence number on this key, from 1.
        payload: the JSON bytes.
        signature: 64 bytes.
    """

    key_expr: str
    epoch: int
    seq: int
    payload: bytes
    signature: bytes


def parse(key_expr: str, data: bytes) -> Envelope | None:
    """The envelope in ``data``, or None when it is not one (unsigned, truncated, foreign)."""
    if len(data) < OVERHEAD_BYTES or data[:4] != MAGIC:
        return None
    _, epoch, seq = _HEAD.unpack_from(data)
    return Envelope(key_expr, epoch, seq, bytes(data[HEADER_LEN:-SIGNATURE_LEN]), bytes(data[-SIGNATURE_LEN:]))


def seal(private_key: Ed25519PrivateKey, key_expr: str, show_hash: bytes, epoch: int, seq: int, payload: bytes) -> bytes:
    """The wire bytes of ``payload`` signed for ``key_expr`` in ``epoch`` at ``seq``."""
    if not (0 <= epoch <= MAX_U64 and 0 <= seq <= MAX_U64):
        raise ValueError("epoch and seq are unsigned 64-bit integers")
    sig = private_key.sign(signed_bytes(key_expr, show_hash, epoch, seq, payload))
    return b"".join((_HEAD.pack(MAGIC, epoch, seq), payload, sig))


def verify(public_key: Ed25519PublicKey, env: Envelope, show_hash: bytes) -> bool:
    """True when ``env`` was signed by ``public_key``'s owner for its key, this show and epoch."""
    try:
        public_key.verify(env.signature, signed_bytes(env.key_expr, show_hash, env.epoch, env.seq, env.payload))
    except InvalidSignature:
        return False
    return True


class Sealer:
    """Signs one party's messages: one sequence counter per key expression, from 1, in one epoch.

    Args:
        private_key: the party's Ed25519 signing key.
        show_hash: the show's hex SHA-256.
        epoch: the run's epoch (the conductor's; an agent learns it from the signed sync reply).
    """

    def __init__(self, private_key: Ed25519PrivateKey, show_hash: str, epoch: int) -> None:
        self.private_key = private_key
        self.show_hash = show_hash_bytes(show_hash)
        self.epoch = int(epoch)
        self._seq: defaultdict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def next_seq(self, key_expr: str) -> int:
        with self._lock:
            self._seq[key_expr] += 1
            return self._seq[key_expr]

    def seal(self, key_expr: str, payload: bytes, seq: int | None = None) -> bytes:
        """``payload`` signed for ``key_expr`` with the next sequence number (or ``seq``)."""
        return seal(self.private_key, key_expr, self.show_hash, self.epoch,
                    self.next_seq(key_expr) if seq is None else int(seq), payload)
