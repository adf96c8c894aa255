"""One self-contained HTML page: inline CSS, plots as base64 PNG ``data:`` images, no URL at all.

Every text that comes from a log (names, messages, paths) goes through ``escape``, which is
:func:`showctl.ui.text.html`: control characters written visibly, then HTML-escaped.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence

import numpy as np

from showctl import __version__
from showctl.report import plots
from showctl.report.analysis import VERDICT_CLEAR, VERDICT_NO_DATA, RunAnalysis
from showctl.report.compare import Comparison
from showctl.report.terminal import bounds_line, fence_finding
from showctl.ui.text import html as escape

MAX_EVENT_ROWS = 500
MAX_DRONE_ROWS = 60

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;color:#1d2330;background:#f5f6f8}
main{max-width:1100px;margin:0 auto;padding:24px}
h1{font-size:1.6em;margin:0 0 4px} h2{margin-top:32px;border-bottom:2px solid #d9dde3;padding-bottom:4px}
h3{margin-top:22px}
.meta{color:#5a6270;font-size:.9em}
.verdict{padding:14px 18px;border-radius:8px;margin:16px 0;font-size:1.15em}
.verdict.clear{background:#e3f5e6;border:2px solid #2f9e44}
.verdict.violated{background:#fde8e8;border:2px solid #c92a2a}
.verdict.nodata{background:#fff4db;border:2px solid #e8a200}
.verdict b{font-size:1.2em;letter-spacing:.05em}
.notes{background:#fff8e1;border-left:4px solid #e8a200;padding:8px 14px;margin:10px 0}
table{border-collapse:collapse;margin:10px 0;font-size:.88em;background:#fff}
th,td{border:1px solid #d9dde3;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#eef0f3} td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.bad td{background:#fde8e8} td.worse{color:#c92a2a;font-weight:600} td.better{color:#2f7d32}
figure{margin:14px 0;background:#fff;padding:8px;border:1px solid #d9dde3;border-radius:6px}
figure img{max-width:100%;height:auto;display:block}
figcaption{color:#5a6270;font-size:.85em;margin-top:4px}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(200px,1fr));gap:10px}
.card{background:#fff;border:1px solid #d9dde3;border-radius:6px;padding:10px}
.card .v{font-size:1.35em;font-weight:600} .card .k{color:#5a6270;font-size:.85em}
.card.bad{border:2px solid #c92a2a;background:#fde8e8} .card.warn{border:2px solid #e8a200;background:#fff4db}
footer{color:#8a919c;font-size:.8em;margin:30px 0 10px}
"""


def _img(png: bytes, alt: str, caption: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure><img alt="{escape(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{escape(caption)}</figcaption></figure>")


def _f(x: float, digits: int = 3, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:.{digits}f}{(' ' + unit) if unit else ''}"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], num_cols: Sequence[int] = (),
           row_classes: Sequence[str] | None = None) -> str:
    out = ["<table><thead><tr>", *(f"<th>{escape(h)}</th>" for h in head), "</tr></thead><tbody>"]
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        out.append(f"<tr{cls}>")
        for j, cell in enumerate(row):
            out.append(f'<td class="num">{cell}</td>' if j in num_cols else f"<td>{cell}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _verdict(r: RunAnalysis) -> str:
    cls = {VERDICT_CLEAR: "clear", VERDICT_NO_DATA: "nodata"}.get(r.verdict, "violated")
    head = {VERDICT_CLEAR: "CLEAR", VERDICT_NO_DATA: "NO DATA", "incomplete": "INCOMPLETE"}.get(r.verdict, "VIOLATED")
    body = (f"minimum separation {_f(r.separation.min_m)} m ≥ {r.min_separation_m:g} m, no drone outside the "
            f"outer fence, {escape(bounds_line(r))}") if r.is_clear else \
        "<br>".join(escape(x) for x in r.verdict_reasons)
    flown = "FLOWN" if r.flown else "NOT FLOWN: " + "; ".join(escape(x) for x in r.flown_reasons)
    return f'<div class="verdict {cls}"><b>{head}</b> — {body}<br><b>{flown}</b></div>'


def _cards(r: RunAnalysis) -> str:
    """The key figures as cards; a card is marked where it fails a bound (bad) or is inside a margin (warn)."""
    s, sol = r.separation, r.solve
    share = r.localization.share_localized
    worst_loc = float(np.nanmin(share)) if np.isfinite(share).any() else float("nan")
    fb = sum(v for k, v in r.status_counts.items() if k.startswith("FALLBACK"))
    mx = np.asarray(r.tracking.max_m, dtype=float)
    w = int(np.nanargmax(mx)) if np.isfinite(mx).any() else -1
    fence_where, fence_style = fence_finding(r)
    late = r.late_tick_share
    sep_cls = ("bad" if s.min_m < r.min_separation_m else "warn" if s.min_m < r.d_safe_m else "") \
        if math.isfinite(s.min_m) else ""
    items = [
        ("minimum separation", f"{_f(s.min_m)} m",
         f"{escape(r.name(s.drones[0]))}–{escape(r.name(s.drones[1]))} at {escape(r.when(s.t_s))}"
         if s.tick_index >= 0 else "—", sep_cls),
        ("closest to outer fence", f"{_f(r.fence.min_m)} m", escape(fence_where),
         {"red": "bad", "yellow": "warn"}.get(fence_style or "", "")),
        ("tracking max / bound", f"{_f(mx[w] if w >= 0 else float('nan'))} / {_f(r.tracking_limit_m)} m",
         f"{escape(r.name(w))} at {escape(r.when(float(r.tracking.max_t_s[w])))}" if w >= 0 else "—",
         "bad" if w >= 0 and mx[w] > r.tracking_limit_m else ""),
        ("late ticks / bound", f"{_f(late * 100, 1)} / {_f(r.max_late_tick_share * 100, 1)} %",
         f"{sol.n_tick_deadline_misses} of {r.n_ticks} ticks after the "
         f"{sol.deadline_s * 1e3:g} ms deadline",
         "bad" if math.isfinite(late) and late > r.max_late_tick_share else ""),
        ("LP solve p99 / max", f"{_f(sol.p99_s * 1e3, 2)} / {_f(sol.max_s * 1e3, 2)} ms",
         f"{sol.n_over_deadline} over the {sol.deadline_s * 1e3:g} ms deadline", ""),
        ("localized, worst drone", f"{_f(worst_loc * 100, 1)} %", f"{len(r.localization.losses)} losses", ""),
        ("LP fallbacks", str(fb), f"{len(r.safety_events)} safety events", ""),
    ]
    return '<div class="grid">' + "".join(
        f'<div class="card{" " + cls if cls else ""}"><div class="k">{escape(k)}</div><div class="v">{v}</div>'
        f'<div class="k">{sub}</div></div>'
        for k, v, sub, cls in items) + "</div>"


def _values(lo: float, hi: float) -> str:
    if not math.isfinite(lo):
        return "—"
    return _f(lo) if lo == hi else f"{_f(lo)}–{_f(hi)}"


def _events_table(r: RunAnalysis) -> str:
    """The safety events grouped by drone and kind (the fleet's first, then drone by drone)."""
    ev = r.safety_events
    if not ev:
        return "<p>No safety events were logged.</p>"
    rows, classes = [], []
    groups = r.event_groups
    for g in groups[:MAX_EVENT_ROWS]:
        rows.append([escape(", ".join(r.name(i) for i in g.drones)) if g.drones else "(fleet)", escape(g.kind.name),
                     str(g.count), escape(r.when(g.first_s)), escape(r.when(g.last_s)) if g.count > 1 else "",
                     _values(g.value_min, g.value_max), _f(g.limit), escape(g.message)])
        classes.append("bad" if g.kind.name in ("SEPARATION_VIOLATION", "FENCE_VIOLATION") else "")
    more = (f"<p>… and {len(groups) - MAX_EVENT_ROWS} more groups (see <code>--json</code>).</p>"
            if len(groups) > MAX_EVENT_ROWS else "")
    lead = (f"<p>{len(ev)} event{'s' * (len(ev) != 1)} in {len(groups)} group{'s' * (len(groups) != 1)} by drone "
            f"and kind; every event is in <code>--json</code>.</p>")
    return lead + _table(["drones", "kind", "count", "first", "last", "values", "limit", "first message"],
                         rows, (2, 5, 6), classes) + more


def _intervals_table(r: RunAnalysis) -> str:
    rows = []
    for label, ivs in (("below min separation", r.separation.below_min_separation),
                       ("outside outer fence", r.fence.outside)):
        for iv in ivs[:50]:
            rows.append([escape(label), escape(r.when(iv.start_s)), _f(iv.duration_s, 2),
                         escape(", ".join(r.name(i) for i in iv.drones)), _f(iv.worst), escape(r.when(iv.worst_s))])
    if not rows:
        return ""
    return "<h3>Violations found in the log</h3>" + _table(
        ["what", "from", "duration [s]", "drones", "worst [m]", "worst at"], rows, (2, 4), ["bad"] * len(rows))


def _closest_table(r: RunAnalysis) -> str:
    if not r.separation.closest_pairs:
        return ""
    rows = [[escape(r.name(i)), escape(r.name(j)), _f(d), escape(r.when(t))] for i, j, d, t in r.separation.closest_pairs]
    return "<h3>Closest pairs</h3>" + _table(["drone", "drone", "closest [m]", "at"], rows, (2,))


def _drone_table(r: RunAnalysis) -> str:
    n = r.n_drones
    order = np.argsort(-np.nan_to_num(r.tracking.rms_m, nan=-1.0))[:MAX_DRONE_ROWS]
    rows = []
    for i in order:
        i = int(i)
        act = r.activity.share[i] if r.activity.share.shape[0] > i else np.full(len(r.activity.flags), np.nan)
        rows.append([escape(r.name(i)), _f(r.tracking.rms_m[i]), _f(r.tracking.max_m[i]),
                     _f(r.localization.share_localized[i] * 100, 1), str(int(r.fallbacks_per_drone[i])),
                     *(_f(a * 100, 0) for a in act)])
    cap = f"<p>The {MAX_DRONE_ROWS} drones with the largest tracking error of {n}.</p>" if n > MAX_DRONE_ROWS else ""
    head = ["drone", "tracking RMS [m]", "tracking max [m]", "localized [%]", "fallbacks",
            *(f"{f} [%]" for f in r.activity.flags)]
    return "<h3>Per drone</h3>" + cap + _table(head, rows, tuple(range(1, len(head))))


def _status_table(r: RunAnalysis) -> str:
    total = sum(r.status_counts.values()) or 1
    rows = [[escape(k), str(v), _f(100.0 * v / total, 2)] for k, v in r.status_counts.items()]
    return _table(["LP status", "drone-ticks", "%"], rows, (1, 2))


def run_section(r: RunAnalysis, title: str | None = None, figures: dict[str, bytes] | None = None) -> str:
    """The HTML of one run: verdict, key figures, events, plots, tables."""
    figs = figures if figures is not None else plots.report_figures(r)
    meta = (f"{escape(r.path)} · show <b>{escape(r.show_name)}</b> ({escape(r.show_hash[:12])}) · "
            f"{r.n_drones} drones · {r.n_ticks} ticks, {_f(r.start_s, 2)}–{_f(r.end_s, 2)} s · "
            f"positions judged: {escape(r.position_source)} · min separation {r.min_separation_m:g} m, "
            f"d_safe {r.d_safe_m:g} m")
    notes = "".join(f"<div class='notes'>{escape(n)}</div>" for n in r.notes)
    parts = [f"<h2>{escape(title)}</h2>" if title else "", f'<p class="meta">{meta}</p>', _verdict(r), notes,
             _cards(r), "<h3>Safety events</h3>", _events_table(r), _intervals_table(r),
             _img(figs["min_distance"], "minimum pairwise distance over time",
                  "Minimum distance between any two drones at every tick, against the hard minimum separation "
                  "(judged) and the controller's d_safe (paper Fig. 7a/b)."),
             _closest_table(r),
             _img(figs["fence_distance"], "distance to the geofence over time",
                  "Signed distance of the drone closest to the outer fence (negative: outside; paper Fig. 10)."),
             _img(figs["paths"], "top and side views of flown and desired paths",
                  "Flown against desired paths, top (x–y) and side (x–z) (paper Fig. 7c/d)."),
             _img(figs["tracking"], "tracking error per drone", "Distance from the desired position per drone."),
             _img(figs["solve_time"], "LP solve time histogram",
                  "LP build-and-solve time of every drone at every tick, with the control deadline (paper Fig. 12's measure)."),
             _img(figs["localization"], "localization timeline", "When each drone had a fresh pose."),
             _img(figs["constraint_activity"], "constraint activity per drone",
                  "Share of the ticks each drone's LP ran with each constraint family active."),
             "<h3>LP outcomes</h3>", _status_table(r), _drone_table(r)]
    return "\n".join(p for p in parts if p)


def _comparison_section(c: Comparison, figures: dict[str, bytes]) -> str:
    rows = []
    for row in c.rows:
        d = row.delta
        cls = "worse" if row.worse_in_b else ("better" if (math.isfinite(d) and d != 0 and row.better) else "")
        digits = 0 if row.unit == "count" else (1 if row.unit == "%" else 3)
        rows.append([escape(row.label), escape(row.unit), _f(row.a, digits), _f(row.b, digits),
                     f'<span class="{cls}">{"+" if math.isfinite(d) and d > 0 else ""}{_f(d, digits)}</span>',
                     escape({"lower": "lower", "higher": "higher"}.get(row.better, ""))])
    notes = "".join(f"<div class='notes'>{escape(n)}</div>" for n in c.notes)
    verdicts = (f"<p>A: <b>{escape(c.a.verdict.upper())}</b> ({escape(c.a.path)}) · "
                f"B: <b>{escape(c.b.verdict.upper())}</b> ({escape(c.b.path)})</p>")
    return "\n".join([
        "<h2>Comparison: A against B</h2>", verdicts, notes,
        _table(["figure", "unit", "A", "B", "B − A", "better"], rows, (2, 3, 4)),
        _img(figures["min_distance"], "minimum distance, both runs", "Closest pair over time, both runs."),
        _img(figures["fence_distance"], "fence distance, both runs", "Distance to the geofence, both runs."),
        _img(figures["solve_time"], "solve times, both runs", "LP solve-time distributions, both runs."),
    ])


def render_html(runs: Sequence[RunAnalysis], comparison: Comparison | None = None) -> str:
    """The whole page for one run, or for two runs with their comparison first."""
    title = "showctl flight report — " + " vs ".join(r.show_name for r in runs)
    body = []
    if comparison is not None:
        body.append(_comparison_section(comparison, plots.comparison_figures(comparison.a, comparison.b)))
        for tag, r in zip("AB", runs):
            body.append(run_section(r, f"Run {tag}: {r.path}"))
    else:
        body.append(run_section(runs[0]))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{escape(title)}</title>"
            f"<style>{_CSS}</style></head><body><main><h1>{escape(title)}</h1>\n"
            + "\n".join(body)
            + f"\n<footer>Written by showctl {escape(__version__)} report; self-contained, no external resources.</footer>"
            "</main></body></html>\n")
