"""The paper's Fig. 12 experiment: solve time of random LPs with 5 … 5000 safe-distance rows.

Random inputs (one LP = one drone): own position uniform in a 20 × 20 × 10 m box
(x, y ∈ [−10, 10], z ∈ [0, 10]), yaw uniform in (−π, π]; desired position within 2 m of it,
desired yaw within ±0.5 rad; own and desired velocity uniform in the 3 m/s ball, yaw rates
uniform in ±0.5 rad/s; the m other drones uniform in a cube centred on the drone with volume
8·m m³ (about one drone per 8 m³). Velocity-level constraints, d_safe 1 m, a_max 0.2 m/s²,
no geofence, fresh pose — so the LP has exactly m soft rows unless pruning is on.

A batched backend (``vertex``) is timed as it runs in the controller: many of these LPs, each one
drone with its own m peers (an explicit peer list, :class:`PeerLists`, so no LP sees another's
peers), built in one ``build_batch`` call and solved in one ``solve_batch`` call; it reports the
batch's time divided by its LPs. The batched LPs are the same LPs as the one-at-a-time ones, row
for row (tested).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from showctl.control.backends import get_backend
from showctl.control.build import build_batch
from showctl.control.config import ControllerConfig
from showctl.control.inputs import ControlInputs, SharedStates


def _ball(rng: np.random.Generator, radius: float, size: int) -> np.ndarray:
    d = rng.normal(size=(size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * radius * rng.uniform(0, 1, size=(size, 1)) ** (1 / 3)


def random_lp_inputs(n_constraints: int, rng: np.random.Generator) -> ControlInputs:
    """One random LP's inputs as documented in the module docstring."""
    own = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(0, 10)])
    yaw = rng.uniform(-np.pi, np.pi)
    pose = np.concatenate([own, [yaw]])
    desired = np.concatenate([own + _ball(rng, 2.0, 1)[0], [yaw + rng.uniform(-0.5, 0.5)]])
    vel = np.concatenate([_ball(rng, 3.0, 1)[0], [rng.uniform(-0.5, 0.5)]])
    dvel = np.concatenate([_ball(rng, 3.0, 1)[0], [rng.uniform(-0.5, 0.5)]])
    side = (8.0 * n_constraints) ** (1 / 3)
    peers = own + rng.uniform(-side / 2, side / 2, size=(n_constraints, 3))
    shared = SharedStates(np.arange(1, n_constraints + 1), peers, np.zeros(n_constraints))
    return ControlInputs(0.0, np.array([0]), pose[None], vel[None], np.zeros(1), desired[None], dvel[None], shared)


@dataclass(frozen=True)
class PeerLists(SharedStates):
    """Shared states in which row j is a peer of own drone ``owner[j]`` only (build_batch's
    candidate search honours it): independent LPs in one batch."""

    owner: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        super().__post_init__()
        owner = np.asarray(self.owner, dtype=np.int64).reshape(-1)
        if owner.shape != (self.n,):
            raise ValueError(f"owner must be ({self.n},), got {owner.shape}")
        object.__setattr__(self, "owner", owner)


def batch_of(lps: list[ControlInputs]) -> ControlInputs:
    """Independent one-drone LPs as one batch: drone k keeps exactly LP k's peers (ids renumbered
    so no drone and peer share an id)."""
    sizes = np.array([lp.shared.n for lp in lps], dtype=np.int64)
    base = np.concatenate([[0], np.cumsum(sizes + 1)[:-1]])
    own_ids = base
    peer_ids = np.concatenate([b + 1 + np.arange(s) for b, s in zip(base, sizes)]) if lps else np.zeros(0, np.int64)
    shared = PeerLists(
        peer_ids, np.concatenate([lp.shared.positions_m for lp in lps]),
        np.concatenate([lp.shared.stamps_s for lp in lps]), owner=np.repeat(np.arange(len(lps)), sizes),
    )
    cat = lambda name: np.concatenate([getattr(lp, name) for lp in lps])  # noqa: E731
    return ControlInputs(lps[0].t_s, own_ids, cat("pose"), cat("velocity"), cat("pose_stamp_s"),
                         cat("desired_pose"), cat("desired_velocity"), shared)


BATCH_ROWS = 100_000
"""Peer rows per timed batch (1000 LPs of 5 or 50 rows in one batch, 200 of 500, 20 of 5000; the
controller batches all its drones). It was 25,000 while larger batches of large LPs built slower per
row; since build_batch prefilters in cache-sized chunks they do not (measured at 5000 rows, pruned:
5 LPs per batch 0.60 ms per LP, 10 LPs 0.48, 20 LPs 0.42; unpruned 1.42 and 1.33)."""
MIN_SAMPLES = 5
"""A batched backend is timed over at least this many batches (repeating the LPs if needed)."""


BENCH_CONFIG = ControllerConfig(d_safe_m=1.0, a_max_mps2=(0.2, 0.2, 0.2), fence=None, avoidance="none")  # the paper's LP: safe-distance rows only


@dataclass
class LPBenchRow:
    """Timings for one backend at one size (milliseconds per LP)."""

    backend: str
    n_constraints: int
    n_lps: int
    build_median_ms: float
    build_p95_ms: float
    solve_median_ms: float
    solve_p95_ms: float
    total_median_ms: float
    rows_after_pruning: float
    batched: bool
    failures: int

    batch_size: int = 1
    """LPs per timed batch (1: one at a time)."""

    def as_dict(self) -> dict:
        return asdict(self)


def _time_batched(backend, inputs: list[ControlInputs], config, progress=None) -> tuple:
    """Per-LP build and solve times of batches of ``inputs`` (batch time / LPs, one sample per batch)."""
    n_lps = len(inputs)
    size = max(1, inputs[0].shared.n)
    per = max(1, min(n_lps, BATCH_ROWS // size))
    chunks = [inputs[k:k + per] for k in range(0, n_lps, per)]
    combined = [batch_of(c) for c in chunks]
    repeats = max(1, -(-MIN_SAMPLES // len(chunks)))
    build_t, solve_t, rows, failures = [], [], np.zeros(n_lps), 0
    for rep in range(repeats):
        k0 = 0
        for chunk, inp in zip(chunks, combined):
            t0 = time.perf_counter()
            batch, _, _ = build_batch(inp, config)
            t1 = time.perf_counter()
            sol = backend.solve_batch(batch)
            t2 = time.perf_counter()
            build_t.append((t1 - t0) / len(chunk))
            solve_t.append((t2 - t1) / len(chunk))
            if rep == 0:
                rows[k0:k0 + len(chunk)] = np.diff(batch.soft_offsets)
                failures += int(np.count_nonzero(~sol.ok))
                if progress:
                    progress(len(chunk))
            k0 += len(chunk)
    return np.array(build_t), np.array(solve_t), rows, failures, per


def run_lp_bench(
    sizes: list[int], n_lps: int, backends: list[str], seed: int = 0, prune: bool = False,
    progress=None, batch: bool = True,
) -> list[LPBenchRow]:
    """Time building and solving ``n_lps`` random LPs per size and backend (same LPs for all).

    Args:
        progress: optional callable(advance: int) for a progress bar.
        batch: time batched backends on batches of LPs (False: one LP at a time, like the others).
    """
    out: list[LPBenchRow] = []
    use_batches = bool(batch)  # (``batch`` is reused below for the LP batches themselves)
    config = BENCH_CONFIG.model_copy(update={"prune_redundant": prune})
    for size in sizes:
        rng = np.random.default_rng(seed + size)
        inputs = [random_lp_inputs(size, rng) for _ in range(n_lps)]
        for name in backends:
            backend = get_backend(name)
            if use_batches and backend.batched:
                build_t, solve_t, rows, failures, per = _time_batched(backend, inputs, config, progress)
                out.append(_row(name, size, n_lps, build_t, solve_t, rows, failures, batched=True, batch_size=per))
                continue
            build_t = np.empty(n_lps)
            solve_t = np.empty(n_lps)
            rows = np.empty(n_lps)
            failures = 0
            for k, inp in enumerate(inputs):
                t0 = time.perf_counter()
                batch, _, _ = build_batch(inp, config)
                t1 = time.perf_counter()
                sol = backend.solve_batch(batch)
                t2 = time.perf_counter()
                build_t[k], solve_t[k] = t1 - t0, t2 - t1
                rows[k] = batch.soft_offsets[-1]
                failures += int(not sol.ok[0])
                if progress:
                    progress(1)
            out.append(_row(name, size, n_lps, build_t, solve_t, rows, failures, batched=False))
    return out


def _row(name: str, size: int, n_lps: int, build_t: np.ndarray, solve_t: np.ndarray, rows: np.ndarray,
         failures: int, **extra) -> LPBenchRow:
    """A result row from per-LP build and solve times (s)."""
    total = build_t + solve_t
    return LPBenchRow(
        backend=name, n_constraints=size, n_lps=n_lps,
        build_median_ms=float(np.median(build_t) * 1e3), build_p95_ms=float(np.percentile(build_t, 95) * 1e3),
        solve_median_ms=float(np.median(solve_t) * 1e3), solve_p95_ms=float(np.percentile(solve_t, 95) * 1e3),
        total_median_ms=float(np.median(total) * 1e3), rows_after_pruning=float(np.mean(rows)),
        failures=failures, **extra,
    )
