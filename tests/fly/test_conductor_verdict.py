"""The distributed conductor's verdict (`fly --distributed` exit code), from assembled records:
the same honest rules as a one-process fly (showctl.runtime.verdict), judged tick by tick."""

import numpy as np

from showctl.records import DroneMode
from showctl.runtime.conductor import _blank_row, _Judge, assemble_record
from showctl.runtime.summary import closest_pair
from showctl.runtime.verdict import flight_verdict


def rows_at(show, t_s, offset_m=None, mode=DroneMode.SHOW):
    want = show.trajectories.evaluate(t_s, 0)
    rows = []
    for i in range(show.n_drones):
        r = _blank_row()
        pose = want[i].copy()
        if offset_m is not None:
            pose[:3] += offset_m[i]
        r["true_pose"] = [pose.tolist()]
        r["est_pose"] = [pose.tolist()]
        r["desired_pose"] = [want[i].tolist()]
        r["mode"] = [int(mode)]
        rows.append(r)
    return rows


def judge_run(show, offset_m=None):
    j = _Judge(show)
    n = show.n_drones
    for k, t in enumerate(np.arange(0.0, show.end_s, 0.25)):
        rec = assemble_record(k, float(t), rows_at(show, float(t), offset_m))
        j.add(rec, np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))
    return j.acc.finish(1.0, n, 0)


def test_a_show_flown_as_planned_is_flown(hop_show):
    s = judge_run(hop_show)
    v = flight_verdict(s, list(hop_show.drone_names))
    assert v.flown, v.reasons
    assert abs(s.min_separation_m - 2.0) < 1e-6  # homes 2 m apart
    assert np.allclose(s.max_height_m, 1.2, atol=1e-6)


def test_tracking_beyond_the_bound_and_a_missing_landing_are_not_flown(hop_show):
    off = np.zeros((hop_show.n_drones, 3))
    off[2] = [0.0, 0.0, 0.5]  # cleo 0.5 m above her trajectory all show long (bound 0.3 m)
    s = judge_run(hop_show, off)
    v = flight_verdict(s, ["ana", "ben", "dan", "eva"])
    assert not v.flown
    assert any("tracked worse" in r and "cleo 0.50 m" in r for r in v.reasons), v.reasons
    assert any("not on the ground at the end: cleo" in r for r in v.reasons), v.reasons


def test_closest_pair_by_hand():
    pos = np.array([[0.0, 0, 0], [3.0, 4, 0], [np.nan, 0, 0], [3.0, 4, 1.5]])
    nearest, pair = closest_pair(pos)
    assert pair == (1.5, 1, 3)
    assert nearest[0] == 5.0 and np.isinf(nearest[2])
    assert closest_pair(pos[:1])[1] is None
