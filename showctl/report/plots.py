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
            ax.annotate(f"{s.min_m:.3f} m  {_name(r, s.drones[0])}–{_name(r, s.drones[1])}", (s.t_s, s.min_m),
                        textcoords="offset points", xytext=(6, -12), fontsize=8, color=color, parse_math=False)
    r0 = runs[0]
    ax.axhline(r0.min_separation_m, color="tab:red", ls="--", lw=1.2, label=f"min separation {r0.min_separation_m:g} m")
    ax.axhline(r0.d_safe_m, color="tab:orange", ls=":", lw=1.2, label=f"d_safe {r0.d_safe_m:g} m")
    ax.set_xlabel("show time [s]")
    ax.set_ylabel("distance [m]")
    ax.set_title("Closest pair over time")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def fence_distance(runs: Sequence[RunAnalysis], labels: Sequence[str] | None = None) -> Figure:
    """Distance of the worst drone to the outer geofence over time (paper Fig. 10)."""
    fig = _fig()
    ax = fig.add_subplot()
    for (label, r), color in zip(_labelled(runs, labels), _RUN_COLORS):
        ax.plot(r.t_s, r.fence.per_tick_m, color=color, lw=1.0, label=f"{label} closest drone to the fence".strip())
        if np.isfinite(r.fence.min_m):
            ax.plot([r.fence.t_s], [r.fence.min_m], "o", color=color, ms=5)
            ax.annotate(f"{r.fence.min_m:.3f} m  {_name(r, r.fence.drone)}", (r.fence.t_s, r.fence.min_m),
                        textcoords="offset points", xytext=(6, -12), fontsize=8, color=color, parse_math=False)
    r0 = runs[0]
    ax.axhline(0.0, color="tab:red", ls="--", lw=1.2, label="outer fence")
    if r0.fence_box_m and r0.inner_box_m:
        margin = r0.inner_box_m[0][0] - r0.fence_box_m[0][0]
        ax.axhline(margin, color="tab:orange", ls=":", lw=1.2, label=f"inner fence ({margin:g} m in)")
    ax.set_xlabel("show time [s]")
    ax.set_ylabel("signed distance [m] (negative: outside)")
    ax.set_title("Distance to the geofence")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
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
    for ax, (a, b), name in zip(axes, ((0, 1), (0, 2)), ("top view (x–y)", "side view (x–z)")):
        for k in range(len(drones)):
            line, = ax.plot(flown[:, k, a], flown[:, k, b], lw=lw, alpha=0.85)
            ax.plot(desired[:, k, a], desired[:, k, b], lw=lw * 0.8, ls="--", color=line.get_color(), alpha=0.5)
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
    shown = f"{len(drones)} of {r.n_drones} drones" if len(drones) < r.n_drones else f"{r.n_drones} drones"
    fig.suptitle(f"Flown (solid) against desired (dashed) paths, {shown}; × closest pair; fence red",
                 fontsize=10)
    return fig


def _per_drone(ax, r: RunAnalysis, values: Sequence[np.ndarray], names: Sequence[str], ylabel: str) -> None:
    """Grouped bars for a few drones, sorted profiles for many."""
    n = r.n_drones
    if n <= MAX_BARS:
        x = np.arange(n)
        width = 0.8 / len(values)
        for k, (v, label) in enumerate(zip(values, names)):
            ax.bar(x + (k - (len(values) - 1) / 2) * width, np.nan_to_num(v), width, label=label)
        ax.set_xticks(x, [_name(r, i) for i in range(n)], rotation=90 if n > 12 else 0, fontsize=7, parse_math=False)
    else:
        order = np.argsort(-np.nan_to_num(values[0], nan=-np.inf))
        for v, label in zip(values, names):
            ax.plot(np.arange(n), np.asarray(v)[order], lw=1.2, label=f"{label} (sorted by {names[0]})")
        for rank in range(min(5, n)):  # name the worst few
            i = int(order[rank])
            ax.annotate(_name(r, i), (rank, float(np.nan_to_num(values[0][i]))), fontsize=7,
                        textcoords="offset points", xytext=(4, 2 + 8 * rank), parse_math=False)
        ax.set_xlabel(f"drones, worst first ({n})")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)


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
    ax.legend(fontsize=8)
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
