"""Schemathesis fuzzing of the OpenAPI (operator token): no 5xx, every response documented
and matching its schema. Kept short: a few examples per operation."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from gs_helpers import authorize_as_operator, make_settings
from hypothesis import HealthCheck, settings

from groundstation.app import create_app

schemathesis = pytest.importorskip("schemathesis")
from schemathesis.checks import positive_data_acceptance  # noqa: E402

DATA_DIR = Path(tempfile.mkdtemp(prefix="batmobility-gs-fuzz-"))  # the app exists at import
APP = create_app(make_settings(DATA_DIR))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def station() -> Iterator[None]:
    """Run the app's lifespan (the station) around the module's fuzz cases, then remove its
    data folder (it holds the vehicle keys)."""
    with TestClient(APP):
        yield
    shutil.rmtree(DATA_DIR, ignore_errors=True)


authorize_as_operator(schema)


@schema.parametrize()
@settings(max_examples=8, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):  # type: ignore[no-untyped-def]
    # Free-form profile and mission bodies are schema-valid JSON objects that the station
    # validates physically (422 with the problems), so "schema-valid data is accepted" does
    # not hold by design; every other check (no 5xx, documented status codes, response
    # schemas, Allow headers, auth) does.
    case.call_and_validate(excluded_checks=[positive_data_acceptance])
