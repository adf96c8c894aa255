"""Real ArduCopter SITL vehicles for the ``sitl`` tests: booted once per module, in parallel, on
loopback, in temporary directories, stopped by their process ids.

The binary is ``$ARDUPILOT_SITL``, else ``../shared/sitl/arducopter``. Without it the tests skip
with the reason, except under ``SHOWCTL_REQUIRE_SITL=1`` (the README's full test command), where a
missing binary is a failure.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402

from showctl.choreo import load_show  # noqa: E402
from showctl.fleet.origin import ShowOrigin  # noqa: E402
from showctl.sitl import SitlFleet, find_sitl_binary  # noqa: E402
from tests.required import required

REPO = Path(__file__).resolve().parents[2]
INTRO = REPO / "shows" / "intro_5.yaml"
ORIGIN = ShowOrigin(latitude_deg=-35.363261, longitude_deg=149.165230, altitude_m=584.0, heading_deg=30.0)
"""The show frame: CMAC, +y 30° east of north (a frame that is not the vehicles' north-aligned one)."""
TEST_PARAMS = {"FS_GCS_ENABLE": 5.0, "BATT_FS_LOW_ACT": 1.0, "BATT_FS_CRT_ACT": 1.0}
"""A lost ground link lands in place (the firmware's default 0 leaves it off); battery failsafes land."""


def sitl_binary() -> Path:
    return required(find_sitl_binary(), "SHOWCTL_REQUIRE_SITL", "no ArduCopter SITL binary",
                    "set $ARDUPILOT_SITL or provide ../shared/sitl/arducopter")


@pytest.fixture(scope="module")
def sitl_five(tmp_path_factory):
    """Five ArduCopter instances at intro_5's homes in one show frame (module-scoped: their
    estimators need ~30-40 s from boot, so every test of the module shares them)."""
    binary = sitl_binary()
    show = load_show(INTRO)
    root = tmp_path_factory.mktemp("sitl")
    fleet = SitlFleet(ORIGIN, show.homes_m.tolist(), list(show.drone_names), binary=binary,
                      heading_deg=ORIGIN.heading_deg + 90.0, params=TEST_PARAMS, root=root)
    fleet.start()
    try:
        fleet.check_running(1.0)
        yield fleet
    finally:
        fleet.stop()
        for inst in fleet.instances:
            assert not inst.alive(), f"SITL {inst.workdir.name} (pid {inst.pid}) still running"


class VehicleWatch:
    """A second ground station on one vehicle's SERIAL2: reads its own state (mode, armed, landed
    state) and plays the pilot (a mode switch). Closed before the instance stops."""

    def __init__(self, connection: str, system_id: int) -> None:
        from pymavlink import mavutil

        self.sysid = system_id
        self.conn = mavutil.mavlink_connection(connection, source_system=254, source_component=191,
                                               dialect="ardupilotmega")
        self.mode = -1
        self.armed = None
        self.landed_state = -1
        self.z_up_m = float("nan")

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        last_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() - last_hb > 0.5:
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                last_hb = time.monotonic()
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != 1:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.mode = int(msg.custom_mode)
                self.armed = bool(msg.base_mode & 128)
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_state = int(msg.landed_state)
            elif kind == "LOCAL_POSITION_NED":
                self.z_up_m = -float(msg.z)

    def wait(self, pred, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pump(0.3)
            if pred(self):
                return True
        return False

    def set_mode(self, custom_mode: int) -> None:
        self.conn.mav.command_long_send(self.sysid, 1, 176, 0, 1, custom_mode, 0, 0, 0, 0, 0)

    def request_streams(self, timeout_s: float = 10.0) -> None:
        """Ask for the landed state and the position on this link (a UDP link answers only once
        the vehicle has sent on it, so the first heartbeat is waited for)."""
        assert self.wait(lambda w: w.armed is not None, timeout_s), "no heartbeat on the second link"
        for msg_id, hz in ((245, 5.0), (32, 5.0)):
            self.conn.mav.command_long_send(self.sysid, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()
