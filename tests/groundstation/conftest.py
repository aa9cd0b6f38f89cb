"""Fixtures: a live station (real uvicorn on 127.0.0.1) and a synthetic vehicle connected
through the real GroundStationLink."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from gs_helpers import AGENT, LiveStation, make_settings, serve
from gs_vehicle import SyntheticVehicle, connected_vehicle

from groundstation.app import create_app


@pytest.fixture
def live(tmp_path: Path) -> Iterator[LiveStation]:
    yield from serve(create_app(make_settings(tmp_path)))


@pytest.fixture
def vehicle(live: LiveStation) -> Iterator[SyntheticVehicle]:
    yield from connected_vehicle(live.agent_url, AGENT)
