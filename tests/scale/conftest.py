"""Fixtures of the Ray tests (both modules)."""

from __future__ import annotations

import pytest
from scale_helpers import fly_lockstep

from onboard_agent.jobs import PoolRunner


@pytest.fixture(scope="session")
def flight_reference(tmp_path_factory: pytest.TempPathFactory) -> str:
    """results.json of :func:`scale_helpers.fly_lockstep` in one local process (no Ray)."""
    return fly_lockstep(tmp_path_factory.mktemp("flights-pool1"), PoolRunner(1, show=False))[0]
