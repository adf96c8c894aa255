import math

import pytest

from showctl.errors import ConfigError
from showctl.platform import PROFILES, PlatformProfile, load_profile


def test_bebop2_defaults_from_the_paper():
    p = load_profile("bebop2")
    assert p.command_mode == "attitude"
    assert p.drag_per_s == (0.576335778073963, 0.584975281133000)
    assert p.tilt_gain_mps2 == (9.81, 9.81)
    assert p.max_velocity_estimate == (3.5, 3.5, 3.5, pytest.approx(10 * math.pi / 9))
    assert p.gate_bound_M == (10, 10, 10, 10)


def test_planning_accel_within_tilt_authority():
    # the compiler's acceleration must be reachable at the planned top speed with drag:
    # G·tan(tilt) − k·v ≥ a_max_plan at v = max speed would be too strict; we ask for
    # authority at half speed, where shows spend their accelerations
    p = PROFILES["bebop2"]
    spare = 9.81 * math.tan(p.max_tilt_rad) - max(p.drag_per_s) * p.max_horizontal_speed_mps / 2
    assert spare >= p.max_horizontal_accel_mps2
    # and terminal speed at full tilt exceeds the planned top speed
    assert 9.81 * math.tan(p.max_tilt_rad) / max(p.drag_per_s) > p.max_horizontal_speed_mps


def test_yaml_profile_with_base_and_overrides(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("base: bebop2\nname: heavy\nmax_tilt_rad: 0.3\n")
    p = load_profile(f, overrides={"kp_position_per_s": 2.0})
    assert p.name == "heavy" and p.max_tilt_rad == 0.3 and p.kp_position_per_s == 2.0
    assert p.drag_per_s == PROFILES["bebop2"].drag_per_s


def test_bad_profiles_raise_config_error(tmp_path):
    with pytest.raises(ConfigError):
        load_profile("no-such-profile")
    with pytest.raises(ConfigError) as e:
        load_profile("bebop2", overrides={"max_tilt": 0.3})
    assert "max_tilt_rad" in e.value.hint
    with pytest.raises(ConfigError):
        load_profile("bebop2", overrides={"max_tilt_rad": -1})
    f = tmp_path / "bad.yaml"
    f.write_text("- a list\n")
    with pytest.raises(ConfigError):
        load_profile(f)


def test_every_field_has_a_unit_or_is_dimensionless():
    units = ("_rad", "_mps", "_mps2", "_s", "_per_s", "_radps", "_M", "name", "mode", "estimate", "kd_velocity")
    for name in PlatformProfile.model_fields:
        assert any(name.endswith(u) or u in name for u in units), name
