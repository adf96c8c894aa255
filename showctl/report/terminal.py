"""The terminal summary: rich renderables for one run or a comparison (printing is the CLI's job).

Every text from a log (names, paths, messages, reasons) is shown as written: Text objects and the
safe :class:`~showctl.ui.text.Table`, never markup, control characters written visibly.
"""

from __future__ import annotations

import math

import numpy as np
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.text import Text

from showctl.report.analysis import VERDICT_CLEAR, VERDICT_INCOMPLETE, VERDICT_NO_DATA, RunAnalysis
from showctl.report.compare import Comparison
from showctl.ui.text import Table, joined, text, visible

MAX_EVENTS = 20
MAX_DRONES = 10


def _f(x: float, digits: int = 3) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def verdict_panel(r: RunAnalysis) -> Panel:
    """Clear / violated / no data, with the reasons."""
    if r.verdict == VERDICT_CLEAR:
        body = Text.assemble(("CLEAR", "bold green"),
                             f"  minimum separation {_f(r.separation.min_m)} m ≥ {r.min_separation_m:g} m, "
                             f"no drone outside the outer fence (closest {_f(r.fence.min_m)} m inside)")
        style = "green"
    elif r.verdict == VERDICT_NO_DATA:
        body, style = Text.assemble(("NO DATA", "bold yellow"), "  the log holds no ticks"), "yellow"
    elif r.verdict == VERDICT_INCOMPLETE:
        body = Text.assemble(("INCOMPLETE", "bold red"), "\n" + "\n".join(f"• {visible(x)}" for x in r.verdict_reasons))
        style = "red"
    else:
        body = Text.assemble(("VIOLATED", "bold red"), "\n" + "\n".join(f"• {visible(x)}" for x in r.verdict_reasons))
        style = "red"
    body.append("\n")
    body.append("FLOWN" if r.flown else "NOT FLOWN: " + joined(r.flown_reasons, "; "),
                style="bold green" if r.flown else "bold red")
    for note in r.notes:
        body.append(f"\nnote: {visible(note)}", style="yellow")
    title = text(f"{r.show_name} · {r.n_drones} drones · {r.n_ticks} ticks · {r.path}")
    return Panel(body, title=title, border_style=style, expand=False)


def key_figures_table(r: RunAnalysis) -> Table:
    """The few numbers a crew asks for first."""
    s, sol, fen = r.separation, r.solve, r.fence
    t = Table(title="Key figures", show_header=True, header_style="bold")
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("where / when")
    pair = f"{r.name(s.drones[0])}–{r.name(s.drones[1])}" if s.tick_index >= 0 else ""
    t.add_row("minimum separation", f"{_f(s.min_m)} m", f"{pair} at {r.when(s.t_s)}" if pair else "—")
    t.add_row("  limit / d_safe", f"{r.min_separation_m:g} / {r.d_safe_m:g} m",
              f"{len(s.below_min_separation)} stretches below the limit, {len(s.below_d_safe)} below d_safe")
    t.add_row("closest to outer fence", f"{_f(fen.min_m)} m",
              f"{r.name(fen.drone)} at {r.when(fen.t_s)}" if fen.drone >= 0 else "—")
    rms = r.tracking.rms_m
    if np.isfinite(rms).any():
        w = int(np.nanargmax(rms))
        t.add_row("tracking RMS, median / worst", f"{_f(float(np.nanmedian(rms)))} / {_f(float(rms[w]))} m", r.name(w))
    t.add_row("LP solve p50 / p99 / max", f"{_f(sol.p50_s * 1e3, 2)} / {_f(sol.p99_s * 1e3, 2)} / {_f(sol.max_s * 1e3, 2)} ms",
              f"{sol.n_over_deadline} of {sol.samples_s.size} over {sol.deadline_s * 1e3:g} ms; "
              f"{sol.n_tick_deadline_misses} ticks late")
    share = r.localization.share_localized
    if np.isfinite(share).any():
        w = int(np.nanargmin(share))
        t.add_row("localized, worst drone", f"{_f(float(share[w]) * 100, 1)} %",
                  f"{r.name(w)}; {len(r.localization.losses)} losses in all")
    fb = {k: v for k, v in r.status_counts.items() if k.startswith("FALLBACK") and v}
    t.add_row("LP fallbacks", str(sum(fb.values())), ", ".join(f"{k.removeprefix('FALLBACK_')} {v}" for k, v in fb.items()) or "none")
    return t


def events_table(r: RunAnalysis) -> Table | Text:
    """The first safety events."""
    ev = r.safety_events
    if not ev:
        return Text("No safety events logged.", style="green")
    t = Table(title=f"Safety events ({len(ev)}{', first ' + str(MAX_EVENTS) if len(ev) > MAX_EVENTS else ''})",
              header_style="bold")
    for c in ("time", "kind", "drones", "value", "limit", "message"):
        t.add_column(c, justify="right" if c in ("value", "limit") else "left")
    for e in ev[:MAX_EVENTS]:
        style = "red" if e.kind.name in ("SEPARATION_VIOLATION", "FENCE_VIOLATION") else None
        t.add_row(r.when(e.t_s), e.kind.name, joined(r.name(i) for i in e.drones), _f(e.value), _f(e.limit),
                  e.message, style=style)
    return t


def drones_table(r: RunAnalysis) -> Table:
    """The drones with the largest tracking error, with their localization and constraint activity."""
    order = np.argsort(-np.nan_to_num(r.tracking.rms_m, nan=-1.0))[:MAX_DRONES]
    t = Table(title=f"Drones by tracking error (top {min(MAX_DRONES, r.n_drones)} of {r.n_drones})", header_style="bold")
    for c in ("drone", "RMS m", "max m", "localized %", "fallbacks", *(f"{f} %" for f in r.activity.flags)):
        t.add_column(c, justify="left" if c == "drone" else "right")
    for i in order:
        i = int(i)
        t.add_row(r.name(i), _f(r.tracking.rms_m[i]), _f(r.tracking.max_m[i]),
                  _f(r.localization.share_localized[i] * 100, 1), str(int(r.fallbacks_per_drone[i])),
                  *(_f(a * 100, 0) for a in r.activity.share[i]))
    return t


MAX_LANDINGS = 20


def landings_table(r: RunAnalysis) -> Table | Text:
    """How each drone's flight ended: the ones that did not land first, then the landings."""
    ends = r.landings
    if not ends:
        return Text("No drone's end of flight is in the log.", style="yellow")
    order = sorted(ends, key=lambda x: (x.state == "landed", x.t_s if math.isfinite(x.t_s) else 0.0))
    n_landed = sum(x.state == "landed" for x in ends)
    t = Table(title=f"Landings ({n_landed} of {len(ends)} landed"
              + (f"; first {MAX_LANDINGS} shown" if len(ends) > MAX_LANDINGS else "") + ")", header_style="bold")
    for c in ("drone", "end", "at", "x m", "y m", "why it came down"):
        t.add_column(c, justify="right" if c in ("x m", "y m") else "left")
    for x in order[:MAX_LANDINGS]:
        t.add_row(r.name(x.drone), x.state, r.when(x.t_s) if math.isfinite(x.t_s) else "—",
                  _f(x.xy_m[0], 2), _f(x.xy_m[1], 2), x.cause, style=None if x.state == "landed" else "red")
    return t


def parts_table(r: RunAnalysis) -> Table | None:
    """The logs a flight was read from (a conductor's and its agents'), None for one log."""
    if not r.parts:
        return None
    t = Table(title=f"One flight from {sum(p.status == 'read' for p in r.parts)} logs", header_style="bold")
    for c in ("log", "role", "from", "to", "state"):
        t.add_column(c)
    for p in r.parts:
        state = ("whole" if p.whole else f"incomplete: {p.reason}") if p.status == "read" else f"{p.status}: {p.reason}"
        t.add_row(p.path, p.role if p.drone is None else f"agent {p.drone}", r.when(p.start_s),
                  r.when(p.end_s), state, style=None if p.whole else "yellow")
    return t


def render_run(r: RunAnalysis) -> RenderableType:
    """Everything for one run."""
    parts = parts_table(r)
    return Group(verdict_panel(r), *([parts] if parts is not None else []), key_figures_table(r),
                 landings_table(r), events_table(r), drones_table(r))


def render_comparison(c: Comparison) -> RenderableType:
    """A against B: key figures and deltas (red where B is worse)."""
    t = Table(title=f"A: {c.a.path}  against  B: {c.b.path}", header_style="bold")
    for col in ("figure", "A", "B", "B − A"):
        t.add_column(col, justify="left" if col == "figure" else "right")
    t.add_row("verdict", c.a.verdict.upper(), c.b.verdict.upper(), "")
    for row in c.rows:
        digits = 0 if row.unit == "count" else (1 if row.unit == "%" else 3)
        d = row.delta
        delta = ("+" if math.isfinite(d) and d > 0 else "") + _f(d, digits)
        t.add_row(f"{row.label} [{row.unit}]", _f(row.a, digits), _f(row.b, digits),
                  Text(delta, style="red" if row.worse_in_b else ""))
    notes = [text(f"note: {n}", style="yellow") for n in c.notes]
    return Group(t, *notes)
