"""Every TickRecord field and every Event survives a write and a read; Foxglove messages have
Foxglove's shapes; log time is show time."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from flightlog_synth import make_show, make_tick
from showctl.errors import LogError
from showctl.flightlog import FlightLogWriter, read_log
from showctl.flightlog import schemas
from showctl.records import Event, EventKind, TickRecord


def _ticks_with_holes(show, n_ticks: int) -> list[TickRecord]:
    rng = np.random.default_rng(1)
    out = []
    for k in range(n_ticks):
        r = make_tick(show, k, rng)
        r.true_pose[1] = np.nan  # flight-like: no truth for drone 1
        r.true_velocity[1, 2] = np.inf
        r.pose_age_s[2] = np.inf if k % 3 == 0 else r.pose_age_s[2]
        r.localized[2] = k % 5 != 0
        r.objective[0] = np.nan
        r.max_slack[0] = -0.0
        r.status[2] = 4 if k % 4 == 0 else 0
        r.active[1] = 31
        r.n_constraints[0] = 0
        r.mode[1] = 5
        r.nearest_m[0] = 1e-300
        r.solve_time_s[1] = 5e-324  # subnormal: bit-exact storage
        r.deadline_missed = k % 2 == 1
        out.append(r)
    return out


def _all_events(n: int) -> list[Event]:
    evs = []
    for k, kind in enumerate(EventKind):
        evs.append(Event(t_s=0.1 * k, kind=kind, drones=tuple(range(k % n)), message=f"event {kind.name} <&>",
                         value=float("nan") if k % 2 else 1.5 * k, limit=0.8 if k % 3 else float("nan"),
                         data={"k": k, "np": np.float64(2.5), "arr": np.arange(3), "nested": {"a": [1, 2]}}))
    return evs


def test_every_field_and_event_survives(tmp_path: Path) -> None:
    show = make_show(4, 3.0)
    recs = _ticks_with_holes(show, 60)
    events = _all_events(show.n_drones)
    cfg = {"rate_hz": 40.0, "preset": "paper", "seed": 7, "nested": {"x": [1, 2.5]}}
    path = tmp_path / "run.mcap"
    with FlightLogWriter(path, show, cfg) as w:
        for k, r in enumerate(recs):
            w.write_tick(r)
            if k < len(events):
                w.write_event(events[k])
    log = read_log(path)
    assert not log.truncated and log.n_skipped == 0
    assert log.n_ticks == len(recs) and log.n_drones == show.n_drones
    assert log.show is not None and log.show.content_hash() == show.content_hash()
    assert log.config == cfg
    assert log.info["show_hash"] == show.content_hash()
    np.testing.assert_array_equal(log.tick, [r.tick for r in recs])
    np.testing.assert_array_equal(log.t_s, [r.t_s for r in recs])
    np.testing.assert_array_equal(log.deadline_missed, [r.deadline_missed for r in recs])
    for name in schemas.TICK_ARRAY_FIELDS:
        got = getattr(log, name)
        want = np.stack([getattr(r, name) for r in recs])
        assert got.shape == want.shape, name
        assert got.dtype == schemas.memory_dtype(name), name
        # bit-exact, NaN and inf included
        np.testing.assert_array_equal(got, want, err_msg=name)
        if got.dtype.kind == "f":
            assert np.array_equal(np.signbit(got), np.signbit(want)), name
    # a row back as a TickRecord
    r5 = log.tick_record(5)
    assert r5.tick == 5 and r5.deadline_missed == recs[5].deadline_missed
    np.testing.assert_array_equal(r5.est_pose, recs[5].est_pose)
    # events: every kind, NaN value and limit, numpy data made JSON
    assert [e.kind for e in log.events] == [e.kind for e in events]
    for got_e, want_e in zip(log.events, events):
        assert got_e.t_s == want_e.t_s and got_e.drones == want_e.drones and got_e.message == want_e.message
        assert (math.isnan(got_e.value) and math.isnan(want_e.value)) or got_e.value == want_e.value
        assert (math.isnan(got_e.limit) and math.isnan(want_e.limit)) or got_e.limit == want_e.limit
        assert got_e.data == {"k": want_e.data["k"], "np": 2.5, "arr": [0, 1, 2], "nested": {"a": [1, 2]}}


def test_summary_lists_foxglove_and_showctl_schemas(tmp_path: Path) -> None:
    show = make_show(3, 2.0)
    path = tmp_path / "run.mcap"
    with FlightLogWriter(path, show, {}) as w:
        for k in range(80):
            w.write_tick(make_tick(show, k))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    names = {s.name for s in summary.schemas.values()}
    assert {"foxglove.SceneUpdate", "foxglove.FrameTransforms", "showctl.TickRecord", "showctl.Event"} <= names
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    for s in summary.schemas.values():
        assert json.loads(s.data)["title"] == s.name
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == {schemas.TOPIC_TICK, schemas.TOPIC_EVENTS, schemas.TOPIC_SCENE, schemas.TOPIC_TF}
    assert all(c.message_encoding == "json" for c in topics.values())
    counts = summary.statistics.channel_message_counts
    assert counts[topics[schemas.TOPIC_TICK].id] == 80
    assert counts[topics[schemas.TOPIC_SCENE].id] == 20  # 2 s at 10 Hz
    assert counts[topics[schemas.TOPIC_TF].id] == 20


def test_foxglove_messages_have_foxglove_shape(tmp_path: Path) -> None:
    show = make_show(3, 2.0)
    rec = make_tick(show, 0)
    rec.true_pose[:, 3] = [0.0, np.pi / 2, -np.pi / 3]
    rec.true_pose[2] = np.nan  # no truth for drone 2: its estimate is displayed
    path = tmp_path / "run.mcap"
    with FlightLogWriter(path, show, {}) as w:
        w.write_tick(rec)
    with open(path, "rb") as f:
        msgs = {ch.topic: json.loads(m.data) for _, ch, m in make_reader(f).iter_messages(
            topics=[schemas.TOPIC_SCENE, schemas.TOPIC_TF])}
    scene, tf = msgs[schemas.TOPIC_SCENE], msgs[schemas.TOPIC_TF]
    assert [e["id"] for e in scene["entities"]] == [f"drone/{n}" for n in show.drone_names] + ["stage/geofence"]
    expected = np.where(np.isfinite(rec.true_pose), rec.true_pose, rec.est_pose)
    for i, e in enumerate(scene["entities"][:3]):
        assert e["frame_id"] == "world" and e["timestamp"] == {"sec": 0, "nsec": 0}
        pos = e["spheres"][0]["pose"]["position"]
        assert [pos["x"], pos["y"], pos["z"]] == pytest.approx(expected[i, :3].tolist(), abs=5e-5)  # 0.1 mm display
        assert e["spheres"][0]["size"]["x"] == show.stage.min_separation_m
        for key in ("lifetime", "frame_locked", "metadata", "arrows", "cubes", "cylinders", "lines",
                    "triangles", "texts", "models"):
            assert key in e
        assert e["texts"][0]["text"] == show.drone_names[i]
    q = scene["entities"][1]["spheres"][0]["pose"]["orientation"]  # yaw π/2, (x, y, z, w) order
    assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx([0, 0, math.sin(np.pi / 4), math.cos(np.pi / 4)], abs=1e-6)
    assert scene["entities"][-1]["lines"][0]["type"] == 2 and len(scene["entities"][-1]["lines"][0]["points"]) == 24
    assert [t["child_frame_id"] for t in tf["transforms"]] == [f"drone/{n}" for n in show.drone_names]
    assert all(t["parent_frame_id"] == "world" for t in tf["transforms"])
    r = tf["transforms"][2]["rotation"]
    assert r["z"] == pytest.approx(math.sin(expected[2, 3] / 2), abs=1e-6)
    assert r["w"] == pytest.approx(math.cos(expected[2, 3] / 2), abs=1e-6)


def test_log_time_is_show_time_from_a_non_negative_origin(tmp_path: Path) -> None:
    show = make_show(2, 2.0, start_s=-1.0)  # show starts before t = 0
    path = tmp_path / "run.mcap"
    with FlightLogWriter(path, show, {}) as w:
        assert w.time_origin_s == -1.0
        for k in range(10):
            w.write_tick(make_tick(show, k))
        w.write_event(Event(t_s=-0.5, kind=EventKind.INFO, message="countdown"))
    with open(path, "rb") as f:
        times = {(ch.topic, m.sequence): m.log_time for _, ch, m in make_reader(f).iter_messages()}
    for k in range(10):
        assert times[(schemas.TOPIC_TICK, k)] == round(k / 40 * 1e9)
    assert times[(schemas.TOPIC_EVENTS, 0)] == 500_000_000
    assert min(times.values()) >= 0


def test_float32_storage_is_close(tmp_path: Path) -> None:
    show = make_show(3, 1.0)
    recs = [make_tick(show, k) for k in range(10)]
    path = tmp_path / "f4.mcap"
    with FlightLogWriter(path, show, {}, float_dtype="<f4") as w:
        for r in recs:
            w.write_tick(r)
    log = read_log(path)
    assert log.est_pose.dtype == np.float64
    np.testing.assert_allclose(log.est_pose, np.stack([r.est_pose for r in recs]), rtol=1e-6)
    np.testing.assert_array_equal(log.status, np.stack([r.status for r in recs]))


def test_reader_takes_plain_json_arrays(tmp_path: Path) -> None:
    """A tick written by another producer as plain JSON lists (null = NaN) reads the same."""
    show = make_show(2, 1.0)
    rec = make_tick(show, 3)
    rec.objective[:] = np.nan
    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(schemas.SCHEMA_TICK, "jsonschema", schemas.schema_bytes(schemas.SCHEMA_TICK))
        cid = w.register_channel(schemas.TOPIC_TICK, "json", sid)
        w.add_attachment(0, 0, schemas.ATTACHMENT_SHOW, "application/json", json.dumps(show.to_dict()).encode())
        d = rec.to_json_dict()
        msg = {"tick": d["tick"], "t_s": d["t_s"], "deadline_missed": d["deadline_missed"],
               "arrays": {k: d[k] for k in schemas.TICK_ARRAY_FIELDS}}
        w.add_message(cid, log_time=0, publish_time=0, data=json.dumps(msg).encode())
        w.finish()
    log = read_log(path)
    assert log.n_ticks == 1
    for name in schemas.TICK_ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(log, name)[0], getattr(rec, name), err_msg=name)


def test_writer_rejects_wrong_drone_count_and_bad_config(tmp_path: Path) -> None:
    show = make_show(3, 1.0)
    with FlightLogWriter(tmp_path / "a.mcap", show, {}) as w:
        with pytest.raises(LogError):
            w.write_tick(make_tick(make_show(2, 1.0), 0))
    with pytest.raises(LogError):
        FlightLogWriter(tmp_path / "b.mcap", show, {"callback": object()})
    with pytest.raises(LogError):
        FlightLogWriter(tmp_path / "missing-dir" / "c.mcap", show, {})


def test_reader_rejects_non_mcap_and_missing(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    with pytest.raises(LogError, match="not an MCAP file") as exc:
        read_log(bad)
    assert exc.value.hint
    with pytest.raises(LogError, match="does not exist"):
        read_log(tmp_path / "nope.mcap")
    with pytest.raises(LogError):
        read_log(tmp_path)


def test_background_writer_writes_the_same_log(tmp_path: Path) -> None:
    show = make_show(4, 3.0)
    recs = _ticks_with_holes(show, 60)
    logs = []
    for background in (False, True):
        path = tmp_path / f"bg-{background}.mcap"
        with FlightLogWriter(path, show, {"a": 1}, background=background) as w:
            for k, r in enumerate(recs):
                w.write_tick(r)
                if k == 10:
                    w.write_event(Event(t_s=r.t_s, kind=EventKind.OPERATOR, message="hold"))
        logs.append(read_log(path))
    a, b = logs
    assert not b.truncated and b.n_ticks == a.n_ticks and b.topics == a.topics
    for name in schemas.TICK_ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert [e.message for e in b.events] == ["hold"]


def test_background_writer_reports_write_failures(tmp_path: Path) -> None:
    """A background write error never raises into the loop: health() and on_error report it."""
    show = make_show(2, 1.0)
    told: list[str] = []
    w = FlightLogWriter(tmp_path / "fail.mcap", show, {}, background=True, on_error=told.append)

    def broken(*args, **kwargs):
        raise OSError("No space left on device")

    w._mcap.add_message = broken  # type: ignore[method-assign]
    w.write_tick(make_tick(show, 0))
    health = w.close()
    assert not health.ok and "No space left" in (health.error or "")
    assert health.dropped_records == 1 and health.last_t_s is None
    assert len(told) == 1 and "No space left" in told[0]
    assert "log incomplete" in health.describe()


def test_inline_writer_raises_write_failures_as_log_errors(tmp_path: Path) -> None:
    show = make_show(2, 1.0)
    w = FlightLogWriter(tmp_path / "fail.mcap", show, {})

    def broken(*args, **kwargs):
        raise OSError("No space left on device")

    w._mcap.add_message = broken  # type: ignore[method-assign]
    with pytest.raises(LogError, match="No space left"):
        w.write_tick(make_tick(show, 0))
    with pytest.raises(LogError, match="No space left"):
        w.write_tick(make_tick(show, 1))
    assert not w.close().ok
