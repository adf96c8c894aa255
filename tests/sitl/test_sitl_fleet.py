"""showctl against the real ArduCopter firmware (SITL): each test asserts on the flight log and on
the vehicles' own final state, read over a second link (SERIAL2)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from showctl.fleet import mavlink_codec as codec
from showctl.flightlog.reader import read_log
from tests.sitl.conftest import VehicleWatch

pytestmark = pytest.mark.sitl

ONE_SHOW = """
show: solo_{name}
stage:
  geofence: {{min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}}
  min_separation: 0.8
  inflation: 0.3
  a_max: 1.0
fleet:
  platform: sitl-copter
  names: [{name}]
  home: {{line: {{start: [{x}, {y}, 0], end: [{x}, {y}, 0]}}}}
  heading: 90
formations:
  up: {{line: {{start: [{x}, {y}, 1.5], end: [{x}, {y}, 1.5]}}}}
  side: {{line: {{start: [{x2}, {y2}, 1.5], end: [{x2}, {y2}, 1.5]}}}}
sequence:
  - takeoff: {{height: 1.5, duration: 4s}}
  - goto: {{formation: side, duration: 4s}}
  - goto: {{formation: up, duration: 4s}}
  - land: {{duration: 4s}}
"""


def _fly(show: Path, fleet: Path, log: Path, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-c", "from showctl.cli import main; main()", "fly", str(show), "--fleet", str(fleet),
                           "--no-dashboard", "--countdown", "3", "--log", str(log)],
                          capture_output=True, text=True, timeout=timeout_s, env=env)


def _one_drone(sitl_five, k: int, tmp_path: Path, mode: str) -> tuple[Path, Path, str]:
    inst = sitl_five.instances[k]
    name = sitl_five.names[k]
    x, y, _ = sitl_five.homes_show_m[k]
    show = tmp_path / f"solo_{name}.yaml"
    show.write_text(ONE_SHOW.format(name=name, x=x, y=y, x2=x + 1.5, y2=y + 1.0))
    spec = sitl_five.fleet_dict(command_mode=mode, profile="sitl-copter" if mode == "velocity" else "bebop2")
    spec["drones"] = [spec["drones"][k]]
    fleet = tmp_path / "FLEET.yaml"
    fleet.write_text(yaml.safe_dump(spec))
    return show, fleet, inst.aux_connection


def test_one_vehicle_velocity_mode_takes_off_flies_lands_and_disarms(sitl_five, tmp_path) -> None:
    show, fleet, aux = _one_drone(sitl_five, 0, tmp_path, "velocity")
    log = tmp_path / "v.mcap"
    res = _fly(show, fleet, log)
    out = res.stdout + res.stderr
    assert "autopilot take-off" in out and "LAND mode" in out, out[-3000:]
    flight = read_log(log)
    z = flight.arrays["est_pose"][:, 0, 2]
    assert z.max() > 1.3, out[-2000:]  # it flew the show's 1.5 m, not a hop
    watch = VehicleWatch(aux, sitl_five.instances[0].system_id)
    try:
        watch.request_streams()
        assert watch.wait(lambda w: w.armed is False and w.mode == codec.ARDUCOPTER_MODE_LAND, 20.0), \
            f"mode {watch.mode} armed {watch.armed}"
    finally:
        watch.close()
    # the verdict is honest: exit 0 exactly when FLOWN is printed (tracking is judged against the
    # stage's bound; on a machine whose cores are shared the LP ticks run late and tracking suffers)
    assert ("FLOWN" in out) and ((res.returncode == 0) == ("NOT FLOWN" not in out)), out[-3000:]


@pytest.mark.xfail(strict=True, reason="issue 14, open: in GUIDED_NOGPS the LP's pose is never fresh "
                   "(localized 0/1) and the vehicle stays on the ground; fly says NOT FLOWN and exits 1")
def test_one_vehicle_attitude_mode_guided_nogps_takes_off_and_disarms(sitl_five, tmp_path) -> None:
    show, fleet, aux = _one_drone(sitl_five, 1, tmp_path, "attitude")
    log = tmp_path / "a.mcap"
    res = _fly(show, fleet, log)
    out = res.stdout + res.stderr
    flight = read_log(log)
    z = flight.arrays["est_pose"][:, 0, 2]
    assert z.max() > 1.0, out[-3000:]  # GUIDED_NOGPS took the type_mask 7 targets and climbed
    assert "LAND mode" in out, out[-3000:]
    watch = VehicleWatch(aux, sitl_five.instances[1].system_id)
    try:
        watch.request_streams()
        assert watch.wait(lambda w: w.armed is False, 20.0), f"mode {watch.mode} armed {watch.armed}"
    finally:
        watch.close()
    # the verdict is honest either way: exit 0 only with FLOWN printed
    assert (res.returncode == 0) == ("NOT FLOWN" not in out), out[-3000:]
