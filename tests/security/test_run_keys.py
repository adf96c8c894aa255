"""How a distributed run gets its keys and endpoint: ephemeral keys on loopback (each agent handed
its own part only), refused on a network endpoint without a key directory or without TLS; and the
`bench security` figures' shape (not their values)."""

import json
import shutil

import pytest
from typer.testing import CliRunner

from showctl.errors import ConfigError
from showctl.runtime.conductor import _conductor_keys, new_epoch, resolve_endpoint


def test_the_default_endpoint_is_mutual_tls_on_loopback(tmp_path):
    assert resolve_endpoint(None, None).startswith("tls/127.0.0.1:")
    assert resolve_endpoint(None, tmp_path, has_tls=False).startswith("tcp/127.0.0.1:")
    assert resolve_endpoint("tcp/127.0.0.1:7447", None) == "tcp/127.0.0.1:7447"  # loopback: signatures suffice
    with pytest.raises(ConfigError, match="needs keys made for it"):
        resolve_endpoint("tls/10.0.0.2:7447", None)
    with pytest.raises(ConfigError, match="needs tls/"):
        resolve_endpoint("tcp/10.0.0.2:7447", tmp_path)
    assert resolve_endpoint("tls/10.0.0.2:7447", tmp_path) == "tls/10.0.0.2:7447"


def test_ephemeral_keys_hand_each_agent_its_own(hop_show):
    from showctl.runtime.conductor import ConductorConfig

    ring, dirs, tmp = _conductor_keys(hop_show, ConductorConfig(show_path=None))
    try:
        assert ring.ephemeral and ring.has_tls and set(dirs) == set(hop_show.drone_names)
        for name, d in dirs.items():
            private = sorted(p.name for p in d.rglob("*.key"))
            assert private == ["sign.key", "tls.key"] and (d / "drones" / name / "sign.key").exists()
            assert (tmp / "all" / "conductor" / "sign.key").exists() and not (d / "conductor").exists()
    finally:
        shutil.rmtree(tmp)
    assert new_epoch() != new_epoch() and 0 < new_epoch() < 2 ** 63


def test_bench_security_reports_medians_ratios_and_the_budget():
    from showctl.cli import app
    from showctl.security.bench import run_security_bench

    r = run_security_bench(block=4, repeats=1)
    assert r.verify_us > 0 and r.sign_us > 0 and r.receive_ratio > 1.0 and r.send_ratio > 1.0
    assert any(k.startswith("agent, tcp: 8 peers") for k in r.cpu_share) and len(r.budget) == 2
    assert any(k.startswith("agent, tls: 16 peers") for k in r.cpu_share)
    out = CliRunner().invoke(app, ["bench", "security", "--block", "3", "--repeats", "1", "--json"])
    assert out.exit_code == 0, out.output
    d = json.loads(out.output)
    assert {"verify_us", "receive_signed_us", "receive_unsigned_us", "receive_tls_origin_us", "receive_ratio",
            "budget_met", "cpu_share"} <= set(d)
