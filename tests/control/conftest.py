import numpy as np
import pytest

from showctl.control import ControlInputs, ControllerConfig, SharedStates


def single(pose, vel, dpose, dvel, peers=None, age_s=0.0):
    return ControlInputs.for_single(pose, vel, dpose, dvel, peers_m=peers, pose_age_s=age_s)


@pytest.fixture
def config():
    # the paper's rows only: hand numbers are for eq. 10–13 (avoidance rows have their own tests)
    return ControllerConfig(d_safe_m=2.0, a_max_mps2=(0.2, 0.2, 0.2), avoidance="none")


def batch_inputs(rng: np.random.Generator, n: int, spread_m: float = 6.0, stale_share: float = 0.0):
    pos = rng.uniform(-spread_m, spread_m, size=(n, 3)) + np.array([0, 0, 5.0])
    yaw = rng.uniform(-np.pi, np.pi, size=n)
    pose = np.column_stack([pos, yaw])
    vel = np.column_stack([rng.uniform(-3, 3, size=(n, 3)), rng.uniform(-1, 1, size=n)])
    dpose = pose + np.column_stack([rng.uniform(-2, 2, size=(n, 3)), rng.uniform(-3, 3, size=n)])
    dvel = np.column_stack([rng.uniform(-2, 2, size=(n, 3)), rng.uniform(-0.5, 0.5, size=n)])
    stamps = np.where(rng.uniform(size=n) < stale_share, -1.0, 0.0)
    shared = SharedStates(np.arange(n), pos, np.zeros(n))
    return ControlInputs(0.0, np.arange(n), pose, vel, stamps, dpose, dvel, shared)
