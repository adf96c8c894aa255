"""Every export, read back: the same positions at the same show times, within each format's
resolution and 1 ms (issue 17 items 2 and 3).

Resolutions: ``.showc`` exact; ``.skyc`` 1 mm (cubic resampling within 0.25 mm, positions written
to the micrometre); Crazyswarm exact copies 1e-9 m, refits the 2 cm tolerance (float32 evaluation
included). "Within 1 ms": a position may differ by the resolution plus what 1 ms of motion covers,
and each drone's take-off starts at the same millisecond.
"""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from showctl.compiled import CompiledShow
from showctl.formats.crazyswarm import crazyswarm_export, read_crazyswarm_export, read_sidecar, write_crazyswarm
from showctl.formats.skyc import read_skyc, write_skyc
from showctl.trajectory import TrajectorySet

from .conftest import SAMPLE_SHOWS

STEP_S = 0.01  # read back every 10 ms
TIME_S = 1e-3


def _positions(trajs):
    """Positions (T, N, 3) at times t of a list of trajectories, as a function of t."""
    packed = TrajectorySet(trajs)
    return lambda t_s: packed.evaluate(t_s)[..., :3]


def _check(show: CompiledShow, backs: dict, t_s: np.ndarray) -> dict[str, float]:
    """Worst distance per format between its read-back ``back(t)`` (T, N, 3) and the show at
    times t, each within its resolution plus 1 ms of motion, take-offs at the same millisecond.

    Args:
        backs: format name → (back, resolution_m).
    In chunks of time, the show evaluated once a chunk for every format (a 500-drone show at every
    10 ms is 12 million positions).
    """
    worst = dict.fromkeys(backs, 0.0)
    up = {name: np.full(show.n_drones, np.nan) for name in [*backs, "show"]}
    for t in np.array_split(t_s, max(1, t_s.size // 1000)):
        ref = show.trajectories.evaluate(t)[..., :3]
        speed = np.linalg.norm(show.trajectories.evaluate(t, 1)[..., :3], axis=-1)
        zs = {"show": ref[..., 2]}
        for name, (back, resolution_m) in backs.items():
            got = back(t)
            err = np.linalg.norm(got - ref, axis=-1)
            assert np.all(err <= resolution_m + speed * TIME_S + 1e-9), f"{name}: {err.max():.6f} m"
            worst[name] = max(worst[name], float(err.max()))
            zs[name] = got[..., 2]
        for name, z in zs.items():  # the first time each drone is 1 cm above its home
            above = z > show.homes_m[None, :, 2] + 0.01
            first = np.where(above.any(axis=0), t[np.argmax(above, axis=0)], np.nan)
            up[name] = np.where(np.isnan(up[name]), first, up[name])
    for name in backs:
        assert np.all(np.abs(up[name] - up["show"]) <= TIME_S + 1e-9), f"{name}: take-offs at {up[name]} s"
    return worst


def _check_ms_grid(path) -> None:
    """Every segment boundary (and each drone's takeoffTime) on the whole-millisecond grid."""
    with zipfile.ZipFile(path) as zf:
        doc = json.loads(zf.read("show.json"))
    for d in doc["swarm"]["drones"]:
        tr = d["settings"]["trajectory"]
        ms = np.array([tr["takeoffTime"]] + [p[0] for p in tr["points"]]) * 1000
        assert np.abs(ms - np.round(ms)).max() < 1e-6


def _every_way(show: CompiledShow, tmp, time_origin=None, crazyswarm=True, refit=None, showc=True) -> dict[str, float]:
    """Export ``show`` every way (``refit``: its default Crazyswarm export, when already made) and
    check each read-back; the worst error per format."""
    t0 = 0.0 if time_origin is None else (show.start_s if time_origin == "start" else float(time_origin))
    t = np.arange(t0, show.end_s + 0.5, STEP_S)
    backs = {}
    if showc:  # showctl's own file (its JSON of swarm_500's 118,500 pieces takes 20 s; tests/choreo keep it)
        again = CompiledShow.load(show.save(tmp / "s.showc"))
        backs["showc"] = (lambda x: again.trajectories.evaluate(x)[..., :3], 1e-12)
    skyc = write_skyc(show, tmp / "s.skyc", time_origin=time_origin)
    _check_ms_grid(skyc)
    back = read_skyc(skyc, profile=show.profile)
    assert back.metadata["skyc_time_origin"]["show_time_s"] == t0 and back.metadata["skyc_frame"] == "stage"
    # the file's clock starts at the origin: its time t is show time t0 + t
    backs["skyc"] = (lambda x: back.trajectories.evaluate(x - t0)[..., :3], 1e-3)
    if crazyswarm:
        ways = [("crazyswarm", {}, 0.02), ("crazyswarm exact", {"max_pieces": 10**6}, 1e-9)]
        if show.n_drones > 50:  # exact copies are proven on the smaller shows; swarm_500's are 40 s more
            ways = ways[:1]
        for name, options, res in ways:
            folder = tmp / name.replace(" ", "_")
            export = refit if (refit is not None and not options) else \
                crazyswarm_export(show, time_origin=time_origin, **options)
            write_crazyswarm(show, folder, export=export)
            assert read_sidecar(folder)["time_origin"]["show_time_s"] == t0
            trajs = read_crazyswarm_export(folder)
            assert list(trajs) == list(show.drone_names)
            backs[name] = (_positions(list(trajs.values())), res)
    return _check(show, backs, t)


def test_intro_5_round_trips_every_way(intro_5, intro_5_export, tmp_path):
    errs = _every_way(intro_5, tmp_path, refit=intro_5_export)
    assert errs["showc"] == 0.0 and errs["skyc"] < 1e-3 and errs["crazyswarm exact"] < 1e-9
    assert 0 < errs["crazyswarm"] <= 0.02


def test_an_explicit_time_origin_moves_every_files_zero(intro_5, tmp_path):
    _every_way(intro_5, tmp_path, time_origin="start", crazyswarm=False)
    export = crazyswarm_export(intro_5, time_origin="start", max_pieces=10**6)
    assert export.durations_s[0].sum() == pytest.approx(intro_5.end_s - 0.5)  # no leading hold: t = 0 is the first beat


HEAVY = os.environ.get("SHOWCTL_HEAVY") == "1"
"""swarm_500's round trip takes about 130 s on 2 cores: over the full command's budget, so it runs
when asked for (``SHOWCTL_HEAVY=1``); the other sample shows run in the full command."""


@pytest.mark.slow
@pytest.mark.parametrize("path", [p if p.stem != "swarm_500" or HEAVY else
                                  pytest.param(p, marks=pytest.mark.skip(reason="SHOWCTL_HEAVY=1 runs it (130 s)"))
                                  for p in SAMPLE_SHOWS], ids=lambda p: p.stem)
def test_every_sample_show_round_trips_every_way(path, tmp_path):
    from showctl.choreo import load_show

    show = load_show(path)
    errs = _every_way(show, tmp_path, showc=False)  # the interchange formats
    assert errs["skyc"] < 1e-3 and errs["crazyswarm"] <= 0.02 and errs.get("crazyswarm exact", 0.0) < 1e-9
