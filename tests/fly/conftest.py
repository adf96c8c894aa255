"""Shared helpers of the fly tests: the short shows and a session on virtual drones."""

from pathlib import Path

import pytest

HERE = Path(__file__).parent
SHORT = HERE / "short_5.yaml"
HOP = HERE / "hop_5.yaml"


@pytest.fixture(scope="session")
def short_show():
    from showctl.choreo import load_show

    return load_show(SHORT)


@pytest.fixture(scope="session")
def hop_show():
    from showctl.choreo import load_show

    return load_show(HOP)


@pytest.fixture(scope="session")
def flown_hop(hop_show):
    """hop_5 flown once to the end on ideal virtual drones (FastClock): (session, records, result).

    Shared by the tests that only read a whole, undisturbed flight (its records and last state are
    not changed by them); about 450 ticks of closed loop, so it is flown once per test session."""
    rec = Recorder()
    session = make_session(hop_show, on_tick=rec)
    result = session.run()
    return session, rec.recs, result


def make_session(show, clock=None, keys=None, faults="ideal", options=None, setup=None, **kw):
    """A FlySession on virtual drones (FastClock unless a clock is given; no log)."""
    from showctl.control import ControllerConfig, LPController
    from showctl.runtime.clock import FastClock
    from showctl.runtime.fly import FlyOptions, FlySession, virtual_fleet
    from showctl.ui.keys import KeyInterpreter, ScriptedKeys

    fleet = virtual_fleet(show, faults, 0)
    if setup is not None:
        setup(fleet)
    cfg = ControllerConfig.from_stage(show.stage, show.profile)
    source = ScriptedKeys(keys) if keys else None
    user_tick = kw.pop("on_tick", None)

    def on_tick(rec, session):  # bound every run: a hang fails instead of waiting forever
        assert rec.t_s <= show.end_s + 60.0, "the run did not end 60 s after the show"
        if user_tick is not None:
            user_tick(rec, session)

    kw["on_tick"] = on_tick
    return FlySession(show, fleet, LPController(cfg, "vertex"), clock or FastClock(), options or FlyOptions(settle_timeout_s=3.0),
                      key_source=source, keys=KeyInterpreter(show.drone_names) if keys else None, **kw)


class Recorder:
    """on_tick hook keeping every record."""

    def __init__(self):
        self.recs = []

    def __call__(self, rec, session):
        self.recs.append(rec)
