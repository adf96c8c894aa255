"""The terminal summary: rich renderables for one run or a comparison (printing is the CLI's job).

Every text from a log (names, paths, messages, reasons) is shown as written: Text objects and the
safe :class:`~showctl.ui.text.Table`, never markup, control characters written visibly.

No cell ever drops a character: every column folds what does not fit onto the next line (rich's
default is an ellipsis, which cut the numbers of a report piped to a file at 80 columns), and
:func:`natural_width` gives the width at which nothing needs folding, for output that is not a
terminal.
"""

from __future__ import annotations

import math

import numpy as np
from rich.console import Console, Group, RenderableType
from rich.measure import Measurement
from rich.panel import Panel
from rich.text import Text

from showctl.report.analysis import VERDICT_CLEAR, VERDICT_INCOMPLETE, VERDICT_NO_DATA, RunAnalysis
from showctl.report.compare import Comparison
from showctl.ui.text import Table, joined, text, visible

MAX_EVENTS = 20
MAX_DRONES = 10


def _f(x: float, digits: int = 3) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _table(title: str, *columns: str, right: tuple[str, ...] = ()) -> Table:
    """A table whose columns fold what does not fit (never an ellipsis), ``right`` ones right-aligned."""
    t = Table(title=title, header_style="bold")
    for c in columns:
        t.add_column(c, justify="right" if c in right else "left", overflow="fold")
    return t


def natural_width(console: Console, renderables: list[RenderableType]) -> int:
    """The width at which no table among ``renderables`` folds a cell (for a file or a pipe), at
    least 80: a table's numbers stay whole on their line, while the verdict's sentences wrap
    between words as in a terminal."""
    options = console.options.update_width(100_000)
    tables: list[RenderableType] = []
    stack = list(renderables)
    while stack:
        item = stack.pop()
        if isinstance(item, Group):
            stack.extend(item.renderables)
        elif isinstance(item, Table):
            tables.append(item)
    return max([80] + [Measurement.get(console, options, t).maximum for t in tables])


def _pct(share: float) -> str:
    return "—" if not math.isfinite(share) else f"{share * 100:g}"


def bounds_line(r: RunAnalysis) -> str:
    """The stage's bounds on the run itself, as the clear verdict states them."""
    mx = np.asarray(r.tracking.max_m, dtype=float)
    worst = f"worst {_f(float(np.nanmax(mx)), 2)} m" if np.isfinite(mx).any() else "not measured"
    share = r.late_tick_share
    late = (f"{r.solve.n_tick_deadline_misses} of {r.n_ticks} ticks late ({_f(share * 100, 1)} %, "
            f"bound {_pct(r.max_late_tick_share)} %)")
    return f"tracking within {_f(r.tracking_limit_m, 2)} m ({worst}), {late}"


def verdict_panel(r: RunAnalysis) -> Panel:
    """Clear / violated / incomplete / no data, with the reasons (each with its figure and bound)."""
    if r.verdict == VERDICT_CLEAR:
        body = Text.assemble(("CLEAR", "bold green"),
                             f"  minimum separation {_f(r.separation.min_m)} m ≥ {r.min_separation_m:g} m, "
                             f"no drone outside the outer fence, {bounds_line(r)}")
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


def fence_finding(r: RunAnalysis) -> tuple[str, str | None]:
    """The closest approach to the outer fence in words, and its style: red outside the fence,
    yellow past the controller's inner fence (within the margin), None where it is no finding."""
    fen = r.fence
    if fen.drone < 0 or not math.isfinite(fen.min_m):
        return "—", None
    where = f"{r.name(fen.drone)}, {fen.face.replace('_', ' ')} face, at {r.when(fen.t_s)}"
    margin = r.fence_margin_m
    if fen.min_m < 0:
        return f"{where}: outside", "red"
    if math.isfinite(margin) and fen.min_m < margin:
        return f"{where}: past the inner fence ({margin:g} m in)", "yellow"
    return where, None


def key_figures_table(r: RunAnalysis) -> Table:
    """The few numbers a crew asks for first; a row is red where it fails a bound of the stage,
    yellow where it is inside a margin (below d_safe, past the inner fence)."""
    s, sol, fen = r.separation, r.solve, r.fence
    t = _table("Key figures", "figure", "value", "where / when", right=("value",))
    pair = f"{r.name(s.drones[0])}–{r.name(s.drones[1])}" if s.tick_index >= 0 else ""
    sep_style = ("red" if s.min_m < r.min_separation_m else "yellow" if s.min_m < r.d_safe_m else None) \
        if math.isfinite(s.min_m) else None
    t.add_row("minimum separation", f"{_f(s.min_m)} m", f"{pair} at {r.when(s.t_s)}" if pair else "—", style=sep_style)
    t.add_row("  limit / d_safe", f"{r.min_separation_m:g} / {r.d_safe_m:g} m",
              f"{len(s.below_min_separation)} stretches below the limit, {len(s.below_d_safe)} below d_safe")
    where, style = fence_finding(r)
    t.add_row("closest to outer fence", f"{_f(fen.min_m)} m", where, style=style)
    rms, mx = r.tracking.rms_m, np.asarray(r.tracking.max_m, dtype=float)
    if np.isfinite(rms).any():
        w = int(np.nanargmax(rms))
        t.add_row("tracking RMS, median / worst", f"{_f(float(np.nanmedian(rms)))} / {_f(float(rms[w]))} m", r.name(w))
    if np.isfinite(mx).any():
        w = int(np.nanargmax(mx))
        over = math.isfinite(r.tracking_limit_m) and mx[w] > r.tracking_limit_m
        t.add_row("tracking max / bound", f"{_f(float(mx[w]))} / {_f(r.tracking_limit_m)} m",
                  f"{r.name(w)} at {r.when(float(r.tracking.max_t_s[w]))}", style="red" if over else None)
    t.add_row("LP solve p50 / p99 / max", f"{_f(sol.p50_s * 1e3, 2)} / {_f(sol.p99_s * 1e3, 2)} / {_f(sol.max_s * 1e3, 2)} ms",
              f"{sol.n_over_deadline} of {sol.samples_s.size} over {sol.deadline_s * 1e3:g} ms")
    share = r.late_tick_share
    over = math.isfinite(share) and math.isfinite(r.max_late_tick_share) and share > r.max_late_tick_share
    t.add_row("late ticks / bound", f"{_f(share * 100, 1)} / {_f(r.max_late_tick_share * 100, 1)} %",
              f"{sol.n_tick_deadline_misses} of {r.n_ticks} ticks finished after the deadline",
              style="red" if over else None)
    loc = r.localization.share_localized
    if np.isfinite(loc).any():
        w = int(np.nanargmin(loc))
        t.add_row("localized, worst drone", f"{_f(float(loc[w]) * 100, 1)} %",
                  f"{r.name(w)}; {len(r.localization.losses)} losses in all")
    fb = {k: v for k, v in r.status_counts.items() if k.startswith("FALLBACK") and v}
    t.add_row("LP fallbacks", str(sum(fb.values())), ", ".join(f"{k.removeprefix('FALLBACK_')} {v}" for k, v in fb.items()) or "none")
    return t


def _values(lo: float, hi: float) -> str:
    if not math.isfinite(lo):
        return "—"
    return _f(lo) if lo == hi else f"{_f(lo)}–{_f(hi)}"


def events_table(r: RunAnalysis) -> Table | Text:
    """The safety events grouped by drone and kind: the fleet's first, then drone by drone."""
    ev = r.safety_events
    if not ev:
        return Text("No safety events logged.", style="green")
    groups = r.event_groups
    t = _table(f"Safety events ({len(ev)}) by drone and kind ({len(groups)}"
               f"{', first ' + str(MAX_EVENTS) + ' shown' if len(groups) > MAX_EVENTS else ''})",
               "drones", "kind", "count", "first", "last", "values", "limit", "first message",
               right=("count", "values", "limit"))
    for g in groups[:MAX_EVENTS]:
        style = "red" if g.kind.name in ("SEPARATION_VIOLATION", "FENCE_VIOLATION") else None
        t.add_row(joined(r.name(i) for i in g.drones) if g.drones else "(fleet)", g.kind.name, str(g.count),
                  r.when(g.first_s), r.when(g.last_s) if g.count > 1 else "", _values(g.value_min, g.value_max),
                  _f(g.limit), g.message, style=style)
    return t


def drones_table(r: RunAnalysis) -> Table:
    """The drones with the largest tracking error, with their localization and constraint activity."""
    order = np.argsort(-np.nan_to_num(r.tracking.rms_m, nan=-1.0))[:MAX_DRONES]
    cols = ("drone", "RMS m", "max m", "localized %", "fallbacks", *(f"{f} %" for f in r.activity.flags))
    t = _table(f"Drones by tracking error (top {min(MAX_DRONES, r.n_drones)} of {r.n_drones})", *cols, right=cols[1:])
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
    t = _table(f"Landings ({n_landed} of {len(ends)} landed"
               + (f"; first {MAX_LANDINGS} shown" if len(ends) > MAX_LANDINGS else "") + ")",
               "drone", "end", "at", "x m", "y m", "why it came down", right=("x m", "y m"))
    for x in order[:MAX_LANDINGS]:
        t.add_row(r.name(x.drone), x.state, r.when(x.t_s) if math.isfinite(x.t_s) else "—",
                  _f(x.xy_m[0], 2), _f(x.xy_m[1], 2), x.cause, style=None if x.state == "landed" else "red")
    return t


def parts_table(r: RunAnalysis) -> Table | None:
    """The logs a flight was read from (a conductor's and its agents'), None for one log."""
    if not r.parts:
        return None
    t = _table(f"One flight from {sum(p.status == 'read' for p in r.parts)} logs", "log", "role", "from", "to", "state")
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
    t = _table(f"A: {c.a.path}  against  B: {c.b.path}", "figure", "A", "B", "B − A", right=("A", "B", "B − A"))
    t.add_row("verdict", c.a.verdict.upper(), c.b.verdict.upper(), "")
    for row in c.rows:
        digits = 0 if row.unit == "count" else (1 if row.unit == "%" else 3)
        d = row.delta
        delta = ("+" if math.isfinite(d) and d > 0 else "") + _f(d, digits)
        t.add_row(f"{row.label} [{row.unit}]", _f(row.a, digits), _f(row.b, digits),
                  Text(delta, style="red" if row.worse_in_b else ""))
    notes = [text(f"note: {n}", style="yellow") for n in c.notes]
    return Group(t, *notes)
