"""The hostile-input fuzz suite (issue 23): schemathesis over the OpenAPI in *negative* mode
(schema-violating bodies, parameters and strings where numbers go), and hypothesis over real
profile and mission documents with one number replaced by NaN, Infinity, a string, a
boolean, null or a huge value, sent as raw JSON the way an attacker would. The station must
answer every one with a documented 4xx (or a 200 that says "invalid"), never a 5xx, and
never store or forward any of them."""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from gs_helpers import OP_HEADERS, VIEW_HEADERS, authorize_as_operator, make_settings
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.app import create_app
from onboard_agent.paths import CONFIGS
from onboard_agent.radar.profile import load_profile
from onboard_agent.tomlio import read_toml

schemathesis = pytest.importorskip("schemathesis")
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import positive_data_acceptance  # noqa: E402

DATA_DIR = Path(tempfile.mkdtemp(prefix="batmobility-gs-hostile-"))
APP = create_app(make_settings(DATA_DIR))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
schema.config.generation.update(modes=[GenerationMode.NEGATIVE])
NOT_NUMBERS: list[Any] = [math.nan, math.inf, -math.inf, "0.5", True]
"""Never a valid value of a number field."""
HOSTILE: list[Any] = [*NOT_NUMBERS, None, 1e308, -(10**400)]
"""Also null (valid only where a field is optional) and values beyond every limit."""
JSON = {"Content-Type": "application/json"}


@pytest.fixture(scope="module", autouse=True)
def station() -> Iterator[TestClient]:
    """The app's lifespan around the module's cases, then its data folder (vehicle keys) goes."""
    with TestClient(APP) as client:
        yield client
    shutil.rmtree(DATA_DIR, ignore_errors=True)


authorize_as_operator(schema)


@schema.parametrize()
@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
def test_schema_violating_requests_are_refused_cleanly(case):  # type: ignore[no-untyped-def]
    case.call_and_validate(excluded_checks=[positive_data_acceptance])


def numeric_paths(doc: Any, at: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths to every number (not bool) in a JSON document."""
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in numeric_paths(v, (*at, k))]
    if isinstance(doc, list):
        return [p for i, v in enumerate(doc) for p in numeric_paths(v, (*at, i))]
    return [at] if isinstance(doc, int | float) and not isinstance(doc, bool) else []


def replaced(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    out = json.loads(json.dumps(doc))
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


PROFILE = load_profile("40hz").to_toml_dict() | {"name": "fuzzed"}
PROFILE_PATHS = numeric_paths(PROFILE)
MISSION = read_toml(CONFIGS / "missions" / "square.toml")
MISSION_PATHS = numeric_paths(MISSION)


def raw(doc: Any) -> str:
    return json.dumps(doc)  # writes NaN / Infinity / huge integers as an attacker may


@given(path=st.sampled_from(PROFILE_PATHS), value=st.sampled_from(HOSTILE))
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_hostile_number_makes_a_profile(station: TestClient, path, value):  # type: ignore[no-untyped-def]
    body = raw(replaced(PROFILE, path, value))
    v = station.post("/api/validate/profile", headers=VIEW_HEADERS | JSON, content=body)
    assert v.status_code in (200, 400), v.text
    if v.status_code == 200 and any(value is bad for bad in NOT_NUMBERS):
        assert v.json()["valid"] is False, (path, value)
    r = station.put("/api/profiles/fuzzed", headers=OP_HEADERS | JSON, content=body)
    assert r.status_code in (200, 400, 422), r.text
    if r.status_code == 200:
        assert not any(value is bad for bad in NOT_NUMBERS), (path, value)
        saved = (DATA_DIR / "profiles" / "fuzzed.toml").read_text()
        assert "nan" not in saved and "inf" not in saved
        assert station.delete("/api/profiles/fuzzed", headers=OP_HEADERS).status_code == 204


@given(path=st.sampled_from(MISSION_PATHS), value=st.sampled_from(HOSTILE))
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_hostile_number_makes_a_mission(station: TestClient, path, value):  # type: ignore[no-untyped-def]
    body = raw({"mission": replaced(MISSION, path, value), "profile": "40hz"})
    r = station.post("/api/validate/mission", headers=VIEW_HEADERS | JSON, content=body)
    assert r.status_code in (200, 400, 422), r.text
    if r.status_code == 200 and any(value is bad for bad in NOT_NUMBERS):
        assert r.json()["valid"] is False, (path, value)
