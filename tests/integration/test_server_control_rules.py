"""Latched means latched, the lease is bound to the credential, session changes need the lease, and autonomy
is armed explicitly - on a real server process, a simulated Fetch over real Zenoh and a real SQLite file."""

from __future__ import annotations

import sqlite3
import time

import pytest

from server.auth import hash_token
from server.store import open_store
from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge, WsClient, is_proposal

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ROBOT = "rules1"
SECOND_OPERATOR = "second-operator-token"  # another operator's own token (stored like a configured one)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rules")
    store = open_store(tmp / "study.db")
    with store.conn:
        store.db.execute(
            "INSERT INTO auth_tokens (role, token_hash, label, created_at) VALUES ('operator', ?, 'config', 0)",
            [hash_token(SECOND_OPERATOR)],
        )
    store.close()
    server = ServerProcess(tmp, grace_period_s=0.3)
    bridge = SimBridge(ROBOT, server.zenoh_endpoint, 10.0)
    try:
        server.wait_robot(ROBOT)
        wait_until(lambda: server.robot(ROBOT)["state"], 10, "robot state")
        yield server
    finally:
        bridge.stop()
        server.stop()


def as_second(server: ServerProcess, method: str, path: str, body=None, client: str = "tab1"):
    headers = {"Authorization": f"Bearer {SECOND_OPERATOR}", "X-Client-Id": client}
    return server.http.request(method, path, json=body, headers=headers)


def rows(server: ServerProcess, sql: str, params=()) -> list:
    with sqlite3.connect(server.db, timeout=10) as conn:
        return conn.execute(sql, params).fetchall()


def reset(server: ServerProcess) -> None:
    server.post(f"/api/robots/{ROBOT}/estop/reset")
    wait_until(lambda: not server.robot(ROBOT)["estop"]["latched"], 10, "the e-stop reset")


def test_every_change_but_the_reset_is_refused_while_latched(server):
    server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True})
    server.put(f"/api/robots/{ROBOT}/mode", {"mode": "assist"})
    assert server.post(f"/api/robots/{ROBOT}/estop").status_code == 200
    refused = {
        "mode": server.put(f"/api/robots/{ROBOT}/mode", {"mode": "auto"}),
        "policy": server.put(f"/api/robots/{ROBOT}/policy", {"vote_window_s": 0.3}),
        "model": server.put(f"/api/robots/{ROBOT}/model", {"version": "constant-1"}),
        "session": server.post(
            "/api/sessions", {"participant_code": "P5", "condition": "auto", "robot_id": ROBOT}
        ),
        "arm": server.post(f"/api/robots/{ROBOT}/arm"),
    }
    ws = WsClient(server)
    try:
        results = []
        for request in ({"type": "set_mode", "mode": "auto"}, {"type": "arm", "armed": True}):
            rid = request["type"]
            ws.send({**request, "robot_id": ROBOT, "request_id": rid})
            results.append(
                ws.wait(lambda m, r=rid: m["type"] == "result" and m.get("request_id") == r, 10, rid)
            )
    finally:
        ws.close()
    assert {k: r.status_code for k, r in refused.items()} == dict.fromkeys(refused, 409), {
        k: r.text for k, r in refused.items()
    }
    assert all("e-stopped" in r.json()["detail"] for r in refused.values()), {
        k: r.text for k, r in refused.items()
    }
    for result in results:  # the WebSocket's actions follow the same rules
        assert not result["ok"] and result["status"] == 409 and "e-stopped" in result["detail"], result
    robot = server.robot(ROBOT)
    assert robot["mode"] == "assist" and not robot["armed"] and robot["estop"]["latched"]
    reset(server)
    assert server.robot(ROBOT)["mode"] == "assist"  # the reset resumes in the mode chosen before the latch
    assert server.put(f"/api/robots/{ROBOT}/mode", {"mode": "teleop"}).json()["mode"] == "teleop"


def test_the_lease_is_bound_to_the_credential_not_only_the_client_id(server):
    assert server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True}).status_code == 200
    holder = server.get(f"/api/robots/{ROBOT}", role="viewer").json()["lease"]["holder"]
    assert holder == "tab1"  # anyone can read the holder's id ...
    spoofed = {  # ... but another operator sending it gets no rights
        "mode": as_second(server, "PUT", f"/api/robots/{ROBOT}/mode", {"mode": "assist"}, client=holder),
        "primitive": as_second(
            server,
            "POST",
            f"/api/robots/{ROBOT}/primitive",
            {"primitive": "APPROACH", "otp": "LEFT"},
            client=holder,
        ),
        "control": as_second(
            server, "POST", f"/api/robots/{ROBOT}/control", {"control": "REVERSE"}, client=holder
        ),
        "release": as_second(server, "DELETE", f"/api/robots/{ROBOT}/lease", client=holder),
    }
    assert {k: r.status_code for k, r in spoofed.items()} == dict.fromkeys(spoofed, 409)
    assert "another login" in spoofed["mode"].json()["detail"]
    assert server.robot(ROBOT)["lease"]["holder"] == "tab1" and server.robot(ROBOT)["mode"] == "teleop"
    taken = as_second(server, "POST", f"/api/robots/{ROBOT}/lease", {"take_over": True}, client=holder)
    assert taken.status_code == 200  # taking over stays possible, explicitly (and recorded)
    assert server.put(f"/api/robots/{ROBOT}/mode", {"mode": "assist"}).status_code == 409  # the first lost it
    assert (
        as_second(server, "PUT", f"/api/robots/{ROBOT}/mode", {"mode": "teleop"}, client=holder).status_code
        == 200
    )
    server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True})


def test_session_changes_need_the_lease(server):
    server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True})
    sid = server.post(
        "/api/sessions", {"participant_code": "P6", "condition": "teleop", "robot_id": ROBOT}
    ).json()["id"]
    watcher = {
        "stage": server.post(f"/api/sessions/{sid}/stage", {"name": "Assembly"}, client="tab-watch"),
        "end": server.post(f"/api/sessions/{sid}/end", client="tab-watch"),
        "new": server.post(
            "/api/sessions",
            {"participant_code": "P7", "condition": "assist", "robot_id": ROBOT},
            client="tab-watch",
        ),
    }
    assert {k: r.status_code for k, r in watcher.items()} == dict.fromkeys(watcher, 409), {
        k: r.text for k, r in watcher.items()
    }
    assert server.get(f"/api/sessions/{sid}").json()["ended_at"] is None
    assert server.post(f"/api/sessions/{sid}/end").status_code == 200  # the holder may


def test_autonomy_acts_only_once_armed_by_the_operator(server):
    server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True})
    ws = WsClient(server)
    try:
        sid = server.post(
            "/api/sessions", {"participant_code": "P8", "condition": "auto", "robot_id": ROBOT}
        ).json()["id"]
        robot = server.robot(ROBOT)
        assert robot["mode"] == "auto" and not robot["armed"]  # creating an auto session does not arm
        later = (
            time.time() + 1.0
        )  # the constant policy says "go" at every step: a second of them, no proposal
        ws.wait(
            lambda m: (
                m["type"] == "prediction"
                and m["prediction"]["decision_point"] is not None
                and m["server_time"] > later
            ),
            10,
            "predictions at a decision point",
        )
        assert not [m for m in ws.messages.snapshot() if is_proposal(ROBOT, session_id=sid)(m)]
        armed = server.post(f"/api/robots/{ROBOT}/arm")
        assert armed.status_code == 200 and armed.json()["armed"], armed.text
        armed_at = armed.json()["armed_at"]
        proposal = ws.wait(is_proposal(ROBOT, session_id=sid), 10, "an auto proposal after arming")[
            "proposal"
        ]
        assert proposal["created_at"] >= armed_at and proposal["mode"] == "auto"
        ws.wait(
            lambda m: m["type"] == "command" and m["command"]["name"] == "APPROACH", 10, "the auto execution"
        )
        assert server.put(f"/api/robots/{ROBOT}/mode", {"mode": "assist"}).status_code == 200
        assert not server.robot(ROBOT)["armed"]  # a mode change disarms
        wrong_mode = server.post(f"/api/robots/{ROBOT}/arm")
        assert wrong_mode.status_code == 409 and "auto" in wrong_mode.json()["detail"]
    finally:
        ws.close()
    server.post(
        f"/api/robots/{ROBOT}/estop"
    )  # stop whatever it does; leave the robot as the next test wants it
    reset(server)
    wait_until(
        lambda: (
            rows(server, "SELECT count(*) FROM events WHERE session_id = ? AND kind = 'armed'", [sid])
            == [(1,)]
        ),
        10,
        "the armed event in the record",
    )
    kinds = rows(
        server,
        "SELECT json_extract(details, '$.reason') FROM events WHERE session_id = ? AND kind = 'disarmed'",
        [sid],
    )
    assert ("mode change",) in kinds
