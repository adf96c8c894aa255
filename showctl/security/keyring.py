"""Key directories: every party's Ed25519 signing key and TLS certificate, and the public bundle.

``showctl keys make DIR --show SHOW.yaml`` (:func:`make_keyring`) writes::

    DIR/public.json              the public bundle: every party's Ed25519 public key and certificate,
                                 and the CA certificate (public; the same file for everyone)
    DIR/ca.crt                   the show's CA certificate (public)
    DIR/ca.key                   the CA's private key (0600; only to issue certificates: keep it offline)
    DIR/conductor/sign.key       the conductor's Ed25519 signing key (0600)
    DIR/conductor/tls.crt|.key   its TLS certificate and key (key 0600)
    DIR/drones/<name>/sign.key   each drone's signing key (0600), tls.crt, tls.key (0600)

Directories are 0700. A party needs ``public.json``, ``ca.crt`` and its own sub-directory only
(:func:`handout` copies exactly that): a ground station flying drone ``ana`` gets
``public.json``, ``ca.crt`` and ``drones/ana/``. Loading (:func:`load_keyring`) refuses a private
file that group or others may read, a signing key that does not match the bundle, and a
certificate not issued by the show's CA.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from showctl.security import certs
from showctl.security.errors import KeyringError

CONDUCTOR = "conductor"
BUNDLE_FILE = "public.json"
CA_CERT_FILE = "ca.crt"
CA_KEY_FILE = "ca.key"
SIGN_KEY_FILE = "sign.key"
TLS_CERT_FILE = "tls.crt"
TLS_KEY_FILE = "tls.key"
FORMAT = "showctl-keys"
VERSION = 1
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,62}$")


def check_party_name(name: str) -> None:
    """A drone name usable as a key chunk, a file name and a certificate name (letters, digits,
    ``.``, ``_``, ``-``; not ``conductor``), else KeyringError."""
    if not isinstance(name, str) or not _NAME.match(name) or name == CONDUCTOR:
        raise KeyringError(f"drone name {name!r} cannot carry keys (Zenoh key chunk, file and certificate name)",
                           hint="name drones with letters, digits, '.', '_' and '-' only (not 'conductor')")


def party_dir(root: Path, party: str) -> Path:
    """``root/conductor`` or ``root/drones/<name>``."""
    return Path(root) / CONDUCTOR if party == CONDUCTOR else Path(root) / "drones" / party


def fingerprint(public_key: Ed25519PublicKey) -> str:
    """16 hex digits of the SHA-256 of the raw public key (for humans)."""
    return hashlib.sha256(_raw(public_key)).hexdigest()[:16]


def _raw(public_key: Ed25519PublicKey) -> bytes:
    return public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


@dataclass(frozen=True)
class PublicBundle:
    """Everyone's public keys: what a party verifies with.

    Attributes:
        conductor: the conductor's Ed25519 public key.
        drones: each drone's Ed25519 public key, by name.
        certs: each party's TLS certificate (PEM), by party ("conductor" or a drone name); empty
            for a signing-only key directory.
        ca_pem: the show's CA certificate (PEM), None without TLS.
    """

    conductor: Ed25519PublicKey
    drones: dict[str, Ed25519PublicKey]
    certs: dict[str, bytes] = field(default_factory=dict)
    ca_pem: bytes | None = None

    def public_key(self, party: str) -> Ed25519PublicKey | None:
        return self.conductor if party == CONDUCTOR else self.drones.get(party)

    def to_json(self) -> str:
        def entry(party: str, key: Ed25519PublicKey) -> dict:
            cert = self.certs.get(party)
            return {"ed25519": base64.b64encode(_raw(key)).decode(), "cert": None if cert is None else cert.decode()}

        return json.dumps({"format": FORMAT, "version": VERSION, "conductor": entry(CONDUCTOR, self.conductor),
                           "drones": {n: entry(n, k) for n, k in self.drones.items()},
                           "ca": None if self.ca_pem is None else self.ca_pem.decode()}, indent=1)

    @staticmethod
    def from_json(text: str, where: str = BUNDLE_FILE) -> PublicBundle:
        try:
            d = json.loads(text)
            if d.get("format") != FORMAT or d.get("version") != VERSION:
                raise ValueError(f"not a {FORMAT} v{VERSION} bundle")

            def key(e: dict) -> Ed25519PublicKey:
                return Ed25519PublicKey.from_public_bytes(base64.b64decode(e["ed25519"], validate=True))

            drones = {str(n): key(e) for n, e in d["drones"].items()}
            certs_ = {n: e["cert"].encode() for n, e in d["drones"].items() if e.get("cert")}
            if d["conductor"].get("cert"):
                certs_[CONDUCTOR] = d["conductor"]["cert"].encode()
            return PublicBundle(key(d["conductor"]), drones, certs_, d["ca"].encode() if d.get("ca") else None)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise KeyringError(f"{where}: not a valid public key bundle ({exc})",
                               hint="make one with `showctl keys make DIR --show SHOW.yaml`") from None


@dataclass(frozen=True)
class Keyring:
    """One party's keys: its signing key, its TLS files, and the public bundle.

    Attributes:
        root: the key directory.
        party: "conductor" or a drone name.
        bundle: everyone's public keys.
        signing_key: this party's Ed25519 private key.
        ca_cert_path / tls_cert_path / tls_key_path: files for Zenoh's TLS (None without TLS).
        ephemeral: made for one run (``fly --distributed`` without ``--key-dir``).
    """

    root: Path
    party: str
    bundle: PublicBundle
    signing_key: Ed25519PrivateKey
    ca_cert_path: Path | None = None
    tls_cert_path: Path | None = None
    tls_key_path: Path | None = None
    ephemeral: bool = False

    @property
    def has_tls(self) -> bool:
        return self.ca_cert_path is not None and self.tls_cert_path is not None and self.tls_key_path is not None


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)


def _write_public(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)


def _mkdir(path: Path) -> None:
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path, 0o700)


def make_keyring(root: str | Path, drones: Sequence[str], sans: Sequence[str] = (), days: float = 30.0,
                 tls: bool = True, now: _dt.datetime | None = None, title: str = "") -> PublicBundle:
    """Write a key directory for the conductor and ``drones`` (see the module docstring).

    Args:
        root: the directory (created 0700; refused when it already holds a key directory).
        drones: the show's drone names (:func:`check_party_name`).
        sans: extra subject alternative names of every certificate (the addresses the ground
            stations listen on); 127.0.0.1, ::1 and localhost are always there.
        days: certificate validity.
        tls: also make the CA and the TLS certificates.
        now: the time the certificates start (injected in tests).
        title: put in the CA's name (the show's).
    Returns the public bundle written.
    """
    root = Path(root)
    names = list(drones)
    for n in names:
        check_party_name(n)
    if len(set(names)) != len(names):
        raise KeyringError("drone names repeat", hint="every drone needs a name of its own")
    if not names:
        raise KeyringError("no drones to make keys for", hint="give --show SHOW.yaml or --drones a,b,c")
    if (root / BUNDLE_FILE).exists() or (root / CONDUCTOR).exists():
        raise KeyringError(f"{root} already holds a key directory (keys are never overwritten)",
                           hint="choose a new directory, or remove the old one yourself when its keys are retired")
    now = now or _dt.datetime.now(_dt.timezone.utc)
    _mkdir(root)
    ca_key = ca_cert = None
    if tls:
        ca_key, ca_cert = certs.make_ca(title or root.name, now, days)
        _write_private(root / CA_KEY_FILE, certs.pem_private(ca_key))
        _write_public(root / CA_CERT_FILE, certs.pem(ca_cert))
    pubs: dict[str, Ed25519PublicKey] = {}
    cert_pems: dict[str, bytes] = {}
    for party in [CONDUCTOR, *names]:
        d = party_dir(root, party)
        _mkdir(d.parent)
        _mkdir(d)
        k = Ed25519PrivateKey.generate()
        _write_private(d / SIGN_KEY_FILE, k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                         serialization.NoEncryption()))
        pubs[party] = k.public_key()
        if tls:
            issued = certs.issue(ca_key, ca_cert, party, sans, now, days)
            _write_private(d / TLS_KEY_FILE, issued.key_pem)
            _write_public(d / TLS_CERT_FILE, issued.cert_pem)
            cert_pems[party] = issued.cert_pem
    bundle = PublicBundle(pubs[CONDUCTOR], {n: pubs[n] for n in names}, cert_pems,
                          None if ca_cert is None else certs.pem(ca_cert))
    _write_public(root / BUNDLE_FILE, bundle.to_json().encode())
    return bundle


def _read_private(path: Path) -> bytes:
    try:
        st = os.stat(path)
    except OSError:
        raise KeyringError(f"{path} is missing", hint="make the keys with `showctl keys make`") from None
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise KeyringError(f"{path} may be read by others (mode {stat.S_IMODE(st.st_mode):04o})",
                           hint=f"chmod 600 {path}")
    return path.read_bytes()


def load_bundle(root: str | Path) -> PublicBundle:
    path = Path(root) / BUNDLE_FILE
    try:
        text = path.read_text()
    except OSError as exc:
        raise KeyringError(f"cannot read the public key bundle {path}: {exc.strerror}",
                           hint="give the key directory made by `showctl keys make` (--key-dir DIR)") from None
    return PublicBundle.from_json(text, str(path))


def load_keyring(root: str | Path, party: str, ephemeral: bool = False) -> Keyring:
    """``party``'s keys from ``root`` (KeyringError with the file and the fix when anything is off)."""
    root = Path(root)
    bundle = load_bundle(root)
    if bundle.public_key(party) is None:
        raise KeyringError(f"{root / BUNDLE_FILE} has no key for {party!r}",
                           hint="make keys for the show's drones: `showctl keys make DIR --show SHOW.yaml`")
    d = party_dir(root, party)
    raw = _read_private(d / SIGN_KEY_FILE)
    try:
        key = serialization.load_pem_private_key(raw, password=None)
    except (ValueError, TypeError) as exc:
        raise KeyringError(f"{d / SIGN_KEY_FILE} is not a PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise KeyringError(f"{d / SIGN_KEY_FILE} is not an Ed25519 key")
    if _raw(key.public_key()) != _raw(bundle.public_key(party)):  # type: ignore[arg-type]
        raise KeyringError(f"{d / SIGN_KEY_FILE} does not match {party}'s public key in {root / BUNDLE_FILE}",
                           hint="the key and the bundle come from different `keys make` runs")
    ca = root / CA_CERT_FILE
    cert, tls_key = d / TLS_CERT_FILE, d / TLS_KEY_FILE
    if not (ca.exists() and cert.exists()):
        return Keyring(root, party, bundle, key, ephemeral=ephemeral)
    _read_private(tls_key)  # present and not readable by others
    ca_pem = ca.read_bytes()
    if bundle.ca_pem is not None and bundle.ca_pem != ca_pem:
        raise KeyringError(f"{ca} is not the CA of {root / BUNDLE_FILE}")
    why = certs.check_certificate(cert.read_bytes(), ca_pem, party, _dt.datetime.now(_dt.timezone.utc))
    if why:
        raise KeyringError(f"{cert}: {why}", hint="issue new certificates with `showctl keys make`")
    return Keyring(root, party, bundle, key, ca, cert, tls_key, ephemeral)


def check_bundle(bundle: PublicBundle, drones: Sequence[str], tls: bool, now: _dt.datetime | None = None,
                 valid_for_s: float = 0.0) -> list[str]:
    """The conductor's preflight of every drone's keys: each show drone has a public key (and, with
    TLS, a certificate for its name issued by the show's CA and valid for the show); the findings,
    empty when all are fine."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    out = []
    for n in drones:
        if n not in bundle.drones:
            out.append(f"{n}: no public key in the bundle")
            continue
        if tls:
            cert = bundle.certs.get(n)
            if cert is None or bundle.ca_pem is None:
                out.append(f"{n}: no TLS certificate in the bundle")
                continue
            why = certs.check_certificate(cert, bundle.ca_pem, n, now, valid_for_s)
            if why:
                out.append(f"{n}: certificate {why}")
    return out


def handout(root: str | Path, party: str, dest: str | Path) -> Path:
    """Copy what ``party`` needs (the bundle, the CA certificate, its own directory; no other
    private key) into ``dest`` (created 0700). Returns ``dest``."""
    root, dest = Path(root), Path(dest)
    _mkdir(dest)
    for f in (BUNDLE_FILE, CA_CERT_FILE):
        if (root / f).exists():
            shutil.copyfile(root / f, dest / f)
    src, dst = party_dir(root, party), party_dir(dest, party)
    _mkdir(dst.parent)
    _mkdir(dst)
    for f in sorted(src.iterdir()):
        shutil.copyfile(f, dst / f.name)
        os.chmod(dst / f.name, stat.S_IMODE(os.stat(f).st_mode))
    return dest


def ephemeral_keys(drones: Sequence[str], sans: Sequence[str] = (), tls: bool = True) -> Path:
    """A key directory for one run in a new private temporary directory (0700; the caller removes
    it): the conductor of ``fly --distributed`` without ``--key-dir`` hands each local agent its
    own part (:func:`handout`)."""
    tmp = Path(tempfile.mkdtemp(prefix="showctl-keys-"))
    make_keyring(tmp / "all", drones, sans, days=2.0, tls=tls, title="ephemeral")
    return tmp
