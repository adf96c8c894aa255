"""Issue 7 item 7: a shortened 5-drone show flown in real time through MAVLink virtual drones."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from showctl.choreo import load_show
from showctl.cli import app
from showctl.flightlog import read_log
from showctl.records import DroneMode

from .conftest import free_udp_ports
from showctl.virtual.server import VirtualDrones, fleet_yaml

SHOW = Path(__file__).resolve().parents[1] / "fly" / "short_5.yaml"


def test_short_show_flown_in_real_time_over_mavlink(tmp_path: Path) -> None:
    show = load_show(SHOW)
    port = free_udp_ports(show.n_drones)
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(fleet_yaml(show.n_drones, port, names=show.drone_names))
    log = tmp_path / "fly.mcap"
    yaw0 = np.full(show.n_drones, math.pi / 2)  # the show's homes face north (heading 90)
    with VirtualDrones(show.n_drones, port, faults="lab", seed=1, homes_m=show.homes_m, initial_yaw_rad=yaw0):
        r = CliRunner().invoke(app, ["fly", str(SHOW), "--fleet", str(fleet_file), "--no-dashboard",
                                     "--countdown", "0", "--log", str(log)])
    assert r.exit_code == 0, r.output
    assert "Traceback" not in r.output
    data = read_log(log)
    assert data.n_ticks > 30 * 18 * 0.8  # the whole 18 s show at (almost) 40 Hz
    last_mode = data.mode[-1]
    assert np.all(np.isin(last_mode, [int(DroneMode.LANDED)])), last_mode
    airborne = data.est_pose[:, :, 2].max(axis=0)
    assert np.all(airborne > 1.0)  # every drone took off and flew the ring
    assert float(np.nanmin(data.nearest_m[data.t_s > 1.0])) >= show.stage.min_separation_m
