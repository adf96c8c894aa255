"""Key directories: `showctl keys make` writes private files 0600 (directories 0700) and a public
bundle; loading refuses open, mismatched or foreign keys; a handout holds one party's private keys
only; the preflight check finds a drone without keys or with a certificate that expires."""

import datetime as dt
import os
import shutil
import stat

import pytest
from typer.testing import CliRunner

from showctl.cli import app
from showctl.security.errors import KeyringError
from showctl.security.keyring import check_bundle, handout, load_bundle, load_keyring, make_keyring
from tests.security.conftest import NAMES


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


def test_private_files_are_0600_and_directories_0700(keys):
    private = [keys / "ca.key"] + [keys / "conductor" / f for f in ("sign.key", "tls.key")] + \
        [keys / "drones" / n / f for n in NAMES for f in ("sign.key", "tls.key")]
    for p in private:
        assert _mode(p) == 0o600, p
    for d in [keys, keys / "conductor", keys / "drones"] + [keys / "drones" / n for n in NAMES]:
        assert _mode(d) == 0o700, d
    bundle = load_bundle(keys)
    assert set(bundle.drones) == set(NAMES) and set(bundle.certs) == {"conductor", *NAMES} and bundle.ca_pem


def test_every_party_loads_its_own_keys(rings):
    for party, ring in rings.items():
        assert ring.party == party and ring.has_tls
        assert ring.bundle.public_key(party).public_bytes_raw() == ring.signing_key.public_key().public_bytes_raw()


def test_keys_are_never_overwritten(keys):
    with pytest.raises(KeyringError, match="never overwritten"):
        make_keyring(keys, NAMES)


@pytest.mark.parametrize("name", ["a/b", "", "conductor", "x y", "*", "-x"])
def test_names_that_cannot_carry_keys_are_refused(tmp_path, name):
    with pytest.raises(KeyringError, match="cannot carry keys"):
        make_keyring(tmp_path / "k", ["ana", name], tls=False)


def test_loading_refuses_open_mismatched_and_foreign_keys(keys, tmp_path):
    k = tmp_path / "k"
    shutil.copytree(keys, k)
    os.chmod(k / "drones" / "ana" / "tls.key", 0o640)
    with pytest.raises(KeyringError, match="may be read by others") as e:
        load_keyring(k, "ana")
    assert "chmod 600" in str(e.value)
    os.chmod(k / "drones" / "ana" / "tls.key", 0o600)
    load_keyring(k, "ana")
    # ben's signing key in ana's place: not the bundle's key for ana
    os.remove(k / "drones" / "ana" / "sign.key")
    shutil.copyfile(k / "drones" / "ben" / "sign.key", k / "drones" / "ana" / "sign.key")
    os.chmod(k / "drones" / "ana" / "sign.key", 0o600)
    with pytest.raises(KeyringError, match="does not match"):
        load_keyring(k, "ana")
    # a certificate from another CA
    other = tmp_path / "other"
    make_keyring(other, NAMES)
    os.remove(k / "drones" / "ben" / "tls.crt")
    shutil.copyfile(other / "drones" / "ben" / "tls.crt", k / "drones" / "ben" / "tls.crt")
    with pytest.raises(KeyringError, match="not signed by the show's CA"):
        load_keyring(k, "ben")
    with pytest.raises(KeyringError, match="no key for 'mallory'"):
        load_keyring(k, "mallory")


def test_a_handout_holds_one_partys_private_keys(keys, tmp_path):
    d = handout(keys, "ben", tmp_path / "ben")
    files = sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())
    assert files == ["ca.crt", "drones/ben/sign.key", "drones/ben/tls.crt", "drones/ben/tls.key", "public.json"]
    assert _mode(d / "drones" / "ben" / "sign.key") == 0o600
    assert load_keyring(d, "ben").has_tls
    with pytest.raises(KeyringError, match="missing"):
        load_keyring(d, "ana")


def test_the_preflight_finds_missing_keys_and_expiring_certificates(rings):
    bundle = rings["conductor"].bundle
    assert check_bundle(bundle, NAMES, tls=True) == []
    assert check_bundle(bundle, [*NAMES, "dora"], tls=True) == ["dora: no public key in the bundle"]
    later = dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=40)
    found = check_bundle(bundle, NAMES, tls=True, now=later)
    assert len(found) == 3 and all("expires" in f for f in found)
    soon = check_bundle(bundle, NAMES, tls=True, valid_for_s=60 * 86400)  # the show would outlast them
    assert len(soon) == 3


def test_keys_cli_makes_and_checks(tmp_path):
    runner = CliRunner()
    d = tmp_path / "k"
    r = runner.invoke(app, ["keys", "make", str(d), "--drones", "ana,ben", "--san", "10.0.0.5"])
    assert r.exit_code == 0, r.output
    assert "conductor" in r.output and "ana" in r.output and "0600" in r.output
    r = runner.invoke(app, ["keys", "check", str(d), "--drones", "ana,ben"])
    assert r.exit_code == 0 and "keys fine" in r.output, r.output
    r = runner.invoke(app, ["keys", "check", str(d), "--drones", "ana,ben,cleo"])
    assert r.exit_code == 1 and "cleo: no public key" in r.output
    r = runner.invoke(app, ["keys", "make", str(d), "--drones", "ana"])
    assert r.exit_code == 2 and "never overwritten" in r.output
    from cryptography import x509

    cert = x509.load_pem_x509_certificate((d / "drones" / "ana" / "tls.crt").read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "::1", "10.0.0.5"}
