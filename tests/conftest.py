import functools

import pytest

from drake_mpccbf.scenario import load_scenario
from drake_mpccbf.simulation import simulate


@functools.cache
def _run(name: str, overrides: tuple[str, ...]):
    return simulate(load_scenario(name, overrides), name=name)


@pytest.fixture(scope="session")
def run_scenario():
    """simulate(name, overrides) with results cached for the whole session."""
    return lambda name, *overrides: _run(name, tuple(overrides))
