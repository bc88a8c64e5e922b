"""After `handover-console demo`, the README's `export SESSION --out FILE.csv` finds the demo's session:
the demo records into the database every other command reads (data/handover.db, or HANDOVER_DATABASE)."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys

import httpx
import pytest

from tests.integration.bridge_rig import REPO, wait_until
from tests.integration.test_server_demo import start_demo

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def frames_of(db, session_id: int) -> int:
    if not db.exists():
        return 0
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT count(*) FROM frames WHERE session_id = ?", [session_id]).fetchone()[0]


def test_the_readme_export_finds_the_demos_session(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("HANDOVER_DATABASE", "HANDOVER_DB")}
    env["PYTHONPATH"] = str(REPO)
    proc, lines = start_demo(None, cwd=tmp_path, env=env)  # no --db, no variable: the defaults
    db = tmp_path / "data" / "handover.db"
    try:
        text = lambda: "".join(lines)  # noqa: E731
        wait_until(
            lambda: "bridge pid" in text() or proc.poll() is not None, 60, "the demo's URLs", poll=0.05
        )
        assert "study record: data/handover.db" in text(), text()
        operator = re.search(r"operator:\s+(http://127\.0\.0\.1:\d+)/\?token=(\S+)", text())
        assert operator, text()
        headers = {"Authorization": f"Bearer {operator.group(2)}", "X-Client-Id": "readme"}
        with httpx.Client(base_url=operator.group(1), timeout=10, headers=headers) as http:
            wait_until(
                lambda: any(r["alive"] for r in http.get("/api/health").json()["robots"]), 30, "the robot"
            )
            body = {"participant_code": "P-demo", "condition": "assist", "robot_id": "fetch1"}
            session = http.post("/api/sessions", json=body)
            assert session.status_code == 201, session.text
            session_id = session.json()["id"]
            wait_until(lambda: frames_of(db, session_id) >= 5, 30, "the demo's frames in data/handover.db")
            http.post(f"/api/sessions/{session_id}/end")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0, text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    cli = [sys.executable, "-m", "server.cli"]
    export = subprocess.run(
        [*cli, "export", str(session_id), "--out", "FILE.csv"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert export.returncode == 0, export.stderr
    rows = (tmp_path / "FILE.csv").read_text().splitlines()
    assert len(rows) - 1 == frames_of(db, session_id) >= 5
    info = subprocess.run(
        [*cli, "db", "info"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )
    assert info.returncode == 0 and "database: data/handover.db" in info.stdout
