"""The virtual MAVLink drones refuse what ArduCopter 4.7 refuses and answer as it does.

Each test walks one refusal or one life-cycle step on the simulated clock (no wall-clock
assertions). Most drive the pure :class:`VirtualAutopilot` coupled to a :class:`SimFleet` (the
``Rig`` below: what ``VirtualDrones.serve_once`` does, without sockets); the last ones go over
loopback with an injected clock for the streams, requests, parameters and STATUSTEXT.
The facts copied are listed in ``showctl/virtual/ardupilot.py`` with their sources.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from showctl import frames
from showctl.fleet.sim import SimFleet
from showctl.platform.profile import load_profile
from showctl.virtual import ardupilot as ap
from showctl.virtual.ardupilot import Refusal
from showctl.virtual.autopilot import VirtualAutopilot

DT_S = 0.02
"""Simulated step of the rig (50 Hz, a ground station's command rate)."""
ARM = (1.0,)
DISARM = (0.0,)
G = 6  # MAV_TYPE_GCS


def quat(tilt_fwd: float = 0.0, tilt_left: float = 0.0, yaw_enu: float = 0.0) -> np.ndarray:
    """SET_ATTITUDE_TARGET quaternion (NED/FRD) of a tilt at an ENU yaw, written out here
    rather than taken from the ground station's codec."""
    return np.asarray(frames.quat_wxyz_from_euler(-tilt_left, -tilt_fwd, math.pi / 2 - yaw_enu))


class Rig:
    """One virtual autopilot flying one simulated airframe, stepped on the simulated clock."""

    def __init__(self, profile: str = "bebop2", estimator_start_s: float = 0.5,
                 attitude_ready_s: float | None = None, **params: float) -> None:
        prof = load_profile(profile)
        self.sim = SimFleet(np.zeros((1, 3)), prof, "ideal", physics_rate_hz=100.0)
        p = ap.params_for("4.7")
        p["WPNAV_SPEED_UP"] = prof.max_climb_speed_mps * 100.0
        p["WPNAV_SPEED_DN"] = prof.max_descent_speed_mps * 100.0
        p.update(params)
        self.ap = VirtualAutopilot(command_mode=prof.command_mode, params=p,
                                   estimator_start_s=estimator_start_s,
                                   attitude_ready_s=attitude_ready_s)
        self.t = 0.0
        self.last_cmd = np.zeros(4)
        self.history: list[tuple[float, int, bool, int, float]] = []
        self.step(0.0)

    @property
    def z(self) -> float:
        return float(self.sim.state.pose()[0, 2])

    @property
    def yaw(self) -> float:
        return float(self.sim.state.pose()[0, 3])

    @property
    def on_ground(self) -> bool:
        return bool(self.sim.state.on_ground[0])

    def step(self, dt_s: float = DT_S) -> None:
        self.t += dt_s
        st = self.sim.read_state(self.t)
        pose, vel = st.true_pose[0], st.true_velocity[0]
        self.last_cmd = self.ap.sim_command(self.t, float(pose[2]), vel[:3], float(pose[3]),
                                            bool(st.on_ground[0]), position_enu_m=pose[:3])
        if self.ap.phase == "stopped" and self.sim.state.motors_on[0]:
            self.sim.stop_responding(0, self.t, mode="motors_off", link_lost=False)
        self.sim.send(self.t, self.last_cmd[None, :])
        self.history.append((self.t, self.ap.custom_mode, self.ap.armed,
                             self.ap.landed_state(), self.z))

    def run(self, seconds: float, each: Callable[[Rig], None] | None = None,
            dt_s: float = DT_S) -> None:
        for _ in range(int(round(seconds / dt_s))):
            if each is not None:
                each(self)
            self.step(dt_s)

    def until(self, pred: Callable[[Rig], bool], limit_s: float,
              each: Callable[[Rig], None] | None = None, dt_s: float = DT_S) -> float:
        """Step until ``pred``; the simulated time it took (fails past ``limit_s``)."""
        t0 = self.t
        while not pred(self):
            assert self.t - t0 < limit_s, f"not within {limit_s} s of simulated time"
            if each is not None:
                each(self)
            self.step(dt_s)
        return self.t - t0

    def cmd(self, command: int, *params: float) -> int:
        return self.ap.command_long(self.t, command, params, self.on_ground)

    def mode(self, mode: int) -> int:
        return self.cmd(ap.MAV_CMD_DO_SET_MODE, 1.0, float(mode))

    def attitude(self, q: np.ndarray, thrust: float = 0.5, type_mask: int = 7,
                 yaw_rate: float = 0.0) -> bool:
        return self.ap.attitude_target(self.t, q, yaw_rate, thrust, type_mask, self.yaw)

    def velocity(self, v_ned: tuple[float, float, float], yaw_rate: float = 0.0,
                 type_mask: int = 1479, frame: int = ap.MAV_FRAME_LOCAL_NED) -> bool:
        return self.ap.velocity_target(self.t, frame, type_mask, *v_ned, yaw_rate)

    def ready(self) -> None:
        self.run(max(0.0, self.ap.estimator_start_s - self.t) + 0.05)

    def airborne_in_guided(self, height_m: float = 2.0) -> None:
        self.ready()
        assert self.mode(ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
        assert self.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED
        assert self.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m) == ap.MAV_RESULT_ACCEPTED
        self.until(lambda r: r.ap.landed_state() == ap.LANDED_IN_AIR, 15.0)

    def airborne_in_guided_nogps(self, height_m: float = 1.5) -> None:
        self.ready()
        assert self.mode(ap.GUIDED_NOGPS) == ap.MAV_RESULT_ACCEPTED
        assert self.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED
        q = quat(yaw_enu=self.yaw)
        self.until(lambda r: r.z >= height_m, 10.0, each=lambda r: r.attitude(q, thrust=0.8))


# --- boot, estimator, arming --------------------------------------------------------------------
def test_boots_in_stabilize_disarmed_and_on_the_ground() -> None:
    r = Rig()
    assert (r.ap.custom_mode, r.ap.armed, r.ap.landed_state()) == (ap.STABILIZE, False,
                                                                  ap.LANDED_ON_GROUND)
    assert r.ap.params["MAV_SYSID"] == 1 and "SYSID_THISMAV" not in r.ap.params


def test_arming_before_the_estimator_is_ready_fails_with_a_prearm_text() -> None:
    r = Rig(estimator_start_s=2.0)
    r.run(1.0)
    assert not r.ap.estimator_ready(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED
    assert r.ap.refused(Refusal.ESTIMATOR_NOT_READY) == 1
    assert any(text.startswith("Arm: ") for _, text in r.ap.statustexts)  # as SITL says it
    assert not r.ap.armed
    r.run(1.05)
    assert r.ap.estimator_ready(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED
    assert r.ap.armed


def test_a_positioning_dropout_fails_prearm_in_a_mode_that_needs_a_position() -> None:
    r = Rig()
    r.ready()
    r.ap.position_ok = False  # what the server sets while the feed is older than vision_timeout_s
    assert r.mode(ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    assert not r.ap.prearm_ok(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED
    assert r.ap.refused(Refusal.ESTIMATOR_NOT_READY) == 1
    assert r.mode(ap.STABILIZE) == ap.MAV_RESULT_ACCEPTED  # no position needed (as SITL)
    assert r.ap.prearm_ok(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED


def test_attitude_before_position_arms_only_where_no_position_is_needed() -> None:
    """SITL: the pre-arm bit is set in STABILIZE at 20-30 s, EKF3 uses GPS at ~40 s; between
    them STABILIZE and GUIDED_NOGPS arm, GUIDED and LOITER fail "Arm: Need Position Estimate",
    and an armed vehicle cannot enter GUIDED (measured)."""
    r = Rig(estimator_start_s=4.0, attitude_ready_s=2.0)
    r.run(1.0)
    assert not r.ap.prearm_ok(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED
    assert r.ap.statustexts[-1][1] == "Arm: AHRS: EKF3 still initialising"
    r.run(1.5)
    assert r.ap.prearm_ok(r.t) and not r.ap.prearm_ok(r.t, ap.GUIDED)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED
    assert r.mode(ap.GUIDED) == ap.MAV_RESULT_FAILED
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *DISARM) == ap.MAV_RESULT_ACCEPTED
    for mode in (ap.GUIDED, ap.LOITER):
        assert r.mode(mode) == ap.MAV_RESULT_ACCEPTED  # disarmed: any mode
        assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED
        assert r.ap.statustexts[-1][1] == "Arm: Need Position Estimate"
    assert r.mode(ap.GUIDED_NOGPS) == ap.MAV_RESULT_ACCEPTED
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *DISARM) == ap.MAV_RESULT_ACCEPTED
    r.run(1.6)
    assert r.mode(ap.GUIDED) == ap.MAV_RESULT_ACCEPTED and r.ap.prearm_ok(r.t)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED


def test_the_prearm_bit_is_the_last_of_the_checks_run_once_a_second() -> None:
    """AP_Arming::update runs at 1 Hz: on SITL the bit was still clear in GUIDED just after EKF3
    had a position, while the arming (checked at once) passed."""
    r = Rig(estimator_start_s=2.5, attitude_ready_s=0.5)
    assert r.mode(ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    bits = []
    r.run(4.0, each=lambda rig: bits.append((round(rig.t, 2), rig.ap.prearm_bit)))
    first = next(t for t, b in bits if b)
    assert 2.5 <= first < 3.5 + DT_S  # the first check at or after the estimator's start
    flips = [k for k in range(1, len(bits)) if bits[k][1] != bits[k - 1][1]]
    assert len(flips) == 1
    r2 = Rig(estimator_start_s=2.5, attitude_ready_s=0.5)
    r2.mode(ap.GUIDED)
    r2.until(lambda rig: rig.ap.prearm_ok(rig.t), 5.0)
    assert not r2.ap.prearm_bit  # the bit lags (checks at 0, 1, 2, 3 s) ...
    assert r2.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_ACCEPTED  # ... arming does not


def test_force_arm_skips_the_prearm_checks() -> None:
    r = Rig(estimator_start_s=5.0)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, ap.FORCE_ARM_MAGIC) == ap.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("mode", [ap.LAND, ap.RTL, ap.BRAKE])
def test_arming_in_a_mode_that_is_not_armable_fails(mode: int) -> None:
    r = Rig()
    r.ready()
    assert r.mode(mode) == ap.MAV_RESULT_ACCEPTED
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED
    assert r.ap.refused(Refusal.MODE_NOT_ARMABLE) == 1


# --- modes ------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", [ap.GUIDED, ap.GUIDED_NOGPS, ap.LAND, ap.LOITER, ap.STABILIZE,
                                  ap.RTL, ap.ALT_HOLD])
def test_do_set_mode_is_accepted_and_the_heartbeat_mode_follows(mode: int) -> None:
    r = Rig()
    r.ready()
    assert r.mode(mode) == ap.MAV_RESULT_ACCEPTED
    assert r.ap.custom_mode == mode


def test_modes_that_need_a_position_are_refused_armed_before_the_estimator_is_ready() -> None:
    r = Rig(estimator_start_s=5.0)
    assert r.mode(ap.GUIDED) == ap.MAV_RESULT_ACCEPTED  # disarmed: any mode (measured on SITL)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED  # but no arming
    r.mode(ap.STABILIZE)
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, ap.FORCE_ARM_MAGIC) == ap.MAV_RESULT_ACCEPTED
    for mode in (ap.GUIDED, ap.LOITER, ap.RTL):
        assert r.mode(mode) == ap.MAV_RESULT_FAILED
    assert r.ap.refused(Refusal.ESTIMATOR_NOT_READY) == 4
    assert r.mode(ap.GUIDED_NOGPS) == ap.MAV_RESULT_ACCEPTED  # no position needed
    assert r.mode(ap.LAND) == ap.MAV_RESULT_ACCEPTED


def test_set_mode_refusals() -> None:
    r = Rig()
    r.ready()
    assert r.mode(99) == ap.MAV_RESULT_FAILED
    assert r.cmd(ap.MAV_CMD_DO_SET_MODE, 0.0, float(ap.GUIDED)) == ap.MAV_RESULT_DENIED
    assert r.ap.refusal_counts == {Refusal.UNKNOWN_MODE: 1, Refusal.NO_CUSTOM_MODE_FLAG: 1}
    assert r.ap.custom_mode == ap.STABILIZE


# --- DISARM_DELAY, disarm -------------------------------------------------------------------------
def test_armed_on_the_ground_without_take_off_disarms_after_disarm_delay() -> None:
    r = Rig()
    r.ready()
    r.mode(ap.GUIDED)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    armed_at = r.t
    r.run(9.9)
    assert r.ap.armed
    took = r.until(lambda rr: not rr.ap.armed, 0.5)
    assert r.t - armed_at == pytest.approx(10.0, abs=DT_S + 1e-6)
    assert took < 0.5


def test_disarm_delay_zero_never_disarms() -> None:
    r = Rig(DISARM_DELAY=0.0)
    r.ready()
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    r.run(15.0)
    assert r.ap.armed


def test_disarm_in_the_air_fails_and_force_disarm_stops_the_motors() -> None:
    r = Rig()
    r.airborne_in_guided()
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *DISARM) == ap.MAV_RESULT_FAILED
    assert r.ap.refused(Refusal.DISARM_IN_AIR) == 1 and r.ap.armed
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, ap.FORCE_DISARM_MAGIC) == ap.MAV_RESULT_ACCEPTED
    assert r.ap.phase == "stopped" and not r.ap.armed
    r.until(lambda rr: rr.on_ground, 3.0)  # it falls
    assert r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM) == ap.MAV_RESULT_FAILED


# --- setpoints outside a guided mode ----------------------------------------------------------------
@pytest.mark.parametrize("mode", [ap.STABILIZE, ap.LOITER, ap.ALT_HOLD])
def test_setpoints_are_ignored_outside_guided(mode: int) -> None:
    r = Rig()
    r.ready()
    r.mode(mode)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    assert not r.attitude(quat(yaw_enu=r.yaw), thrust=0.9)
    assert not r.velocity((0.0, 0.0, -1.0))
    assert r.ap.refused(Refusal.NOT_GUIDED) == 2
    r.run(1.0)
    assert r.on_ground and r.z < 0.01


def test_loiter_holds_position_and_ignores_setpoints() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    x0 = r.sim.state.pose()[0, :3].copy()
    assert r.mode(ap.LOITER) == ap.MAV_RESULT_ACCEPTED
    r.run(3.0, each=lambda rr: rr.velocity((1.0, 0.0, 0.0)))
    assert np.linalg.norm(r.sim.state.pose()[0, :3] - x0) < 0.1
    assert r.ap.refused(Refusal.NOT_GUIDED) == round(3.0 / DT_S)


# --- SET_ATTITUDE_TARGET ------------------------------------------------------------------------------
def test_partial_body_rates_are_refused_and_the_vehicle_stops() -> None:
    r = Rig()
    r.airborne_in_guided_nogps()
    assert r.attitude(quat(0.1, 0.0, r.yaw), thrust=0.5, type_mask=7)
    r.step()
    assert r.last_cmd[0] == pytest.approx(0.1)
    assert not r.attitude(quat(0.1, 0.0, r.yaw), thrust=0.7, type_mask=3, yaw_rate=0.3)
    assert r.ap.refused(Refusal.PARTIAL_BODY_RATES) == 1
    r.step()
    np.testing.assert_allclose(r.last_cmd[:3], [0.0, 0.0, 0.0], atol=1e-9)  # level, zero climb


@pytest.mark.parametrize(("type_mask", "q_scale", "reason"), [
    (1, 1.0, Refusal.PARTIAL_BODY_RATES),
    (6, 1.0, Refusal.PARTIAL_BODY_RATES),
    (7 | 64, 1.0, Refusal.THRUST_IGNORED),
    (7, 1.01, Refusal.NON_UNIT_QUATERNION),
    (128 | 7, 1.0, Refusal.ATTITUDE_IGNORED),
])
def test_attitude_target_refusals(type_mask: int, q_scale: float, reason: Refusal) -> None:
    r = Rig()
    r.airborne_in_guided_nogps()
    assert r.attitude(quat(0.1, 0.05, r.yaw), thrust=0.6)
    assert not r.attitude(quat(0.1, 0.0, r.yaw) * q_scale, thrust=0.7, type_mask=type_mask)
    assert r.ap.refusal_counts == {reason: 1}
    assert r.ap.target_kind == "stop"


def test_all_three_body_rates_are_accepted() -> None:
    r = Rig()
    r.airborne_in_guided_nogps()
    assert r.attitude(quat(0.0, 0.0, r.yaw), thrust=0.5, type_mask=0, yaw_rate=-0.3)
    r.step()
    assert r.last_cmd[3] == pytest.approx(0.3)  # FRD body yaw rate −0.3 = ENU +0.3 at level


def test_type_mask_7_turns_the_vehicle_to_the_quaternions_yaw() -> None:
    r = Rig()
    r.airborne_in_guided_nogps()
    target = r.yaw + 1.0
    r.run(4.0, each=lambda rr: rr.attitude(quat(yaw_enu=target), thrust=0.5))
    assert float(frames.wrap_angle(r.yaw - target)) == pytest.approx(0.0, abs=0.03)


def test_thrust_is_a_climb_rate_scaled_by_the_wpnav_speeds() -> None:
    r = Rig()  # bebop2: WPNAV_SPEED_UP 100, WPNAV_SPEED_DN 80
    r.airborne_in_guided_nogps()
    for thrust, climb in ((0.5, 0.0), (1.0, 1.0), (0.75, 0.5), (0.0, -0.8), (0.25, -0.4)):
        assert r.attitude(quat(yaw_enu=r.yaw), thrust=thrust)
        r.step()
        assert r.last_cmd[2] == pytest.approx(climb)


def test_guided_nogps_takes_off_on_thrust_above_half_only() -> None:
    r = Rig()
    r.ready()
    r.mode(ap.GUIDED_NOGPS)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    q = quat(yaw_enu=r.yaw)
    r.run(2.0, each=lambda rr: rr.attitude(q, thrust=0.5))
    assert r.on_ground and r.ap.landed_state() == ap.LANDED_ON_GROUND
    r.run(2.0, each=lambda rr: rr.attitude(q, thrust=0.8))
    assert r.z > 0.5 and r.ap.landed_state() == ap.LANDED_IN_AIR


def test_guided_nogps_attitude_target_lapses_after_guid_timeout() -> None:
    r = Rig(GUID_TIMEOUT=1.0)
    r.airborne_in_guided_nogps()
    assert r.attitude(quat(0.1, 0.0, r.yaw), thrust=0.7)
    sent = r.t
    r.step()
    assert r.last_cmd[0] == pytest.approx(0.1)
    r.until(lambda rr: rr.last_cmd[0] == 0.0, 2.0)
    assert r.t - sent == pytest.approx(1.0, abs=DT_S + 1e-6)
    assert r.last_cmd[2] == 0.0  # level, zero climb, coasting


# --- GUIDED: take-off, velocity ----------------------------------------------------------------------
def test_guided_velocity_is_not_acted_on_while_landed() -> None:
    r = Rig("generic_velocity")
    r.ready()
    r.mode(ap.GUIDED)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    r.run(2.0, each=lambda rr: rr.velocity((0.0, 0.0, -1.0)))
    assert r.on_ground and r.ap.armed
    assert r.ap.refused(Refusal.LANDED) == round(2.0 / DT_S)


def test_nav_takeoff_in_guided_climbs_reporting_takeoff_then_in_air() -> None:
    r = Rig("generic_velocity")
    r.ready()
    r.mode(ap.GUIDED)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    assert r.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == ap.MAV_RESULT_ACCEPTED
    spool = r.until(lambda rr: rr.ap.landed_state() == ap.LANDED_TAKEOFF, 5.0)
    assert spool == pytest.approx(3.0, abs=DT_S + 1e-6)  # SITL: ON_GROUND for 3.1 s, spooling up
    assert r.z < 0.01
    took = r.until(lambda rr: rr.ap.landed_state() == ap.LANDED_IN_AIR, 10.0)
    assert 1.0 < took < 5.0  # SITL: 3.6 s to 3 m
    assert r.z == pytest.approx(2.0, abs=0.15)
    states = [h[3] for h in r.history]
    assert states.index(ap.LANDED_TAKEOFF) < states.index(ap.LANDED_IN_AIR)
    r.run(1.0, each=lambda rr: rr.velocity((1.0, 0.0, 0.0)))  # now velocity setpoints fly
    assert r.sim.state.pose()[0, 1] > 0.3  # NED north = ENU y


def test_nav_takeoff_refusals() -> None:
    r = Rig()
    r.ready()
    r.mode(ap.GUIDED)
    assert r.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == ap.MAV_RESULT_FAILED
    r.mode(ap.STABILIZE)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    assert r.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == ap.MAV_RESULT_FAILED
    r.mode(ap.GUIDED)
    assert r.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan) == ap.MAV_RESULT_FAILED
    assert r.ap.refusal_counts == {Refusal.DISARMED: 1, Refusal.TAKEOFF_NOT_GUIDED: 1,
                                   Refusal.TAKEOFF_BAD_ALTITUDE: 1}
    r2 = Rig()
    r2.airborne_in_guided()
    assert r2.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == ap.MAV_RESULT_FAILED
    assert r2.ap.refused(Refusal.TAKEOFF_IN_AIR) == 1


def test_nav_takeoff_in_guided_nogps_is_accepted_but_not_flown() -> None:
    r = Rig()
    r.ready()
    r.mode(ap.GUIDED_NOGPS)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    assert r.cmd(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == ap.MAV_RESULT_ACCEPTED  # SITL
    r.run(3.0)
    assert r.on_ground and r.ap.landed_state() == ap.LANDED_ON_GROUND


def test_velocity_setpoint_refusals() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    assert not r.velocity((1.0, 0.0, 0.0), type_mask=0b1111_1111_1000)  # a position target
    assert not r.velocity((1.0, 0.0, 0.0), type_mask=0b1111_1111_1111)  # nothing used
    assert not r.velocity((1.0, 0.0, 0.0), frame=6)  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: stops
    assert r.ap.target_kind == "stop"
    assert not r.velocity((math.nan, 0.0, 0.0))
    r.mode(ap.GUIDED_NOGPS)
    assert not r.velocity((1.0, 0.0, 0.0))
    assert r.ap.refusal_counts == {Refusal.POSITION_TARGET: 1, Refusal.NO_VELOCITY: 1,
                                   Refusal.BAD_FRAME: 1, Refusal.NOT_FINITE: 1,
                                   Refusal.VELOCITY_IN_GUIDED_NOGPS: 1}
    assert r.ap.rejected_setpoints == 5


def test_guided_velocity_stops_after_guid_timeout() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    assert r.velocity((1.0, 0.5, 0.0))
    sent = r.t
    r.step()
    np.testing.assert_allclose(r.last_cmd[:3], [0.5, 1.0, 0.0], atol=1e-9)
    r.until(lambda rr: abs(rr.last_cmd[0]) < 1e-9 and abs(rr.last_cmd[1]) < 1e-9, 4.0)
    assert r.t - sent == pytest.approx(3.0, abs=DT_S + 1e-6)


def test_velocity_setpoints_fly_an_attitude_airframe_too() -> None:
    r = Rig("bebop2")
    r.airborne_in_guided()
    r.run(3.0, each=lambda rr: rr.velocity((0.0, 0.5, 0.0)))  # 0.5 m/s east
    v = r.sim.state.velocity4()[0]
    assert v[0] == pytest.approx(0.5, abs=0.1) and abs(v[1]) < 0.1


# --- LAND, RTL ----------------------------------------------------------------------------------------
def test_land_descends_touches_down_and_disarms_by_itself() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided(3.0)
    x0 = r.sim.state.pose()[0, :2].copy()
    assert r.mode(ap.LAND) == ap.MAV_RESULT_ACCEPTED
    r.step()
    assert r.ap.landed_state() == ap.LANDED_LANDING
    r.until(lambda rr: rr.on_ground, 10.0)
    touchdown = r.t
    assert r.ap.armed and r.ap.landed_state() == ap.LANDED_LANDING
    r.until(lambda rr: rr.ap.landed_state() == ap.LANDED_ON_GROUND, 3.0)
    assert r.t - touchdown == pytest.approx(1.5, abs=DT_S + 1e-6)  # SITL: 1.5 s
    assert r.ap.armed
    r.until(lambda rr: not rr.ap.armed, 3.0)
    assert r.t - touchdown == pytest.approx(2.0, abs=DT_S + 1e-6)  # SITL: 2.1 s
    assert np.linalg.norm(r.sim.state.pose()[0, :2] - x0) < 0.1  # in place
    states = [h[3] for h in r.history]
    assert states[-1] == ap.LANDED_ON_GROUND


def test_nav_land_switches_to_land_mode() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    assert r.cmd(ap.MAV_CMD_NAV_LAND) == ap.MAV_RESULT_ACCEPTED
    assert r.ap.custom_mode == ap.LAND


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_rtl_climbs_returns_home_lands_and_disarms() -> None:
    r = Rig("generic_velocity", RTL_ALT=400.0)
    r.airborne_in_guided(2.0)
    r.run(3.0, each=lambda rr: rr.velocity((0.0, 1.0, 0.0)))  # 3 m east of home
    assert r.sim.state.pose()[0, 0] > 2.0
    assert r.mode(ap.RTL) == ap.MAV_RESULT_ACCEPTED
    top = [0.0]

    def track(rr: Rig) -> None:
        top[0] = max(top[0], rr.z)

    r.until(lambda rr: not rr.ap.armed, 30.0, each=track)
    assert top[0] == pytest.approx(4.0, abs=0.2)  # RTL_ALT 400 cm
    assert np.linalg.norm(r.sim.state.pose()[0, :2]) < 0.3  # home
    assert r.on_ground and r.ap.custom_mode == ap.RTL


# --- GCS failsafe -----------------------------------------------------------------------------------
def _lose_gcs(r: Rig, **params: float) -> None:
    r.ap.params.update(params)
    r.ap.gcs_heartbeat(r.t, 255)


@pytest.mark.parametrize(("enable", "mode"), [(1, ap.RTL), (3, ap.SMART_RTL), (4, ap.SMART_RTL),
                                              (5, ap.LAND), (6, ap.RTL), (7, ap.BRAKE)])
@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_gcs_failsafe_action_shows_in_the_mode(enable: int, mode: int) -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    _lose_gcs(r, FS_GCS_ENABLE=float(enable))
    lost_at = r.t
    r.until(lambda rr: rr.ap.custom_mode != ap.GUIDED, 6.0)
    assert r.t - lost_at == pytest.approx(5.0, abs=DT_S + 1e-6)  # FS_GCS_TIMEOUT
    assert r.ap.custom_mode == mode and r.ap.gcs_failsafe
    assert any(text == "GCS Failsafe" for _, text in r.ap.statustexts)


def test_gcs_failsafe_land_pauses_then_lands_in_place_and_disarms() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    x0 = r.sim.state.pose()[0, :2].copy()
    _lose_gcs(r, FS_GCS_ENABLE=5.0)
    r.until(lambda rr: rr.ap.custom_mode == ap.LAND, 6.0)
    z0 = r.z
    r.run(3.5)
    assert r.z == pytest.approx(z0, abs=0.05)  # the 4 s pause of a failsafe landing
    r.until(lambda rr: not rr.ap.armed, 15.0)
    assert r.on_ground and np.linalg.norm(r.sim.state.pose()[0, :2] - x0) < 0.1


def test_gcs_failsafe_needs_a_heartbeat_from_mav_gcs_sysid_first() -> None:
    r = Rig("generic_velocity", FS_GCS_ENABLE=5.0)
    r.airborne_in_guided()
    r.run(6.0)  # no ground station ever seen
    assert r.ap.custom_mode == ap.GUIDED
    r.ap.gcs_heartbeat(r.t, 42)  # another system's heartbeat does not count
    r.run(6.0)
    assert r.ap.custom_mode == ap.GUIDED and not r.ap.gcs_failsafe


def test_gcs_failsafe_disabled_by_default() -> None:
    r = Rig("generic_velocity")
    assert r.ap.params["FS_GCS_ENABLE"] == 0
    r.airborne_in_guided()
    r.ap.gcs_heartbeat(r.t, 255)
    r.run(6.0)
    assert r.ap.custom_mode == ap.GUIDED and r.ap.armed


@pytest.mark.slow  # (quick command's budget: the full command runs it)
def test_gcs_failsafe_does_nothing_in_loiter_with_the_default_fs_options() -> None:
    r = Rig("generic_velocity")
    r.airborne_in_guided()
    r.mode(ap.LOITER)
    _lose_gcs(r, FS_GCS_ENABLE=5.0)
    r.run(6.0)
    assert r.ap.gcs_failsafe and r.ap.custom_mode == ap.LOITER  # FS_OPTIONS 16: pilot-controlled
    r2 = Rig("generic_velocity")
    r2.airborne_in_guided()
    r2.mode(ap.LOITER)
    _lose_gcs(r2, FS_GCS_ENABLE=5.0, FS_OPTIONS=0.0)
    r2.run(6.0)
    assert r2.ap.custom_mode == ap.LAND


def test_gcs_failsafe_on_the_ground_disarms() -> None:
    r = Rig()
    r.ready()
    r.mode(ap.GUIDED)
    r.cmd(ap.MAV_CMD_COMPONENT_ARM_DISARM, *ARM)
    _lose_gcs(r, FS_GCS_ENABLE=1.0)
    r.run(5.1)
    assert not r.ap.armed and r.ap.custom_mode == ap.GUIDED


def test_firmware_46_names() -> None:
    p = ap.params_for("4.6")
    assert "SYSID_THISMAV" in p and "MAV_SYSID" not in p and "SR1_POSITION" in p
    a = VirtualAutopilot("attitude", params=p, firmware="4.6", estimator_start_s=0.0)
    a.params["SYSID_MYGCS"] = 200.0
    a.gcs_heartbeat(1.0, 200)
    assert a.last_gcs_heartbeat_s == 1.0


# --- over loopback: streams, requests, parameters, STATUSTEXT ---------------------------------------
class Wire:
    """One VirtualDrones server on an injected clock and a raw ground-station link to it."""

    def __init__(self, count: int = 1, **kw: object) -> None:
        from showctl.fleet.mavlink import open_connection
        from showctl.virtual import VirtualDrones
        from tests.mavlink.conftest import free_udp_ports

        self.now = [100.0]
        port = free_udp_ports(count)
        kw.setdefault("estimator_start_s", 1.0)
        self.vd = VirtualDrones(count, port, clock=lambda: self.now[0], **kw)
        self.gcs = [open_connection(f"udpout:127.0.0.1:{port + i}", 255, 190) for i in range(count)]
        self.heard: list[list] = [[] for _ in range(count)]
        for g in self.gcs:
            g.mav.heartbeat_send(G, 8, 0, 0, 4)  # udpout: the first packet tells the server where we are
        self.pump(0.0)

    def close(self) -> None:
        for g in self.gcs:
            g.close()
        self.vd.stop()

    def drain(self) -> None:
        for i, g in enumerate(self.gcs):
            while (msg := g.recv_match(blocking=False)) is not None:
                if msg.get_type() != "BAD_DATA":
                    self.heard[i].append((self.vd.t_s, msg))

    def pump(self, seconds: float, dt_s: float = 0.02) -> None:
        """Advance the simulated clock by ``seconds`` in steps, serving and listening."""
        for _ in range(max(1, int(round(seconds / dt_s)))):
            if seconds > 0:
                self.now[0] += dt_s
            self.vd.serve_once()
            self.drain()

    def wait(self, pred: Callable[[], bool], timeout_s: float = 2.0) -> bool:
        """Serve without moving the simulated clock until ``pred`` (sockets are real)."""
        from tests.mavlink.conftest import wait_for

        def step() -> bool:
            self.vd.serve_once()
            self.drain()
            return bool(pred())

        return wait_for(step, timeout_s)

    def kinds(self, drone: int = 0, since_s: float = -math.inf) -> list[str]:
        return [m.get_type() for t, m in self.heard[drone] if t >= since_s]

    def last(self, kind: str, drone: int = 0):  # noqa: ANN201 - a pymavlink message
        found = [m for _, m in self.heard[drone] if m.get_type() == kind]
        return found[-1] if found else None

    def command(self, command: int, *params: float, drone: int = 0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        before = len([1 for _, m in self.heard[drone] if m.get_type() == "COMMAND_ACK"])
        self.gcs[drone].mav.command_long_send(self.vd.vehicles[drone].system_id, 1, command, 0, *p)
        assert self.wait(lambda: len([1 for _, m in self.heard[drone]
                                      if m.get_type() == "COMMAND_ACK"]) > before)
        ack = self.last("COMMAND_ACK", drone)
        assert ack.command == command
        return int(ack.result)


@pytest.fixture
def wire():  # noqa: ANN201
    w = Wire()
    yield w
    w.close()


def test_only_heartbeats_until_a_message_interval_is_set(wire: Wire) -> None:
    wire.pump(2.0)
    assert set(wire.kinds()) == {"HEARTBEAT"}
    hb = wire.last("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode, hb.system_status) == (
        ap.MAV_TYPE_QUADROTOR, ap.MAV_AUTOPILOT_ARDUPILOTMEGA, ap.STABILIZE, ap.MAV_STATE_STANDBY)
    assert hb.base_mode & ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED
    assert wire.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, ap.MSG_LOCAL_POSITION_NED, 20_000) \
        == ap.MAV_RESULT_ACCEPTED
    t0 = wire.vd.t_s
    wire.pump(1.0)
    n = wire.kinds(since_s=t0 + 1e-6).count("LOCAL_POSITION_NED")
    assert 48 <= n <= 51  # 50 Hz on the simulated clock
    assert wire.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, ap.MSG_LOCAL_POSITION_NED, -1) \
        == ap.MAV_RESULT_ACCEPTED
    t1 = wire.vd.t_s
    wire.pump(0.5)
    assert "LOCAL_POSITION_NED" not in wire.kinds(since_s=t1 + 0.05)


def test_unknown_message_ids_are_denied(wire: Wire) -> None:
    assert wire.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000) == ap.MAV_RESULT_DENIED
    assert wire.command(ap.MAV_CMD_REQUEST_MESSAGE, 9999) == ap.MAV_RESULT_FAILED  # measured
    assert wire.vd.refusal_counts()[0] == {Refusal.UNKNOWN_MESSAGE_ID: 2}


def test_request_message_sends_autopilot_version_and_origin_once(wire: Wire) -> None:
    assert wire.command(ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_AUTOPILOT_VERSION) == ap.MAV_RESULT_ACCEPTED
    assert wire.wait(lambda: wire.last("AUTOPILOT_VERSION") is not None)
    v = wire.last("AUTOPILOT_VERSION")
    assert v.flight_sw_version == 0x04070000
    need = (ap.CAP_MAVLINK2 | ap.CAP_SET_ATTITUDE_TARGET | ap.CAP_SET_POSITION_TARGET_LOCAL_NED
            | ap.CAP_COMMAND_INT)
    assert v.capabilities & need == need
    # no origin before the estimator has one: ACKed, nothing sent (as ArduPilot)
    assert wire.command(ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_GPS_GLOBAL_ORIGIN) == ap.MAV_RESULT_ACCEPTED
    wire.pump(0.1)
    assert wire.last("GPS_GLOBAL_ORIGIN") is None
    wire.pump(1.0)
    assert wire.command(ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_GPS_GLOBAL_ORIGIN) == ap.MAV_RESULT_ACCEPTED
    assert wire.wait(lambda: wire.last("GPS_GLOBAL_ORIGIN") is not None)
    o = wire.last("GPS_GLOBAL_ORIGIN")
    lat, lon, alt = wire.vd.origin_lla_of(0)
    assert (o.latitude, o.longitude, o.altitude) == (round(lat * 1e7), round(lon * 1e7),
                                                     round(alt * 1000))
    assert wire.kinds().count("AUTOPILOT_VERSION") == 1


def test_estimator_flags_and_prearm_bit_before_and_after_start(wire: Wire) -> None:
    for msg_id in (ap.MSG_EKF_STATUS_REPORT, ap.MSG_SYS_STATUS):
        assert wire.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) == ap.MAV_RESULT_ACCEPTED
    wire.pump(0.3)
    assert wire.last("EKF_STATUS_REPORT").flags & ap.EKF_CONST_POS_MODE
    assert not wire.last("SYS_STATUS").onboard_control_sensors_health & ap.SENSOR_PREARM_CHECK
    assert wire.command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ap.MAV_RESULT_FAILED
    assert wire.wait(lambda: wire.last("STATUSTEXT") is not None)
    assert wire.last("STATUSTEXT").text.startswith("Arm: ")
    wire.pump(1.0)
    assert wire.last("EKF_STATUS_REPORT").flags == ap.EKF_FLAGS_HEALTHY == 0b1100111111
    assert wire.last("SYS_STATUS").onboard_control_sensors_health & ap.SENSOR_PREARM_CHECK
    assert wire.command(ap.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    assert wire.command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ap.MAV_RESULT_ACCEPTED
    wire.pump(1.1)
    hb = wire.last("HEARTBEAT")
    assert hb.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == ap.GUIDED
    assert hb.system_status == ap.MAV_STATE_STANDBY  # armed but landed: still STANDBY (as ArduCopter)


def test_parameters_use_the_47_names(wire: Wire) -> None:
    g = wire.gcs[0]
    for name in (b"MAV_SYSID", b"SYSID_THISMAV", b"WPNAV_SPEED_UP", b"FS_OPTIONS", b"NO_SUCH_PARAM"):
        g.mav.param_request_read_send(1, 1, name, -1)
    assert wire.wait(lambda: len([1 for _, m in wire.heard[0] if m.get_type() == "PARAM_VALUE"]) >= 3)
    wire.pump(0.2)
    got = {m.param_id: m.param_value for _, m in wire.heard[0] if m.get_type() == "PARAM_VALUE"}
    assert got == {"MAV_SYSID": 1.0, "WPNAV_SPEED_UP": 100.0, "FS_OPTIONS": 16.0}  # bebop2 speed


def test_firmware_46_answers_the_old_names() -> None:
    w = Wire(firmware="4.6")
    try:
        w.gcs[0].mav.param_request_read_send(1, 1, b"SYSID_THISMAV", -1)
        assert w.wait(lambda: w.last("PARAM_VALUE") is not None)
        assert w.last("PARAM_VALUE").param_id == "SYSID_THISMAV"
        assert w.command(ap.MAV_CMD_REQUEST_MESSAGE, ap.MSG_AUTOPILOT_VERSION) == ap.MAV_RESULT_ACCEPTED
        assert w.wait(lambda: w.last("AUTOPILOT_VERSION") is not None)
        assert w.last("AUTOPILOT_VERSION").flight_sw_version >> 16 == 0x0406
    finally:
        w.close()


def test_per_vehicle_ekf_origins_each_start_at_zero() -> None:
    w = Wire(count=2, ekf_origin="per_vehicle", estimator_start_s=0.0)
    try:
        for i in range(2):
            assert w.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, ap.MSG_LOCAL_POSITION_NED, 100_000,
                             drone=i) == ap.MAV_RESULT_ACCEPTED
        w.pump(0.3)
        lpn = [w.last("LOCAL_POSITION_NED", i) for i in range(2)]
        assert abs(lpn[0].y) < 1e-6 and abs(lpn[1].y) < 1e-6  # both at their own origin
        o0, o1 = w.vd.origin_lla_of(0), w.vd.origin_lla_of(1)
        import pymap3d

        e, n, _ = pymap3d.geodetic2enu(o1[0], o1[1], o1[2], o0[0], o0[1], o0[2])
        assert (e, n) == (pytest.approx(1.5, abs=1e-3), pytest.approx(0.0, abs=1e-3))
    finally:
        w.close()


def test_life_cycle_over_the_wire_guided_takeoff_land_disarm() -> None:
    """The sequence a conformance scenario expects from ArduCopter: ACKs, modes, landed states,
    armed flags, on the simulated clock."""
    w = Wire(profile="generic_velocity", estimator_start_s=0.5)
    try:
        for msg_id in (ap.MSG_EXTENDED_SYS_STATE, ap.MSG_LOCAL_POSITION_NED):
            assert w.command(ap.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000) == ap.MAV_RESULT_ACCEPTED
        acks = [w.command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1)]  # too early
        w.pump(0.6)
        acks += [w.command(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0),  # disarmed
                 w.command(ap.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED),
                 w.command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                 w.command(ap.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)]
        assert acks == [ap.MAV_RESULT_FAILED, ap.MAV_RESULT_FAILED, ap.MAV_RESULT_ACCEPTED,
                        ap.MAV_RESULT_ACCEPTED, ap.MAV_RESULT_ACCEPTED]
        w.pump(8.0)
        assert w.last("EXTENDED_SYS_STATE").landed_state == ap.LANDED_IN_AIR
        assert -w.last("LOCAL_POSITION_NED").z == pytest.approx(2.0, abs=0.15)
        assert w.command(ap.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ap.MAV_RESULT_FAILED  # in the air
        assert w.command(ap.MAV_CMD_DO_SET_MODE, 1, ap.LAND) == ap.MAV_RESULT_ACCEPTED
        w.pump(8.0)
        states = [m.landed_state for _, m in w.heard[0] if m.get_type() == "EXTENDED_SYS_STATE"]
        seen = [s for k, s in enumerate(states) if k == 0 or states[k - 1] != s]
        assert seen == [ap.LANDED_ON_GROUND, ap.LANDED_TAKEOFF, ap.LANDED_IN_AIR,
                        ap.LANDED_LANDING, ap.LANDED_ON_GROUND]
        hbs = [(m.custom_mode, bool(m.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED))
               for _, m in w.heard[0] if m.get_type() == "HEARTBEAT"]
        changes = [h for k, h in enumerate(hbs) if k == 0 or hbs[k - 1] != h]
        assert changes == [(ap.STABILIZE, False), (ap.GUIDED, True), (ap.LAND, True),
                           (ap.LAND, False)]
        assert w.vd.refusal_counts()[0] == {Refusal.ESTIMATOR_NOT_READY: 1, Refusal.DISARMED: 1,
                                            Refusal.DISARM_IN_AIR: 1}
    finally:
        w.close()


def test_serving_a_time_a_few_nanoseconds_before_a_physics_step_does_not_stop_the_server(wire: Wire) -> None:
    """SimFleet rounds such a time up to the step and then refused the send at it: the server's
    thread died (seen in the SITL conformance run at 49.27 s)."""
    wire.now[0] += 0.27 - 3e-9  # 0.6 µ-steps before the 54th 200 Hz step
    wire.vd.serve_once()
    wire.now[0] += 0.01
    wire.vd.serve_once()
    assert wire.vd.t_s == pytest.approx(0.28)
