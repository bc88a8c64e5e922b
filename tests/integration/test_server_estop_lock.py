"""The e-stop never waits for SQLite: a real second sqlite3 connection holds the write lock (BEGIN IMMEDIATE)
while a real server and a simulated Fetch run; the e-stop reaches the robot during the lock, and its record is
in SQLite once the lock is gone - also after a kill -9 of the server during the lock (journal replay)."""

from __future__ import annotations

import os
import signal
import sqlite3
import threading
import time

import pytest

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge, WsClient

pytestmark = [pytest.mark.integration, pytest.mark.slow]
LOCK_S = 5.0


class WriteLock:
    """A second connection holding BEGIN IMMEDIATE on the study record until `release()` (or `seconds`)."""

    def __init__(self, db, seconds: float = LOCK_S):
        self.held, self.released_at = threading.Event(), None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._hold, args=(db, seconds), daemon=True)
        self._thread.start()
        assert self.held.wait(10), "could not take the write lock"

    def _hold(self, db, seconds: float) -> None:
        conn = sqlite3.connect(db, timeout=30, isolation_level=None)
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("UPDATE sessions SET notes = notes")
        self.held.set()
        self._stop.wait(seconds)
        self.released_at = time.time()
        conn.execute("ROLLBACK")
        conn.close()

    def release(self) -> None:
        self._stop.set()
        self._thread.join(10)


def rows(db, sql: str, params=()) -> list:
    with sqlite3.connect(db, timeout=30) as conn:
        return conn.execute(sql, params).fetchall()


def start(tmp_path, robot: str):
    server = ServerProcess(tmp_path)
    bridge = SimBridge(robot, server.zenoh_endpoint, 1.0)
    server.wait_robot(robot)
    sid = server.post(
        "/api/sessions", {"participant_code": "P1", "condition": "teleop", "robot_id": robot}
    ).json()["id"]
    wait_until(lambda: server.robot(robot)["state"], 10, "robot state")
    return server, bridge, sid


def approach_under_way(server: ServerProcess, robot: str) -> None:
    assert (
        server.post(f"/api/robots/{robot}/primitive", {"primitive": "APPROACH", "otp": "LEFT"}).status_code
        == 200
    )
    wait_until(
        lambda: (server.robot(robot)["state"] or {}).get("primitive") == "APPROACH", 5, "APPROACH under way"
    )


def test_estop_reaches_the_robot_while_another_connection_holds_the_write_lock(tmp_path):
    server, bridge, sid = start(tmp_path, "lock1")
    ws = WsClient(server)
    try:
        approach_under_way(server, "lock1")
        lock = WriteLock(server.db)
        answer = server.post("/api/robots/lock1/estop")
        assert answer.status_code == 200, answer.text
        command_id = answer.json()["command_id"]
        ack = ws.wait(
            lambda m: (
                m["type"] == "command" and m["command"]["command_id"] == command_id and m["command"]["acked"]
            ),
            10,
            "the robot's e-stop ack",
        )
        held = server.robot("lock1")
        recording = server.http.get("/api/health").json()["recording"]
        assert lock.released_at is None, "the e-stop waited for the lock"
        assert held["estop"]["robot_confirmed"] and (held["state"] or {}).get("estopped")
        assert recording["pending_journal_entries"] >= 1 and recording["behind_s"] > 0, recording
        assert rows(server.db, "SELECT count(*) FROM commands WHERE id = ?", [command_id]) == [(0,)]
        lock.release()
        assert ack["_received"] < lock.released_at
        wait_until(
            lambda: rows(server.db, "SELECT name FROM commands WHERE id = ?", [command_id]) == [("ESTOP",)],
            15,
            "the e-stop's row in SQLite after the lock",
        )
        assert rows(
            server.db, "SELECT count(*) FROM events WHERE kind = 'estop' AND session_id = ?", [sid]
        ) == [(1,)]
        assert rows(
            server.db, "SELECT action FROM decisions WHERE session_id = ? AND action = 'estop'", [sid]
        )
        wait_until(
            lambda: server.http.get("/api/health").json()["recording"]["pending"] == 0, 15, "caught up"
        )
    finally:
        ws.close()
        bridge.stop()
        server.stop()


def test_an_estop_sent_during_the_lock_is_in_the_record_after_kill_9(tmp_path):
    server, bridge, sid = start(tmp_path, "lock2")
    try:
        approach_under_way(server, "lock2")
        lock = WriteLock(server.db, seconds=60)
        command_id = server.post("/api/robots/lock2/estop").json()["command_id"]
        wait_until(lambda: server.robot("lock2")["estop"]["robot_confirmed"], 10, "the robot's e-stop ack")
        os.kill(server.proc.pid, signal.SIGKILL)
        server.proc.wait(5)
        lock.release()
        assert rows(server.db, "SELECT count(*) FROM commands WHERE id = ?", [command_id]) == [(0,)]
    finally:
        bridge.stop()
        server.stop()
    again = ServerProcess(tmp_path)  # start-up replays the journal
    try:
        assert rows(server.db, "SELECT name, session_id FROM commands WHERE id = ?", [command_id]) == [
            ("ESTOP", sid)
        ]
        assert rows(
            server.db, "SELECT count(*) FROM events WHERE kind = 'estop' AND session_id = ?", [sid]
        ) == [(1,)]
        assert rows(server.db, "PRAGMA integrity_check") == [("ok",)]
    finally:
        again.stop()
    with sqlite3.connect(server.db) as conn:  # a second start applies nothing twice
        applied = conn.execute("SELECT applied_through FROM journal_state").fetchone()[0]
    again = ServerProcess(tmp_path)
    again.stop()
    assert rows(server.db, "SELECT count(*) FROM commands WHERE id = ?", [command_id]) == [(1,)]
    assert rows(server.db, "SELECT applied_through FROM journal_state") == [(applied,)]
