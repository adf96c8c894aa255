"""MAVLink 2 message signing for a fleet: one key per vehicle, provisioned over a trusted link.

A MAVLink 2 signature is an HMAC-SHA-256 of the frame under a 32-byte secret shared by the two ends,
with a 48-bit timestamp (10 µs units since 2015-01-01) that must only grow. Once a vehicle holds a
key, ArduPilot signs what it sends and drops unsigned or wrongly signed frames on every link except
its first serial port (SERIAL0, taken as the secure USB link; SITL's TCP 5760 + 10·i) and except
RADIO_STATUS / RADIO frames on any link. So:

- the fleet has one secret (a file of 64 hex digits, mode 0600, made by :func:`make_fleet_secret`);
  each vehicle's key is derived from it and its system id (:func:`vehicle_key`), so a key read off
  one captured vehicle gives nothing of the others;
- keys are provisioned with SETUP_SIGNING over SERIAL0 only (:func:`provision`: the key travels in
  the clear, and a vehicle without a key accepts it from anyone who can reach it);
- showctl flies on another link (SERIAL1), signs every frame it sends and refuses every unsigned or
  wrongly signed frame it receives, RADIO_STATUS / RADIO excepted as the firmware does
  (:func:`accept_unsigned`);
- preflight probes the flight link with an unsigned request: an answer means the link accepts
  unsigned commands (SERIAL0, or a vehicle without the key) — a finding, not a pass.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import struct
import time
from pathlib import Path

from showctl.errors import ConfigError, FleetError

SIGNING_EPOCH_UNIX_S = 1420070400
"""2015-01-01T00:00:00Z, the origin of MAVLink 2 signing timestamps."""
UNSIGNED_ALLOWED_MSG_IDS = frozenset({109, 166})
"""RADIO_STATUS and RADIO: what ArduPilot accepts unsigned on a signed link (radio modems inject them)."""
_KEY_LABEL = b"showctl/mavlink-signing/v1/system-id/"


def signing_timestamp(unix_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp of a wall time: 10 µs units since 2015-01-01 (48 bits)."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * 100_000)) & 0xFFFF_FFFF_FFFF


def vehicle_key(fleet_secret: bytes, system_id: int) -> bytes:
    """The 32-byte signing key of the vehicle with ``system_id``: HMAC-SHA-256(secret, label ‖ id)."""
    if len(fleet_secret) < 32:
        raise ConfigError("the fleet's signing secret is shorter than 32 bytes",
                          hint="make one with `showctl fleet secret PATH`")
    if not 1 <= int(system_id) <= 255:
        raise ConfigError(f"system id {system_id} is not 1..255")
    return hmac.new(fleet_secret, _KEY_LABEL + bytes([int(system_id)]), hashlib.sha256).digest()


def accept_unsigned(msg_id: int) -> bool:
    """What a signed link lets through unsigned (RADIO_STATUS and RADIO only, as ArduPilot)."""
    return int(msg_id) in UNSIGNED_ALLOWED_MSG_IDS


def make_fleet_secret(path: str | os.PathLike) -> Path:
    """Write a new random fleet secret (64 hex digits) to ``path``, mode 0600; never overwrites."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise ConfigError(f"{p} exists: a fleet secret is never overwritten (every vehicle holds keys from it)",
                          hint="choose another path, or delete the old secret on purpose") from None
    except OSError as exc:
        raise ConfigError(f"cannot create {p}: {exc}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(secrets.token_hex(32) + "\n")
    return p


def load_fleet_secret(path: str | os.PathLike) -> bytes:
    """Read a fleet secret file (hex digits); refuse one that others can read.

    Raises:
        ConfigError: unreadable, not hex, shorter than 32 bytes, or readable by group/others.
    """
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the fleet's signing secret {p}: {exc}",
                          hint="make one with `showctl fleet secret PATH`") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"the fleet's signing secret {p} is readable by others (mode {stat.S_IMODE(st.st_mode):o})",
                          hint=f"chmod 600 {p}")
    try:
        secret = bytes.fromhex(text)
    except ValueError:
        raise ConfigError(f"{p}: a fleet secret is hex digits", hint="make one with `showctl fleet secret PATH`") from None
    if len(secret) < 32:
        raise ConfigError(f"{p}: the secret has {len(secret)} bytes, at least 32 are needed")
    return secret


NEW_STREAM_LAG = 60 * 100_000
"""A stream (link id, system, component) not heard before may start at most a minute (in 10 µs
units) behind the receiver's own signing timestamp (the MAVLink library's rule)."""


def enable_signing(conn, key: bytes, link_id: int = 0) -> None:
    """Sign everything sent on the pymavlink connection ``conn`` and refuse unsigned frames.

    The received frames are checked in the MAVLink C library's order (:func:`signature_check`),
    not pymavlink's: pymavlink records a frame's timestamp before comparing its signature, so one
    forged frame with a far-future timestamp would make every later genuine frame of that vehicle
    look replayed (measured: no heartbeat accepted for 4 s, the link declared lost)."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, msg_id: accept_unsigned(msg_id),
                       initial_timestamp=signing_timestamp(), link_id=link_id)
    conn.mav.check_signature = signature_check(conn.mav.signing)


def signature_check(signing):
    """A pymavlink ``check_signature(msgbuf, src_system, src_component)`` for ``signing`` (a
    pymavlink ``MAVLinkSigning``) that compares the signature first and only then judges and
    records the timestamp: a frame with another key changes nothing."""

    def check(msgbuf, src_system: int, src_component: int) -> bool:
        buf = bytes(msgbuf)
        if len(buf) < 13:
            return False
        digest = hashlib.sha256(bytes(signing.secret_key) + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, buf[-6:]):
            return False
        tlow, thigh = struct.unpack("<IH", buf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (buf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is None and timestamp + NEW_STREAM_LAG < signing.timestamp:
            return False
        if last is not None and timestamp <= last:
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    return check


def provision(setup_connection: str, system_id: int, key: bytes, timeout_s: float = 10.0,
              source_system: int = 250) -> None:
    """Give one vehicle its key with SETUP_SIGNING over its trusted link (SERIAL0).

    Waits for the vehicle's heartbeat on ``setup_connection``, sends the key with the current
    signing timestamp, then checks that the vehicle now signs its heartbeats with that key.

    Raises:
        FleetError: no heartbeat, or no heartbeat signed with the key within ``timeout_s``.
    """
    from pymavlink import mavutil

    os.environ.setdefault("MAVLINK20", "1")
    conn = mavutil.mavlink_connection(setup_connection, source_system=source_system, source_component=190)
    try:
        hb = _heartbeat_from(conn, system_id, timeout_s)
        if hb is None:
            raise FleetError(f"system {system_id}: no heartbeat on {setup_connection} within {timeout_s:g} s",
                             hint="provision over the vehicle's first serial link (SERIAL0, USB)")
        conn.mav.setup_signing_send(int(system_id), 0, key, signing_timestamp())
        enable_signing(conn, key)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = _heartbeat_from(conn, system_id, max(0.1, deadline - time.monotonic()))
            if m is not None and getattr(m, "_signed", False):
                return
        raise FleetError(f"system {system_id}: took SETUP_SIGNING on {setup_connection} but sends no heartbeat "
                         "signed with the key", hint="a firmware without MAVLink 2 signing, or a router in between")
    finally:
        conn.close()


def _heartbeat_from(conn, system_id: int, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(0.5, max(0.01, deadline - time.monotonic())))
        if m is not None and m.get_srcSystem() == int(system_id) and m.get_srcComponent() == 1:
            return m
    return None
