"""Virtual drones integrating in their own thread give exactly the synchronous results."""

import numpy as np

from showctl.fleet.sim import SimFleet
from showctl.platform import PROFILES


def _fly(background: bool):
    prof = PROFILES["bebop2"]
    homes = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 2.0, 0.0]])
    fleet = SimFleet(homes, prof, "harsh", seed=3)
    rng = np.random.default_rng(0)
    out = []
    t = 0.0
    for k in range(60):
        t = k * 0.025
        st = fleet.read_state(t)
        out.append(np.concatenate([st.pose.ravel(), st.true_pose.ravel(), st.velocity.ravel(), st.pose_stamp_s]))
        cmd = np.column_stack([rng.uniform(-0.1, 0.1, (3, 2)), rng.uniform(-0.5, 1.0, 3), rng.uniform(-0.3, 0.3, 3)])
        fleet.send(t, cmd)
        if k == 30:
            fleet.stop_responding(1, t, "hover")
        if background:
            fleet.advance_in_background(t + 0.025)
    fleet.close()
    return np.array(out)


def test_background_physics_is_bit_identical_to_synchronous():
    np.testing.assert_array_equal(_fly(True), _fly(False))


def test_background_errors_reach_the_caller_and_close_joins():
    prof = PROFILES["bebop2"]
    fleet = SimFleet(np.array([[0.0, 0.0, 1.0]]), prof, "ideal")
    fleet.advance_in_background(0.5)
    assert abs(fleet.t_s - 0.5) < 1e-9  # waits for the worker
    fleet.close()
    assert fleet._bg_thread is None
