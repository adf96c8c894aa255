"""PNG plots of the paper's experiments (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_fig7(series, out_dir: Path, d_safe_m: float) -> list[Path]:
    """Distance between the two drones over time, one panel per (preset, model) — Fig. 7a/b."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    keys = sorted({(p, m) for p, m, _ in series})
    for preset, model in keys:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for (p, m, v), (t, d) in sorted(series.items()):
            if p == preset and m == model:
                ax.plot(t, d, label=f"{v:g} m/s")
        ax.axhline(d_safe_m, color="k", ls="--", lw=1, label="d_safe")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance between drones (m)")
        ax.set_title(f"Fig. 7 — {model}-level constraint, preset {preset}")
        ax.set_ylim(0, 6)
        ax.legend(loc="upper right")
        ax.grid(alpha=0.3)
        path = out_dir / f"fig7_{model}_{preset}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_geofence(rows, series, out_dir: Path) -> list[Path]:
    """Fig. 9 (violation vs a_max at 3 m/s), Fig. 10 (distance over time), Fig. 11 (vs speed)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    presets = sorted({r.preset for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for preset in presets:
        a_rows = sorted([r for r in rows if r.preset == preset and r.speed_mps == 3.0], key=lambda r: r.a_max_mps2)
        a = np.array([r.a_max_mps2 for r in a_rows])
        med = np.array([r.violation_median_m for r in a_rows])
        err = np.array([[r.violation_median_m - r.violation_min_m, r.violation_max_m - r.violation_median_m] for r in a_rows]).T
        axes[0].errorbar(a, med, yerr=err, marker="o", capsize=3, label=preset)
        v_rows = sorted([r for r in rows if r.preset == preset and r.a_max_mps2 == 0.2], key=lambda r: r.speed_mps)
        v = np.array([r.speed_mps for r in v_rows])
        axes[1].errorbar(v, [r.violation_median_m for r in v_rows],
                         yerr=np.array([[r.violation_median_m - r.violation_min_m, r.violation_max_m - r.violation_median_m] for r in v_rows]).T,
                         marker="o", capsize=3, label=preset)
    axes[0].set_xlabel("a_max (m/s²)")
    axes[0].set_ylabel("max violation (m)")
    axes[0].set_title("Fig. 9 — at 3 m/s")
    axes[1].set_xlabel("desired speed (m/s)")
    axes[1].set_title("Fig. 11 — a_max 0.2")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    path = out_dir / "fig9_fig11_geofence.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    for preset in presets:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for (p, a, v), (t, d) in sorted(series.items()):
            if p == preset and v == 3.0:
                ax.plot(t, d, label=f"a_max {a:g}")
        ax.axhline(0, color="k", lw=1, label="geofence")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance to geofence (m)")
        ax.set_title(f"Fig. 10 — 3 m/s, preset {preset}")
        ax.legend()
        ax.grid(alpha=0.3)
        path = out_dir / f"fig10_{preset}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
