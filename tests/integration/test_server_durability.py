"""kill -9 of the server: the study record is intact, holds every decision and command it answered for
(after the next start has replayed the journal), and telemetry up to at most the last second."""

from __future__ import annotations

import os
import signal
import sqlite3
import time

import pytest

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge

pytestmark = pytest.mark.integration


@pytest.mark.slow
def test_kill_9_keeps_every_decision_and_command(tmp_path):
    server = ServerProcess(tmp_path, telemetry_flush_s=0.25)
    bridge = SimBridge("durable1", server.zenoh_endpoint)
    try:
        server.wait_robot("durable1")
        sid = server.post(
            "/api/sessions", {"participant_code": "P99", "condition": "teleop", "robot_id": "durable1"}
        ).json()["id"]
        wait_until(
            lambda: server.get("/api/robots/durable1").json()["state"], 10, "robot state on the server"
        )
        results = []
        for body in ({"primitive": "APPROACH", "otp": "LEFT"},):
            results.append(server.post("/api/robots/durable1/primitive", body).json())
        for control in ("HOLD", "RESUME", "HOLD", "REVERSE", "HOLD"):
            results.append(server.post("/api/robots/durable1/control", {"control": control}).json())
        results.append(server.post("/api/robots/durable1/estop").json())
        time.sleep(0.6)  # telemetry keeps flowing for a moment
        last_answer = server.post("/api/robots/durable1/estop/reset").json()
        results.append(last_answer)
        killed_at = time.time()
        os.kill(server.proc.pid, signal.SIGKILL)
        server.proc.wait(5)
    finally:
        bridge.stop()
        server.stop()
    assert all(r.get("command_id") for r in results), results
    ServerProcess(tmp_path).stop()  # what the journal holds and SQLite had not yet got is applied at start-up
    with sqlite3.connect(server.db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        commands = {row[0] for row in conn.execute("SELECT id FROM commands WHERE session_id = ?", [sid])}
        decisions = {row[0] for row in conn.execute("SELECT id FROM decisions WHERE session_id = ?", [sid])}
        last_pose = conn.execute(
            "SELECT max(received_at) FROM pose_frames WHERE session_id = ?", [sid]
        ).fetchone()[0]
        frames = conn.execute("SELECT count(*) FROM frames WHERE session_id = ?", [sid]).fetchone()[0]
    assert {r["command_id"] for r in results} <= commands
    assert {r["decision_id"] for r in results} <= decisions
    assert last_pose is not None and last_pose >= killed_at - 1.0
    assert frames > 5
