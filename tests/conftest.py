"""Shared fixtures: a simulated bench with its twins, started and stopped per test."""

import pytest

from sphbench.sim.twins.bench import BenchParams
from sphbench.sim.twins.session import SimSession


@pytest.fixture
def session(tmp_path):
    """A fast simulated bench (speed max) with twins; yields the SimSession."""
    s = SimSession(BenchParams(boot_delay=0.05), seed=3, speed=None)
    s.counter.link = None
    s.start()
    yield s
    s.stop()


def make_session(**kw) -> SimSession:
    params = kw.pop("params", BenchParams(boot_delay=0.05))
    return SimSession(params, **kw).start()
