"""Honest verdicts end to end: a show whose drones never take off is not "flown" (fly and simulate).

What is judged is the verdict on a whole flight, so the flights are of pair_2 (two drones, 4.5 s),
the cheapest show that flies."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from showctl.cli import app
from tests.fly.conftest import HERE, make_session

PAIR = HERE / "pair_2.yaml"


def test_drones_that_never_take_off_fail_the_fly_verdict() -> None:
    from showctl.choreo import load_show

    def motors_dead(fleet) -> None:  # every motor stopped before the show: nobody can climb
        for i in range(fleet.n_drones):
            fleet.stop_responding(i, 0.0, "motors_off", link_lost=False)

    res = make_session(load_show(PAIR), setup=motors_dead).run()
    assert len(res.landed) == 2  # they are all on the ground...
    assert not res.ok  # ...but the show was not flown
    assert res.verdict.reasons[0] == "never left the ground: ana, ben"


def test_simulate_prints_the_verdict_and_exits_1_when_not_flown(tmp_path: Path) -> None:
    ok = CliRunner().invoke(app, ["simulate", str(PAIR), "--no-log", "--faults", "ideal"])
    assert ok.exit_code == 0 and "FLOWN" in ok.output and "NOT FLOWN" not in ok.output, ok.output
    strict = tmp_path / "pair_strict.yaml"
    strict.write_text(PAIR.read_text().replace("  safety_model: velocity\n",
                                              "  safety_model: velocity\n  tracking_bound: 0.001\n"))
    bad = CliRunner().invoke(app, ["simulate", str(strict), "--no-log", "--faults", "ideal", "--json"])
    assert bad.exit_code == 1, bad.output
    import json

    verdict = json.loads(bad.output)["verdict"]
    assert verdict["flown"] is False and verdict["reasons"][0].startswith("tracked worse than the bound 0.00 m")
