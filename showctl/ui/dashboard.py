"""The live dashboard of ``showctl fly``: rendered from the latest tick, off the control loop.

The loop hands its latest :class:`~showctl.records.TickRecord` to a
:class:`~showctl.runtime.fly.LiveTelemetry` (one assignment). :class:`Dashboard` draws from there
in its own thread: on a terminal a rich ``Live`` (refreshed ``refresh_hz`` ≥ 5 times a second);
otherwise plain status lines every ``period_s`` and one line per event. The loop never waits for it.

Per drone: mode, link and localization, position error (to the trajectory), nearest neighbour,
active constraint families and largest slack, command, LP build+solve time, battery.
"""

from __future__ import annotations

import threading
from typing import IO

import numpy as np
from rich.console import Console, Group
from rich.text import Text

from showctl.records import Active, DroneMode, LPStatus
from showctl.runtime.fly import LiveTelemetry, LiveView
from showctl.ui.text import Table, text, visible

_ACTIVE_LETTERS = ((Active.PEER, "P"), (Active.FENCE, "F"), (Active.TILT, "T"), (Active.LIMIT, "L"), (Active.GATE, "G"), (Active.AVOID, "A"))
_MODE_STYLE = {"SHOW": "green", "HOLD": "yellow", "LANDING": "cyan", "LANDED": "dim", "LOST": "bold red", "RELEASED": "bold magenta",
               "STOPPED": "bold red", "GROUND": "dim"}


def active_text(flags: int) -> str:
    """Active flags as letters: P peer, F fence, T tilt, L limit, G localization gate."""
    return "".join(c for f, c in _ACTIVE_LETTERS if int(flags) & int(f)) or "·"


def clock_text(view: LiveView) -> str:
    rec = view.record
    if rec is None:
        return f"{view.phase}"
    music = view.show.music
    beat = f"  bar:beat {music.format(rec.t_s)}" if music is not None else ""
    return f"t {rec.t_s:7.2f} s / {view.show.end_s:.1f} s{beat}"


def _rows(view: LiveView):
    rec = view.record
    assert rec is not None
    n = rec.n_drones
    st = view.state
    link = np.asarray(st.link_ok) if st is not None else (view.links if view.links is not None else np.ones(n, bool))
    batt = np.asarray(st.battery_frac) if st is not None else (view.battery if view.battery is not None else np.full(n, np.nan))
    judge = np.where(np.isfinite(rec.true_pose), rec.true_pose, rec.est_pose)
    err = np.linalg.norm(rec.est_pose[:, :3] - rec.desired_pose[:, :3], axis=1)
    return link, batt, judge, err


def status_line(view: LiveView) -> str:
    """One plain line: clock, modes, worst figures (for non-terminals); control characters of a
    user string in it (the log alarm names a path) are written visibly."""
    rec = view.record
    if rec is None:
        return f"[{view.phase}]"
    link, _, _, err = _rows(view)
    modes = {}
    for m in rec.mode:
        modes[DroneMode(int(m)).name] = modes.get(DroneMode(int(m)).name, 0) + 1
    mode_s = " ".join(f"{k.lower()} {v}" for k, v in modes.items())
    near = rec.nearest_m[np.isfinite(rec.nearest_m)]
    near_s = f"{near.min():.2f} m" if near.size else "—"
    ran = rec.status != int(LPStatus.NOT_RUN)
    solve = f"{rec.solve_time_s[ran].max() * 1e3:.2f} ms" if ran.any() else "—"
    alarm = view.extra.get("log_alarm")
    return (f"{clock_text(view)} | {view.phase} | {mode_s} | links {int(np.sum(link))}/{rec.n_drones} | "
            f"localized {int(np.sum(rec.localized))}/{rec.n_drones} | nearest {near_s} | "
            f"max err {np.nanmax(err) if np.isfinite(err).any() else float('nan'):.2f} m | LP max {solve}"
            + (f" | LOG: {visible(alarm)}" if alarm else ""))


def render(view: LiveView, max_rows: int = 60, n_events: int = 8):
    """The dashboard as a rich renderable; names, events and the prompt are shown as written
    (:mod:`showctl.ui.text`)."""
    head = text(f"showctl fly — {view.show.name}   {clock_text(view)}   [{view.phase}]", style="bold")
    rec = view.record
    parts: list = [head]
    alarm = view.extra.get("log_alarm")
    if alarm:  # the flight log stopped or drops records: the crew must know while flying
        parts.append(text(f"LOG: {alarm}", style="bold red"))
    if rec is not None:
        link, batt, judge, err = _rows(view)
        t = Table(box=None, pad_edge=False, header_style="bold")
        for col in ("#", "drone", "mode", "link", "loc", "err m", "near m", "active", "slack", "command", "LP ms", "batt"):
            t.add_column(col, justify="left" if col in ("drone", "mode", "active", "command") else "right")
        for i in range(min(rec.n_drones, max_rows)):
            mode = DroneMode(int(rec.mode[i])).name
            cmd = rec.command[i]
            t.add_row(
                str(i), view.show.drone_names[i], Text(mode, style=_MODE_STYLE.get(mode, "")),
                Text("ok" if link[i] else "LOST", style="" if link[i] else "bold red"),
                Text("ok" if rec.localized[i] else f"{rec.pose_age_s[i]:.1f}s", style="" if rec.localized[i] else "yellow"),
                f"{err[i]:.2f}" if np.isfinite(err[i]) else "—",
                f"{rec.nearest_m[i]:.2f}" if np.isfinite(rec.nearest_m[i]) else "—",
                active_text(int(rec.active[i])),
                f"{rec.max_slack[i]:.2f}" if rec.max_slack[i] > 0 else "0",
                " ".join(f"{c:+.2f}" for c in cmd),
                f"{rec.solve_time_s[i] * 1e3:.2f}" if rec.status[i] != int(LPStatus.NOT_RUN) else "—",
                f"{batt[i]:.0%}" if np.isfinite(batt[i]) else "—",
            )
        parts.append(t)
        if rec.n_drones > max_rows:
            parts.append(Text(f"… {rec.n_drones - max_rows} more drones", style="dim"))
    evs = view.events[-n_events:]
    if evs:
        parts.append(Text("events", style="bold"))
        for e in evs:
            parts.append(text(f"  {e.t_s:7.2f} s  {e.kind.name.lower():<20} {e.message}"))
    if view.prompt:
        parts.append(text(view.prompt, style="reverse"))
    return Group(*parts)


class Dashboard:
    """Draws the telemetry in its own thread until :meth:`stop`.

    Args:
        telemetry: the loop's hand-over point.
        console: where to draw (a terminal gets the live view, anything else plain lines).
        refresh_hz: live refresh rate (≥ 5).
        period_s: plain status-line period.
        live: force the live view on or off (None = console.is_terminal).
    """

    def __init__(self, telemetry: LiveTelemetry, console: Console | None = None, refresh_hz: float = 8.0,
                 period_s: float = 1.0, live: bool | None = None, file: IO[str] | None = None) -> None:
        self.telemetry = telemetry
        self.console = console or Console(file=file)
        self.refresh_hz = max(5.0, float(refresh_hz))
        self.period_s = period_s
        self.live_mode = self.console.is_terminal if live is None else live
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._live = None
        self._n_events = 0
        self.frames = 0

    def _renderable(self):
        self.frames += 1
        return render(self.telemetry.view())

    def start(self) -> Dashboard:
        if self.live_mode:
            from rich.live import Live

            self._live = Live(get_renderable=self._renderable, console=self.console,
                              refresh_per_second=self.refresh_hz, transient=False, redirect_stdout=False,
                              redirect_stderr=False)
            self._live.start()
        else:
            self._thread = threading.Thread(target=self._plain, name="showctl-dashboard", daemon=True)
            self._thread.start()
        return self

    def _print_plain(self) -> None:
        view = self.telemetry.view()
        events = view.events
        for e in events[self._n_events:len(events)]:
            self.console.print(text(f"event {e.t_s:8.2f} s {e.kind.name.lower()}: {e.message}"), soft_wrap=True)
        self._n_events = len(events)
        self.console.print(text(status_line(view)), soft_wrap=True)
        self.frames += 1

    def _plain(self) -> None:
        while not self._stop.wait(self.period_s):
            self._print_plain()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._print_plain()
        if self._live is not None:
            self._live.refresh()
            self._live.stop()
