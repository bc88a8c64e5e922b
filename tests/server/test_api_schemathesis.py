"""Schemathesis against the live OpenAPI spec with valid tokens: no 5xx, responses match the schema.

Bounded: a few examples per operation, plus one run of Schemathesis' coverage phase (its command line,
every check: unsupported methods with their `Allow`, malformed and non-UTF-8 bodies, wrong types).
"""

from __future__ import annotations

import subprocess
import sys

import pytest
import requests
import schemathesis
from hypothesis import HealthCheck, given, settings

from tests.server.api_rig import TOKENS, InProcessServer


@pytest.fixture(scope="module")
def api_server(tmp_path_factory):
    server = InProcessServer(tmp_path_factory.mktemp("schemathesis"))
    yield server
    server.stop()


@pytest.fixture(scope="module")
def api_schema(api_server):
    return schemathesis.openapi.from_url(api_server.base + "/openapi.json")


@pytest.fixture(scope="module")
def http_session():
    with requests.Session() as session:
        yield session


@pytest.mark.slow
def test_api_conforms_to_its_schema(api_schema, api_server, http_session):
    # The operator token may call every route (annotations included), so every operation is exercised past auth.
    headers = {"Authorization": f"Bearer {TOKENS['operator']}", "X-Client-Id": "schemathesis"}
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 25
    for operation in operations:

        @settings(max_examples=4, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        @given(case=operation.as_strategy())
        def check(case):
            case.call_and_validate(base_url=api_server.base, session=http_session, headers=headers)

        check()


@pytest.mark.slow
def test_coverage_phase_finds_nothing(api_server, tmp_path):
    # Deterministic: ~1,300 cases at the schema's edges, each judged by every check Schemathesis has.
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "schemathesis.cli",
            "run",
            api_server.base + "/openapi.json",
            "--phases",
            "coverage",
            "--checks",
            "all",
            "--generation-deterministic",
            "-H",
            f"Authorization: Bearer {TOKENS['operator']}",
            "-H",
            "X-Client-Id: schemathesis-coverage",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-8000:] + run.stderr[-2000:]
