"""Study structure through the API: participants, sessions, stages with the questionnaire pause, observer
annotations with history, and the exports (FACT CSV readable by the training pipeline + corrections)."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
import time

import httpx
import pytest

from policy.fact_csv import read_fact_csv
from policy.fact_schema import BaseStatus, Status
from policy.vocabulary import Primitive
from tests.integration.bridge_rig import wait_until
from tests.server.api_rig import InProcessServer
from tests.server.live_fakes import AT_STORAGE, pose, state

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


@pytest.fixture
def server(tmp_path):
    server = InProcessServer(tmp_path)
    yield server
    server.stop()


@pytest.fixture
def op(server):
    with httpx.Client(base_url=server.base, headers=server.headers("operator"), timeout=10) as client:
        yield client


def test_sessions_stages_and_the_questionnaire_pause(server, op):
    assert op.post("/api/participants", json={"code": "P07"}).status_code == 201
    assert op.post("/api/participants", json={"code": "P07"}).status_code == 409
    session = op.post(
        "/api/sessions", json={"participant_code": "P07", "condition": "auto", "robot_id": "r1"}
    ).json()
    assert server.live.session_id == session["id"] and server.live.mode.value == "auto"
    for name in ("Preparation", "Assembly", "Questionnaire", "Painting"):
        view = op.post(f"/api/sessions/{session['id']}/stage", json={"name": name}).json()
    assert [(s["name"], s["kind"]) for s in view["stages"]] == [
        ("Preparation", "task"),
        ("Assembly", "task"),
        ("Questionnaire", "pause"),
        ("Painting", "task"),
    ]
    assert (
        all(s["end_time_s"] is not None for s in view["stages"][:-1])
        and view["current_stage"]["name"] == "Painting"
    )
    ended = op.post(f"/api/sessions/{session['id']}/end").json()
    assert ended["ended_at"] is not None and ended["current_stage"] is None
    assert server.live.session_id not in (
        None,
        session["id"],
    )  # the robot records into a new automatic session
    assert op.post(f"/api/sessions/{session['id']}/stage", json={"name": "Assembly"}).status_code == 409
    assert op.get("/api/sessions/999").status_code == 404


def test_annotations_are_revisions_and_only_the_newest_counts(server, op):
    sid = op.post(
        "/api/sessions", json={"participant_code": "P08", "condition": "assist", "robot_id": "r1"}
    ).json()["id"]
    obs = httpx.Client(base_url=server.base, headers=server.headers("observer", "obs1"))
    url = f"/api/sessions/{sid}/episodes/0/annotations"
    assert obs.post(url, json={"quality": "GOOD"}).json()["revision"] == 1
    assert (
        obs.post(url, json={"handover_type": "ROBOT TO HUMAN", "errors": ["timing_late"]}).json()["revision"]
        == 2
    )
    third = obs.post(url, json={"quality": "BAD", "notes": "reached early", "notes_time_s": 12.5}).json()
    assert (third["quality"], third["handover_type"], third["errors"], third["notes"]) == (
        "BAD",
        "ROBOT TO HUMAN",
        ["timing_late"],
        "reached early",
    )
    assert [a["quality"] for a in op.get(url).json()] == ["GOOD", "GOOD", "BAD"]
    assert (
        httpx.post(server.base + url, json={"quality": "GOOD"}, headers=server.headers("viewer")).status_code
        == 403
    )
    assert obs.post(url, json={"quality": "EXCELLENT"}).status_code == 422
    obs.close()


def test_live_session_exports_as_fact_csv_and_corrections(server, op, tmp_path):
    sid = op.post(
        "/api/sessions", json={"participant_code": "P09", "condition": "assist", "robot_id": "r1"}
    ).json()["id"]
    live = server.live

    def drive():
        start = live.session_started_at
        places = (
            [AT_STORAGE] * 8
            + [
                dict(
                    status=Status.TO_PARTICIPANT,
                    base=BaseStatus.TO_PARTICIPANT,
                    primitive=Primitive.APPROACH,
                    progress=0.5,
                )
            ]
            * 6
            + [AT_STORAGE] * 4
        )
        for i, kwargs in enumerate(places):
            live.on_state(state(i + 1, t=0.1 * i, **kwargs))
            live.on_pose(pose(i + 1, 0.1 * i))
            live.tick(start + 0.1 * i + 0.001)

    server.call_sync(drive)
    proposal = server.live.proposal
    assert proposal is not None and proposal.primitive == Primitive.APPROACH
    assert op.post(f"/api/proposals/{proposal.id}/reject").status_code == 200
    httpx.post(
        f"{server.base}/api/sessions/{sid}/episodes/0/annotations",
        json={"quality": "GOOD"},
        headers=server.headers("observer"),
    )
    fact = op.get(f"/api/sessions/{sid}/export/fact.csv")
    assert fact.status_code == 200 and fact.headers["content-type"].startswith("text/csv")
    path = tmp_path / "live.csv"
    path.write_text(fact.text, newline="")
    session = read_fact_csv(path)  # the training pipeline reads the project's own logs
    assert len(session) >= 18 and session.episode[-1] == 0
    assert session.category("handover quality", 0).value == "GOOD"
    corrections = list(
        csv.DictReader(io.StringIO(op.get(f"/api/sessions/{sid}/export/corrections.csv").text))
    )
    rejected = [r for r in corrections if r["action"] == "reject"]
    assert rejected and rejected[0]["proposed_primitive"] == "APPROACH" and rejected[0]["corrected"] == "1"
    assert '"episode_start"' in rejected[0]["probabilities"]


def test_export_command_writes_both_files(server, op, tmp_path):
    sid = op.post(
        "/api/sessions", json={"participant_code": "P10", "condition": "teleop", "robot_id": "r1"}
    ).json()["id"]
    server.call_sync(
        lambda: [server.live.on_state(state(1, **AT_STORAGE)), server.live.tick(time.time() + 0.5)]
    )
    server.call(server.runtime.recorder.durable(lambda s: None))
    wait_until(
        lambda: server.runtime.read(
            lambda s: s.db.execute("SELECT count(*) FROM frames WHERE session_id = ?", [sid]).fetchone()[0]
        ),
        5,
        "frames",
    )
    out = tmp_path / "s.csv"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "export",
            str(sid),
            "--out",
            str(out),
            "--db",
            str(server.settings.database),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert out.exists() and (tmp_path / "s.corrections.csv").read_text().startswith("session_id,time_s,")


def test_a_clean_shutdown_ends_the_open_sessions(tmp_path):
    server = InProcessServer(tmp_path)
    sid = server.live.session_id
    server.stop()
    import sqlite3

    with sqlite3.connect(server.settings.database) as conn:
        assert conn.execute("SELECT ended_at IS NOT NULL FROM sessions WHERE id = ?", [sid]).fetchone() == (
            1,
        )
