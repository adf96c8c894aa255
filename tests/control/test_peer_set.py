"""Issue 15, defect 8: a drone's peer set is built the same way in the simulator (one process,
InProcessBus) and in a ``showctl agent`` (ZenohBus): fed the same state, both give its LP the
same rows."""

import numpy as np
import pytest

from showctl.control import ControlInputs, ControllerConfig, LPController
from showctl.records import Active
from showctl.runtime.bus import InProcessBus, StateMessage
from showctl.stage import Geofence

NAMES = ("ana", "ben", "cleo", "dan", "eve")


class _Handle:
    def put(self, payload):
        pass

    def undeclare(self):
        pass


class _Session:
    """Enough of a Zenoh session for ZenohBus (nothing goes over the wire)."""

    def declare_publisher(self, key):
        return _Handle()

    def declare_subscriber(self, key, callback):
        return _Handle()


def _state(seed: int):
    rng = np.random.default_rng(seed)
    n = len(NAMES)
    pos = rng.uniform(-2.5, 2.5, (n, 3)) + [0, 0, 4]
    pose = np.column_stack([pos, rng.uniform(-np.pi, np.pi, n)])
    vel = np.column_stack([rng.normal(0, 1.0, (n, 3)), np.zeros(n)])
    intents = vel[:, :3] + rng.normal(0, 0.5, (n, 3))  # what each controller commanded last tick
    dpose = pose + np.column_stack([rng.normal(0, 1.0, (n, 3)), np.zeros(n)])
    dvel = np.column_stack([rng.normal(0, 1.0, (n, 3)), np.zeros(n)])
    return pose, vel, intents, dpose, dvel


def _rows(problem, ref_map):
    out = {}
    for kind, ref, a, b in zip(problem.soft_kind, problem.soft_ref, problem.soft_a, problem.soft_b):
        ref = int(ref)
        if kind in (Active.PEER, Active.AVOID):
            ref = ref_map(ref)
        out[(int(kind), ref)] = (a, b)
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("peer_model", ["relative", "reciprocal"])
def test_agent_and_simulator_build_the_same_rows(seed, peer_model):
    from showctl.runtime.agent import agent_bus

    cfg = ControllerConfig(d_safe_m=1.1, peer_model=peer_model, fence=Geofence(min_m=(-6, -6, 0.5), max_m=(6, 6, 9)))
    pose, vel, intents, dpose, dvel = _state(seed)
    n, t = len(NAMES), 10.0
    stamps = np.full(n, t)

    # the simulator: one bus for all, every drone's LP in one step
    sim_bus = InProcessBus(n, peer_max_speed_mps=3.5, silent_after_s=cfg.localization_timeout_s)
    sim_bus.publish(np.ones(n, bool), pose[:, :3], vel[:, :3], stamps, intents)
    sim = LPController(cfg).step(ControlInputs(t, np.arange(n), pose, vel, stamps, dpose, dvel, sim_bus.snapshot(t)))

    for me in range(n):
        # the agent of drone `me`: the others' messages arrive over Zenoh, its own row is what it published
        bus = agent_bus(_Session(), "showctl/x", NAMES, me, peer_max_speed_mps=3.5,
                        silent_after_s=cfg.localization_timeout_s)
        for k in range(n):
            if k != me:
                msg = StateMessage(NAMES[k], k, t, tuple(pose[k, :3]), tuple(vel[k, :3]), "SHOW", 1)
                bus.peers.update(msg, intents[k])
        bus.publish(np.ones(1, bool), pose[me:me + 1, :3], vel[me:me + 1, :3], stamps[me:me + 1], intents[me:me + 1])
        one = LPController(cfg).step(ControlInputs(t, np.array([0]), pose[me:me + 1], vel[me:me + 1], stamps[me:me + 1],
                                                   dpose[me:me + 1], dvel[me:me + 1], bus.snapshot(t)))
        got = _rows(one.batch.problem(0), lambda ref: ref - 1)  # the agent's peers: show index + 1
        want = _rows(sim.batch.problem(me), lambda ref: ref)
        assert sorted(got) == sorted(want), f"drone {me}"
        for key, (a, b) in want.items():
            np.testing.assert_allclose(got[key][0], a, rtol=0, atol=1e-12, err_msg=f"drone {me} row {key}")
            assert got[key][1] == pytest.approx(b, rel=1e-12, abs=1e-12), f"drone {me} row {key}"
        np.testing.assert_allclose(one.batch.v_pid[0], sim.batch.v_pid[me], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.command[0], sim.command[me], rtol=0, atol=1e-9)
