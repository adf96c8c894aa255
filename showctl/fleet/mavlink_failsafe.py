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
