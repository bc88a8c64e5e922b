"""The live loop end to end: a real server process, sim bridges in their own processes, Zenoh on loopback,
the study record in a SQLite file. The sim runs 10x faster than real time so an episode takes seconds."""

from __future__ import annotations

import sqlite3
import time

import pytest

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge, WsClient, is_proposal, robot_state

pytestmark = pytest.mark.integration
AT_PARTICIPANT = ("TO PARTICIPANT", "PARTICIPANT HANDOVER")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = ServerProcess(tmp_path_factory.mktemp("server"))
    yield server
    server.stop()


@pytest.fixture
def robot(server, request):
    """A fresh simulated robot per test (its own bridge process and id)."""
    robot_id = request.node.name.replace("test_", "").replace("_", "-")[:40]
    bridge = SimBridge(robot_id, server.zenoh_endpoint)
    try:
        server.wait_robot(robot_id)
        yield robot_id, bridge
    finally:
        bridge.stop()


@pytest.fixture
def ws(server):
    client = WsClient(server)
    yield client
    client.close()


def db_rows(server, sql, params=()):
    with sqlite3.connect(server.db) as conn:
        return conn.execute(sql, params).fetchall()


def session_for(server, robot_id: str, condition: str) -> int:
    r = server.post(
        "/api/sessions",
        {"participant_code": f"P-{robot_id}"[:32], "condition": condition, "robot_id": robot_id},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.mark.slow
def test_assist_full_episode_with_an_otp_change_is_executed_and_recorded(server, robot, ws):
    robot_id, _ = robot
    sid = session_for(server, robot_id, "assist")
    proposal = ws.wait(
        is_proposal(robot_id, "START_EPISODE", session_id=sid), what="a START_EPISODE proposal"
    )["proposal"]
    assert proposal["primitive"] == "APPROACH" and proposal["probabilities"]["episode_start"]
    r = server.post(f"/api/proposals/{proposal['id']}/approve", {"otp": "LEFT"})
    assert r.status_code == 200, r.text
    ws.wait(
        robot_state(robot_id, lambda s: s["primitive"] == "APPROACH" and s["otp"] == "LEFT"),
        what="the robot approaching",
    )
    for point in ("START_TRANSFER", "TRANSFER_COMPLETE"):
        p = ws.wait(is_proposal(robot_id, point, session_id=sid), timeout=15, what=f"a {point} proposal")[
            "proposal"
        ]
        assert server.post(f"/api/proposals/{p['id']}/approve").status_code == 200
    # RETRACT runs, the experimenter exchanges, and the robot is back: the next episode is proposed.
    ws.wait(
        lambda m: (
            is_proposal(robot_id, "START_EPISODE", session_id=sid)(m)
            and m["proposal"]["id"] != proposal["id"]
        ),
        timeout=20,
        what="the next START_EPISODE proposal",
    )
    decisions = db_rows(
        server,
        "SELECT action, proposed_primitive, executed_primitive, executed_otp FROM decisions"
        " WHERE session_id = ? ORDER BY id",
        [sid],
    )
    # The OTP is re-estimated at the participant (the constant policy says MIDDLE).
    assert decisions[:3] == [
        ("change_otp", "APPROACH", "APPROACH", "LEFT"),
        ("approve", "REACH", "REACH", "MIDDLE"),
        ("approve", "RETRACT", "RETRACT", None),
    ]
    acks = db_rows(
        server,
        "SELECT c.name, a.accepted FROM commands c JOIN acks a ON a.command_id = c.id"
        " WHERE c.session_id = ? ORDER BY c.issued_at",
        [sid],
    )
    assert acks == [("APPROACH", 1), ("REACH", 1), ("RETRACT", 1)]
    wait_until(
        lambda: (
            db_rows(
                server,
                "SELECT count(*) FROM episodes WHERE session_id = ? AND number = 0 AND end_time_s IS NULL",
                [sid],
            )[0][0]
            == 1
        ),
        5,
        "episode 0 recorded",
    )
    assert db_rows(server, "SELECT count(*) FROM frames WHERE session_id = ?", [sid])[0][0] > 20


def test_auto_mode_executes_after_the_grace_period_and_veto_holds_it(server, robot, ws):
    robot_id, _ = robot
    sid = session_for(server, robot_id, "auto")
    armed = server.post(f"/api/robots/{robot_id}/arm")  # an auto session proposes nothing until armed
    assert armed.status_code == 200 and armed.json()["armed"], armed.text
    proposal = ws.wait(is_proposal(robot_id, "START_EPISODE", session_id=sid), what="an auto proposal")[
        "proposal"
    ]
    assert proposal["execute_at"] == pytest.approx(proposal["created_at"] + 0.3, abs=0.01)
    ws.wait(
        robot_state(robot_id, lambda s: s["primitive"] == "APPROACH" and not s["held"]), what="auto execution"
    )
    assert server.post(f"/api/robots/{robot_id}/veto").status_code == 200
    ws.wait(robot_state(robot_id, lambda s: s["held"]), what="the primitive held after the veto")
    assert ("vetoed",) in db_rows(server, "SELECT status FROM proposals WHERE id = ?", [proposal["id"]])


def test_teleop_manual_primitives_wizard_of_oz(server, robot, ws):
    robot_id, _ = robot
    sid = session_for(server, robot_id, "teleop")
    ws.wait(
        lambda m: m["type"] == "prediction" and m["prediction"]["robot_id"] == robot_id,
        what="predictions as hints",
    )
    r = server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "RIGHT"})
    assert r.status_code == 200, r.text
    ws.wait(
        lambda m: (
            m["type"] == "command"
            and m["command"]["command_id"] == r.json()["command_id"]
            and m["command"]["acked"]
        ),
        what="the robot accepting APPROACH",
    )
    ws.wait(
        robot_state(robot_id, lambda s: s["status"] in AT_PARTICIPANT and s["primitive"] is None),
        timeout=10,
        what="the robot at the participant",
    )
    assert (
        server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "REACH", "otp": "RIGHT"}).status_code
        == 200
    )
    ws.wait(
        robot_state(robot_id, lambda s: s["gripper"][1] < -0.3 and s["primitive"] is None),
        timeout=10,
        what="the arm at the RIGHT OTP",
    )
    assert not [
        m for m in ws.messages.snapshot() if is_proposal(robot_id, session_id=sid)(m)
    ]  # teleop: no proposals
    assert db_rows(
        server, "SELECT action, executed_primitive FROM decisions WHERE session_id = ? ORDER BY id", [sid]
    ) == [("manual", "APPROACH"), ("manual", "REACH")]


def test_estop_is_confirmed_by_the_robot_fast_and_latches(server, robot, ws):
    robot_id, _ = robot
    session_for(server, robot_id, "teleop")
    server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "MIDDLE"})
    ws.wait(robot_state(robot_id, lambda s: s["primitive"] == "APPROACH"), what="the robot moving")
    start = time.time()
    r = server.post(f"/api/robots/{robot_id}/estop", client="another-tab")  # any operator, no lease
    assert r.status_code == 200, r.text
    command_id = r.json()["command_id"]
    ack = ws.wait(
        lambda m: (
            m["type"] == "command" and m["command"]["command_id"] == command_id and m["command"]["acked"]
        ),
        timeout=3,
        what="the robot's e-stop acknowledgement",
    )
    latency = ack["_received"] - start
    print(f"BENCH estop_api_to_ack_ms {latency * 1000:.1f} ms")
    assert latency < 0.5, f"e-stop took {latency:.3f} s from the API call to the robot's ack"
    estop = server.robot(robot_id)["estop"]
    assert (estop["latched"], estop["robot_confirmed"], estop["by"]) == (True, True, "another-tab"), estop
    refused = server.post(f"/api/robots/{robot_id}/control", {"control": "RESUME"})
    assert refused.status_code == 409 and "e-stopped" in refused.json()["detail"]
    assert server.post(f"/api/robots/{robot_id}/estop/reset").status_code == 200
    wait_until(
        lambda: not server.robot(robot_id)["estop"]["latched"],
        3,
        "the latch cleared by the robot's RESET ack",
    )


def test_lease_take_over_is_explicit_and_recorded(server, robot):
    robot_id, _ = robot
    assert (
        server.post(f"/api/robots/{robot_id}/lease", {"take_over": False}, client="tab1").status_code == 200
    )
    other = server.post(f"/api/robots/{robot_id}/control", {"control": "HOLD"}, client="tab2")
    assert other.status_code == 409 and "tab1" in other.json()["detail"]
    assert (
        server.post(f"/api/robots/{robot_id}/lease", {"take_over": False}, client="tab2").status_code == 409
    )
    taken = server.post(f"/api/robots/{robot_id}/lease", {"take_over": True}, client="tab2")
    assert taken.json()["holder"] == "tab2" and taken.json()["previous_holder"] == "tab1"
    assert server.put(f"/api/robots/{robot_id}/mode", {"mode": "teleop"}, client="tab1").status_code == 409
    assert server.put(f"/api/robots/{robot_id}/mode", {"mode": "teleop"}, client="tab2").status_code == 200
    events = db_rows(server, "SELECT details FROM events WHERE robot_id = ? AND kind = 'lease'", [robot_id])
    assert any('"taken_from":"tab1"' in d for (d,) in events)


def test_unanswered_assist_proposals_expire(server, robot, ws):
    robot_id, _ = robot
    sid = session_for(server, robot_id, "assist")
    p = ws.wait(is_proposal(robot_id, "START_EPISODE", session_id=sid), what="a proposal")["proposal"]
    expired = ws.wait(
        lambda m: is_proposal(robot_id, status="expired")(m) and m["proposal"]["id"] == p["id"],
        timeout=5,
        what="the proposal expiring",
    )
    assert expired["proposal"]["resolved_at"] >= p["expires_at"]
    assert server.post(f"/api/proposals/{p['id']}/approve").status_code == 409


def test_robot_disappearing_mid_primitive(server, robot, ws):
    robot_id, bridge = robot
    session_for(server, robot_id, "teleop")
    server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "MIDDLE"})
    ws.wait(robot_state(robot_id, lambda s: s["primitive"] == "APPROACH"), what="the robot moving")
    bridge.kill()
    ws.wait(
        lambda m: m["type"] == "robot" and m["robot"]["robot_id"] == robot_id and not m["robot"]["alive"],
        timeout=5,
        what="the robot reported lost",
    )
    lost_at = time.time()
    r = server.post(f"/api/robots/{robot_id}/control", {"control": "RESUME"})
    assert r.status_code == 409 and "not alive" in r.json()["detail"]
    health = server.http.get("/api/health").json()
    assert {"robot_id": robot_id, "alive": False} == {
        k: v
        for k, v in next(x for x in health["robots"] if x["robot_id"] == robot_id).items()
        if k in ("robot_id", "alive")
    }
    lost = wait_until(
        lambda: db_rows(
            server, "SELECT details FROM events WHERE robot_id = ? AND kind = 'robot_lost'", [robot_id]
        ),
        3,
        "robot_lost recorded",
    )
    assert '"running_primitive":"APPROACH"' in lost[0][0]
    back = SimBridge(robot_id, server.zenoh_endpoint)  # the robot restarts: same id, fresh sim
    try:
        ws.wait(
            lambda m: (
                m["type"] == "robot"
                and m["robot"]["robot_id"] == robot_id
                and m["robot"]["alive"]
                and m["_received"] > lost_at
            ),
            timeout=20,
            what="the robot found again",
        )
        r = server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "LEFT"})
        assert r.status_code == 200, r.text
        ws.wait(
            lambda m: (
                m["type"] == "command"
                and m["command"]["command_id"] == r.json()["command_id"]
                and m["command"]["acked"]
            ),
            what="the restarted robot accepting a command",
        )
    finally:
        back.stop()


def test_websocket_refuses_foreign_origins_and_bad_tokens(server):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    for origin, token, code in (
        ("http://evil.example", "op-secret-token", 4403),
        (server.base, "wrong", 4401),
    ):
        with connect(f"ws://127.0.0.1:{server.port}/ws?token={token}", origin=origin, open_timeout=10) as ws:
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)
        assert closed.value.rcvd.code == code
