"""X.509 for Zenoh's mutual TLS: the show's own certificate authority and one certificate per
party (conductor, each drone), generated with ``cryptography`` (ECDSA P-256, SHA-256).

Each party's certificate carries its identity in the common name (:func:`common_name`), which
Zenoh's access control matches (``cert_common_names``), and the addresses it listens on as subject
alternative names (127.0.0.1, ::1 and localhost always, more with ``showctl keys make --san``), which
the connecting side checks (``verify_name_on_connect``). The CA signs nothing else: a peer without a
certificate from this show's CA cannot complete the TLS handshake with any party.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
from collections.abc import Sequence
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

DEFAULT_SANS = ("127.0.0.1", "::1", "localhost")
CONDUCTOR_CN = "showctl-conductor"


def common_name(party: str) -> str:
    """The certificate common name of a party: ``showctl-conductor`` or ``showctl-drone-<name>``."""
    return CONDUCTOR_CN if party == "conductor" else f"showctl-drone-{party}"


@dataclass(frozen=True)
class Issued:
    """A private key and its certificate (PEM bytes)."""

    key_pem: bytes
    cert_pem: bytes


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _pem_key(k) -> bytes:
    return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def _san(names: Sequence[str]) -> x509.SubjectAlternativeName:
    out: list[x509.GeneralName] = []
    for n in dict.fromkeys(names):
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(out)


def make_ca(title: str, now: _dt.datetime, days: float) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA (may sign leaf certificates only: path length 0)."""
    k = _key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"showctl show CA {title}"[:64])])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(k.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(k.public_key()), critical=False)
            .sign(k, hashes.SHA256()))
    return k, cert


def issue(ca_key, ca_cert: x509.Certificate, party: str, sans: Sequence[str], now: _dt.datetime, days: float) -> Issued:
    """A leaf certificate for ``party`` (server and client authentication: every party both
    listens and connects in Zenoh's peer mesh)."""
    k = _key()
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name(party))]))
            .issuer_name(ca_cert.subject).public_key(k.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
            .add_extension(_san([*DEFAULT_SANS, *sans]), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return Issued(_pem_key(k), cert.public_bytes(serialization.Encoding.PEM))


def pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def pem_private(k) -> bytes:
    return _pem_key(k)


def check_certificate(cert_pem: bytes, ca_pem: bytes, party: str, now: _dt.datetime, valid_for_s: float = 0.0) -> str:
    """'' when ``cert_pem`` is ``party``'s certificate, signed by the CA and valid from ``now`` for
    ``valid_for_s`` more seconds; else what is wrong."""
    try:
        cert = x509.load_pem_x509_certificate(cert_pem)
        ca = x509.load_pem_x509_certificate(ca_pem)
    except ValueError as exc:
        return f"not a PEM certificate ({exc})"
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, Exception) as exc:  # InvalidSignature and friends
        return f"not signed by the show's CA ({type(exc).__name__})"
    cns = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
    if cns != [common_name(party)]:
        return f"common name {cns} is not {common_name(party)!r}"
    if now < cert.not_valid_before_utc:
        return f"not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC"
    if now + _dt.timedelta(seconds=valid_for_s) > cert.not_valid_after_utc:
        return f"expires {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC"
    return ""
