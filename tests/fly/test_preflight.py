"""Preflight checks on virtual drones (pure; no clock)."""

import numpy as np

from showctl.runtime.fly import virtual_fleet
from showctl.runtime.preflight import PreflightFinding, run_preflight


def test_virtual_drones_at_home_pass(short_show):
    rep = run_preflight(short_show, virtual_fleet(short_show, "lab", 0))
    assert rep.ok, rep.findings
    assert rep.checks == ["clearance", "link", "pose", "home", "battery"]


def test_a_drone_away_from_home_fails(short_show):
    from dataclasses import replace

    fleet = virtual_fleet(short_show, "ideal", 0)  # drones at the show's homes
    homes = np.asarray(short_show.homes_m).copy()
    homes[3, 0] += 1.0  # the show expects dan 1 m further east
    rep = run_preflight(replace(short_show, homes_m=homes), fleet, force=True)
    assert not rep.ok
    assert [f.drone for f in rep.errors] == ["dan"] and rep.errors[0].check == "home"
    assert any(f.check == "clearance" and f.severity == "warning" for f in rep.findings)  # --force says so


class _Hooked:
    """A fleet wrapper with the MAVLink fleet's preflight hook."""

    def __init__(self, fleet, findings):
        self._f, self._findings = fleet, findings
        self.drone_names = fleet.drone_names

    def read_state(self, t_s):
        return self._f.read_state(t_s)

    def preflight_checks(self):
        return self._findings


def test_the_fleets_own_checks_count(short_show):
    fleet = _Hooked(virtual_fleet(short_show, "ideal", 0),
                    ["ana: FS_GCS_ENABLE = RTL (must be land or hover)",
                     PreflightFinding("fleet", "warning", "ben: battery unknown", "ben")])
    rep = run_preflight(short_show, fleet, force=True)
    assert "fleet" in rep.checks and not rep.ok
    assert [f.message for f in rep.errors] == ["ana: FS_GCS_ENABLE = RTL (must be land or hover)"]


def test_a_stale_pose_or_a_lost_link_fails(short_show):
    fleet = virtual_fleet(short_show, "ideal", 0)
    fleet.stop_responding(1, 0.0, "hover", link_lost=True)
    fleet.schedule_dropout(2, -10.0, 10.0)
    fleet.advance_to(1.0)
    rep = run_preflight(short_show, fleet, t_s=1.0, force=True)
    checks = {f.drone: f.check for f in rep.errors}
    assert checks.get("ben") == "link" and checks.get("cleo") == "pose"
