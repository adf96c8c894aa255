"""Sensor presets: the fixed numbers of lab and paper, overrides, YAML, and the docs table."""

from __future__ import annotations

from pathlib import Path

import pytest

from showctl.errors import ConfigError
from showctl.sim.presets import PRESETS, SensorProfile, load_sensor_profile, presets_table_markdown

DOC = Path(__file__).resolve().parents[2] / "docs" / "sensor-presets.md"


def test_lab_is_fixed_by_issue_4():
    p = PRESETS["lab"]
    assert (p.pose.rate_hz, p.pose.sigma_m, p.pose.latency_s) == (100.0, 0.01, 0.020)
    assert (p.velocity.rate_hz, p.velocity.sigma_mps, p.velocity.latency_s) == (100.0, 0.02, 0.020)
    assert p.command_latency_s == 0.020 and p.mismatch.relative == 0.10
    assert p.random_dropouts.rate_per_min == 0 and p.dropouts == ()
    assert p.pose.latency_jitter_s == 0 and p.gusts.rate_per_min == 0


def test_paper_is_fixed_by_issue_4():
    p = PRESETS["paper"]
    assert (p.pose.rate_hz, p.pose.sigma_m, p.pose.latency_s) == (24.0, 0.02, 0.040)
    assert (p.velocity.rate_hz, p.velocity.sigma_mps, p.velocity.latency_s) == (5.0, 0.05, 0.200)
    assert p.command_latency_s == 0.050


def test_ideal_is_exact():
    p = PRESETS["ideal"]
    assert p.pose.rate_hz is None and p.velocity.rate_hz is None
    assert p.pose.sigma_m == p.pose.sigma_yaw_rad == p.pose.latency_s == 0
    assert p.velocity.sigma_mps == p.velocity.latency_s == 0
    assert p.command_latency_s == 0 and p.mismatch.relative == 0


def test_stage_and_harsh_have_faults():
    s, h = PRESETS["stage"], PRESETS["harsh"]
    assert s.random_dropouts.rate_per_min > 0 and s.gusts.rate_per_min > 0
    assert h.mismatch.relative == 0.20
    assert h.pose.sigma_m > s.pose.sigma_m and h.command_latency_s > s.command_latency_s
    assert h.random_dropouts.rate_per_min > s.random_dropouts.rate_per_min


def test_overrides_merge_field_by_field():
    p = load_sensor_profile("lab", {"pose": {"sigma_m": 0.05}, "mismatch": {"relative": 0.2}})
    assert p.pose.sigma_m == 0.05 and p.pose.rate_hz == 100.0 and p.pose.latency_s == 0.02
    assert p.mismatch.relative == 0.2 and p.mismatch.draw == "sign"
    assert p.name == "lab+overrides"
    assert PRESETS["lab"].pose.sigma_m == 0.01  # the preset itself is untouched


def test_bad_override_raises_config_error():
    with pytest.raises(ConfigError):
        load_sensor_profile("lab", {"pose": {"sigma": 0.05}})
    with pytest.raises(ConfigError):
        load_sensor_profile("lab", {"pose": {"sigma_m": -1}})
    with pytest.raises(ConfigError):
        load_sensor_profile("nope")


def test_yaml_file_with_base(tmp_path):
    f = tmp_path / "hall.yaml"
    f.write_text(
        "base: paper\nvelocity:\n  latency_s: 0.1\ndropouts:\n  - {drone: 1, start_s: 3, end_s: 5}\n",
        encoding="utf-8",
    )
    p = load_sensor_profile(f)
    assert p.velocity.latency_s == 0.1 and p.velocity.rate_hz == 5.0 and p.pose.rate_hz == 24.0
    assert p.dropouts[0].drone == 1 and p.dropouts[0].end_s == 5.0
    assert p.name == "paper+hall"


def test_programmatic_faults():
    p = PRESETS["ideal"].with_dropout(0, 1.0, 2.0).with_stop(1, 5.0, "motors_off").with_gust(None, 2.0, (0.3, 0.0))
    assert len(p.dropouts) == 1 and p.stops[0].mode == "motors_off" and p.scheduled_gusts[0].drone is None
    assert isinstance(p, SensorProfile)
    with pytest.raises(ValueError):
        PRESETS["ideal"].with_dropout(0, 2.0, 1.0)


def test_docs_table_matches_the_presets():
    text = DOC.read_text(encoding="utf-8")
    assert presets_table_markdown() in text
