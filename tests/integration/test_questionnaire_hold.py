"""The questionnaire tablet against a real server subprocess and a sim bridge over Zenoh: opening it holds
the moving robot (and it stays held while open and after), the participant's token can answer but never
command the robot, and the answers land in the study record per stage."""

from __future__ import annotations

import pytest

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge
from tests.integration.tablet import participant_token


@pytest.fixture
def rig(tmp_path):
    server = ServerProcess(tmp_path)
    bridge = SimBridge("r1", server.zenoh_endpoint, speed=1.0)
    try:
        server.wait_robot("r1")
        yield server
    finally:
        bridge.stop()
        server.stop()


@pytest.mark.slow
def test_robot_held_while_the_questionnaire_is_open(rig):
    server = rig
    tablet = {"Authorization": f"Bearer {participant_token(server)}", "X-Client-Id": "tablet"}
    session = server.post(
        "/api/sessions", {"participant_code": "P01", "condition": "assist", "robot_id": "r1"}
    )
    assert session.status_code == 201, session.text
    sid = session.json()["id"]
    assert server.post(f"/api/sessions/{sid}/stage", {"name": "Assembly"}).status_code == 200
    moving = server.post("/api/robots/r1/primitive", {"primitive": "APPROACH", "otp": "LEFT"})
    assert moving.status_code == 200, moving.text
    wait_until(
        lambda: (s := server.robot("r1").get("state")) and s["primitive"] == "APPROACH" and not s["held"],
        15,
        "the robot approaching",
    )

    opened = server.post("/api/questionnaires/open", {"session_id": sid})
    assert opened.status_code == 200, opened.text
    view = opened.json()
    assert (view["stage"], view["held_robot"]) == ("Assembly", "r1")
    assert [i["id"] for i in view["instruments"]] == ["collaboration", "perception"]
    wait_until(lambda: server.robot("r1")["state"]["held"], 5, "the robot held")
    assert server.get(f"/api/sessions/{sid}").json()["current_stage"]["name"] == "Questionnaire"

    # the tablet: reads the questionnaire and answers, and nothing else
    current = server.http.get("/api/questionnaires/current", headers=tablet).json()
    assert current["open"] and current["participant_code"] == "P01"
    answer = {"instrument": "perception", "scale": "safety", "values": {"sa1": 4, "sa2": 2, "sa3": 1}}
    assert server.http.post("/api/questionnaires/answers", json=answer, headers=tablet).status_code == 200
    for path, body in (
        ("/api/robots/r1/control", {"control": "RESUME"}),
        ("/api/robots/r1/primitive", {"primitive": "RETRACT"}),
        ("/api/robots/r1/estop/reset", {}),
        ("/api/questionnaires/close", {}),
    ):
        refused = server.http.post(path, json=body, headers=tablet)
        assert refused.status_code == 403 and "participant" in refused.json()["detail"], (path, refused.text)
    for path in ("/api/robots", f"/api/sessions/{sid}/episodes", "/api/report"):
        assert server.http.get(path, headers=tablet).status_code == 403, path
    bad = server.http.post(
        "/api/questionnaires/answers",
        headers=tablet,
        json={**answer, "values": {"sa1": 9, "sa2": 2, "sa3": 1}},
    )
    assert bad.status_code == 422 and "1..5" in bad.json()["detail"]
    # the operator cannot move the robot either while the participant is busy with the tablet
    for path, body in (
        ("/api/robots/r1/control", {"control": "RESUME"}),
        ("/api/robots/r1/control", {"control": "REVERSE"}),
        ("/api/robots/r1/primitive", {"primitive": "RETRACT"}),
    ):
        refused = server.post(path, body)
        assert refused.status_code == 409 and "questionnaire is open" in refused.json()["detail"], (
            refused.text
        )
    assert server.post("/api/robots/r1/control", {"control": "HOLD"}).status_code == 200  # stopping is fine
    assert server.robot("r1")["state"]["held"]  # still held after all of that

    closed = server.post("/api/questionnaires/close")
    assert closed.status_code == 200 and not closed.json()["open"]
    assert server.robot("r1")["state"]["held"]  # closing does not move the robot: the operator resumes
    resumed = server.post("/api/robots/r1/control", {"control": "RESUME"})
    assert resumed.status_code == 200, resumed.text
    wait_until(lambda: not server.robot("r1")["state"]["held"], 5, "the robot resumed after the close")
    assert not server.http.get("/api/questionnaires/current", headers=tablet).json()["open"]
    csv = server.get(f"/api/questionnaires/export.csv?sessions={sid}").text.splitlines()
    assert csv[0].startswith("session,participant,condition,stage") and len(csv) == 4
    assert csv[1].startswith(f"{sid},P01,assist,Assembly,perception,safety,sa1,0,4")
