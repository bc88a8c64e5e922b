"""One operator-action path: a REST route and its WebSocket message reach `server.actions.act` and get the same
answer (status and reason), e.g. an unknown proposal is 404 on both (was 409 on the socket)."""

from __future__ import annotations

import json

import httpx
import pytest

from tests.server.api_rig import TOKENS, InProcessServer


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = InProcessServer(tmp_path_factory.mktemp("actions"))
    yield server
    server.stop()


def _over_the_socket(server, message: dict) -> tuple[int, str]:
    from websockets.sync.client import connect

    url = f"ws://127.0.0.1:{server.runtime.port}/ws?token={TOKENS['operator']}&client_id=tab1"
    with connect(url) as ws:
        ws.send(json.dumps({**message, "request_id": "r"}))
        reply = json.loads(ws.recv(timeout=5))
        while reply["type"] != "result":
            reply = json.loads(ws.recv(timeout=5))
    assert reply["ok"] is False and reply["request_id"] == "r"
    return reply["status"], reply["detail"]


def _over_rest(server, method: str, path: str, body: dict | None = None) -> tuple[int, str]:
    with httpx.Client(base_url=server.base, timeout=10) as http:
        answer = http.request(method, path, json=body or {}, headers=server.headers("operator", "tab1"))
    return answer.status_code, answer.json()["detail"]


@pytest.mark.parametrize(
    ("method", "path", "body", "message"),
    [
        ("POST", "/api/proposals/nope/approve", {}, {"type": "approve", "proposal_id": "nope"}),
        ("POST", "/api/proposals/nope/reject", None, {"type": "reject", "proposal_id": "nope"}),
        ("POST", "/api/robots/ghost/veto", None, {"type": "veto", "robot_id": "ghost"}),
        ("POST", "/api/robots/r1/estop/reset", None, {"type": "estop_reset", "robot_id": "r1"}),
    ],
)
def test_rest_and_websocket_refuse_alike(server, method, path, body, message):
    rest = _over_rest(server, method, path, body)
    assert rest[0] in (404, 409), rest
    assert _over_the_socket(server, message) == rest


def test_an_unknown_proposal_is_404_everywhere(server):
    assert _over_rest(server, "POST", "/api/proposals/nope/approve", {}) == (404, "no proposal 'nope'")
    assert _over_the_socket(server, {"type": "reject", "proposal_id": "nope"}) == (404, "no proposal 'nope'")
