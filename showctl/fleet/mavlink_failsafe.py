"""The link-loss failsafe of a MAVLink vehicle, judged for a swarm: hover or land in place, never RTL.

On a lost ground link the autopilot's own failsafe acts. In a swarm a return-to-launch (or a
SmartRTL retracing its path) flies through the other drones, so the preflight accepts only actions
that stay in place: land, or brake/hold then land.

ArduCopter (``ArduCopter/defines.h``, ``events.cpp``; FS_GCS_ENABLE and FS_THR_ENABLE share the
values): 0 disabled, 1 always RTL, 2 continue mission in AUTO else RTL, 3 SmartRTL or RTL,
4 SmartRTL or land, 5 always land, 6 auto DO_LAND_START or RTL, 7 brake or land.
PX4: NAV_DLL_ACT (data-link loss) 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 lockdown.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

FailsafeAction = Literal["land", "hover", "rtl", "disabled", "terminate", "unknown"]

ARDUPILOT_FAILSAFE_PARAMS = ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_THR_ENABLE", "FS_OPTIONS")
"""ArduCopter parameters the preflight reads."""

PX4_FAILSAFE_PARAMS = ("NAV_DLL_ACT", "COM_DL_LOSS_T")
"""PX4 parameters the preflight reads when the ArduPilot ones are absent."""

_ARDU_ACTIONS: dict[int, FailsafeAction] = {
    0: "disabled", 1: "rtl", 2: "rtl", 3: "rtl", 4: "rtl", 5: "land", 6: "rtl", 7: "hover",
}
_PX4_ACTIONS: dict[int, FailsafeAction] = {
    0: "disabled", 1: "hover", 2: "rtl", 3: "land", 5: "terminate", 6: "terminate",
}


@dataclass(frozen=True)
class FailsafeReport:
    """What a vehicle will do when it loses the ground link.

    Attributes:
        drone: drone name.
        action: ``land`` / ``hover`` (brake or hold, then land) are safe in a swarm; ``rtl``,
            ``disabled`` (keeps its last setpoint, coasts), ``terminate`` and ``unknown`` are not.
        ok: True only for ``land`` and ``hover``.
        timeout_s: the vehicle's link-loss timeout, s (NaN when not reported).
        params: the parameter values read (name → value; missing ones absent).
        detail: one sentence for the crew.
    """

    drone: str
    action: FailsafeAction
    ok: bool
    timeout_s: float
    params: dict[str, float] = field(default_factory=dict)
    detail: str = ""


def classify_failsafe(drone: str, params: dict[str, float]) -> FailsafeReport:
    """Judge the link-loss failsafe from the parameters read off a vehicle (pure).

    ArduCopter's FS_GCS_ENABLE decides when present; otherwise PX4's NAV_DLL_ACT; otherwise the
    action is ``unknown`` (not ok).
    """
    nan = float("nan")
    if "FS_GCS_ENABLE" in params:
        value = int(round(params["FS_GCS_ENABLE"]))
        action = _ARDU_ACTIONS.get(value, "unknown")
        timeout = float(params.get("FS_GCS_TIMEOUT", nan))
        text = f"FS_GCS_ENABLE = {value}"
        fix = "set FS_GCS_ENABLE = 5 (always land) or 7 (brake or land)"
    elif "NAV_DLL_ACT" in params:
        value = int(round(params["NAV_DLL_ACT"]))
        action = _PX4_ACTIONS.get(value, "unknown")
        timeout = float(params.get("COM_DL_LOSS_T", nan))
        text = f"NAV_DLL_ACT = {value}"
        fix = "set NAV_DLL_ACT = 1 (hold) or 3 (land)"
    else:
        return FailsafeReport(drone, "unknown", False, nan, dict(params),
                              f"{drone}: no link-loss failsafe parameter answered "
                              "(FS_GCS_ENABLE / NAV_DLL_ACT)")
    ok = action in ("land", "hover")
    detail = f"{drone}: {text} → {action}" + ("" if ok else f" — not safe in a swarm; {fix}")
    return FailsafeReport(drone, action, ok, timeout, dict(params), detail)


# --- firmware-aware preflight (ArduCopter 4.x) ---------------------------------------------------
ARDUCOPTER_SHOW_PARAMS = ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS", "GUID_TIMEOUT", "FENCE_ENABLE",
                          "FENCE_ACTION", "BATT_MONITOR", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT")
"""What the preflight reads off an ArduCopter 4.x vehicle (names as of 4.7: MAV_SYSID replaced
SYSID_THISMAV and MAVx_* the SRx_* stream rates; the failsafe names below are unchanged)."""

_FENCE_ACTIONS = {0: "report only", 1: "RTL or land", 2: "land", 3: "SmartRTL or RTL or land",
                  4: "brake or land", 5: "SmartRTL or land"}
_BATT_ACTIONS = {0: "none", 1: "land", 2: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or land",
                 5: "terminate", 6: "DO_LAND_START or RTL", 7: "brake or land"}
MAX_GUIDED_TIMEOUT_S = 3.0
"""A GUIDED vehicle that hears no setpoint for GUID_TIMEOUT stops; longer than this it would coast
on a stale setpoint through the swarm."""


@dataclass(frozen=True)
class ParamFinding:
    """One preflight finding about a vehicle's parameters."""

    drone: str
    severity: Literal["error", "warning"]
    message: str


def judge_arducopter(drone: str, firmware: str, params: dict[str, float]) -> list[ParamFinding]:
    """Judge an ArduCopter vehicle's failsafes for a swarm show (pure).

    Unreadable parameters are findings (an unread check is not a pass). The link-loss failsafe must
    land or brake in place; the guided-mode timeout must stop the vehicle within
    :data:`MAX_GUIDED_TIMEOUT_S`; an enabled geofence and the battery failsafes must land or brake
    (an RTL in the middle of a swarm is a collision)."""
    out: list[ParamFinding] = []
    missing = [n for n in ARDUCOPTER_SHOW_PARAMS if n not in params]
    if missing:
        out.append(ParamFinding(drone, "error", f"{drone} ({firmware}): parameters not readable: {', '.join(missing)} "
                                "(the check could not run)"))
    fs = classify_failsafe(drone, params)
    if "FS_GCS_ENABLE" in params and not fs.ok:
        out.append(ParamFinding(drone, "error", f"link-loss failsafe {fs.action}: {fs.detail}"))
    gt = params.get("GUID_TIMEOUT")
    if gt is not None and not (0 < gt <= MAX_GUIDED_TIMEOUT_S):
        out.append(ParamFinding(drone, "error", f"{drone}: GUID_TIMEOUT = {gt:g} s: a vehicle that stops hearing "
                                f"setpoints must stop within {MAX_GUIDED_TIMEOUT_S:g} s"))
    if params.get("FENCE_ENABLE", 0.0) >= 0.5 and "FENCE_ACTION" in params:
        act = int(round(params["FENCE_ACTION"]))
        if act not in (2, 4):
            out.append(ParamFinding(drone, "error", f"{drone}: FENCE_ACTION = {act} ({_FENCE_ACTIONS.get(act, '?')}): "
                                    "a fence breach must land (2) or brake (4), not return through the swarm"))
    if params.get("BATT_MONITOR", 0.0) >= 0.5:
        for name in ("BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT"):
            if name in params:
                act = int(round(params[name]))
                if act not in (1, 7):
                    sev: Literal["error", "warning"] = "warning" if act == 0 else "error"
                    out.append(ParamFinding(drone, sev, f"{drone}: {name} = {act} ({_BATT_ACTIONS.get(act, '?')}): "
                                            "a battery failsafe in a swarm should land (1) or brake and land (7)"))
    elif "BATT_MONITOR" in params:
        out.append(ParamFinding(drone, "warning", f"{drone}: no battery monitor (BATT_MONITOR = 0): battery not checked"))
    return out
