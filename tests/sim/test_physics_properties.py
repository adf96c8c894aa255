"""Properties of the physics under arbitrary commands (hypothesis): the ground holds, limits hold,
nothing turns NaN."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from showctl.platform.profile import PlatformProfile
from showctl.sim.physics import PhysicsState, QuadPhysics
from showctl.sim.truth import ModelMismatch, draw_truth

P = PlatformProfile()
finite = st.floats(-5.0, 5.0, allow_nan=False)
command = st.lists(finite, min_size=4, max_size=4)


@settings(max_examples=40, deadline=None)
@given(
    seq=st.lists(st.tuples(command, st.integers(1, 80)), min_size=1, max_size=8),
    z0=st.floats(0.0, 3.0),
    yaw0=st.floats(-math.pi, math.pi),
    seed=st.integers(0, 2**16),
    motors_off_at=st.one_of(st.none(), st.integers(0, 300)),
)
def test_ground_and_limits_hold_for_any_commands(seq, z0, yaw0, seed, motors_off_at):
    truth = draw_truth(P, 2, ModelMismatch(relative=0.2, draw="uniform"), np.random.default_rng(seed))
    st0 = PhysicsState.at_rest(np.array([[0.0, 0.0, z0], [1.0, 1.0, 0.0]]), np.array([yaw0, -yaw0]))
    ph = QuadPhysics(st0, truth, 1 / 400)
    k = 0
    for cmd, steps in seq:
        u = np.array([cmd, [-c for c in cmd]], dtype=float)
        for _ in range(steps):
            if motors_off_at is not None and k == motors_off_at:
                ph.stop_motors(np.array([True, False]))
            x_before = ph.state.position_m.copy()
            was_resting = ph.state.on_ground.copy()
            ph.step(u)
            k += 1
            s = ph.state
            assert np.all(np.isfinite(s.position_m)) and np.all(np.isfinite(s.velocity_mps))
            assert np.all(s.position_m[:, 2] >= 0.0)
            assert np.all(np.abs(s.tilt_rad) <= P.max_tilt_rad + 1e-12)
            assert np.all(s.velocity_mps[:, 2] <= P.max_climb_speed_mps + 1e-9)
            assert np.all(np.abs(s.yaw_rate_radps) <= P.max_yaw_rate_radps + 1e-9)
            assert np.all((-math.pi < s.yaw_rad) & (s.yaw_rad <= math.pi))
            # a drone that was resting and still rests has not moved
            stay = was_resting & s.on_ground
            assert np.array_equal(s.position_m[stay], x_before[stay])
            assert not s.velocity_mps[s.on_ground].any()
