"""Every state-changing route and WebSocket message refuses a missing or wrong-role token; GET changes nothing."""

from __future__ import annotations

import json
import re

import httpx
import pytest

from server.actions import ACTION_ROLES, WEBSOCKET_ACTIONS
from server.api_models import Role
from tests.server.api_rig import TOKENS, InProcessServer

ANNOTATION_ROUTE = re.compile(r"/annotations$")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = InProcessServer(tmp_path_factory.mktemp("auth"))
    yield server
    server.stop()


@pytest.fixture(scope="module")
def http(server):
    with httpx.Client(base_url=server.base, timeout=10) as client:  # one client: no per-request TLS setup
        yield client


def _fill(path: str) -> str:
    return re.sub(r"\{[^}]+\}", lambda m: "1" if m.group(0) in ("{session_id}", "{episode}") else "r1", path)


def state_changing_routes(spec: dict) -> list[tuple[str, str]]:
    return [
        (method.upper(), path) for path, ops in spec["paths"].items() for method in ops if method != "get"
    ]


@pytest.mark.slow
def test_every_state_changing_route_refuses_missing_and_wrong_role_tokens(server, http):
    spec = http.get("/openapi.json").json()
    routes = state_changing_routes(spec)
    assert len(routes) >= 15
    for method, path in routes:
        allowed = {Role.OPERATOR, Role.OBSERVER} if ANNOTATION_ROUTE.search(path) else {Role.OPERATOR}
        if path == "/api/questionnaires/answers":  # the participant's tablet answers (and nothing else)
            allowed = {Role.OPERATOR, Role.PARTICIPANT}
        url = _fill(path)
        missing = http.request(method, url, json={}, headers=server.headers(None))
        assert missing.status_code == 401, (method, path, missing.text)
        wrong = http.request(method, url, json={}, headers={"Authorization": "Bearer not-a-token"})
        assert wrong.status_code == 401, (method, path)
        for role in set(Role) - allowed:
            refused = http.request(method, url, json={}, headers=server.headers(role.value))
            assert refused.status_code == 403, (method, path, role, refused.text)
        for role in allowed:  # the right role gets past auth (to validation or the action itself)
            assert http.request(method, url, json={}, headers=server.headers(role.value)).status_code not in (
                401,
                403,
            )


def test_reads_need_a_token_but_any_role_and_health_none(server, http):
    spec = http.get("/openapi.json").json()
    assert http.get("/api/health").json()["robots"][0]["robot_id"] == "r1"
    for path, ops in spec["paths"].items():
        if "get" not in ops or path == "/api/health":
            continue
        assert http.get(_fill(path)).status_code == 401, path
        assert http.get(_fill(path), headers=server.headers("viewer")).status_code != 403, path


def test_websocket_messages_are_checked_against_the_role(server):
    from websockets.sync.client import connect

    samples = {
        "approve": {"proposal_id": "x"},
        "reject": {"proposal_id": "x"},
        "veto": {"robot_id": "r1"},
        "control": {"robot_id": "r1", "control": "HOLD"},
        "manual": {"robot_id": "r1", "primitive": "APPROACH"},
        "estop": {"robot_id": "r1"},
        "estop_reset": {"robot_id": "r1"},
        "set_mode": {"robot_id": "r1", "mode": "auto"},
        "arm": {"robot_id": "r1", "armed": True},
        "lease": {"robot_id": "r1"},
        "annotate": {"session_id": 1, "episode": 0, "update": {"quality": "GOOD"}},
        "ping": {"id": 1, "client_time": 1.0},
    }
    assert set(samples) == WEBSOCKET_ACTIONS | {"ping"}
    sent_before = len(server.link.sent)
    with connect(f"ws://127.0.0.1:{server.runtime.port}/ws?token={TOKENS['viewer']}&client_id=v1") as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "snapshot"
        for kind, body in samples.items():
            ws.send(json.dumps({"type": kind, "request_id": kind, **body}))
            reply = json.loads(ws.recv(timeout=5))
            while reply["type"] not in ("result", "pong"):
                reply = json.loads(ws.recv(timeout=5))
            if kind == "ping":  # any role with a live stream
                assert reply["type"] == "pong"
            else:
                assert Role.VIEWER not in ACTION_ROLES[kind]  # no action is the viewer's
                assert (reply["ok"], reply["status"], reply["request_id"]) == (False, 403, kind)
    assert len(server.link.sent) == sent_before  # nothing reached the robot


def test_bad_websocket_messages_get_a_reason_and_the_socket_stays_open(server):
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{server.runtime.port}/ws?token={TOKENS['operator']}&client_id=op9") as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "snapshot"
        for bad in (b"\x00\x01", "not json", json.dumps({"type": "approve"}), json.dumps({"type": "launch"})):
            ws.send(bad)
            reply = json.loads(ws.recv(timeout=5))
            while reply["type"] != "result":
                reply = json.loads(ws.recv(timeout=5))
            assert (reply["ok"], reply["status"]) == (False, 422) and reply["detail"]
        ws.send(json.dumps({"type": "ping", "id": 7, "client_time": 1.5}))
        reply = json.loads(ws.recv(timeout=5))
        while reply["type"] != "pong":
            reply = json.loads(ws.recv(timeout=5))
        assert (reply["id"], reply["client_time"]) == (7, 1.5)


def test_the_participant_tablet_gets_no_live_stream(server):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    token = server.headers("participant")["Authorization"].removeprefix("Bearer ")
    with connect(f"ws://127.0.0.1:{server.runtime.port}/ws?token={token}&client_id=tablet") as ws:
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=5)
    assert closed.value.rcvd.code == 4403 and "participant" in closed.value.rcvd.reason


def test_the_console_pages_are_served_without_a_token(server, http):
    for page in ("/", "/observer.html"):
        r = http.get(page)
        assert r.status_code == 200 and "text/html" in r.headers["content-type"], page
    assert http.get("/openapi.json").json()["info"]["title"] == "handover-console"
