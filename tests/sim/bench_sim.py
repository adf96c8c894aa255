"""Simulator speed: physics steps per second for N drones (not a test; no timing asserts).

Run: ``python -m tests.sim.bench_sim``. Prints, for N = 5, 50, 500, 1000 at 400 Hz, the steps per
second of the bare physics (QuadPhysics.step) and of the whole SimFleet (delay line, gusts,
sensors, dropouts) under the ``lab`` and ``harsh`` presets, and the real-time factor (steps/s ÷ 400).
"""

from __future__ import annotations

import time

import numpy as np

from showctl.fleet.sim import SimFleet
from showctl.platform.profile import PlatformProfile
from showctl.sim.physics import PhysicsState, QuadPhysics
from showctl.sim.truth import TruthModel


def bench_physics(n: int, steps: int) -> float:
    prof = PlatformProfile()
    homes = np.column_stack([np.arange(n) * 2.0, np.zeros(n), np.ones(n)])
    ph = QuadPhysics(PhysicsState.at_rest(homes), TruthModel.from_profile(prof, n), 1 / 400)
    u = np.tile([0.05, -0.03, 0.2, 0.1], (n, 1))
    t0 = time.perf_counter()
    for _ in range(steps):
        ph.step(u)
    return steps / (time.perf_counter() - t0)


def bench_fleet(n: int, steps: int, preset: str) -> float:
    prof = PlatformProfile()
    homes = np.column_stack([np.arange(n) * 2.0, np.zeros(n), np.ones(n)])
    f = SimFleet(homes, prof, preset, seed=0)
    u = np.tile([0.05, -0.03, 0.2, 0.1], (n, 1))
    t0 = time.perf_counter()
    for k in range(steps // 10):  # control at 40 Hz: 10 physics steps per tick
        t = k / 40.0
        f.read_state(t)
        f.send(t, u)
    return (steps // 10) * 10 / (time.perf_counter() - t0)


def main() -> None:
    print(f"{'N':>6} {'physics steps/s':>16} {'fleet lab steps/s':>18} {'fleet harsh steps/s':>20} {'RTF lab':>8}")
    for n in (5, 50, 500, 1000):
        steps = 4000 if n <= 50 else 1000
        p = bench_physics(n, steps)
        fl = bench_fleet(n, steps, "lab")
        fh = bench_fleet(n, steps, "harsh")
        print(f"{n:>6} {p:>16.0f} {fl:>18.0f} {fh:>20.0f} {fl / 400:>8.1f}")


if __name__ == "__main__":
    main()
