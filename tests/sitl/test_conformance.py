"""Conformance (issue 14 item 7): the virtual drones answer as the real ArduCopter firmware does.

One SITL instance and one virtual vehicle are booted once for the module, side by side. Every
scenario below is one script, played against both back-ends at the same time (one thread each)
through the same small driver (:class:`Probe`: raw pymavlink COMMAND_LONG / SET_* messages on the
vehicle's flight link, SERIAL1). The driver records what came back — each COMMAND_ACK's result or
"no answer", whether a burst of setpoints had an effect (the vehicle climbed) or none, the
HEARTBEAT's custom_mode and armed flag, the SYS_STATUS pre-arm bit, the landed states seen — and
the test asserts the two records are equal. SITL is the truth: where they differed, the virtual
drones were fixed (``showctl/virtual``).

Kept differences, not compared on purpose:

- timing: the virtual vehicle's estimator stages are set (``ATTITUDE_READY_S``,
  ``POSITION_READY_S``) while SITL's come when EKF3 gets there (pre-arm bit 20-30 s, GPS ~40 s);
  SITL's take-off spools up for 1-3 s, its landing from 1 m takes ~7 s. The scripts wait for
  conditions, never for times;
- the STATUSTEXT of an arming refusal before the attitude is ready: SITL says whichever check
  fails first ("Arm: Accels inconsistent", "Arm: EKF attitude is bad", "Arm: AHRS: EKF3 still
  initialising"), the virtual vehicle always the last. The position and mode texts are compared;
- the phase of the SYS_STATUS pre-arm bit: both run the checks behind it once a second
  (measured on SITL: still clear in GUIDED just after the EKF had a position, while an arming
  then passed), so right after a change it may read either way: the scripts wait for it;
- the first ~5 s after boot: SITL's RC mode switch is read once and may override a DO_SET_MODE
  that was ACKed (measured: LAND ACKed at 3.7 s, heartbeat still STABILIZE). The scripts start
  once the EKF reports an attitude;
- how high a climb goes: the airframes differ (the virtual one flies the ``sitl-copter``
  profile); "climbed" means at least ``CLIMB_M``.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402

from showctl.fleet.signing import provision, signing_timestamp, vehicle_key  # noqa: E402
from showctl.virtual import VirtualDrones  # noqa: E402
from showctl.virtual import ardupilot as ap  # noqa: E402
from tests.mavlink.conftest import free_udp_ports  # noqa: E402
from tests.sitl.conftest import sitl_binary  # noqa: E402

pytestmark = pytest.mark.sitl

SYSID = 1
HOME = (-35.363261, 149.165230, 584.0, 0.0)
SECRET = b"conformance-fleet-secret-32bytes"
KEY = vehicle_key(SECRET, SYSID)
WRONG_KEY = vehicle_key(b"another-fleet-secret-of-32-bytes", SYSID)
ATTITUDE_READY_S = 15.0
POSITION_READY_S = 25.0
"""The virtual vehicle's estimator stages (simulated time from its start), as SITL's in order:
attitude well after the first arming attempt (~8 s), the position well after the scenario's
steps between the two."""
CLIMB_M = 0.2
"""A burst of setpoints "climbed" when the vehicle rose at least this much (SITL: 0.57 m in 1.5 s
at thrust 0.8 in GUIDED_NOGPS, 0.15 m in 1 s at 0.8 m/s in GUIDED)."""
TELEMETRY_HZ = ((ap.MSG_HEARTBEAT, 5), (ap.MSG_LOCAL_POSITION_NED, 10), (ap.MSG_EXTENDED_SYS_STATE, 5),
                (ap.MSG_SYS_STATUS, 2), (ap.MSG_EKF_STATUS_REPORT, 5))
"""What the probes stream (SET_MESSAGE_INTERVAL, ACKed by both): heartbeats at 5 Hz, so a mode
change is seen within 0.2 s."""
MODES = {v: k for k, v in ap.MODE_NAMES.items()}
RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED"}
LANDED = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
Q_LEVEL = (1.0, 0.0, 0.0, 0.0)


class Link:
    """A raw pymavlink ground station on one link of the vehicle, with a receive thread keeping
    the vehicle's latest state. It verifies frames with ``KEY`` and keeps every frame
    (``_signed``: signed with ``KEY``); it sends a GCS heartbeat each second."""

    def __init__(self, connection: str, source_system: int = 245) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(connection, source_system=source_system, source_component=190,
                                               dialect="ardupilotmega")
        self.conn.mav.robust_parsing = True
        self.conn.setup_signing(KEY, sign_outgoing=False, allow_unsigned_callback=lambda mav, msg_id: True,
                                link_id=7)
        self.cond = threading.Condition()
        self.hb: tuple[float, int, bool] | None = None
        self.hb_frame: tuple[bool, bool, int] = (False, False, -1)
        """The last heartbeat's frame: (signed, signed with KEY, link id)."""
        self.acks: list[tuple[float, int, int]] = []
        self.texts: list[tuple[float, str]] = []
        self.z_up_m = math.nan
        self.landed: list[int] = []
        self.prearm: tuple[float, bool] | None = None
        self.ekf_flags = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"probe-{connection}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_hb = -math.inf
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb >= 1.0:
                last_hb = now
                try:
                    self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                except OSError:
                    pass
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.05)
            except Exception:  # noqa: BLE001 - pymavlink raises bare errors on garbage
                continue
            if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != SYSID or m.get_srcComponent() != 1:
                continue
            self._take(m, time.monotonic())

    def _take(self, m: Any, t: float) -> None:
        kind = m.get_type()
        with self.cond:
            if kind == "HEARTBEAT":
                self.hb = (t, int(m.custom_mode), bool(m.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED))
                buf = m.get_msgbuf()
                signed = bool(buf[2] & 1)
                self.hb_frame = (signed, bool(m._signed), int(buf[-13]) if signed else -1)
            elif kind == "COMMAND_ACK":
                self.acks.append((t, int(m.command), int(m.result)))
            elif kind == "STATUSTEXT":
                self.texts.append((t, str(m.text)))
            elif kind == "LOCAL_POSITION_NED":
                self.z_up_m = -float(m.z)
            elif kind == "EXTENDED_SYS_STATE":
                if not self.landed or self.landed[-1] != int(m.landed_state):
                    self.landed.append(int(m.landed_state))
            elif kind == "SYS_STATUS":
                self.prearm = (t, bool(m.onboard_control_sensors_health & ap.SENSOR_PREARM_CHECK))
            elif kind == "EKF_STATUS_REPORT":
                self.ekf_flags = int(m.flags)
            self.cond.notify_all()

    def wait(self, pred: Callable[[Link], Any], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while not pred(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.05))
            return True

    def encoder(self, key: bytes | None = None) -> Any:
        """A MAVLink encoder on this link: unsigned, or signing with ``key`` (another stream)."""
        enc = self.conn.mav.__class__(self.conn, srcSystem=self.conn.mav.srcSystem,
                                      srcComponent=self.conn.mav.srcComponent)
        if key is not None:
            enc.signing.secret_key = key
            enc.signing.sign_outgoing = True
            enc.signing.link_id = 9
            enc.signing.timestamp = signing_timestamp()
        return enc

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


class Probe:
    """The driver: plays a script on one back-end's flight link and records what came back."""

    def __init__(self, name: str, backend: Backend, link: Link | None = None,
                 record: list[tuple] | None = None) -> None:
        self.name = name
        self.backend = backend
        self.link = Link(backend.connection) if link is None else link
        self.record: list[tuple] = [] if record is None else record

    def sign(self, on: bool) -> None:
        """Sign what the link's own encoder sends (commands, the GCS heartbeat) with KEY."""
        self.link.conn.mav.signing.sign_outgoing = on

    def note(self, *row: Any) -> None:
        self.record.append(row)

    # --- primitives ------------------------------------------------------------------------------
    def _ack(self, command: int, params: tuple[float, ...], enc: Any = None, raw: bytes | None = None,
             timeout_s: float = 1.5) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        if raw is not None:
            self.link.conn.write(raw)
        else:
            enc = self.link.conn.mav if enc is None else enc
            enc.command_long_send(SYSID, 1, command, 0, *p)
        got: list[int] = []

        def acked(link: Link) -> bool:
            got.extend(r for t, c, r in link.acks if t >= t0 and c == command)
            return bool(got)
        self.link.wait(acked, timeout_s)
        return got[0] if got else None

    def command(self, label: str, command: int, *params: float, enc: Any = None, text: bool = False) -> int | None:
        """COMMAND_LONG → the ACK's result (or no answer); with ``text``, the "Arm: " text too."""
        t0 = time.monotonic()
        r = self._ack(command, params, enc)
        row: tuple = (label, "no answer" if r is None else RESULTS.get(r, r))
        if text:
            self.link.wait(lambda lk: any(t >= t0 and s.startswith("Arm: ") for t, s in lk.texts), 1.0)
            row += (next((s for t, s in self.link.texts if t >= t0 and s.startswith("Arm: ")), None),)
        self.note(*row)
        return r

    def mode(self, name: str | int, flag: float = 1.0) -> None:
        number = MODES[name] if isinstance(name, str) else int(name)
        self.command(f"DO_SET_MODE {name}" + ("" if flag else " without the custom-mode flag"),
                     ap.MAV_CMD_DO_SET_MODE, flag, float(number))
        self.heartbeat(f"after DO_SET_MODE {name}")

    def arm(self, label: str = "arm", text: bool = False) -> None:
        self.command(label, ap.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, text=text)

    def disarm(self, label: str = "disarm") -> None:
        self.command(label, ap.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)

    def takeoff(self, label: str, height_m: float = 1.0) -> None:
        self.command(label, ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m)

    def heartbeat(self, label: str) -> None:
        """The mode and armed flag of the next heartbeat (streamed at 5 Hz)."""
        t0 = time.monotonic() + 0.05
        ok = self.link.wait(lambda lk: lk.hb is not None and lk.hb[0] > t0, 3.0)
        hb = self.link.hb
        if not ok or hb is None:
            self.note(label, "no heartbeat")
            return
        self.note(label, ap.MODE_NAMES.get(hb[1], str(hb[1])), "armed" if hb[2] else "disarmed")

    def prearm(self, label: str) -> None:
        """The SYS_STATUS pre-arm bit of the next report (2 Hz)."""
        t0 = time.monotonic() + 0.05
        ok = self.link.wait(lambda lk: lk.prearm is not None and lk.prearm[0] > t0, 3.0)
        self.note(label, "pre-arm " + ("?" if not ok else "passes" if self.link.prearm[1] else "fails"))

    def until(self, label: str, pred: Callable[[Link], Any], timeout_s: float) -> None:
        self.note(label, "yes" if self.link.wait(pred, timeout_s) else "timed out")

    def burst(self, label: str, send: Callable[[], None], seconds: float = 1.5) -> None:
        """Send setpoints at 10 Hz for ``seconds``; did the vehicle climb (``CLIMB_M``)?"""
        z0 = self.link.z_up_m
        top = z0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            send()
            time.sleep(0.1)
            top = max(top, self.link.z_up_m)
        self.link.wait(lambda lk: False, 0.4)
        top = max(top, self.link.z_up_m)
        self.note(label, "climbed" if top - z0 >= CLIMB_M else "no effect")

    def velocity(self, vz_down_mps: float) -> Callable[[], None]:
        return lambda: self.link.conn.mav.set_position_target_local_ned_send(
            0, SYSID, 1, ap.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0, 0, 0, vz_down_mps, 0, 0, 0, 0, 0)

    def attitude(self, q: tuple[float, ...], thrust: float, type_mask: int = 7) -> Callable[[], None]:
        return lambda: self.link.conn.mav.set_attitude_target_send(0, SYSID, 1, type_mask, list(q), 0, 0, 0, thrust)

    def landed_states(self, label: str | None) -> None:
        """The landed states seen since the last call (None: start afresh, noting nothing)."""
        with self.link.cond:
            seen, self.link.landed = list(self.link.landed), self.link.landed[-1:]
        if label is not None:
            self.note(label, " → ".join(LANDED.get(s, str(s)) for s in seen))

    def close(self) -> None:
        self.link.close()


def has_position(link: Link) -> bool:
    return bool(link.ekf_flags & ap.EKF_POS_HORIZ_REL) and not link.ekf_flags & ap.EKF_CONST_POS_MODE


# --- the two back-ends ------------------------------------------------------------------------------
@dataclass
class Backend:
    """What the scripts need from a back-end beyond its flight link."""

    connection: str
    provision: Callable[[bytes | None], None]
    """Give the vehicle a key over SERIAL0, or (None) turn its signing off."""
    serial0: Callable[[], Any]
    """A context manager: the ground side of SERIAL0, free for the duration."""


def _sitl_backend(inst: Any) -> Backend:
    return Backend(inst.connection, inst.provision_signing, inst.setup_link)


def _virtual_backend(vd: VirtualDrones) -> Backend:
    setup = vd.setup_connections[0]

    def provision_or_clear(key: bytes | None) -> None:
        if key is not None:
            provision(setup, SYSID, key, timeout_s=10.0)
            return
        s0 = Link(setup, source_system=250)  # as the launcher does it: all-zero key and timestamp
        try:
            assert s0.wait(lambda lk: lk.hb is not None, 5.0), "no heartbeat on the setup link"
            s0.encoder().setup_signing_send(SYSID, 0, bytes(32), 0)
            time.sleep(0.2)
        finally:
            s0.close()

    @contextmanager
    def serial0() -> Iterator[str]:
        yield setup

    return Backend(vd.connections[0], provision_or_clear, serial0)


@pytest.fixture(scope="module")
def probes(tmp_path_factory):  # noqa: ANN201
    """ONE SITL instance and ONE virtual vehicle, booted together; a probe on each flight link,
    streaming ``TELEMETRY_HZ``. The scenarios run in the module's order on this one boot."""
    from showctl.sitl import SitlInstance

    binary = sitl_binary()
    inst = SitlInstance(binary, tmp_path_factory.mktemp("conformance") / "sitl", SYSID, HOME)
    vd = VirtualDrones(1, free_udp_ports(1), profile="sitl-copter", setup_port=free_udp_ports(1),
                       estimator_start_s=POSITION_READY_S, attitude_ready_s=ATTITUDE_READY_S)
    made: list[Probe] = []
    try:
        inst.start()
        vd.start()
        made = [Probe("sitl", _sitl_backend(inst)), Probe("virtual", _virtual_backend(vd))]
        for p in made:
            assert p.link.wait(lambda lk: lk.hb is not None, 30.0), f"{p.name}: no heartbeat"
            acks = [p._ack(ap.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz)) for msg_id, hz in TELEMETRY_HZ]
            assert acks == [ap.MAV_RESULT_ACCEPTED] * len(TELEMETRY_HZ), f"{p.name}: telemetry {acks}"
        yield {p.name: p for p in made}
    finally:
        for p in made:
            p.close()
        vd.stop()
        inst.stop()
        assert not inst.alive(), f"SITL pid {inst.pid} still running"


def play(probes: dict[str, Probe], script: Callable[[Probe], None]) -> dict[str, list[tuple]]:
    """Play ``script`` on both back-ends at once; their records (this scenario's rows)."""
    start = {n: len(p.record) for n, p in probes.items()}
    errors: dict[str, BaseException] = {}

    def run(p: Probe) -> None:
        try:
            script(p)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            errors[p.name] = exc

    threads = [threading.Thread(target=run, args=(p,), name=f"script-{p.name}") for p in probes.values()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(150.0)
    for name, exc in errors.items():
        raise AssertionError(f"{name}: the script failed: {exc!r}") from exc
    return {n: p.record[start[n]:] for n, p in probes.items()}


def assert_same(records: dict[str, list[tuple]]) -> None:
    sitl, virtual = records["sitl"], records["virtual"]
    rows = "\n".join(f"  {str(a):<70} | {b}" for a, b in zip(sitl, virtual))
    print(f"sitl | virtual\n{rows}")  # shown with -s or on failure
    assert virtual == sitl, f"the virtual drone differs from SITL (sitl | virtual):\n{rows}"


# --- the scenarios (in order: they share one boot) -------------------------------------------------
def test_arming_waits_for_the_estimator_attitude_then_position(probes: dict[str, Probe]) -> None:
    """First: it needs the estimator not ready yet (SITL: the pre-arm bit at 20-30 s)."""
    def script(p: Probe) -> None:
        assert p.link.wait(lambda lk: lk.ekf_flags & ap.EKF_ATTITUDE, 30.0), f"{p.name}: EKF without attitude"
        p.heartbeat("boot")
        p.prearm("before the estimator")
        p.arm("arm before the estimator")
        p.heartbeat("after the refused arm")
        p.until("the pre-arm bit set in STABILIZE", lambda lk: lk.prearm and lk.prearm[1], 90.0)
        p.note("position yet", has_position(p.link))
        p.arm("arm in STABILIZE, attitude only")
        p.heartbeat("armed")
        p.mode("GUIDED")  # armed, no position
        p.disarm()
        p.mode("GUIDED")  # disarmed: any mode
        p.prearm("in GUIDED without a position")
        p.arm("arm in GUIDED without a position", text=True)
        p.until("the estimator has a position", has_position, 90.0)
        # the bit comes from checks run once a second: sampled here it reads either way on SITL
        p.until("the pre-arm bit set in GUIDED", lambda lk: lk.prearm and lk.prearm[1], 5.0)
        p.arm("arm in GUIDED")
        p.heartbeat("armed")
        p.disarm()
        p.heartbeat("disarmed")

    assert_same(play(probes, script))


def test_modes_and_take_off_while_disarmed(probes: dict[str, Probe]) -> None:
    def script(p: Probe) -> None:
        p.heartbeat("disarmed")
        p.mode("GUIDED")
        p.mode("GUIDED_NOGPS")
        p.mode("LAND")
        p.mode(99)
        p.mode("GUIDED", flag=0.0)
        p.mode("STABILIZE")
        p.takeoff("NAV_TAKEOFF disarmed in STABILIZE")
        p.mode("GUIDED")
        p.takeoff("NAV_TAKEOFF disarmed in GUIDED")
        p.burst("velocity setpoints disarmed in GUIDED", p.velocity(-1.0))
        p.mode("STABILIZE")

    assert_same(play(probes, script))


def test_setpoints_outside_a_guided_mode_are_ignored(probes: dict[str, Probe]) -> None:
    def script(p: Probe) -> None:
        for mode in ("LOITER", "STABILIZE"):
            p.mode(mode)
            p.arm(f"arm in {mode}")

            def both() -> None:
                p.velocity(-1.0)()
                p.attitude(Q_LEVEL, 0.9)()
            p.burst(f"velocity and attitude setpoints in {mode}", both)
            p.heartbeat(f"in {mode}")
            p.disarm()

    assert_same(play(probes, script))


def test_guided_velocity_setpoints_wait_for_nav_takeoff_then_land_disarms(probes: dict[str, Probe]) -> None:
    def script(p: Probe) -> None:
        p.landed_states(None)
        p.mode("GUIDED")
        p.arm()
        p.burst("velocity setpoints while landed", p.velocity(-1.0))
        p.takeoff("NAV_TAKEOFF to 1 m")
        p.until("in the air at 0.8 m", lambda lk: lk.landed[-1:] == [ap.LANDED_IN_AIR] and lk.z_up_m > 0.8, 20.0)
        p.takeoff("NAV_TAKEOFF in the air")
        p.burst("velocity setpoints in the air", p.velocity(-1.0), seconds=2.0)
        p.disarm("disarm in the air")
        p.mode(99)
        p.mode("LAND")
        p.until("disarmed by the landing", lambda lk: lk.hb is not None and not lk.hb[2], 30.0)
        p.heartbeat("landed")
        p.landed_states("take-off to landing")
        p.arm("arm in LAND", text=True)

    assert_same(play(probes, script))


def test_guided_nogps_refuses_partial_body_rates_and_non_unit_quaternions(probes: dict[str, Probe]) -> None:
    def script(p: Probe) -> None:
        p.landed_states(None)
        p.mode("GUIDED_NOGPS")
        p.arm()
        p.burst("type_mask 3 (yaw rate only), thrust 0.8", p.attitude(Q_LEVEL, 0.8, type_mask=3))
        p.burst("quaternion of norm 1.01, thrust 0.8", p.attitude((1.01, 0.0, 0.0, 0.0), 0.8))
        p.burst("quaternion of norm 2, thrust 0.8", p.attitude((2.0, 0.0, 0.0, 0.0), 0.8))
        p.burst("type_mask 71 (thrust ignored), thrust 0.8", p.attitude(Q_LEVEL, 0.8, type_mask=71))
        p.takeoff("NAV_TAKEOFF in GUIDED_NOGPS")
        p.burst("after NAV_TAKEOFF, hover targets", p.attitude(Q_LEVEL, 0.5))
        p.burst("type_mask 7, thrust 0.8", p.attitude(Q_LEVEL, 0.8))
        p.heartbeat("flying")
        p.mode("LAND")
        p.until("disarmed by the landing", lambda lk: lk.hb is not None and not lk.hb[2], 30.0)
        p.heartbeat("landed")
        p.landed_states("take-off to landing")

    assert_same(play(probes, script))


def test_signing_unsigned_and_wrong_key_unanswered_on_the_flight_link_answered_on_serial0(
        probes: dict[str, Probe]) -> None:
    def script(p: Probe) -> None:
        lk = p.link
        req = (ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_AUTOPILOT_VERSION)
        try:
            p.backend.provision(KEY)
            p.note("provisioned on SERIAL0")
            t0 = time.monotonic()
            lk.wait(lambda k: k.hb is not None and k.hb[0] > t0 + 0.3, 3.0)
            p.note("flight heartbeat (signed, with the key, link id)", lk.hb_frame)
            p.command("unsigned REQUEST_MESSAGE", *req, enc=lk.encoder())
            p.command("wrong-key REQUEST_MESSAGE", *req, enc=lk.encoder(WRONG_KEY))
            p.sign(True)
            p.command("REQUEST_MESSAGE signed with the key", *req)
            enc = lk.conn.mav
            frame = enc.command_long_encode(SYSID, 1, req[0], 0, req[1], 0, 0, 0, 0, 0, 0).pack(enc)
            p.note("the same signed frame", RESULTS.get(p._ack(req[0], (), raw=frame), "no answer"))
            p.note("... replayed", RESULTS.get(p._ack(req[0], (), raw=frame), "no answer"))
            p.sign(False)
            p.command("unsigned DO_SET_MODE GUIDED", ap.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED, enc=lk.encoder())
            p.heartbeat("after the unsigned DO_SET_MODE")
            with p.backend.serial0() as setup:
                s0 = Link(setup, source_system=246)
                try:
                    assert s0.wait(lambda k: k.hb is not None, 5.0), f"{p.name}: no heartbeat on SERIAL0"
                    p.note("SERIAL0 heartbeat (signed, with the key, link id)", s0.hb_frame)
                    probe0 = Probe(p.name, p.backend, link=s0, record=p.record)
                    probe0.command("SERIAL0: unsigned REQUEST_MESSAGE", *req, enc=s0.encoder())
                    probe0.command("SERIAL0: wrong-key REQUEST_MESSAGE", *req, enc=s0.encoder(WRONG_KEY))
                    s0.encoder().setup_signing_send(SYSID, 0, bytes(32), signing_timestamp())
                    time.sleep(0.5)
                finally:
                    s0.close()
            p.command("all-zero key, timestamp > 0: unsigned REQUEST_MESSAGE", *req, enc=lk.encoder())
            p.command("... signed with the all-zero key", *req, enc=lk.encoder(bytes(32)))
        finally:
            p.backend.provision(None)
        p.note("signing off")
        t0 = time.monotonic()
        lk.wait(lambda k: k.hb is not None and k.hb[0] > t0 + 0.3, 3.0)
        p.note("flight heartbeat signed", lk.hb_frame[0])
        p.command("unsigned REQUEST_MESSAGE", *req, enc=lk.encoder())

    assert_same(play(probes, script))
