"""Issue 7 item 7: a shortened 5-drone show flown in real time through MAVLink virtual drones.

Real time is the point (the fleet's links, the vehicles' own clocks), so the flight costs its show's
length in wall time. short_5, not hop_5 (10.5 s): with both cores loaded the virtual vehicles'
telemetry stalls, the LPs hover the drones while their poses are stale, and in hop_5's single hold
bar they did not reach 1.0 m before the landing (0.51-0.55 m, twice in seven runs); short_5's ring
gives them the time."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from showctl.choreo import load_show
from showctl.cli import app
from showctl.fleet import mavlink_codec as codec
from showctl.flightlog import read_log
from showctl.records import DroneMode

from .conftest import free_udp_ports
from tests.verdicts import only_the_machines
from showctl.virtual.server import VirtualDrones, fleet_yaml
import pytest

SHOW = Path(__file__).resolve().parents[1] / "fly" / "short_5.yaml"


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_short_show_flown_in_real_time_over_mavlink(tmp_path: Path) -> None:
    show = load_show(SHOW)
    port = free_udp_ports(show.n_drones)
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(fleet_yaml(show.n_drones, port, names=show.drone_names))
    log = tmp_path / "fly.mcap"
    yaw0 = np.full(show.n_drones, math.pi / 2)  # the show's homes face north (heading 90)
    # show-safe failsafes (ArduCopter 4.7's defaults leave the GCS failsafe off: the preflight refuses them)
    params = {"FS_GCS_ENABLE": 5.0, "BATT_FS_LOW_ACT": 1.0, "BATT_FS_CRT_ACT": 1.0}
    with VirtualDrones(show.n_drones, port, faults="lab", seed=1, homes_m=show.homes_m, initial_yaw_rad=yaw0,
                       params=params, estimator_start_s=0.3) as vd:
        r = CliRunner().invoke(app, ["fly", str(SHOW), "--fleet", str(fleet_file), "--no-dashboard",
                                     "--countdown", "1", "--log", str(log)])
        armed = [vd.autopilot(i).armed for i in range(show.n_drones)]
    assert "Traceback" not in r.output
    assert "landed 5/5" in r.output and not any(armed), r.output  # landed = disarmed, seen by the vehicles
    verdict = next((line.strip() for line in r.output.splitlines() if "FLOWN" in line), "")
    # the verdict is honest: exit 0 exactly when FLOWN; on shared cores late ticks can cost tracking,
    # and then tracking is the only reason given
    assert (r.exit_code == 0) == (verdict == "FLOWN"), r.output
    if r.exit_code:
        assert only_the_machines(verdict), r.output
    data = read_log(log)
    assert data.t_s[-1] >= show.end_s  # the whole show, by the show clock
    last_mode = data.mode[-1]
    assert np.all(np.isin(last_mode, [int(DroneMode.LANDED)])), last_mode
    airborne = data.est_pose[:, :, 2].max(axis=0)
    assert np.all(airborne > 1.0)  # every drone took off and flew the ring
    assert float(np.nanmin(data.nearest_m[data.t_s > 1.0])) >= show.stage.min_separation_m
    # the autopilots' own state, per tick (issue 14 item 3): GUIDED_NOGPS and armed in the show,
    # their estimators vouching, the battery read; disarmed on the ground at the end
    vm, armed, est, batt = (data.arrays[k] for k in ("vehicle_mode", "armed", "estimator_ok", "battery_frac"))
    in_show = data.mode == int(DroneMode.SHOW)
    assert np.all(vm[in_show] == codec.ARDUCOPTER_MODE_GUIDED_NOGPS) and np.all(armed[in_show] == 1)
    assert np.all(est[in_show] == 1) and np.all((batt[in_show] > 0) & (batt[in_show] <= 1))
    assert np.all(vm[-1] == codec.ARDUCOPTER_MODE_LAND)  # the landings were handed to the autopilots
