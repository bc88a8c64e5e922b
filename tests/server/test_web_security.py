"""The web surface of `create_app`: security headers, offline /docs, the documented 405/422 answers, and
the log filter that keeps tokens out of log lines (the real-process check: tests/integration/test_server_secrets.py)."""

from __future__ import annotations

import logging
import re
import warnings

import pytest

from server.app import create_app
from server.settings import Settings
from server.web_security import RedactSecrets, content_security_policy, redact

TOKEN = "op-web-security-token"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with warnings.catch_warnings():  # starlette would rather have httpx2; httpx is what this project uses
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
    settings = Settings(
        database=tmp_path_factory.mktemp("web") / "web.db",
        zenoh_enabled=False,
        scene_enabled=False,
        policy="constant",
        operator_token=TOKEN,
    )
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as client:
        client.headers["Authorization"] = f"Bearer {TOKEN}"
        yield client


def test_every_kind_of_response_carries_the_security_headers(client):
    for path in (
        "/",
        "/observer.html",
        "/js/operator.js",
        "/docs",
        "/openapi.json",
        "/api/health",
        "/api/nope",
    ):
        r = client.get(path)
        csp = r.headers["content-security-policy"]
        assert (
            "default-src 'self'" in csp and "frame-ancestors 'none'" in csp and "'unsafe-inline'" not in csp
        )
        assert "connect-src 'self' ws://127.0.0.1:8000 wss://127.0.0.1:8000" in csp
        assert r.headers["referrer-policy"] == "no-referrer"
        assert r.headers["x-frame-options"] == "DENY" and r.headers["x-content-type-options"] == "nosniff"
    assert client.get("/api/health").headers["cache-control"] == "no-store"


def test_csp_frames_only_the_scene_port_and_ignores_a_forged_host():
    assert "frame-src http://*:8081 https://*:8081;" in content_security_policy("127.0.0.1:8000", 8081)
    assert "frame-src 'none';" in content_security_policy("127.0.0.1:8000", None)
    forged = content_security_policy("evil.example; script-src *", 8081)
    assert "evil" not in forged and "connect-src 'self';" in forged


def test_docs_page_and_its_assets_come_from_the_server(client):
    page = client.get("/docs")
    assert page.status_code == 200 and "<script" in page.text
    assert "//" not in page.text.replace("<!doctype html>", "")  # no absolute (CDN) URL
    for asset in ("/docs/assets/swagger-ui-bundle.js", "/docs/assets/swagger-ui.css", "/docs/init.js"):
        r = client.get(asset)
        assert r.status_code == 200 and len(r.content) > 100, asset
    assert client.get("/redoc").status_code == 404


def test_unsupported_method_on_an_api_path_answers_405_with_its_real_methods(client):
    r = client.options("/api/sessions/1/stage")
    assert (r.status_code, r.headers["allow"]) == (405, "POST") and "OPTIONS" in r.json()["detail"]
    r = client.request("PATCH", "/api/sessions")
    assert (r.status_code, r.headers["allow"]) == (405, "GET, HEAD, POST")
    r = client.get("/api/no/such/route")
    assert r.status_code == 404 and "no API route" in r.json()["detail"]


def test_a_body_that_is_not_utf8_is_a_documented_422(client):
    r = client.post(
        "/api/participants", content=b'{"code": "P\xff"}', headers={"content-type": "application/json"}
    )
    assert r.status_code == 422
    (issue,) = r.json()["detail"]
    assert issue["loc"] == ["body"] and "not UTF-8" in issue["msg"] and "0xff" in issue["msg"]


def test_the_schema_documents_both_shapes_of_422(client):
    spec = client.get("/openapi.json").json()
    schema = spec["paths"]["/api/robots/{robot_id}/primitive"]["post"]["responses"]["422"]
    refs = {s["$ref"].rsplit("/", 1)[1] for s in schema["content"]["application/json"]["schema"]["anyOf"]}
    assert refs == {"ValidationErrorView", "ErrorView"}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            '"WebSocket /ws?token=abc-123&client_id=t1" [accepted]',
            '"WebSocket /ws?token=[redacted]&client_id=t1" [accepted]',
        ),
        ("GET /?key=K_9-x HTTP/1.1", "GET /?key=[redacted] HTTP/1.1"),
        ("authorization: Bearer s3cr3t, next", "authorization: Bearer [redacted], next"),
        ("no secrets here", "no secrets here"),
    ],
)
def test_redact_replaces_secret_values_only(text, expected):
    assert redact(text) == expected


def test_log_filter_redacts_the_formatted_message_and_tracebacks():
    record = logging.LogRecord(
        "uvicorn.error",
        logging.INFO,
        __file__,
        1,
        '%s - "WebSocket %s" [accepted]',
        ("127.0.0.1:5", "/ws?token=tok-1"),
        None,
    )
    assert (
        RedactSecrets().filter(record)
        and record.getMessage() == '127.0.0.1:5 - "WebSocket /ws?token=[redacted]" [accepted]'
    )
    try:
        raise ValueError("bad url /ws?token=tok-2")
    except ValueError:
        import sys

        record = logging.LogRecord("x", logging.ERROR, __file__, 1, "failed", (), sys.exc_info())
    RedactSecrets().filter(record)
    text = logging.Formatter().format(record)
    assert "tok-2" not in text and "token=[redacted]" in text


def test_options_on_every_documented_path_lists_exactly_its_methods(client):
    for template, operations in client.get("/openapi.json").json()["paths"].items():
        methods = {m.upper() for m in operations}
        if "OPTIONS" in methods:
            continue
        r = client.options(re.sub(r"\{[^}]+\}", "1", template))
        assert r.status_code == 405, template
        assert set(r.headers["allow"].split(", ")) == methods | ({"HEAD"} if "GET" in methods else set()), (
            template
        )
