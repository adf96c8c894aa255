"""Every sample show: C2 from the ground back to the ground, exact derivatives, sources."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from showctl.compiled import CompiledShow
from showctl.trajectory import Trajectory, derivative_coeffs

from .conftest import SAMPLE_SHOWS

EXPECTED = {
    "intro_5.yaml",
    "formations_50.yaml",
    "paper_fig6_safe_distance.yaml",
    "paper_fig8_geofence.yaml",
    "swarm_500.yaml",
}


def test_all_sample_shows_present() -> None:
    assert EXPECTED <= set(SAMPLE_SHOWS)


def _joint_values(tr: Trajectory, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Left and right limits of the order-th derivative at interior breaks: (K−1, 4) each."""
    d = derivative_coeffs(tr.coeffs, order)
    h = np.diff(tr.breaks_s)[:-1]
    powers = h[:, None] ** np.arange(d.shape[1])[None, :]
    left = np.einsum("kj,kja->ka", powers, d[:-1])
    right = d[1:, 0, :]
    return left, right


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_continuous_to_acceleration_at_every_joint(compiled_shows: dict[str, CompiledShow], name: str) -> None:
    show = compiled_shows[name]
    for tr in show.trajectories.trajectories:
        assert tr.degree <= 7
        for order in (0, 1, 2):
            left, right = _joint_values(tr, order)
            scale = np.maximum(1.0, np.maximum(np.abs(left), np.abs(right)))
            assert np.all(np.abs(left - right) <= 1e-9 * scale), (name, order)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_starts_and_ends_on_the_ground_at_rest_at_the_homes(compiled_shows: dict[str, CompiledShow], name: str) -> None:
    show = compiled_shows[name]
    ts = show.trajectories
    ground = show.stage.ground_z_m
    assert np.allclose(show.homes_m[:, 2], ground)
    for when in (ts.start_s, ts.end_s):
        p = ts.evaluate(when)
        np.testing.assert_allclose(p[:, :3], show.homes_m, atol=1e-9)
        for order in (1, 2):
            np.testing.assert_allclose(ts.evaluate(when, order), 0.0, atol=1e-9)
    # Every drone has one trajectory spanning the whole show.
    assert {tr.start_s for tr in ts.trajectories} == {ts.start_s}
    assert {tr.end_s for tr in ts.trajectories} == {ts.end_s}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_derivatives_match_finite_differences(compiled_shows: dict[str, CompiledShow], name: str) -> None:
    show = compiled_shows[name]
    ts = show.trajectories
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(ts.start_s + 0.01, ts.end_s - 0.01, 40))
    h = 1e-5
    p_lo, p_hi = ts.evaluate(t - h), ts.evaluate(t + h)
    v, v_lo, v_hi = ts.evaluate(t, 1), ts.evaluate(t - h, 1), ts.evaluate(t + h, 1)
    a = ts.evaluate(t, 2)
    np.testing.assert_allclose((p_hi - p_lo) / (2 * h), v, atol=1e-5)
    np.testing.assert_allclose((v_hi - v_lo) / (2 * h), a, atol=1e-4)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_piece_has_a_source_line(compiled_shows: dict[str, CompiledShow], name: str) -> None:
    show = compiled_shows[name]
    for tr in show.trajectories.trajectories:
        assert np.all(tr.sources >= 0) and np.all(tr.sources < len(show.sources))
    assert all(s.line is not None and s.file.endswith(name) for s in show.sources)


@pytest.mark.parametrize("name", ["intro_5.yaml", "formations_50.yaml"])
def test_dance_shows_keep_min_separation_at_all_times(compiled_shows: dict[str, CompiledShow], name: str) -> None:
    # Sampled every 20 ms; between samples two drones close in by at most 2·v_max·10 ms.
    show = compiled_shows[name]
    ts = show.trajectories
    t = np.arange(ts.start_s, ts.end_s, 0.02)
    vmax = 3.6
    worst = np.inf
    for chunk in np.array_split(t, max(1, t.size // 500)):
        P = ts.evaluate(chunk)[..., :3]
        for k in range(P.shape[0]):
            d, _ = cKDTree(P[k]).query(P[k], k=2)
            worst = min(worst, float(d[:, 1].min()))
    assert worst - 2 * vmax * 0.01 > show.stage.min_separation_m
    assert not [w for w in show.warnings if "d_safe" in w]


def test_paper_shows_match_the_paper(compiled_shows: dict[str, CompiledShow]) -> None:
    fig6 = compiled_shows["paper_fig6_safe_distance.yaml"]
    assert fig6.stage.d_safe_m == pytest.approx(2.0)
    assert fig6.stage.safety_model == "velocity" and fig6.stage.a_max_mps2 == (0.2, 0.2, 0.2)
    np.testing.assert_allclose(np.linalg.norm(fig6.homes_m[0] - fig6.homes_m[1]), 5.0)
    ts = fig6.trajectories
    t = np.linspace(ts.start_s, ts.end_s, 4001)
    v = ts.evaluate(t, 1)
    assert np.hypot(v[..., 0], v[..., 1]).max() == pytest.approx(2.0, rel=1e-6)
    z = ts.evaluate(t)[..., 2]
    assert sorted(np.round(z.max(axis=0), 6)) == [1.25, 1.75]
    assert any("d_safe" in w for w in fig6.warnings)  # the shared goal is on purpose

    fig8 = compiled_shows["paper_fig8_geofence.yaml"]
    inner_x = fig8.stage.inner_fence.max_m[0]
    ts = fig8.trajectories
    t = np.linspace(ts.start_s, ts.end_s, 4001)
    p, v = ts.evaluate(t), ts.evaluate(t, 1)
    assert p[..., 0].max() == pytest.approx(inner_x + 1.0)
    assert p[..., 0].max() < fig8.stage.geofence.max_m[0]
    assert np.hypot(v[..., 0], v[..., 1]).max() == pytest.approx(3.0, rel=1e-6)
    assert any("inner fence" in w for w in fig8.warnings)
