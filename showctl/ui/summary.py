"""Rich renderings of a run summary (simulate, fly)."""

from __future__ import annotations

import numpy as np
from rich.console import Group
from rich.text import Text

from showctl.runtime.summary import RunSummary
from showctl.ui.text import Table, joined, visible


def _f(x: float | None, fmt: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return format(x, fmt)


def summary_renderable(s: RunSummary, title: str | Text = "run summary", max_rows: int = 20) -> Group:
    """The summary tables of one run; every name in them is shown as written (:mod:`showctl.ui.text`).

    Args:
        s: the run's summary.
        title: the main table's title (a str is a user string: the show's name is in it).
        max_rows: most drones in the per-drone table (the worst first).
    """
    verdict = Text("hard limits held", style="bold green") if s.hard_limits_ok else Text("HARD LIMIT BROKEN", style="bold red")
    main = Table(title=title, show_header=False)
    main.add_column("figure")
    main.add_column("value")
    pair = joined(s.min_separation_pair, "–") if s.min_separation_pair else "—"
    main.add_row("verdict", verdict)
    main.add_row("minimum separation", f"{_f(s.min_separation_m)} m at {_f(s.min_separation_t_s, '.2f')} s ({pair}); "
                 f"limit {s.min_separation_limit_m:.2f} m, d_safe {s.d_safe_m:.2f} m")
    main.add_row("worst d_safe violation (Δd)", f"{_f(s.d_safe_violation_m)} m")
    where = f" by {visible(s.fence_excursion_drone)} at {_f(s.fence_excursion_t_s, '.2f')} s" if s.fence_excursion_drone else ""
    main.add_row("outer fence excursion", f"{_f(s.fence_excursion_m)} m{where}")
    main.add_row("inner fence excursion", f"{_f(s.inner_fence_excursion_m)} m")
    rms = np.asarray(s.tracking_rms_m)
    mx = np.asarray(s.tracking_max_m)
    if rms.size:
        main.add_row("tracking error", f"RMS mean {rms.mean():.3f} m, worst RMS {rms.max():.3f} m, max {mx.max():.3f} m")
    main.add_row("localization losses", str(int(np.sum(s.localization_losses))))
    main.add_row("LP status (drone-ticks)", ", ".join(f"{k} {v}" for k, v in s.status_counts.items()))
    main.add_row("LP build+solve per drone", f"p50 {_f(s.solve_p50_ms)} ms, p99 {_f(s.solve_p99_ms)} ms, max {_f(s.solve_max_ms)} ms")
    main.add_row("ticks / show time", f"{s.ticks} / {s.duration_s:.2f} s")
    main.add_row("real-time factor", f"{_f(s.realtime_factor, '.1f')}× ({_f(s.wall_s, '.2f')} s wall)")
    main.add_row("deadline misses", str(s.deadline_misses))
    main.add_row("landed", f"{s.landed} / {len(s.drone_names)}")
    parts = [main]
    if rms.size:
        per = Table(title="tracking per drone" + (f" (worst {max_rows})" if rms.size > max_rows else ""))
        for col in ("drone", "RMS m", "max m", "loc. losses"):
            per.add_column(col, justify="right" if col != "drone" else "left")
        order = np.argsort(-rms)[:max_rows]
        for i in order:
            per.add_row(s.drone_names[i], f"{rms[i]:.3f}", f"{mx[i]:.3f}", str(s.localization_losses[i]))
        parts.append(per)
    return Group(*parts)
