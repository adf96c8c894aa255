"""Report figures with matplotlib's Agg canvas (no pyplot state, no display), as PNG bytes.

Readable at 500 drones: paths are drawn for at most :data:`MAX_PATHS` drones and
:data:`MAX_PATH_POINTS` points each, per-drone bars turn into sorted profiles above
:data:`MAX_BARS` drones, and timelines are images rather than one line per drone.

A name from the log is drawn as written: control characters written visibly
(:func:`showctl.names.visible`, through :func:`_name`) and every Text that can hold one is drawn
with ``parse_math=False`` (a ``$`` in a name is not mathtext).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from showctl.names import visible
from showctl.report.analysis import RunAnalysis

MAX_PATHS = 100
MAX_NAMED_PATHS = 10
"""Up to this many drones drawn, the paths' legend names each drone's colour."""
MAX_PATH_POINTS = 600
MAX_BARS = 40
MAX_TIMELINE_COLUMNS = 1500
_DPI = 100
_RUN_COLORS = ("tab:blue", "tab:purple")


def to_png(fig: Figure) -> bytes:
    """Render a figure to PNG bytes."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, bbox_inches="tight", metadata={"Software": None})
    return buf.getvalue()


def _name(r: RunAnalysis, i: int) -> str:
    """Drone ``i``'s name as drawn: control characters written visibly (draw it with parse_math=False)."""
    return visible(r.name(i))


def _fig(w: float = 9.0, h: float = 3.6) -> Figure:
    return Figure(figsize=(w, h), layout="constrained")


_NOTE_STEP_PT = 14.0
"""Vertical distance between stacked notes, points (an 8-point line is ~11 points tall)."""


def _note(ax, k: int, text: str, xy: tuple[float, float] | None = None, color: str = "black",
          corner: str = "left", fontsize: float = 8.0):
    """The k-th note of a stack in the axes' upper corner, with a thin line to ``xy`` (data).

    Notes never overlap each other, the legend (drawn below the axes, :func:`_legend_below`) or the
    axes' labels: they are stacked ``_NOTE_STEP_PT`` apart from the corner, inside the axes, and
    grow away from the tick labels (rightwards from the left corner). Drawn with parse_math=False.
    """
    from matplotlib.text import OffsetFrom

    left = corner == "left"
    anchor = OffsetFrom(ax, (0.0 if left else 1.0, 1.0), unit="points")
    offset = ((6.0 if left else -6.0), -6.0 - _NOTE_STEP_PT * k)
    props = {} if xy is None else {"arrowprops": dict(arrowstyle="-", color=color, lw=0.6, alpha=0.6,
                                                      shrinkA=0, shrinkB=3)}
    a = ax.annotate(text, xy=(0, 0) if xy is None else xy, xycoords="data", xytext=offset, textcoords=anchor,
                    ha="left" if left else "right", va="top", fontsize=fontsize, color=color, parse_math=False,
                    annotation_clip=False, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85),
                    **props)
    a.set_in_layout(False)
    return a


def _legend_below(fig: Figure, ax, ncols: int | None = None) -> None:
    """The axes' legend under the figure (constrained layout makes room): it covers no data and
    no note. Entries are drawn as written (parse_math=False)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    leg = fig.legend(handles, labels, loc="outside lower center", fontsize=8,
                     ncols=ncols or min(len(labels), 3), frameon=False)
    for t in leg.get_texts():
        t.set_parse_math(False)


def _fit_side_by_side(ax, labels: Sequence[str], fontsize: float) -> bool:
    """Whether ``labels`` fit side by side under the axes, one per equal slot (measured as drawn:
    matplotlib's own text metrics, no drawing; the axes are taken as 85 % of the figure's width)."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    if not labels:
        return True
    font = FontProperties(size=fontsize)
    widest_pt = max(TextToPath().get_text_width_height_descent(t, font, ismath=False)[0] for t in labels)
    slot_pt = 0.85 * ax.figure.get_figwidth() * 72.0 / len(labels)
    return widest_pt + 4.0 <= slot_pt


def _labelled(runs: Sequence[RunAnalysis], labels: Sequence[str] | None) -> list[tuple[str, RunAnalysis]]:
    if labels is None:
        labels = [""] * len(runs) if len(runs) == 1 else [chr(ord("A") + i) for i in range(len(runs))]
    return list(zip(labels, runs))


def min_distance(runs: Sequence[RunAnalysis], labels: Sequence[str] | None = None) -> Figure:
    """Minimum pairwise distance over time against min_separation and d_safe (paper Fig. 7a/b)."""
    fig = _fig()
    ax = fig.add_subplot()
    for (label, r), color in zip(_labelled(runs, labels), _RUN_COLORS):
        ax.plot(r.t_s, r.separation.per_tick_m, color=color, lw=1.0,
                label=f"{label} minimum pairwise distance".strip())
        s = r.separation
        if np.isfinite(s.min_m):
            ax.plot([s.t_s], [s.min_m], "o", color=color, ms=5)
            _note(ax, len(ax.texts), f"{label + ': ' if label else ''}closest {s.min_m:.3f} m, "
                  f"{_name(r, s.drones[0])}–{_name(r, s.drones[1])} at {s.t_s:.2f} s", (s.t_s, s.min_m), color)
    r0 = runs[0]
    ax.axhline(r0.min_separation_m, color="tab:red", ls="--", lw=1.2, label=f"min separation {r0.min_separation_m:g} m")
    ax.axhline(r0.d_safe_m, color="tab:orange", ls=":", lw=1.2, label=f"d_safe {r0.d_safe_m:g} m")
    ax.set_xlabel("show time [s]")
    ax.set_ylabel("distance [m]")
    ax.set_title("Closest pair over time")
    ax.set_ylim(bottom=0, top=ax.get_ylim()[1] * 1.25)  # headroom for the notes
    ax.grid(alpha=0.3)
    _legend_below(fig, ax, 4)
    return fig


def fence_distance(runs: Sequence[RunAnalysis], labels: Sequence[str] | None = None) -> Figure:
    """Distance of the worst drone to the outer geofence over time (paper Fig. 10)."""
    fig = _fig()
    ax = fig.add_subplot()
    for (label, r), color in zip(_labelled(runs, labels), _RUN_COLORS):
        ax.plot(r.t_s, r.fence.per_tick_m, color=color, lw=1.0, label=f"{label} closest drone to the fence".strip())
        if np.isfinite(r.fence.min_m):
            ax.plot([r.fence.t_s], [r.fence.min_m], "o", color=color, ms=5)
            face = f", {r.fence.face.replace('_', ' ')} face" if r.fence.face else ""
            _note(ax, len(ax.texts), f"{label + ': ' if label else ''}closest {r.fence.min_m:.3f} m, "
                  f"{_name(r, r.fence.drone)}{face} at {r.fence.t_s:.2f} s", (r.fence.t_s, r.fence.min_m), color)
    r0 = runs[0]
    ax.axhline(0.0, color="tab:red", ls="--", lw=1.2, label="outer fence")
    if r0.fence_box_m and r0.inner_box_m:
        margin = r0.inner_box_m[0][0] - r0.fence_box_m[0][0]
        ax.axhline(margin, color="tab:orange", ls=":", lw=1.2, label=f"inner fence ({margin:g} m in)")
    ax.set_xlabel("show time [s]")
    ax.set_ylabel("signed distance [m] (negative: outside)")
    ax.set_title("Distance to the geofence (the ground is not a fence)")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.25 * (hi - lo))  # headroom for the notes
    ax.grid(alpha=0.3)
    _legend_below(fig, ax, 4)
    return fig


def _pick(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(int)) if n else np.zeros(0, int)


def paths(r: RunAnalysis) -> Figure:
    """Top (x–y) and side (x–z) views of flown against desired paths (paper Fig. 7c/d)."""
    fig = _fig(10.0, 4.6)
    axes = [fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)]
    drones = _pick(r.n_drones, MAX_PATHS)
    # Always draw the pair that came closest.
    extra = [d for d in r.separation.drones if d >= 0 and d not in drones]
    drones = np.concatenate([drones, np.asarray(extra, dtype=int)]).astype(int)
    ticks = _pick(r.n_ticks, MAX_PATH_POINTS)
    flown = r.positions_m[ticks][:, drones] if r.n_ticks else np.zeros((0, len(drones), 3))
    desired = r.desired_m[ticks][:, drones] if r.n_ticks else np.zeros((0, len(drones), 3))
    lw = 1.0 if len(drones) <= 10 else 0.5
    named = len(drones) <= MAX_NAMED_PATHS
    from matplotlib.lines import Line2D

    colors = []
    for ax, (a, b), name in zip(axes, ((0, 1), (0, 2)), ("top view (x–y)", "side view (x–z)")):
        for k in range(len(drones)):
            line, = ax.plot(flown[:, k, a], flown[:, k, b], lw=lw, alpha=0.85)
            ax.plot(desired[:, k, a], desired[:, k, b], lw=lw * 0.8, ls="--", color=line.get_color(), alpha=0.5)
            if ax is axes[0]:
                colors.append(line.get_color())
        if r.fence_box_m:
            lo, hi = r.fence_box_m
            ax.add_patch(Rectangle((lo[a], lo[b]), hi[a] - lo[a], hi[b] - lo[b], fill=False, ec="tab:red", lw=1.2))
        if r.inner_box_m:
            lo, hi = r.inner_box_m
            ax.add_patch(Rectangle((lo[a], lo[b]), hi[a] - lo[a], hi[b] - lo[b], fill=False, ec="tab:orange",
                                   lw=0.8, ls=":"))
        s = r.separation
        if s.tick_index >= 0:
            p = r.positions_m[s.tick_index, list(s.drones)]
            ax.plot(p[:, a], p[:, b], "x", color="black", ms=7, mew=1.5)
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
    # the legend: what each line style and mark is, and which colour is which drone (up to 10)
    handles = [Line2D([], [], color="0.3", lw=1.0, label="flown"),
               Line2D([], [], color="0.3", lw=0.8, ls="--", alpha=0.6, label="desired"),
               Line2D([], [], color="tab:red", lw=1.2, label="outer fence"),
               Line2D([], [], color="tab:orange", lw=0.8, ls=":", label="inner fence (controller's)")]
    if r.separation.tick_index >= 0:
        i, j = r.separation.drones
        handles.append(Line2D([], [], color="black", marker="x", ls="none", ms=7, mew=1.5,
                              label=f"closest pair {_name(r, i)}–{_name(r, j)} ({r.separation.min_m:.3f} m)"))
    if named:
        handles += [Line2D([], [], color=c, lw=2.0, label=_name(r, int(d))) for c, d in zip(colors, drones)]
    leg = fig.legend(handles=handles, loc="outside lower center", fontsize=8, frameon=False,
                     ncols=min(len(handles), 5))
    for t in leg.get_texts():
        t.set_parse_math(False)
    shown = f"{len(drones)} of {r.n_drones} drones" if len(drones) < r.n_drones else f"{r.n_drones} drones"
    colours = "one colour per drone" if named else "colours: drones, not named (more than " \
        f"{MAX_NAMED_PATHS})"
    fig.suptitle(f"Flown against desired paths, {shown}; {colours}", fontsize=10)
    return fig


def _per_drone(ax, r: RunAnalysis, values: Sequence[np.ndarray], names: Sequence[str], ylabel: str) -> None:
    """Grouped bars for a few drones, sorted profiles for many."""
    n = r.n_drones
    if n <= MAX_BARS:
        x = np.arange(n)
        width = 0.8 / len(values)
        for k, (v, label) in enumerate(zip(values, names)):
            ax.bar(x + (k - (len(values) - 1) / 2) * width, np.nan_to_num(v), width, label=label)
        labels = [_name(r, i) for i in range(n)]
        ax.set_xticks(x, labels, rotation=90 if n > 12 or not _fit_side_by_side(ax, labels, 7.0) else 0,
                      fontsize=7, parse_math=False)
    else:
        order = np.argsort(-np.nan_to_num(values[0], nan=-np.inf))
        for v, label in zip(values, names):
            ax.plot(np.arange(n), np.asarray(v)[order], lw=1.2, label=f"{label} (sorted by {names[0]})")
        for rank in range(min(5, n)):  # name the worst few, a stack in the low (right) corner
            i = int(order[rank])
            _note(ax, rank, f"{rank + 1}. {_name(r, i)} {float(np.nan_to_num(values[0][i])):.3f}", corner="right",
                  fontsize=7)
        ax.set_xlabel(f"drones, worst first ({n})")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    _legend_below(ax.figure, ax)


def tracking(r: RunAnalysis) -> Figure:
    """Tracking error per drone: RMS and maximum distance from the desired position."""
    fig = _fig()
    ax = fig.add_subplot()
    _per_drone(ax, r, [r.tracking.rms_m, r.tracking.max_m], ["RMS", "max"], "tracking error [m]")
    ax.set_title("Tracking error per drone")
    return fig


def solve_time_histogram(runs: Sequence[RunAnalysis], labels: Sequence[str] | None = None) -> Figure:
    """Distribution of LP solve times with the deadline and the misses (paper Fig. 12's measure)."""
    fig = _fig()
    ax = fig.add_subplot()
    deadline_ms = runs[0].solve.deadline_s * 1e3
    top = max([deadline_ms * 1.1] + [float(np.max(r.solve.samples_s)) * 1e3 * 1.02
                                     for r in runs if r.solve.samples_s.size])
    bins = np.linspace(0.0, top, 80)
    for (label, r), color in zip(_labelled(runs, labels), _RUN_COLORS):
        s = r.solve
        if s.samples_s.size == 0:
            continue
        text = (f"{label} p50 {s.p50_s * 1e3:.2f} ms, p99 {s.p99_s * 1e3:.2f} ms, max {s.max_s * 1e3:.2f} ms, "
                f"{s.n_over_deadline} over deadline").strip()
        ax.hist(s.samples_s * 1e3, bins=bins, color=color, alpha=0.6 if len(runs) > 1 else 0.85, label=text)
    ax.axvline(deadline_ms, color="tab:red", ls="--", lw=1.2, label=f"deadline {deadline_ms:g} ms")
    ax.set_yscale("log")
    ax.set_xlabel("LP build + solve time [ms]")
    ax.set_ylabel("solves")
    ax.set_title("LP solve time (all drones, all ticks)")
    ax.grid(alpha=0.3)
    _legend_below(fig, ax, 1)
    return fig


def _timeline_image(mask: np.ndarray) -> np.ndarray:
    """(N, ≤ MAX_TIMELINE_COLUMNS) from a (T, N) bool mask: a column is True if any tick in it is."""
    t = mask.shape[0]
    if t <= MAX_TIMELINE_COLUMNS:
        return mask.T
    edges = np.linspace(0, t, MAX_TIMELINE_COLUMNS + 1).astype(int)
    return np.logical_or.reduceat(mask, edges[:-1], axis=0).T


def localization_timeline(r: RunAnalysis) -> Figure:
    """When each drone had a fresh pose (green) or not (red)."""
    n = r.n_drones
    fig = _fig(9.0, min(2.0 + 0.18 * n, 7.0))
    ax = fig.add_subplot()
    lost = _timeline_image(~np.asarray(r.localized, dtype=bool))
    t0 = r.t_s[0] if r.n_ticks else 0.0
    t1 = r.t_s[-1] if r.n_ticks else 1.0
    from matplotlib.colors import ListedColormap

    ax.imshow(lost.astype(float), aspect="auto", interpolation="nearest", cmap=ListedColormap(["#3a9a4a", "#d62728"]),
              vmin=0, vmax=1, extent=(t0, t1 if t1 > t0 else t0 + 1, n - 0.5, -0.5))
    if n <= 30:
        ax.set_yticks(np.arange(n), [_name(r, i) for i in range(n)], fontsize=7, parse_math=False)
    else:
        ax.set_ylabel(f"drone index (0–{n - 1})")
    share = r.localization.share_localized
    worst = int(np.nanargmin(share)) if np.isfinite(share).any() else -1
    extra = f"; worst {_name(r, worst)} {share[worst] * 100:.1f}%" if worst >= 0 else ""
    ax.set_title(f"Localization (green fresh pose, red lost): {len(r.localization.losses)} losses{extra}",
                 parse_math=False)
    ax.set_xlabel("show time [s]")
    return fig


def constraint_activity(r: RunAnalysis) -> Figure:
    """Share of each drone's LP ticks with each constraint family active (heat map)."""
    n = r.n_drones
    fig = _fig(7.0, min(2.0 + 0.2 * n, 8.0))
    ax = fig.add_subplot()
    share = np.asarray(r.activity.share, dtype=float) * 100.0
    im = ax.imshow(np.nan_to_num(share), aspect="auto", interpolation="nearest", cmap="viridis", vmin=0, vmax=100)
    ax.set_xticks(np.arange(len(r.activity.flags)), r.activity.flags)
    if n <= 30:
        ax.set_yticks(np.arange(n), [_name(r, i) for i in range(n)], fontsize=7, parse_math=False)
        for i in range(n):
            for j in range(share.shape[1]):
                v = share[i, j]
                ax.text(j, i, "—" if not np.isfinite(v) else f"{v:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if (np.isfinite(v) and v < 60) else "black")
    else:
        ax.set_ylabel(f"drone index (0–{n - 1})")
    fig.colorbar(im, ax=ax, label="% of ticks the LP ran")
    ax.set_title("Constraint activity per drone")
    return fig


def report_figures(r: RunAnalysis) -> dict[str, bytes]:
    """All figures of one run, PNG-encoded, in report order."""
    return {
        "min_distance": to_png(min_distance([r])),
        "fence_distance": to_png(fence_distance([r])),
        "paths": to_png(paths(r)),
        "tracking": to_png(tracking(r)),
        "solve_time": to_png(solve_time_histogram([r])),
        "localization": to_png(localization_timeline(r)),
        "constraint_activity": to_png(constraint_activity(r)),
    }


def comparison_figures(a: RunAnalysis, b: RunAnalysis, labels: Sequence[str] = ("A", "B")) -> dict[str, bytes]:
    """Overlays of two runs."""
    return {
        "min_distance": to_png(min_distance([a, b], labels)),
        "fence_distance": to_png(fence_distance([a, b], labels)),
        "solve_time": to_png(solve_time_histogram([a, b], labels)),
    }
