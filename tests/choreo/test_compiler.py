"""Compiler behaviour on small hand-made shows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from showctl.choreo import compile_show, load_show
from showctl.compiled import CompiledShow
from showctl.errors import ShowError

HEAD = """\
show: t
music: {bpm: 120, beats_per_bar: 4, offset: 0.5s}
stage:
  geofence: {min: [-10, -10, 0], max: [10, 10, 6]}
fleet:
  count: 2
  home: [[-2, 0, 0], [2, 0, 0]]
formations:
  far: {points: [[-2, 8, 1], [2, 8, 1]]}
  swap: {points: [[2, 0, 1], [-2, 0, 1]]}
  near: {points: [[0, 0, 1], [0.5, 0, 1]]}
sequence:
  - takeoff: {height: 1, duration: 2 bars}
"""
TAIL = """\
  - goto: {formation: home, duration: 8s}
  - land: {duration: 2 bars}
"""


def show(*steps: str, head: str = HEAD, tail: str = TAIL) -> CompiledShow:
    return compile_show(head + "".join(f"  - {s}\n" for s in steps) + tail)


def test_beats_and_bars_set_the_breaks() -> None:
    s = show("hold: 3 beats")
    tr = s.trajectories.trajectories[0]
    # start at the first beat (0.5 s); takeoff 2 bars = 4 s; hold 3 beats = 1.5 s; 8 s; 2 bars.
    np.testing.assert_allclose(tr.breaks_s, [0.5, 4.5, 6.0, 14.0, 18.0])
    assert s.music is not None and s.music.bpm == 120


def test_infeasible_move_names_line_and_shortest_duration() -> None:
    # 8 m in 2 s: min-jerk peak speed 1.875·8/2 = 7.5 m/s > 3.5, acceleration 11.5 > 2.5. Shortest: max(1.875·8/3.5,
    # √(5.7735·8/2.5)) = max(4.2857, 4.2974) = 4.30 s (acceleration binds).
    with pytest.raises(ShowError) as err:
        show("goto: {formation: far, duration: 2s}")
    e = err.value
    assert e.line == 14
    assert "horizontal acceleration 11.5 m/s²" in e.message  # 5.7735·8/2², the worst ratio
    shortest = max(1.875 * 8 / 3.5, math.sqrt(5.7735 * 8 / 2.5))
    assert f"{math.ceil(shortest * 100) / 100:.2f} s" in e.hint
    assert "8.60 beats" in e.hint  # 4.30 s at 0.5 s a beat


def test_shortest_duration_really_works() -> None:
    show("goto: {formation: far, duration: 4.30s}")
    with pytest.raises(ShowError):
        show("goto: {formation: far, duration: 4.28s}")


def test_vertical_limit_and_yaw_limit() -> None:
    with pytest.raises(ShowError, match="climb speed") as err:
        show(head=HEAD.replace("height: 1, duration: 2 bars", "height: 5, duration: 2 bars"), tail="")
    assert "1.875" not in err.value.hint and "9.38 s" in err.value.hint  # 1.875·5/1.0
    with pytest.raises(ShowError, match="yaw rate"):
        show("hold: {duration: 0.5s, yaw: 180}")


def test_speed_timed_goto_cruises_at_the_speed() -> None:
    s = show("goto: {formation: far, speed: 2.0}")
    ts = s.trajectories
    t = np.linspace(ts.start_s, ts.end_s, 20001)
    v = ts.evaluate(t, 1)
    assert np.hypot(v[..., 0], v[..., 1]).max() == pytest.approx(2.0, rel=1e-9)
    # duration = D/speed + 1.5·speed/accel = 8/2 + 1.5·2/2.5 = 5.2 s
    tr = ts.trajectories[0]
    assert tr.breaks_s[4] - tr.breaks_s[1] == pytest.approx(5.2)
    with pytest.raises(ShowError, match="speed"):
        show("goto: {formation: far, speed: 5.0}")


def test_assignment_uncrosses_and_keep_order_warns() -> None:
    s = show("goto: {formation: swap, duration: 3s}")
    end = s.trajectories.evaluate(s.trajectories.trajectories[0].breaks_s[2])[:, :3]
    np.testing.assert_allclose(end, [[-2, 0, 1], [2, 0, 1]], atol=1e-12)  # nobody moved
    s = show("goto: {formation: swap, duration: 6s, keep_order: true}",
             "goto: {formation: swap, duration: 6s, keep_order: true}")
    assert any("paths may cross" in w for w in s.warnings)


def test_d_safe_warning_and_fence_is_not_an_error() -> None:
    s = show("goto: {formation: near, duration: 3s}", "goto: {formation: far, duration: 6s}")
    assert any("line 14" in w and "0.50 m apart" in w for w in s.warnings)
    s = compile_show(HEAD.replace("far: {points: [[-2, 8, 1], [2, 8, 1]]}", "far: {points: [[-2, 12, 1], [2, 12, 1]]}")
                     + "  - goto: {formation: far, duration: 8s}\n" + TAIL.replace("8s", "12s"))
    assert any("inner fence" in w for w in s.warnings)


def test_orbit_and_wave_return_at_rest() -> None:
    s = show("orbit: {center: [0, 0, 1], turns: 1, duration: 20s, yaw: face_center}",
             "wave: {amplitude: 0.3, period: 4s, duration: 8s}")
    ts = s.trajectories
    br = ts.trajectories[0].breaks_s
    t_orbit_end = 4.5 + 20
    p = ts.evaluate(t_orbit_end)
    np.testing.assert_allclose(p[:, :3], [[-2, 0, 1], [2, 0, 1]], atol=1e-9)
    # Facing the centre (0, 0) from x = −2 means yaw 0 (mod 2π); from x = +2, π.
    t_mid = 4.5 + 10
    mid = ts.evaluate(t_mid)
    for i in range(2):
        to_c = -mid[i, :2]
        want = math.atan2(to_c[1], to_c[0])
        assert math.isclose(math.remainder(mid[i, 3] - want, 2 * math.pi), 0, abs_tol=1e-3)
    assert np.isclose(br, t_orbit_end).any()


def test_parallel_groups_and_repeat() -> None:
    head = HEAD.replace("formations:", "groups:\n  left: [d00]\n  right: [1]\nformations:")
    s = show("parallel: [{group: left, do: [{hold: 2s}]}, {group: right, do: [{wave: {amplitude: 0.2, period: 2s, duration: 4s}}]}]",
             "repeat: {times: 3, do: [{hold: 1 beat}]}", head=head)
    ts = s.trajectories
    assert ts.trajectories[0].end_s == ts.trajectories[1].end_s
    # The left drone idles while the right waves.
    t = np.linspace(4.5, 8.5, 50)
    assert np.ptp(ts.evaluate(t)[:, 0, 2]) == 0
    assert np.ptp(ts.evaluate(t)[:, 1, 2]) > 0.1
    assert any("branch ended early" in src.label for src in s.sources)


@pytest.mark.parametrize(
    "steps,match,line",
    [
        (["goto: {formation: farr, duration: 4s}"], "did you mean 'far'", 14),
        (["takeoff: {height: 1, duration: 2s}"], "already flying", 14),
        (["hold: {duration: 1s, group: lefty}"], "unknown group", 14),
        (["parallel: [{group: [0], do: [{hold: 1s}]}, {group: [d00], do: [{hold: 1s}]}]"], "more than one branch", 14),
        (["path: {waypoints: {d00: [[0, 0, 2]]}, duration: 4s}"], "no waypoints for drone d01", 14),
    ],
)
def test_reference_errors_are_located(steps, match, line) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ShowError, match=match) as err:
        show(*steps)
    assert err.value.line == line


def test_landing_rules() -> None:
    with pytest.raises(ShowError, match="from straight above its home") as err:
        show("goto: {formation: far, duration: 6s}", tail="  - land: {duration: 4s}\n")
    assert err.value.line == 15
    with pytest.raises(ShowError, match="in the air"):
        show(tail="")
    with pytest.raises(ShowError, match="on the ground"):
        compile_show(HEAD.replace("  - takeoff: {height: 1, duration: 2 bars}\n", "  - goto: {formation: far, duration: 4s}\n"))


def test_cues_hold_until_their_time() -> None:
    head = HEAD.replace("sequence:", "cues:\n  drop: bar 5\nsequence:")
    s = show("at: drop\n    hold: 1s", head=head)
    tr = s.trajectories.trajectories[0]
    assert 0.5 + 4 * 2.0 in tr.breaks_s.tolist()  # bar 5 = offset + 4 bars
    with pytest.raises(ShowError, match="should start at") as err:
        show("at: bar 2\n    hold: 1s", head=head)
    assert err.value.line == 16


def test_face_travel_holds_heading_when_slow() -> None:
    s = show("goto: {formation: far, duration: 6s, yaw: face_travel}",
             "hold: {duration: 2s, yaw: face_travel}")
    ts = s.trajectories
    psi_end = ts.evaluate(4.5 + 6)[:, 3]
    np.testing.assert_allclose(np.mod(psi_end, 2 * np.pi), math.pi / 2, atol=1e-9)  # travelling +y
    np.testing.assert_allclose(ts.evaluate(4.5 + 7)[:, 3], psi_end)


def test_load_show_dispatch(tmp_path: Path) -> None:
    text = HEAD + TAIL
    src = tmp_path / "s.yaml"
    src.write_text(text)
    s = load_show(src)
    out = s.save(tmp_path / "s.showc")
    back = load_show(out)
    assert back.content_hash() == s.content_hash()
    assert load_show(src, overrides={"max_horizontal_speed_mps": 3.0}).profile.max_horizontal_speed_mps == 3.0
    with pytest.raises(ShowError, match="unknown show file type"):
        load_show(tmp_path / "s.txt")
    with pytest.raises(ShowError, match="cannot read"):
        load_show(tmp_path / "missing.yaml")


def test_platform_errors_are_show_errors() -> None:
    with pytest.raises(ShowError, match="unknown platform") as err:
        compile_show(HEAD.replace("  count: 2", "  count: 2\n  platform: bebop9") + TAIL)
    assert err.value.line == 7
    with pytest.raises(ShowError, match="override") as err:
        compile_show(HEAD.replace("  count: 2", "  count: 2\n  overrides: {max_speed: 3}") + TAIL)


def test_documented_example_compiles() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "choreography.md").read_text()
    example = doc.split("```yaml\n", 1)[1].split("```", 1)[0]
    s = compile_show(example)
    assert s.n_drones == 5 and s.profile.max_horizontal_speed_mps == 3.0


def test_block_style_errors_point_at_the_move_key() -> None:
    text = HEAD + "  - goto:\n      formation: far\n      duration: 2s\n" + TAIL
    with pytest.raises(ShowError) as err:
        compile_show(text)
    assert (err.value.line, err.value.column) == (14, 5)


def test_yaw_is_unwrapped_over_several_turns() -> None:
    s = show("orbit: {center: [0, 0, 1], turns: 2, duration: 40s, yaw: face_travel}")
    ts = s.trajectories
    t = np.linspace(4.5, 44.5, 4001)
    psi = ts.evaluate(t)[:, 0, 3]
    # From heading 0, turned to the tangent (−90°), then two full turns (the last heading is held
    # once the orbit slows below 0.2 m/s, a little before the end): no wrap to ±π anywhere.
    assert psi[-1] - psi[0] == pytest.approx(4 * math.pi - math.pi / 2, abs=0.2)
    assert np.max(np.abs(np.diff(psi))) < 0.05
    # Tangent of a CCW orbit at (−2, 0): travelling −y, heading −90° (mod 360°).
    mid = ts.evaluate(4.5 + 20)
    assert math.isclose(math.remainder(mid[0, 3] + math.pi / 2, 2 * math.pi), 0, abs_tol=1e-3)


def test_rotate_is_orbit_and_inline_formations_work() -> None:
    s = show("goto: {formation: {circle: {radius: 2, center: [0, 0, 1.5]}}, duration: 5s}",
             "rotate: {turns: -0.5, duration: 10s}", "goto: {formation: {grid: {rows: 1, cols: 2, spacing: 4, z: 1}}, duration: 6s}")
    assert s.n_drones == 2
