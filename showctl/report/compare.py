"""Compare two runs (for example a rehearsal against the performance): key figures and deltas."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from showctl.report.analysis import RunAnalysis


@dataclass(frozen=True)
class FigureRow:
    """One key figure of both runs.

    Attributes:
        label: what it is. unit: its unit (``m``, ``ms``, ``%``, ``count``).
        a / b: the value in run A and run B (NaN when unknown).
        better: ``"lower"`` or ``"higher"`` is better, or ``""`` when neither.
    """

    label: str
    unit: str
    a: float
    b: float
    better: str = ""

    @property
    def delta(self) -> float:
        """b − a."""
        return self.b - self.a

    @property
    def worse_in_b(self) -> bool:
        """B is worse than A by this figure."""
        if not (math.isfinite(self.a) and math.isfinite(self.b)):
            return False
        return (self.better == "lower" and self.b > self.a) or (self.better == "higher" and self.b < self.a)


@dataclass(frozen=True)
class Comparison:
    """Run A against run B."""

    a: RunAnalysis
    b: RunAnalysis
    rows: list[FigureRow]
    notes: list[str] = field(default_factory=list)

    def to_json_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "a": self.a.path, "b": self.b.path, "notes": list(self.notes),
            "verdicts": {"a": self.a.verdict, "b": self.b.verdict},
            "figures": [{"label": r.label, "unit": r.unit, "a": num(r.a), "b": num(r.b), "delta": num(r.delta),
                         "better": r.better, "worse_in_b": r.worse_in_b} for r in self.rows],
        }


def _nanmedian(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.median(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")


def _nanmax(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.max(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")


def _nanmin(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.min(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")


def key_figures(r: RunAnalysis) -> list[tuple[str, str, float, str]]:
    """(label, unit, value, better) for one run, in report order."""
    fallbacks = float(sum(v for k, v in r.status_counts.items() if k.startswith("FALLBACK")))
    return [
        ("minimum separation", "m", r.separation.min_m, "higher"),
        ("time below min separation", "s", float(sum(i.duration_s for i in r.separation.below_min_separation)), "lower"),
        ("time below d_safe", "s", float(sum(i.duration_s for i in r.separation.below_d_safe)), "lower"),
        ("minimum distance to outer fence", "m", r.fence.min_m, "higher"),
        ("tracking RMS, median drone", "m", _nanmedian(r.tracking.rms_m), "lower"),
        ("tracking RMS, worst drone", "m", _nanmax(r.tracking.rms_m), "lower"),
        ("tracking error, maximum", "m", _nanmax(r.tracking.max_m), "lower"),
        ("LP solve time p50", "ms", r.solve.p50_s * 1e3, "lower"),
        ("LP solve time p99", "ms", r.solve.p99_s * 1e3, "lower"),
        ("LP solve time max", "ms", r.solve.max_s * 1e3, "lower"),
        ("LP solves over deadline", "count", float(r.solve.n_over_deadline), "lower"),
        ("ticks past deadline", "count", float(r.solve.n_tick_deadline_misses), "lower"),
        ("localized, worst drone", "%", _nanmin(r.localization.share_localized) * 100.0, "higher"),
        ("localization losses", "count", float(len(r.localization.losses)), "lower"),
        ("LP fallbacks", "count", fallbacks, "lower"),
        ("safety events", "count", float(len(r.safety_events)), "lower"),
        ("duration logged", "s", (r.end_s - r.start_s) if r.n_ticks else float("nan"), ""),
    ]


def compare(a: RunAnalysis, b: RunAnalysis) -> Comparison:
    """Key figures of two runs side by side, with B − A."""
    rows = [FigureRow(la, unit, va, vb, better)
            for (la, unit, va, better), (_, _, vb, _) in zip(key_figures(a), key_figures(b))]
    notes = []
    if a.show_hash != b.show_hash:
        notes.append("the two logs ran different compiled shows (content hashes differ)")
    if a.n_drones != b.n_drones:
        notes.append(f"drone counts differ: {a.n_drones} against {b.n_drones}")
    for tag, r in (("A", a), ("B", b)):
        if r.truncated:
            notes.append(f"log {tag} is truncated: its figures cover the recorded part only")
    return Comparison(a, b, rows, notes)
