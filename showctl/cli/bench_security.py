"""``showctl bench security``: what signing and verifying cost, against unsigned, in one run."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.table import Table

from showctl.cli import bench_app


@bench_app.command("security")
def bench_security(
    block: int = typer.Option(300, "--block", help="Messages per timed block."),
    repeats: int = typer.Option(7, "--repeats", help="Timed blocks (the median is reported)."),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Ed25519 sign/verify, a state message sent and received signed vs unsigned (medians, µs),
    the cheap rejections, and the CPU an agent and the conductor spend on signatures at 40 Hz
    (over tcp/ and over mutual TLS) against the budget: 10 % of one core, over mutual TLS with 16
    peers within an agent's verify radius and 50 beyond, over tcp/ with 8 within it."""
    from showctl.security.bench import AGENT_BUDGET_CORE_SHARE, run_security_bench

    r = run_security_bench(block, repeats)
    if as_json:
        print(json.dumps(r.as_dict(), indent=2))
        return
    t = Table(title=f"signed messages (medians of {repeats} blocks of {block}, µs per message)")
    for c in ("what", "unsigned", "signed", "ratio"):
        t.add_column(c, justify="right")
    t.add_row("Ed25519 sign / verify alone", "", f"{r.sign_us:.1f} / {r.verify_us:.1f}", "")
    t.add_row("state message sent", f"{r.send_unsigned_us:.1f}", f"{r.send_signed_us:.1f}", f"{r.send_ratio:.1f}×")
    t.add_row("state message received (ZenohBus)", f"{r.receive_unsigned_us:.1f}", f"{r.receive_signed_us:.1f}",
              f"{r.receive_ratio:.1f}×")
    t.add_row("  ... over mutual TLS, taken on the transport's word", f"{r.receive_unsigned_us:.1f}",
              f"{r.receive_tls_origin_us:.1f}", f"{r.receive_tls_origin_us / r.receive_unsigned_us:.1f}×")
    t.add_row("rejected: replayed / wrong epoch (no signature checked)", "",
              f"{r.reject_replayed_us:.1f} / {r.reject_wrong_epoch_us:.1f}", "")
    t.add_row("rejected: forged (signature checked)", "", f"{r.reject_forged_us:.1f}", "")
    console = Console()
    console.print(t)
    for what, share in r.cpu_share.items():
        console.print(f"  {what}: {share:.1%} of one core", highlight=False)
    cases = ", ".join(f"{k} {v:.1%}" for k, v in r.budget.items())
    console.print(f"budget: an agent's signature work ≤ {AGENT_BUDGET_CORE_SHARE:.0%} of one core at 40 Hz ({cases}): "
                  f"{'met' if r.budget_met else 'NOT met'}", highlight=False)
